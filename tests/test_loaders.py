"""Scene files (jaxrt.loaders): Mitsuba 3 XML and dicts in, Mitsuba 3 XML out, errors that name the line."""

import math
import os
import textwrap

import numpy as np
import pytest
import trimesh

import jaxrt
from jaxrt.camera import make_camera
from jaxrt.loaders import SceneFileError, export_scene, load_scene
from jaxrt.loaders.mitsuba import look_at_matrix


def _same_scene(p, q):
    """Every array of two presets' scenes and cameras, bit for bit (vertices as corners: the file
    stores each material's run of triangles with its own vertex list)."""
    a, b = p.scene, q.scene
    pairs = [(a.triangles.vertices, b.triangles.vertices), (a.triangles.material, b.triangles.material),
             (a.spheres.center, b.spheres.center), (a.spheres.radius, b.spheres.radius),
             (a.spheres.material, b.spheres.material), (a.light.position, b.light.position),
             (a.light.power, b.light.power), (a.ambient, b.ambient), (a.void, b.void),
             (p.camera.position, q.camera.position), (p.camera.rotation, q.camera.rotation),
             (p.camera.focal, q.camera.focal)]
    pairs += [(a.materials.params[k], b.materials.params[k]) for k in a.materials.params]
    for x, y in pairs:
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert a.materials.kinds == b.materials.kinds
    assert (p.camera.width, p.camera.height) == (q.camera.width, q.camera.height)
    assert p.settings == q.settings
    assert (a.area_light is None) == (b.area_light is None)
    if a.area_light is not None:
        for k in ("corner", "edge_u", "edge_v", "power"):
            np.testing.assert_array_equal(np.asarray(getattr(a.area_light, k)), np.asarray(getattr(b.area_light, k)))
        assert (a.area_light.nx, a.area_light.ny, a.area_light.jittered) == (
            b.area_light.nx, b.area_light.ny, b.area_light.jittered)


# cornell: the default; fig02: flat shading; fig29: spheres, glass, mirror, semi-specular,
# void and new colours; fig31: the area light; fig39: the closed room (fixture, 16x16 grid, AA).
@pytest.mark.parametrize("name", ["cornell", "fig02", "fig29", "fig31", "fig39"])
def test_export_then_load_gives_the_same_scene(tmp_path, name):
    p = jaxrt.get_preset(name, 24, 24)
    written = export_scene(p, tmp_path / f"{name}.xml")
    assert all(os.path.isfile(f) for f in written)
    _same_scene(p, load_scene(written[0]))


def test_export_then_load_gives_the_same_image(tmp_path):
    p = jaxrt.get_preset("fig15", 24, 24)  # spheres and shadows: every kind of primitive
    q = load_scene(export_scene(p, tmp_path / "fig15.xml")[0])
    a = np.asarray(jaxrt.render(p.scene, p.camera, p.settings))
    b = np.asarray(jaxrt.render(q.scene, q.camera, q.settings))
    np.testing.assert_array_equal(a, b)  # same arrays in, same program: the same bits out
    assert a.max() > 0.1  # a lit box, not two black images


def test_smooth_mesh_round_trips_with_its_normals(tmp_path):
    ball = trimesh.creation.icosphere(subdivisions=1, radius=0.3)
    ball.export(tmp_path / "ball.ply", vertex_normal=True)
    mesh = jaxrt.meshes.load_mesh(tmp_path / "ball.ply")
    assert mesh.normals is not None
    p = jaxrt.get_preset("cornell", 16, 16)
    p = jaxrt.Preset("ball", "a ball", jaxrt.scene.add_meshes(p.scene, [(mesh, jaxrt.make_material())]), p.camera,
                     p.settings)
    q = load_scene(export_scene(p, tmp_path / "scene.xml")[0])
    _same_scene(p, q)
    a, b = p.scene.triangles, q.scene.triangles
    # The PLY stores the float32 normals; trimesh reads them back (renormalised: a few ulps).
    np.testing.assert_allclose(np.asarray(b.normals)[np.asarray(b.faces)], np.asarray(a.normals)[np.asarray(a.faces)],
                               atol=1e-6)


def _write(folder, name, text):
    path = folder / name
    path.write_text(textwrap.dedent(text).strip() + "\n")
    return path


SCENE = """
    <scene version="3.0.0">
        <default name="half" value="0.5"/>
        <default name="size" value="2"/>
        <integrator type="direct"/>
        <sensor type="perspective">
            <float name="fov" value="$fov"/>
            <transform name="to_world">
                <lookat origin="0, 0, -3" target="0, 0, 0" up="0, -1, 0"/>
            </transform>
            <film type="hdrfilm">
                <integer name="width" value="40"/>
                <integer name="height" value="20"/>
            </film>
        </sensor>
        <bsdf type="diffuse" id="grey"><rgb name="reflectance" value="$half"/></bsdf>
        <bsdf type="twosided" id="red"><bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.1, 0.1"/></bsdf></bsdf>
        <shape type="cube">
            <transform name="to_world">
                <scale value="0.25"/>
                <rotate y="1" angle="90"/>
                <translate x="0.5" y="$size" z="0"/>
            </transform>
            <ref id="red"/>
        </shape>
        <shape type="rectangle">
            <transform name="to_world">
                <matrix value="2 0 0 0  0 0 2 1  0 2 0 0  0 0 0 1"/>
            </transform>
            <ref id="grey"/>
        </shape>
        <shape type="sphere">
            <point name="center" x="0" y="0" z="1"/>
            <float name="radius" value="0.5"/>
            <transform name="to_world"><scale value="2"/></transform>
            <bsdf type="conductor"/>
        </shape>
        <shape type="sphere">
            <bsdf type="dielectric"><float name="int_ior" value="1.5"/><string name="ext_ior" value="water"/></bsdf>
        </shape>
        <shape type="sphere">
            <point name="center" value="3, 0, 0"/>
            <bsdf type="blendbsdf">
                <float name="weight" value="0.25"/>
                <bsdf type="diffuse"><rgb name="reflectance" value="0.2, 0.4, 0.6"/></bsdf>
                <bsdf type="conductor"><string name="material" value="none"/></bsdf>
            </bsdf>
        </shape>
        <include filename="lights.xml"/>
    </scene>
"""
LIGHTS = """
    <scene version="3.0.0">
        <emitter type="point">
            <point name="position" value="0, -0.5, -0.7"/>
            <rgb name="intensity" value="1, 2, 3"/>
        </emitter>
        <emitter type="constant"><rgb name="radiance" value="0.1, 0.2, 0.3"/></emitter>
    </scene>
"""


@pytest.fixture
def scene_file(tmp_path):
    _write(tmp_path, "lights.xml", LIGHTS)
    return _write(tmp_path, "scene.xml", SCENE)


def test_a_hand_written_file_maps_onto_jaxrt(scene_file):
    p = load_scene(scene_file, fov=str(math.degrees(2 * math.atan(0.5))))
    s = p.scene
    # The cube: [-1, 1]^3 scaled by 0.25, turned 90 degrees about y (x -> -z), moved to (0.5, 2, 0).
    corners = np.asarray(s.triangles.vertices)[:12].reshape(-1, 3)
    np.testing.assert_allclose(corners.min(0), [0.25, 1.75, -0.25], atol=1e-6)  # float32 of a rotation: ulps
    np.testing.assert_allclose(corners.max(0), [0.75, 2.25, 0.25], atol=1e-6)
    # The rectangle's matrix (row-major) takes (x, y, 0) to (2x, 1, 2y).
    rect = np.asarray(s.triangles.vertices)[12:].reshape(-1, 3)
    np.testing.assert_array_equal(np.unique(rect, axis=0), [[-2, 1, -2], [-2, 1, 2], [2, 1, -2], [2, 1, 2]])
    # Spheres: centre and radius under to_world's uniform scale; Mitsuba's defaults.
    np.testing.assert_array_equal(np.asarray(s.spheres.center), [[0, 0, 2], [0, 0, 0], [3, 0, 0]])
    np.testing.assert_array_equal(np.asarray(s.spheres.radius), [1.0, 1.0, 1.0])
    kinds = [s.materials.kinds[i] for i in np.asarray(s.spheres.material)]
    assert kinds == ["mirror", "glass_fresnel", "semi_specular"]
    rows = np.asarray(s.spheres.material)
    assert float(s.materials.ior[rows[1]]) == np.float32(1.5 / 1.3330)  # int_ior / ext_ior ('water')
    assert float(s.materials.reflectance[rows[2]]) == 0.75  # the diffuse BSDF's share, 1 - weight
    np.testing.assert_allclose(np.asarray(s.materials.albedo[rows[2]]), [0.2, 0.4, 0.6], rtol=1e-7)
    # The declared BSDFs hold the first rows, in order; $half filled the grey one.
    assert s.materials.kinds[:2] == ("diffuse", "diffuse")
    np.testing.assert_array_equal(np.asarray(s.materials.albedo[0]), [0.5, 0.5, 0.5])
    # Lights (from the include): P = 4 pi I; the constant emitter is the void colour.
    np.testing.assert_allclose(np.asarray(s.light.power), 4 * np.pi * np.array([1, 2, 3]), rtol=1e-7)
    np.testing.assert_allclose(np.asarray(s.void), [0.1, 0.2, 0.3], rtol=1e-7)
    np.testing.assert_array_equal(np.asarray(s.ambient), [0, 0, 0])
    # The lookat is jaxrt's default camera; fov 2 atan(1/2) along x is f = W.
    c, ref = p.camera, make_camera(40, 20)
    np.testing.assert_allclose(np.asarray(c.rotation), np.asarray(ref.rotation), atol=1e-7)
    np.testing.assert_array_equal(np.asarray(c.position), np.asarray(ref.position))
    assert (c.width, c.height) == (40, 20) and float(c.focal) == pytest.approx(40, rel=1e-6)
    assert p.settings.integrator == "direct" and p.settings.model == "physical"


def test_size_override_keeps_the_field_of_view(scene_file):
    p = load_scene(scene_file, width=80, height=40, fov="30")
    assert (p.camera.width, p.camera.height) == (80, 40)
    assert float(p.camera.fov_degrees) == pytest.approx(30, rel=1e-6)


def test_a_dict_reads_like_the_file(tmp_path):
    d = {
        "type": "scene",
        "sensor": {"type": "perspective", "fov": 40.0, "to_world": look_at_matrix([1, 2, 3], [0, 0, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 16, "height": 16}},
        "box": {"type": "cube", "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.1, 0.2, 0.3]}}},
        "light": {"type": "point", "position": [0, -2, 0], "intensity": {"type": "rgb", "value": 2.0}},
    }
    p = load_scene(d)
    assert p.scene.triangles.count == 12
    np.testing.assert_allclose(np.asarray(p.scene.materials.albedo[0]), [0.1, 0.2, 0.3], rtol=1e-7)
    np.testing.assert_allclose(np.asarray(p.scene.light.power), [8 * np.pi] * 3, rtol=1e-7)
    # Mitsuba's camera looks along +z of to_world; jaxrt's forward is the same, right = -left.
    fwd = -np.array([1, 2, 3]) / np.sqrt(14)
    np.testing.assert_allclose(np.asarray(p.camera.forward), fwd, atol=1e-6)
    np.testing.assert_allclose(np.asarray(p.camera.down) @ np.array([0, 1, 0]) < 0, True)  # up is +y here


def _bad(tmp_path, body, **params):
    _write(tmp_path, "lights.xml", LIGHTS)
    path = _write(tmp_path, "bad.xml", f'<scene version="3.0.0">\n{body}\n</scene>')
    with pytest.raises(SceneFileError) as e:
        load_scene(path, **params)
    return str(e.value)


@pytest.mark.parametrize("body, line, words", [
    ('<shape type="cube"><bsdf type="roughplastic"/></shape>', 2, ["roughplastic", "diffuse", "dielectric"]),
    ('<shape type="teapot"/>', 2, ["teapot", "rectangle"]),
    ('<camera type="perspective"/>', 2, ["<camera>", "sensor"]),
    ('<shape type="cube"><float name="size" value="1"/></shape>', 2, ["'size'", "to_world"]),
    ('<shape type="cube"><ref id="nope"/></shape>', 2, ["nope", "declare"]),
    ('<shape type="cube"><rgb name="x" value="$colour"/></shape>', 2, ["$colour", "<default"]),
    ('<shape type="ply"><string name="filename" value="missing.ply"/></shape>', 2, ["missing.ply", "no such"]),
    ('<shape type="obj"/>', 2, ["filename"]),
    ('<emitter type="spot"/>', 2, ["spot", "point"]),
    ('<shape type="cube"><bsdf type="diffuse"><texture type="bitmap" name="reflectance"/></bsdf></shape>', 2,
     ["texture", "<rgb>"]),
    ('<shape type="cube"><bsdf type="diffuse"><spectrum name="reflectance" value="400:0.1, 700:0.5"/></bsdf></shape>',
     2, ["spectrum", "rgb"]),
    ('<shape type="sphere"><emitter type="area"/></shape>', 2, ["rectangle"]),
    ('<include filename="bad.xml"/>', 2, ["itself", "cycle"]),
    ('<shape type="cube">', 3, ["well-formed"]),
    ('<include filename="lights.xml"/>\n<emitter type="point"/>', 3, ["second point emitter"]),
    ('<shape type="cube"><bsdf type="conductor"><string name="material" value="Unobtainium"/></bsdf></shape>', 2,
     ["Unobtainium", "gold", "eta and k"]),
    ('<shape type="cube"><bsdf type="roughconductor"><float name="alpha_u" value="0.1"/></bsdf></shape>', 2,
     ["isotropic", "alpha"]),
    ('<shape type="cube"><bsdf type="roughdielectric"><float name="alpha" value="2"/></bsdf></shape>', 2,
     ["alpha 2.0", "[0, 1]"]),
    ('<shape type="cube"><bsdf type="plastic"><boolean name="nonlinear" value="true"/></bsdf></shape>', 2,
     ["nonlinear", "false"]),
    ('<shape type="cube"><bsdf type="conductor"><rgb name="eta" value="0.2"/></bsdf></shape>', 2,
     ["both eta and k"]),
])
def test_bad_files_name_the_line_and_the_fix(tmp_path, body, line, words):
    message = _bad(tmp_path, body)
    assert f"bad.xml:{line}" in message, message
    for w in words:
        assert w in message, message
    assert "\n" not in message


def test_cli_exports_and_refuses(tmp_path, capsys):
    from jaxrt.cli import main

    out = tmp_path / "fig15.xml"
    assert main(["export", "--scene", "fig15", "--width", "16", "--height", "16", str(out)]) == 0
    _same_scene(jaxrt.get_preset("fig15", 16, 16), load_scene(out))
    assert main(["export", "--scene", "fig15", str(tmp_path / "no" / "x.xml")]) == 2
    assert "does not exist" in capsys.readouterr().err
    bad = _write(tmp_path, "bad.xml", '<scene version="3.0.0"><shape type="teapot"/></scene>')
    assert main(["render", str(bad), "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "bad.xml:1" in err and "teapot" in err


def test_a_mesh_file_without_normals_is_smooth_as_in_mitsuba(tmp_path):
    box = trimesh.creation.box(extents=(2, 2, 2))  # 8 shared corners, 12 triangles
    box.export(tmp_path / "box.ply", vertex_normal=False)
    body = '<shape type="ply"><string name="filename" value="box.ply"/>{}</shape>'
    smooth = load_scene(_write(tmp_path, "a.xml", f'<scene version="3.0.0">{body.format("")}</scene>')).scene
    # Angle-weighted: each corner sees 90 degrees of each of its three faces, so its normal is
    # the corner's direction (1, 1, 1) / sqrt(3) up to sign, whatever the triangulation.
    t = smooth.triangles
    n, p = np.asarray(t.normals)[np.asarray(t.faces)], np.asarray(t.points)[np.asarray(t.faces)]
    np.testing.assert_allclose(np.abs(n), np.abs(p) / np.sqrt(3), atol=1e-6)  # float32 of 1/sqrt(3)
    flat = '<boolean name="face_normals" value="true"/>'
    assert load_scene(_write(tmp_path, "b.xml", f'<scene version="3.0.0">{body.format(flat)}</scene>')
                      ).scene.triangles.normals is None


def test_bad_numbers_name_the_shape(tmp_path):
    message = _bad(tmp_path, '<shape type="cube">\n<transform name="to_world"><scale value="1e39"/></transform></shape>')
    assert "bad.xml:2" in message and 'shape type="cube"' in message and "float32" in message, message


def test_mitsuba_metals_rough_surfaces_and_plastic_map_onto_the_physical_kinds(tmp_path):
    """Each Mitsuba BSDF becomes the jaxrt kind with the same model and parameters
    (docs/materials.md): named metals take the same RGB eta and k as ``metal=``,
    IOR names their numbers, Mitsuba's defaults (alpha 0.1, polypropylene) apply."""
    from jaxrt.materials.metals import METALS

    body = """
    <shape type="cube" id="a"><bsdf type="conductor"><string name="material" value="Au"/></bsdf></shape>
    <shape type="cube" id="b"><bsdf type="roughconductor"><string name="distribution" value="ggx"/>
        <float name="alpha" value="0.3"/><rgb name="eta" value="0.2, 0.9, 1.1"/><rgb name="k" value="3.9, 2.4, 2.1"/>
        <rgb name="specular_reflectance" value="0.5"/></bsdf></shape>
    <shape type="cube" id="c"><bsdf type="roughdielectric"><string name="distribution" value="ggx"/>
        <string name="int_ior" value="water"/></bsdf></shape>
    <shape type="cube" id="d"><bsdf type="plastic"><rgb name="diffuse_reflectance" value="0.1, 0.2, 0.3"/></bsdf></shape>
    <shape type="cube" id="e"><bsdf type="conductor"/></shape>
    """
    path = _write(tmp_path, "metals.xml", f'<scene version="3.0.0">{body}</scene>')
    m = load_scene(path).scene.materials
    row = {k: i for i, k in enumerate(m.kinds)}
    assert set(row) >= {"conductor", "rough_conductor", "rough_dielectric", "plastic", "mirror"}
    p = {n: np.asarray(v) for n, v in m.params.items()}
    np.testing.assert_allclose(p["eta"][row["conductor"]], METALS["gold"]["eta"], rtol=1e-6)
    np.testing.assert_allclose(p["k"][row["conductor"]], METALS["gold"]["k"], rtol=1e-6)
    rc = row["rough_conductor"]
    np.testing.assert_allclose([p["alpha"][rc], *p["eta"][rc], *p["specular"][rc]],
                               [0.3, 0.2, 0.9, 1.1, 0.5, 0.5, 0.5], rtol=1e-6)
    rd = row["rough_dielectric"]
    np.testing.assert_allclose([p["ior"][rd], p["alpha"][rd]], [1.3330 / 1.000277, 0.1], rtol=1e-6)
    np.testing.assert_allclose([*p["albedo"][row["plastic"]], p["ior"][row["plastic"]]],
                               [0.1, 0.2, 0.3, 1.49 / 1.000277], rtol=1e-6)


def test_beckmann_is_rendered_as_ggx_with_a_warning(tmp_path):
    path = _write(tmp_path, "beck.xml", '<scene version="3.0.0"><shape type="cube">'
                  '<bsdf type="roughconductor"><string name="material" value="Cu"/></bsdf></shape></scene>')
    with pytest.warns(UserWarning, match=r"beck.xml:1.*Beckmann.*GGX.*distribution"):
        m = load_scene(path).scene.materials
    assert "rough_conductor" in m.kinds


@pytest.mark.parametrize("kind, params", [
    ("conductor", dict(metal="gold")),
    ("rough_conductor", dict(metal="copper", alpha=0.25, specular=(0.9, 0.8, 0.7))),
    ("rough_dielectric", dict(ior=1.33, alpha=0.2)),
    ("plastic", dict(albedo=(0.2, 0.4, 0.6), ior=1.6)),
    ("dielectric", dict(ior=1.7)),
])
def test_physical_kinds_export_and_load_back(tmp_path, kind, params):
    import dataclasses

    from jaxrt.scene import make_material

    p = jaxrt.get_preset("cornell-path", 8, 8)
    scene = jaxrt.cornell_scene(area_light=(1, 1, False), materials={"tall block": make_material(kind, **params)})
    p = dataclasses.replace(p, scene=scene)
    assert kind in scene.materials.kinds
    _same_scene(p, load_scene(export_scene(p, tmp_path / "x.xml")[0]))


def test_area_emitters_keep_their_radiance_for_the_path_tracer(tmp_path):
    """A file's area emitter of radiance L is a surface emitting L (what ``path`` and ``photon``
    see, as Mitsuba does) and, for the report's grid, a light of power 4 pi A L. Exported,
    a path-traced scene writes its emitter's own radiance, P / (pi A)."""
    import xml.etree.ElementTree as ET

    body = """<shape type="rectangle"><transform name="to_world"><scale x="0.5" y="0.25"/></transform>
        <emitter type="area"><rgb name="radiance" value="5, 4, 3"/></emitter></shape>
        <integrator type="path"><integer name="max_depth" value="6"/><integer name="rr_depth" value="3"/></integrator>"""
    path = _write(tmp_path, "area.xml", f'<scene version="3.0.0">{body}</scene>')
    p = load_scene(path)
    m = p.scene.materials
    row = m.kinds.index("emitter")
    np.testing.assert_allclose(np.asarray(m.params["radiance"][row]), [5, 4, 3], rtol=1e-7)
    area = 1.0 * 0.5  # Mitsuba's rectangle is [-1, 1]^2, scaled by 0.5 x 0.25
    np.testing.assert_allclose(np.asarray(p.scene.area_light.power), 4 * np.pi * area * np.array([5, 4, 3]), rtol=1e-6)
    assert (p.settings.integrator, p.settings.max_depth, p.settings.rr_depth) == ("path", 6, 3)

    q = jaxrt.get_preset("cornell-path", 8, 8)
    xml = ET.parse(export_scene(q, tmp_path / "cp.xml")[0]).getroot()
    written = [e.find("rgb").get("value") for e in xml.iter("emitter") if e.get("type") == "area"]
    row = q.scene.materials.kinds.index("emitter")
    np.testing.assert_allclose([float(v) for v in written[0].split(",")],
                               np.asarray(q.scene.materials.params["radiance"][row]), rtol=1e-6)
    integrator = xml.find("integrator")
    assert integrator.get("type") == "path"
    assert {i.get("name"): int(i.get("value")) for i in integrator} == {"max_depth": 8, "rr_depth": 5}
