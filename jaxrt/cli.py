"""The ``jaxrt`` command.

    jaxrt scenes
    jaxrt render --scene NAME --width W --height H --out FILE
                 [--method inverse|moller-trumbore] [--seed N]
                 [--aa none|uniform|jittered:N|adaptive:D]

Bad arguments give one line naming the problem and the fix, exit status 2,
and no traceback. Flag names are stable: scripts and course material use them.
"""

from __future__ import annotations

import argparse
import sys
import time


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise _UsageError(f"{message}; see 'jaxrt {self.prog.split()[-1]} --help'" if " " in self.prog else message)


def _whole_number(name, at_least: int):
    """An argparse type: an integer ``>= at_least``, or a one-line error naming ``name``."""

    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a whole number, got {text!r}") from None
        if value < at_least:
            bound = "at least 1" if at_least == 1 else f"{at_least} or more"
            raise argparse.ArgumentTypeError(f"{name} must be {bound}, got {value}")
        return value

    return parse


def _positive_int(name):
    return _whole_number(name, 1)


def _nonnegative_int(name):
    return _whole_number(name, 0)


def _fraction(name):
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not 0.0 <= value <= 1.0:
            raise argparse.ArgumentTypeError(f"{name} must be between 0 and 1, got {value}")
        return value

    return parse


def _aa_spec(text):
    from .antialias import parse_aa
    from .scene import SceneError

    try:
        return parse_aa(text)
    except SceneError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix("aa: ")) from None


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="jaxrt", description="A functional raytracer in JAX.")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    sub.add_parser("scenes", help="list the preset scenes")
    r = sub.add_parser("render", help="render a preset scene to an image file")
    r.add_argument("--scene", default="cornell", help="preset name (see 'jaxrt scenes'); default cornell")
    r.add_argument("--width", type=_positive_int("--width"), default=None,
                   help="pixels (default: the scene's own, 500 for most)")
    r.add_argument("--height", type=_positive_int("--height"), default=None,
                   help="pixels (default: the scene's own, 500 for most)")
    r.add_argument("--out", required=True, help="output file: .png (sRGB 8-bit), .exr or .npy (linear float32)")
    r.add_argument("--method", choices=("inverse", "moller-trumbore"), default=None,
                   help="triangle test: report §1 matrix inverse or §6 Möller-Trumbore (default)")
    r.add_argument("--kernel", choices=("plain", "fast"), default=None, help="intersection kernel")
    r.add_argument("--seed", type=_nonnegative_int("--seed"), default=0, help="random seed (same seed, same image)")
    r.add_argument("--max-bounces", type=_nonnegative_int("--max-bounces"), default=None,
                   help="bounces after the camera ray (mirrors, glass); default from the scene")
    r.add_argument("--min-weight", type=_fraction("--min-weight"), default=None,
                   help="stop rays carrying less than this share of a pixel (default 1e-4)")
    r.add_argument("--branching", choices=("tree", "stochastic"), default=None,
                   help="glass ray tree: keep the heaviest --slots branches, or follow one at random")
    r.add_argument("--slots", type=_positive_int("--slots"), default=None, help="ray slots per pixel (tree)")
    r.add_argument("--spp", type=_positive_int("--spp"), default=None, help="paths per pixel (stochastic)")
    r.add_argument("--model", choices=("report", "physical"), default=None,
                   help="the report's formulas, or Lambert and exact Fresnel")
    r.add_argument("--lights", default=None, metavar="uniform:NxM|jittered:NxM",
                   help="light grid on the scene's area light (scenes with a ceiling opening)")
    r.add_argument("--aa", type=_aa_spec, default=None, metavar="none|uniform|jittered:N|adaptive:D",
                   help="anti-alias edge pixels (report §9): 8 border rays, N jittered rays, or adaptive "
                        "subdivision to depth D; append :all for every pixel; default from the scene")
    r.add_argument("--devices", type=_positive_int("--devices"), default=None,
                   help="split the frame over N devices (on the CPU: N host devices); same image for any N")
    r.add_argument("--tile-size", type=_positive_int("--tile-size"), default=1 << 18,
                   help="pixels per tile (progress and Ctrl-C work tile by tile)")
    r.add_argument("--frames", type=_positive_int("--frames"), default=None,
                   help="render a fly-through of N frames (the camera moves as in figs 3-6): "
                        "numbered files, or one animated .gif")
    r.add_argument("--no-progress", action="store_true", help="never show the progress bar")
    r.add_argument("--no-cache", action="store_true", help="do not use the persistent compilation cache")
    return parser


def _render(args) -> int:
    from . import io

    if args.frames and args.out.lower().endswith(".gif"):
        pass  # an animation
    else:
        io.image_format(args.out)  # fail before any work
    io.check_writable(args.out)
    from .camera import check_size
    from .scenes import default_size

    w0, h0 = default_size(args.scene)
    args.width = w0 if args.width is None else args.width
    args.height = h0 if args.height is None else args.height
    check_size(args.width, args.height)

    if args.devices:
        _request_host_devices(args.devices)
    from ._cache import enable_compilation_cache

    if not args.no_cache:
        enable_compilation_cache()
    from .render import render_tiles
    from .scenes import get_preset

    preset = get_preset(args.scene, args.width, args.height)
    if args.lights:
        preset = _with_lights(preset, args.lights)
    settings = preset.settings
    names = ("method", "kernel", "max_bounces", "min_weight", "branching", "slots", "spp", "model", "aa")
    changes = {k: getattr(args, k) for k in names if getattr(args, k) is not None}
    settings = settings.replace(**changes)
    import jax

    from .render import RenderInterrupted

    if args.frames:
        return _render_frames(args, preset, settings)
    devices = None
    if args.devices:
        devices = jax.devices()[: args.devices]
        if len(devices) < args.devices:
            raise _UsageError(f"--devices: {args.devices} requested but only {len(devices)} available")
    start = time.perf_counter()
    try:
        image = render_tiles(
            preset.scene, preset.camera, settings, progress=False if args.no_progress else None,
            seed=args.seed, devices=devices, tile_size=args.tile_size,
        )
    except RenderInterrupted as stop:
        image = stop.image.copy()
        image[~stop.done] = UNFINISHED
        path = io.save_image(args.out, image)
        if stop.done.all():
            print(f"jaxrt: interrupted during anti-aliasing: {int(stop.unsmoothed.sum())} edge pixels keep "
                  f"their one-ray colour -> {path}", file=sys.stderr)
        else:
            print(f"jaxrt: interrupted: {int(stop.done.sum())} of {stop.done.size} pixels rendered, "
                  f"the rest are magenta -> {path}", file=sys.stderr)
        return 130
    seconds = time.perf_counter() - start
    path = io.save_image(args.out, image)
    print(f"{preset.name}: {args.width}x{args.height} in {seconds:.2f} s -> {path}", file=sys.stderr)
    return 0


def _with_lights(preset, spec: str):
    import dataclasses

    from .lights import parse_grid, with_grid

    nx, ny, jittered = parse_grid(spec)
    if preset.scene.area_light is None:
        raise _UsageError(
            f"--lights: scene {preset.name!r} has a point light, not an area light; "
            "use a scene with a ceiling opening (fig31-fig39)"
        )
    light = with_grid(preset.scene.area_light, nx, ny, jittered)
    return dataclasses.replace(preset, scene=preset.scene.replace(area_light=light))


def fly_through(camera, n: int):
    """``n`` cameras moving from 1.0 behind the preset's camera to 1.5 in front of it,
    turning gently, like the report's figs 3-6."""
    import numpy as np

    from .camera import move, rotate_yaw

    ts = np.linspace(0.0, 1.0, n) if n > 1 else np.zeros(1)
    return [rotate_yaw(move(camera, forward=-1.0 + 2.5 * t), 0.25 * np.sin(2 * np.pi * t)) for t in ts]


def _render_frames(args, preset, settings) -> int:
    """``--frames``: batches of frames through one vmapped, jit-compiled call."""
    import numpy as np
    from tqdm.auto import tqdm

    from . import io
    from .parallel import render_batch, stack_cameras

    cameras = fly_through(preset.camera, args.frames)
    batch = max(1, min(len(cameras), (1 << 20) // (args.width * args.height)))  # ~1M pixels per call
    frames = []
    start = time.perf_counter()
    with tqdm(total=len(cameras), unit="frame", disable=args.no_progress, desc="frames") as bar:
        for k in range(0, len(cameras), batch):
            group = cameras[k : k + batch]
            group += [group[-1]] * (batch - len(group))  # one static batch size: one executable
            out = np.asarray(render_batch(preset.scene, stack_cameras(group), settings, args.seed))
            frames.extend(out[: len(cameras) - k])
            bar.update(min(batch, len(cameras) - k))
    seconds = time.perf_counter() - start
    if args.out.lower().endswith(".gif"):
        written = [io.save_animation(args.out, frames)]
    else:
        written = [io.save_image(p, f) for p, f in zip(io.frame_paths(args.out, len(frames)), frames)]
    print(f"{preset.name}: {len(frames)} frames of {args.width}x{args.height} in {seconds:.2f} s -> "
          f"{written[0]}{' ...' if len(written) > 1 else ''}", file=sys.stderr)
    return 0


#: Colour of pixels an interrupted render did not reach.
UNFINISHED = (1.0, 0.0, 1.0)


def _request_host_devices(n: int) -> None:
    """Ask for ``n`` CPU devices; must run before JAX starts its backend."""
    import os

    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


def main(argv=None) -> int:
    from .io import ImageIOError
    from .scene import SceneError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command == "scenes":
            from .scenes import PRESETS

            width = max(map(len, PRESETS))
            for name, desc in PRESETS.items():
                print(f"{name:<{width}}  {desc}")
            return 0
        if args.command == "render":
            return _render(args)
        parser.print_help()
        return 2
    except (_UsageError, SceneError, ImageIOError) as e:
        print(f"jaxrt: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("jaxrt: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
