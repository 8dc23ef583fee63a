"""Meshes from files (jaxrt.meshes): every format round-trips, bad files get one clear line."""

import os

import numpy as np
import pytest
import trimesh

from jaxrt.meshes import Mesh, MeshError, load_mesh
from jaxrt.scene import SceneError, make_material, make_scene

# Its tests share module-scoped fixtures: pytest-xdist (--dist loadgroup) keeps them on one worker.
pytestmark = pytest.mark.xdist_group("meshes")


def _sorted_triangles(tris):
    """Triangles as a canonical set: corners rotated so the smallest comes first, then rows sorted.

    A format may renumber vertices (STL stores three per face) but keeps each
    face's corners and winding, so this is what must survive a round trip.
    """
    tris = np.round(np.asarray(tris, np.float64), 6)
    out = []
    for t in tris:
        k = min(range(3), key=lambda i: tuple(t[i]))
        out.append(np.roll(t, -k, axis=0).reshape(-1))
    out = np.asarray(out)
    return out[np.lexsort(out.T[::-1])]


@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(subdivisions=2, radius=0.5)


@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "off", "glb"])
def test_every_format_round_trips(tmp_path, sphere, ext):
    path = tmp_path / f"sphere.{ext}"
    sphere.export(path)
    mesh = load_mesh(path)
    assert mesh.faces.shape == (320, 3)
    # Indexed formats keep the 162 shared vertices; STL has none to share.
    assert len(mesh.vertices) == (960 if ext == "stl" else 162)
    # Written as float32 by some formats: 1e-6 of a unit sphere.
    np.testing.assert_allclose(_sorted_triangles(mesh.triangles), _sorted_triangles(sphere.triangles), atol=2e-6)


def test_obj_keeps_normals_uvs_and_mtl_colour(tmp_path):
    (tmp_path / "c.mtl").write_text("newmtl red\nKd 0.8 0.1 0.05\n")
    (tmp_path / "c.obj").write_text(
        "mtllib c.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvn 0 0 1\n"
        "usemtl red\nf 1/1/1 2/2/1 3/3/1\n"
    )
    mesh = load_mesh(tmp_path / "c.obj")
    np.testing.assert_allclose(mesh.normals, [[0, 0, 1]] * 3)
    np.testing.assert_allclose(np.sort(mesh.uvs, axis=0), [[0, 0], [0, 0], [1, 1]])
    # Kd is a linear reflectance; trimesh hands it over as 8 bits (1/255 steps).
    np.testing.assert_allclose(mesh.face_colour, [[0.8, 0.1, 0.05]], atol=1 / 255)


def test_ply_vertex_normals_are_kept_and_absent_ones_are_not_invented(tmp_path, sphere):
    s = sphere.copy()
    _ = s.vertex_normals
    s.export(tmp_path / "n.ply", vertex_normal=True)
    with_normals = load_mesh(tmp_path / "n.ply")
    np.testing.assert_allclose(np.linalg.norm(with_normals.normals, axis=1), 1.0, atol=1e-6)
    # On a sphere the vertex normal is the position's direction (to the file's float32 precision).
    v = with_normals.vertices
    np.testing.assert_allclose(with_normals.normals, v / np.linalg.norm(v, axis=1, keepdims=True), atol=1e-2)
    trimesh.creation.icosphere(subdivisions=1).export(tmp_path / "plain.ply")
    assert load_mesh(tmp_path / "plain.ply").normals is None


def test_transformed_moves_points_and_keeps_outside_out(sphere):
    mesh = Mesh(sphere.vertices, sphere.faces, normals=np.asarray(sphere.vertex_normals))
    m = np.diag([2.0, 2.0, 2.0, 1.0])
    m[:3, 3] = [1, 2, 3]
    moved = mesh.transformed(m)
    np.testing.assert_allclose(moved.vertices, sphere.vertices * 2 + [1, 2, 3])
    mirrored = mesh.transformed(np.diag([-1.0, 1, 1, 1]))
    # Face normals of a mirrored closed mesh still point outward: the winding was flipped.
    t = mirrored.triangles
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    assert (np.einsum("ij,ij->i", n, t.mean(axis=1)) > 0).all()
    with pytest.raises(MeshError, match="singular"):
        mesh.transformed(np.diag([1.0, 0, 1, 1]))


@pytest.mark.parametrize(
    "name, text, match",
    [
        ("empty.obj", "v 0 0 0\nv 1 0 0\n", "no triangles"),
        ("index.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n", r"index\.obj:4: face names vertex 7, but only 3"),
        ("zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "OBJ indices start at 1"),
        ("word.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf a b c\n", r"word\.obj:4: face corner 'a'"),
        ("nan.obj", "v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "vertex 0 is .*finite"),
        ("junk.ply", "ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n", "not a readable PLY"),
        ("junk.glb", "not a glb file at all", "not a readable GLB"),
        ("mesh.fbx", "", "unknown mesh format '.fbx'"),
    ],
)
def test_bad_files_get_one_line_naming_file_and_fix(tmp_path, name, text, match):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(MeshError, match=match) as err:
        load_mesh(path)
    assert "\n" not in str(err.value) and name in str(err.value)


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(MeshError, match="no such mesh file"):
        load_mesh(tmp_path / "nothere.obj")
    if os.geteuid() != 0:  # root reads any file: the permission case only exists for others
        p = tmp_path / "locked.obj"
        p.write_text("v 0 0 0\n")
        p.chmod(0)
        with pytest.raises(MeshError, match="cannot read"):
            load_mesh(p)


def test_out_of_range_faces_in_a_mesh_object():
    with pytest.raises(SceneError, match=r"meshes\[0\].*face 1 names vertex \[0, 1, 5\].*3 vertices"):
        make_scene(meshes=[(Mesh(np.eye(3), np.array([[0, 1, 2], [0, 1, 5]])), 0)], materials=[make_material()])


def test_meshes_join_the_scene_indexed_with_their_normals(sphere):
    mesh = Mesh(sphere.vertices, sphere.faces, normals=np.asarray(sphere.vertex_normals))
    tri = np.array([[[0, 0, 2.0], [1, 0, 2], [0, 1, 2]]])
    scene = make_scene(triangles=tri, meshes=[(mesh, 1)], materials=[make_material(), make_material()], bvh=False)
    t = scene.triangles
    assert t.count == 1 + 320 and t.points.shape == (3 + 162, 3)
    np.testing.assert_array_equal(np.asarray(t.material), [0] + [1] * 320)
    np.testing.assert_array_equal(np.asarray(t.vertices[0]), tri[0])
    # The triangle soup has no normals: zero rows, shaded flat.
    np.testing.assert_array_equal(np.asarray(t.normals[:3]), 0)
    np.testing.assert_allclose(np.asarray(t.normals[3:]), sphere.vertex_normals, atol=1e-6)


def test_zero_area_faces_are_left_out_with_a_warning():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0]], float)
    mesh = Mesh(v, np.array([[0, 1, 2], [0, 1, 3]]))  # the second is a line
    with pytest.warns(UserWarning, match="1 of 2 triangles have no area"):
        scene = make_scene(meshes=[(mesh, 0)], materials=[make_material()])
    assert scene.triangles.count == 1


def test_cli_puts_meshes_in_the_box(tmp_path, capsys, sphere):
    from jaxrt.cli import main
    from jaxrt.io import load_image

    sphere.export(tmp_path / "ball.ply")
    size = ["--width", "24", "--height", "24"]
    assert main(["render", *size, "-o", str(tmp_path / "plain.npy")]) == 0
    assert main(["render", *size, "--mesh", str(tmp_path / "ball.ply"), "--mesh-at=0,1,-0.3", "--mesh-size", "0.9",
                 "-o", str(tmp_path / "ball.npy")]) == 0
    plain, ball = load_image(tmp_path / "plain.npy"), load_image(tmp_path / "ball.npy")
    changed = np.abs(ball - plain).max(axis=-1) > 1e-3
    # A 0.9-wide ball on the floor, behind the short block, shows in the lower middle
    # (rows 13-22 at 24 px, measured) and changes nothing in the upper half.
    assert changed[14:20, 9:14].all() and not changed[:12].any()
    capsys.readouterr()


@pytest.mark.parametrize("args, message", [
    (["--mesh", "nothere.obj"], "--mesh: nothere.obj: no such mesh file"),
    (["--mesh", "BALL", "--mesh-at", "1,2"], "--mesh-at: expected X,Y,Z"),
    (["--mesh", "BALL", "--mesh-at", "0,1,0", "--mesh-at", "0,1,0"], "2 given for 1 --mesh"),
    (["--mesh", "BALL", "--mesh-size", "0"], "--mesh-size: expected a size > 0"),
])
def test_cli_mesh_errors_are_one_line(tmp_path, capsys, sphere, args, message):
    from jaxrt.cli import main

    sphere.export(tmp_path / "ball.obj")
    args = [str(tmp_path / "ball.obj") if a == "BALL" else a for a in args]
    os.chdir(tmp_path)
    code = main(["render", "--width", "8", "--height", "8", "-o", str(tmp_path / "x.png"), *args])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
