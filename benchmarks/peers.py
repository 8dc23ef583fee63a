"""jaxrt against Mitsuba 3 (``llvm_ad_rgb``) on the same work, in one run.

    pip install -e ".[bench]"          # mitsuba, drjit
    apt-get install libllvm19          # Debian's LLVM 15 aborts in Mitsuba's integrators
    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so python benchmarks/peers.py
    python benchmarks/peers.py --size 256 --rounds 3 --reference-side 4

The work: the default scene (course Cornell box, 30 triangles) at 500 x 500,
a point light of the lab's power (Mitsuba's point light takes radiant
intensity, ``P / 4 pi``), Lambertian surfaces (jaxrt ``model="physical"``,
no ambient term), direct light with one shadow ray per camera ray. Mitsuba
uses its ``direct`` integrator (one emitter sample, no BSDF samples) with a
box filter; jaxrt traces pixel centres at 1 spp and ``aa="jittered:16:all"``
(16 jittered rays per pixel plus the centre ray, traced as 17 whole-frame
passes) for the 16-sample rows. jaxrt is timed twice: one compiled frame on
one device, and ``render_tiles`` on two host devices (the work queue of
``jaxrt render --devices 2``: one thread per device, since on the CPU a call
runs in the thread that makes it).

Timing: both renderers are compiled and warmed up first (compile times
apart), then runs alternate between them, ``--rounds`` rounds of
``--repeats`` back-to-back frames each, every batch after one untimed frame
of its own (the first frame after the other renderer's batch waits for its
worker threads to wake while the other's still spin: 2-4 ms at 1 spp); the
median is reported, and the ratio is Mitsuba's median over jaxrt's. Rays per second count camera and shadow
rays (two per sample). Error: mean absolute and RMS difference from a float64
NumPy reference (``tests/reference.py``), averaged over an
``--reference-side`` squared grid of points in every pixel (what a
box-filtered render converges to), and for the 1-spp rows also from the
float64 render of pixel centres (what a 1-spp centre render should match).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
os.environ.setdefault("JAXRT_CACHE_DIR", "off")
# Two host devices for the "jaxrt, 2 devices" rows (render_tiles' work queue,
# what `jaxrt render --devices 2` runs); the 1-device rows use the first only.
if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()

import jaxrt  # noqa: E402  (sets XLA flags before JAX starts)
import jax  # noqa: E402
from _harness import compile_time, header, median_ms  # noqa: E402


def _reference_module():
    spec = importlib.util.spec_from_file_location("reference", os.path.join(HERE, "..", "tests", "reference.py"))
    module = importlib.util.module_from_spec(spec)
    sys.modules["reference"] = module
    spec.loader.exec_module(module)
    return module


def reference_image(size: int, offsets) -> np.ndarray:
    """float64 physical-model render of the default scene, averaged over ``offsets``."""
    ref = _reference_module()
    scene = ref.cornell_box_scene(ambient=(0.0, 0.0, 0.0))
    camera = ref.make_camera(size, size)
    total = np.zeros((size * size, 3))
    for off in offsets:
        o, d = ref.pixel_rays(camera, off)
        hits = ref.closest_hits(scene, o, d)
        colour = ref.diffuse_colour(scene, hits, model="physical")
        total += np.where(hits.hit[:, None], colour, scene.void[None])
    return (total / len(offsets)).reshape(size, size, 3)


def _write_ply(path: str, triangles: np.ndarray) -> None:
    v = triangles.reshape(-1, 3).astype("<f4")
    faces = np.zeros(len(triangles), dtype=[("n", "u1"), ("i", "<i4", 3)])
    faces["n"] = 3
    faces["i"] = np.arange(len(v), dtype="<i4").reshape(-1, 3)
    head = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    with open(path, "wb") as f:
        f.write(head.encode())
        f.write(v.tobytes())
        f.write(faces.tobytes())


def mitsuba_scene(mi, scene, camera, folder: str, spp: int):
    """The same geometry, camera, light and colours as a Mitsuba scene dict."""
    tris = np.asarray(scene.triangles.vertices, np.float64)
    mats = np.asarray(scene.triangles.material)
    albedo = np.asarray(scene.materials.albedo, np.float64)
    fov = float(np.degrees(2 * np.arctan(camera.width / 2 / float(camera.focal))))
    d = {
        "type": "scene",
        "integrator": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0},
        "sensor": {
            "type": "perspective", "fov": fov, "fov_axis": "x",
            "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, -3], target=[0, 0, 0], up=[0, -1, 0]),
            "film": {"type": "hdrfilm", "width": camera.width, "height": camera.height, "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": spp},
        },
        "light": {
            "type": "point", "position": np.asarray(scene.light.position, np.float64).tolist(),
            "intensity": {"type": "rgb", "value": (np.asarray(scene.light.power, np.float64) / (4 * np.pi)).tolist()},
        },
    }
    for m in np.unique(mats):
        path = os.path.join(folder, f"material{m}.ply")
        _write_ply(path, tris[mats == m])
        d[f"mesh{m}"] = {
            "type": "ply", "filename": path, "face_normals": True,
            "bsdf": {"type": "twosided", "bsdf": {"type": "diffuse",
                                                   "reflectance": {"type": "rgb", "value": albedo[m].tolist()}}},
        }
    return mi.load_dict(d)


def errors(image, reference) -> tuple[float, float]:
    diff = np.asarray(image, np.float64) - reference
    return float(np.abs(diff).mean()), float(np.sqrt(np.mean(diff**2)))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--size", type=int, default=500)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--reference-side", type=int, default=6)
    args = parser.parse_args()
    header("jaxrt against Mitsuba 3 llvm_ad_rgb, default scene, direct light")

    import drjit as dr
    import mitsuba as mi

    mi.set_variant("llvm_ad_rgb")
    print(f"mitsuba {mi.__version__}, drjit {dr.__version__}, variant {mi.variant()}\n")

    n = args.size
    preset = jaxrt.get_preset("cornell", n, n)
    scene = preset.scene.replace(ambient=jax.numpy.zeros(3))
    base = preset.settings.replace(model="physical")

    side = args.reference_side
    offsets = [((i + 0.5) / side, (j + 0.5) / side) for i in range(side) for j in range(side)]
    print(f"float64 references ({side}x{side} points per pixel, and pixel centres) ...", flush=True)
    area_ref = reference_image(n, offsets)
    centre_ref = reference_image(n, [(0.5, 0.5)])

    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for spp in (1, 16):
            settings = base if spp == 1 else base.replace(aa="jittered:16:all")
            frame = jax.jit(lambda s, c, settings=settings: jaxrt.render_image(s, c, settings))
            j_compile, compiled = compile_time(frame, scene, preset.camera)
            j_image = np.asarray(compiled(scene, preset.camera))

            mscene = mitsuba_scene(mi, scene, preset.camera, folder, spp)

            def m_render(seed=0):
                img = mi.render(mscene, spp=spp, seed=seed)
                dr.eval(img)
                dr.sync_thread()
                return img

            start = time.perf_counter()
            m_image = np.asarray(m_render())[..., :3]
            m_first = time.perf_counter() - start

            devices = jax.devices()[:2]

            def j2_render():
                return jaxrt.render_tiles(scene, preset.camera, settings, progress=False, devices=devices)

            start = time.perf_counter()
            j2_image = j2_render()
            j2_first = time.perf_counter() - start

            j_times, j2_times, m_times = [], [], []
            compiled(scene, preset.camera).block_until_ready()
            j2_render()
            m_render(1)
            # Each batch starts with one untimed render, for every renderer
            # alike: the first frame after the other renderer's batch pays
            # for its worker threads waking up (and the other's still
            # spinning), 2-4 ms at 1 spp here; the steady state is what a
            # user rendering frames or samples back to back gets.
            for r in range(args.rounds):
                compiled(scene, preset.camera).block_until_ready()
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    compiled(scene, preset.camera).block_until_ready()
                    j_times.append(time.perf_counter() - t0)
                j2_render()
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    j2_render()
                    j2_times.append(time.perf_counter() - t0)
                m_render(1)
                for k in range(args.repeats):
                    t0 = time.perf_counter()
                    m_render(2 + r * args.repeats + k)
                    m_times.append(time.perf_counter() - t0)
            rays_j = n * n * 2 * (17 if spp == 16 else 1)
            rays_m = n * n * 2 * spp
            rows.append(("jaxrt", spp, j_compile, median_ms(j_times), rays_j, j_image))
            rows.append((f"jaxrt, {len(devices)} devices", spp, j2_first - np.median(j2_times), median_ms(j2_times),
                         rays_j, j2_image))
            rows.append(("mitsuba", spp, m_first - np.median(m_times), median_ms(m_times), rays_m, m_image))

    print("| renderer | spp | compile s | ms/frame | Mrays/s | MAE vs area ref | RMSE vs area ref | MAE vs centre ref |")
    print("|---|---|---|---|---|---|---|---|")
    for name, spp, c, ms, rays, image in rows:
        mae, rmse = errors(image, area_ref)
        centre = f"{errors(image, centre_ref)[0]:.2e}" if spp == 1 else "-"
        print(f"| {name} | {spp} | {c:.2f} | {ms:.1f} | {rays / (ms / 1e3) / 1e6:.0f} | {mae:.2e} | {rmse:.2e} | {centre} |")
    print()
    for spp in (1, 16):
        m = next(r for r in rows if r[0] == "mitsuba" and r[1] == spp)
        for j in (r for r in rows if r[0].startswith("jaxrt") and r[1] == spp):
            print(f"ratio at {spp} spp, {j[0]} (Mitsuba ms / jaxrt ms): {m[3] / j[3]:.2f}; "
                  f"per ray: {(m[3] / m[4]) / (j[3] / j[4]):.2f}")

if __name__ == "__main__":
    main()
