"""The ``jaxrt`` command.

    jaxrt scenes
    jaxrt --version
    jaxrt render --scene NAME --width W --height H -o FILE
                 [--method inverse|moller-trumbore] [--seed N]
                 [--aa none|uniform|jittered:N|adaptive:D] [--exposure STOPS]
                 [--aov depth,normal,albedo,position]
                 [--coordinator HOST:PORT --num-processes N --process-id I | --distributed]

Bad arguments give one line naming the problem and the fix, exit status 2,
and no traceback, before any rendering work (``docs/reliability.md`` lists
them). A flag that would have no effect on the image is named in a one-line
``jaxrt: warning:`` on stderr. Flag names are stable: scripts and course
material use them.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path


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
    return _number(name, 0.0, 1.0)


def _seconds(name):
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number of seconds, got {text!r}") from None
        if not math.isfinite(value) or not 1.0 <= value <= 86400.0:
            raise argparse.ArgumentTypeError(f"{name} must be between 1 and 86400 seconds, got {text}")
        return value

    return parse


def _number(name, lo=None, hi=None):
    """An argparse type: a finite number, in ``[lo, hi]`` if given (else the setting's range,
    checked by ``Settings``)."""

    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if lo is not None and not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{name} must be between {lo:g} and {hi:g}, got {value}")
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number, got {text}")
        return value

    return parse


def _aa_spec(text):
    from .antialias import parse_aa
    from .scene import SceneError

    try:
        return parse_aa(text)
    except SceneError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix("aa: ")) from None


def _stops(name):
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number of stops, got {text!r}") from None
        if not math.isfinite(value) or abs(value) > MAX_EXPOSURE:
            raise argparse.ArgumentTypeError(
                f"{name} must be between -{MAX_EXPOSURE} and {MAX_EXPOSURE} stops, got {text}")
        return value

    return parse


def _flare_spec(text):
    from .flare import FlareError, parse_flare

    try:
        return parse_flare(text)
    except FlareError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _aov_list(text):
    from .aov import AOVS

    names = tuple(dict.fromkeys(t.strip() for t in text.split(",") if t.strip()))
    unknown = [n for n in names if n not in AOVS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"unknown output {(unknown[0] if unknown else text)!r}; "
            f"give a comma-separated list of {', '.join(AOVS)}")
    return names


def build_parser() -> argparse.ArgumentParser:
    """The ``jaxrt`` argument parser (subcommands ``scenes``, ``integrators``, ``render``).

    The site's command-line reference is generated from it."""
    parser = _Parser(prog="jaxrt", description="A functional raytracer in JAX.")
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    sub.add_parser("scenes", help="list the preset scenes")
    sub.add_parser("integrators", help="list the integrators (--integrator NAME)")
    r = sub.add_parser("render", help="render a preset scene to an image file")
    r.add_argument("file", nargs="?", default=None, metavar="SCENE.xml",
                   help="a Mitsuba 3 scene file to render (docs/scene-files.md), instead of --scene")
    r.add_argument("--scene", default="cornell",
                   help="preset name (see 'jaxrt scenes') or a Mitsuba 3 .xml scene file; default cornell")
    r.add_argument("--mesh", action="append", default=[], metavar="FILE",
                   help="add a mesh file (OBJ, PLY, STL, OFF, glTF/GLB) to the scene, scaled to fit "
                        "--mesh-size and standing on the floor at --mesh-at; repeatable")
    r.add_argument("--mesh-at", action="append", default=[], metavar="X,Y,Z",
                   help="where the matching --mesh (first with first) stands: its footprint's centre "
                        "(default 0,1,0, the middle of the box's floor; the box spans -1..1 and jaxrt's y "
                        "points down; write --mesh-at=-0.4,1,0 for a leading minus)")
    r.add_argument("--mesh-size", type=float, default=0.8,
                   help="the --mesh's largest extent in world units (default 0.8; the box is 2 wide)")
    r.add_argument("--width", type=_positive_int("--width"), default=None,
                   help="pixels (default: the scene's own, 500 for most)")
    r.add_argument("--height", type=_positive_int("--height"), default=None,
                   help="pixels (default: the scene's own, 500 for most)")
    r.add_argument("-o", "--out", required=True,
                   help="output file: .png (sRGB 8-bit), .exr or .npy (linear float32); never replaced by a "
                        "partial frame (Ctrl-C writes NAME.partial.SUFFIX beside it)")
    r.add_argument("--integrator", default=None, metavar="NAME",
                   help="how rays become colour: auto (default: whitted when a material reflects or "
                        "refracts, else direct), or a name from 'jaxrt integrators'")
    r.add_argument("--method", choices=("inverse", "moller-trumbore", "watertight"), default=None,
                   help="triangle test: report §1 matrix inverse or §6 Möller-Trumbore (default)")
    r.add_argument("--kernel", choices=("plain", "fast"), default=None, help="intersection kernel")
    r.add_argument("--seed", type=_nonnegative_int("--seed"), default=0, help="random seed (same seed, same image)")
    r.add_argument("--max-bounces", type=_nonnegative_int("--max-bounces"), default=None,
                   help="bounces after the camera ray (mirrors, glass); default from the scene")
    r.add_argument("--min-weight", type=_fraction("--min-weight"), default=None,
                   help="stop rays carrying less than this share of a pixel (default 1e-4)")
    r.add_argument("--branching", choices=("tree", "stochastic"), default=None,
                   help="glass ray tree: keep the heaviest --slots branches, or follow one at random")
    r.add_argument("--slots", type=_positive_int("--slots"), default=None,
                   help="ray slots per pixel (tree branching; only glass_fresnel scenes split rays)")
    r.add_argument("--spp", type=_positive_int("--spp"), default=None,
                   help="paths per pixel (stochastic branching; only glass_fresnel scenes split rays)")
    r.add_argument("--max-depth", type=_whole_number("--max-depth", -1), default=None,
                   help="path tracer: longest path, Mitsuba's meaning (-1 unbounded, 1 emitters seen directly)")
    r.add_argument("--rr-depth", type=_positive_int("--rr-depth"), default=None,
                   help="path tracer: Russian roulette from this depth on (default 5)")
    r.add_argument("--strategy", choices=("mis", "light", "bsdf"), default=None,
                   help="path tracer: direct light by MIS (default), light sampling or BSDF sampling only")
    r.add_argument("--sampler", choices=("independent", "sobol"), default=None,
                   help="path tracer: independent random numbers (default) or Owen-scrambled Sobol")
    r.add_argument("--time", type=_seconds("--time"), default=None, metavar="SECONDS",
                   help="path tracer and photon mapper: stop after the pass that ends past this time budget")
    r.add_argument("--photons", type=_positive_int("--photons"), default=None,
                   help="photon mapper: photons emitted per pass (64 to 16777216; default 65536)")
    r.add_argument("--photon-passes", type=_positive_int("--photon-passes"), default=None, metavar="N",
                   help="photon mapper: passes, each one camera sample per pixel and a photon pass "
                        "(default from the scene, 16); with --time, at most this many")
    r.add_argument("--photon-radius", type=_number("--photon-radius"), default=None, metavar="R",
                   help="photon mapper: initial gather radius in world units (the box is 2 wide); "
                        "0 (default) picks a hundredth of the scene's size")
    r.add_argument("--photon-alpha", type=_number("--photon-alpha"), default=None, metavar="ALPHA",
                   help="photon mapper: share of each pass's new photons a pixel keeps, in (0, 1) "
                        "(default 2/3); smaller shrinks the radius faster")
    r.add_argument("--model", choices=("report", "physical"), default=None,
                   help="the report's formulas, or Lambert and exact Fresnel")
    r.add_argument("--lights", default=None, metavar="uniform:NxM|jittered:NxM",
                   help="light grid on the scene's area light (scenes with a ceiling opening)")
    r.add_argument("--aa", type=_aa_spec, default=None, metavar="none|uniform|jittered:N|adaptive:D",
                   help="anti-alias edge pixels (report §9): 8 border rays, N jittered rays, or adaptive "
                        "subdivision to depth D; append :all for every pixel; default from the scene")
    r.add_argument("--devices", type=_positive_int("--devices"), default=None,
                   help="split the frame over N devices (on the CPU: N host devices, at most one per core); "
                        "same image for any N; not with --frames")
    r.add_argument("--tile-size", type=_positive_int("--tile-size"), default=None,
                   help=f"pixels per tile (progress and Ctrl-C work tile by tile); default {DEFAULT_TILE}")
    r.add_argument("--exposure", type=_stops("--exposure"), default=0.0, metavar="STOPS",
                   help="PNG and GIF only: multiply the linear image by 2**STOPS before sRGB encoding; "
                        ".exr and .npy always keep the rendered linear values")
    r.add_argument("--aov", type=_aov_list, default=None, metavar="depth,normal,albedo,position",
                   help="also write auxiliary outputs of the camera rays (float32): layers of the same "
                        "file for .exr, else NAME.depth.exr etc. beside it; depth is inf on a miss")
    r.add_argument("--flare", type=_flare_spec, nargs="?", const="", default=None, metavar="KEY=VALUE,...",
                   help="add a lens flare to the linear frame (starburst of the aperture, halo, ghosts; "
                        "light moved, none added): e.g. --flare, --flare blades=5,threshold=2,strength=0.2 "
                        "(keys: jaxrt.flare.Flare; docs/flare-and-water.md)")
    r.add_argument("--time-sweep", type=_positive_int("--time-sweep"), default=None, metavar="N",
                   help="render N frames of a scene with waves (e.g. --scene water) over "
                        f"{TIME_SWEEP_SECONDS:g} s of its time, in vmapped batches: numbered files, or one animated .gif")
    r.add_argument("--frames", type=_positive_int("--frames"), default=None,
                   help="render a fly-through of N frames (the camera moves as in figs 3-6): "
                        "numbered files, or one animated .gif")
    d = r.add_argument_group("several processes or hosts (docs/distributed.md)")
    d.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                   help="render over several processes: process 0's address and a free port, the same for all")
    d.add_argument("--num-processes", type=_positive_int("--num-processes"), default=None, metavar="N",
                   help="how many processes take part (with --coordinator)")
    d.add_argument("--process-id", type=_nonnegative_int("--process-id"), default=None, metavar="I",
                   help="this process's number, 0 to N-1; process 0 writes the file (with --coordinator)")
    d.add_argument("--distributed", action="store_true",
                   help="join a cluster JAX detects (srun under SLURM, mpirun under Open MPI) without the three above")
    d.add_argument("--peer-timeout", type=_seconds("--peer-timeout"), default=None, metavar="SECONDS",
                   help="stop when another process gives no sign of life for this long (default 30)")
    r.add_argument("--no-progress", action="store_true", help="never show the progress bar")
    r.add_argument("--no-cache", action="store_true", help="do not use the persistent compilation cache")
    x = sub.add_parser("export", help="write a preset scene as a Mitsuba 3 XML file (meshes as PLY beside it)")
    x.add_argument("out", nargs="?", default=None, metavar="OUT.xml", help="the scene file to write")
    x.add_argument("--scene", default="cornell", help="preset name (see 'jaxrt scenes'); default cornell")
    x.add_argument("--out", dest="out_flag", default=None, metavar="OUT.xml", help="the scene file to write")
    x.add_argument("--width", type=_positive_int("--width"), default=None, help="image width (default: the preset's)")
    x.add_argument("--height", type=_positive_int("--height"), default=None,
                   help="image height (default: the preset's)")
    x.add_argument("--lights", default=None, metavar="uniform:NxM|jittered:NxM",
                   help="the area light's grid, as for render")
    return parser


def scene_file(args) -> str | None:
    """The scene file to render (the positional SCENE.xml, or --scene ending in .xml), else ``None``."""
    if getattr(args, "file", None) is not None:
        if args.scene != "cornell":
            raise _UsageError(f"--scene: give a scene file or --scene, not both ({args.file} and {args.scene})")
        return args.file
    return args.scene if args.scene.lower().endswith(".xml") else None


def _export(args) -> int:
    from .loaders import export_scene
    from .scenes import get_preset

    out = args.out or args.out_flag
    if out is None or (args.out and args.out_flag):
        raise _UsageError("export: give the file to write once, e.g. jaxrt export --scene fig29 fig29.xml")
    if not out.lower().endswith(".xml"):
        raise _UsageError(f"export: {out!r} is not an .xml file; name the Mitsuba scene file e.g. {args.scene}.xml")
    folder = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(folder):
        raise _UsageError(f"export: folder {folder} does not exist; create it first")
    preset = get_preset(args.scene, args.width, args.height)
    if args.lights:
        preset = _with_lights(preset, args.lights)
    written = export_scene(preset, out)
    print(f"{preset.name}: {out} and {len(written) - 1} mesh file(s)", file=sys.stderr)
    return 0


#: The span of time ``--time-sweep`` covers (seconds of the waves' time).
TIME_SWEEP_SECONDS = 2.0
#: ``render_tiles``' default tile size (``--tile-size``).
DEFAULT_TILE = 1 << 18
#: ``--exposure`` bound in stops: 2**64 is beyond any HDR image's range.
MAX_EXPOSURE = 64
#: Host devices at most, whatever the core count (``--devices``).
MAX_HOST_DEVICES = 64
#: Settings fields and the flags that set them (errors from ``Settings`` name the flag).
SETTINGS_FLAGS = {
    "integrator": "--integrator", "method": "--method", "kernel": "--kernel", "max_bounces": "--max-bounces", "min_weight": "--min-weight",
    "branching": "--branching", "slots": "--slots", "spp": "--spp", "model": "--model", "aa": "--aa",
    "max_depth": "--max-depth", "rr_depth": "--rr-depth", "strategy": "--strategy", "sampler": "--sampler",
    "photons": "--photons", "photon_passes": "--photon-passes", "photon_radius": "--photon-radius",
    "photon_alpha": "--photon-alpha",
}


def render_tiles(*args, **kwargs):
    """:func:`jaxrt.parallel.render_tiles`, imported on first use (the CLI parses and
    checks its arguments before JAX starts); tests replace this name."""
    from .parallel import render_tiles as impl

    return impl(*args, **kwargs)


def render_batch(*args, **kwargs):
    """:func:`jaxrt.parallel.render_batch` (the frames of ``--frames``), imported on first use."""
    from .parallel import render_batch as impl

    return impl(*args, **kwargs)


def warn(message: str) -> None:
    """One line on stderr: the image is still made, but not as the flags may suggest."""
    print(f"jaxrt: warning: {message}", file=sys.stderr)


def partial_path(out) -> Path:
    """Where an interrupted frame goes: ``shot.png`` -> ``shot.partial.png`` (same format)."""
    out = Path(out)
    return out.with_name(f"{out.stem}.partial{out.suffix}")


def aov_paths(out, names) -> dict[str, Path]:
    """Separate files for AOVs beside a non-EXR ``out``: ``shot.png`` -> ``shot.depth.exr``, ..."""
    out = Path(out)
    return {n: out.with_name(f"{out.stem}.{n}.exr") for n in names}


def host_device_limit() -> int:
    """Most ``--devices`` allowed: one per core, at most :data:`MAX_HOST_DEVICES`."""
    return max(1, min(os.cpu_count() or 1, MAX_HOST_DEVICES))


def distributed_requested(args) -> bool:
    """Whether the flags ask for a render over several processes."""
    return bool(args.distributed or args.coordinator or args.num_processes is not None or args.process_id is not None)


def _check_distributed_flags(args) -> None:
    """``--coordinator``, ``--num-processes``, ``--process-id``, ``--distributed``: complete and consistent."""
    from .distributed import DistributedError, parse_address

    given = [f for f, v in (("--num-processes", args.num_processes), ("--process-id", args.process_id)) if v is not None]
    if args.coordinator is None:
        if given:
            raise _UsageError(
                f"{given[0]}: needs --coordinator HOST:PORT (process 0's address) with --num-processes and "
                "--process-id; or drop them and use --distributed under SLURM or Open MPI")
        if args.peer_timeout is not None and not args.distributed:
            warn("--peer-timeout has no effect on a single-process render; it is for --coordinator or --distributed")
        return
    if args.distributed:
        raise _UsageError("--distributed: detects the cluster itself; drop it when giving --coordinator, "
                          "--num-processes and --process-id")
    try:
        parse_address(args.coordinator)
    except DistributedError as e:
        raise _UsageError(str(e)) from None
    missing = [f for f, v in (("--num-processes", args.num_processes), ("--process-id", args.process_id)) if v is None]
    if missing:
        raise _UsageError(f"--coordinator: give {' and '.join(missing)} too (every process the same "
                          "--num-processes N and its own --process-id, 0 to N-1)")
    if args.process_id >= args.num_processes:
        raise _UsageError(f"--process-id: {args.process_id} is out of range for --num-processes "
                          f"{args.num_processes}; give 0 to {args.num_processes - 1}")


def _check_before_work(args) -> None:
    """Every check that needs no JAX: paths, size, memory, flag combinations.

    Over several processes the output is checked by process 0 alone once
    they have met (:func:`_render_distributed`): other hosts may not see its
    folder."""
    from . import io
    from ._memory import check_fits
    from .camera import check_size
    from .scenes import default_size

    _check_distributed_flags(args)

    if args.time_sweep and args.frames:
        raise _UsageError("--time-sweep: a sweep over time keeps the camera still; drop --frames or --time-sweep")
    if args.time_sweep and distributed_requested(args):
        raise _UsageError("--time-sweep: renders in one process; drop the distributed flags")
    n_frames = args.frames or args.time_sweep
    animation = bool(n_frames) and args.out.lower().endswith(".gif")
    fmt = ".gif" if animation else io.image_format(args.out)  # fail before any work
    if n_frames:
        flag = "--frames" if args.frames else "--time-sweep"
        if args.devices:
            raise _UsageError(f"--devices: {flag} renders its frames in vmapped batches on one device; "
                              "drop --devices, or render single frames with --devices")
        if args.aov:
            raise _UsageError(f"--aov: auxiliary outputs are written for single frames; drop --aov or {flag}")
    if args.devices and args.devices > host_device_limit():
        cores = os.cpu_count() or 1
        raise _UsageError(
            f"--devices: {args.devices} is more than {host_device_limit()} "
            f"({'this machine has ' + str(cores) + ' cores' if cores <= MAX_HOST_DEVICES else 'the cap'}); "
            "each host device is a thread pool, so more devices than cores only adds compile time; "
            f"use --devices {host_device_limit()} or fewer"
        )
    path = scene_file(args)
    if path is not None:
        from .loaders.mitsuba import film_size

        w0, h0 = film_size(path)
    else:
        w0, h0 = default_size(args.scene)
    args.width = w0 if args.width is None else args.width
    args.height = h0 if args.height is None else args.height
    check_size(args.width, args.height)
    if not distributed_requested(args):
        for target in output_targets(args):
            io.check_writable(target)
    channels = sum(1 if n == "depth" else 3 for n in args.aov or ())
    check_fits(args.width, args.height, fmt=fmt, frames=n_frames or 1, channels=channels)


def output_targets(args) -> list:
    """Every file the render will write."""
    from . import io

    n_frames = args.frames or args.time_sweep
    animation = bool(n_frames) and args.out.lower().endswith(".gif")
    targets = [args.out] if not n_frames or animation else io.frame_paths(args.out, n_frames)
    if args.aov and io.image_format(args.out) != ".exr":
        targets += list(aov_paths(args.out, args.aov).values())
    return targets


def _settings(args, preset):
    """The preset's settings with the flags' changes; a bad value is named by its flag."""
    from .scene import SceneError

    changes = {k: getattr(args, k) for k in SETTINGS_FLAGS if getattr(args, k) is not None}
    try:
        return preset.settings.replace(**changes)
    except SceneError as e:
        message = str(e)
        for name in changes:
            if message.startswith(f"{name}:"):
                raise _UsageError(SETTINGS_FLAGS[name] + message[len(name):]) from None
        raise


def ignored_flags(args, preset, settings) -> list[str]:
    """Warnings for flags given that cannot change this render (see ``docs/reliability.md``)."""
    kinds = preset.scene.materials

    def given(*names):
        return [f"--{n.replace('_', '-')}" for n in names if getattr(args, n) is not None]

    out = []
    photon_flags = given("photons", "photon_passes", "photon_radius", "photon_alpha")
    if photon_flags and settings.integrator != "photon":
        out.append(f"{', '.join(photon_flags)} {'has' if len(photon_flags) == 1 else 'have'} no effect with "
                   f"the {settings.integrator} integrator; add --integrator photon --model physical")
    if settings.integrator == "photon":
        flags = given("max_bounces", "min_weight", "branching", "slots", "spp")
        if flags:
            out.append(f"{', '.join(flags)} {'has' if len(flags) == 1 else 'have'} no effect on the photon "
                       "mapper (one camera sample per pass); use --photon-passes and --max-depth")
    elif settings.integrator == "path":
        pass  # every path bounces and samples: --spp and --min-weight count
    elif not kinds.has("mirror", "glass", "glass_fresnel", "semi_specular"):
        flags = given("max_bounces", "min_weight", "branching", "slots", "spp")
        if flags:
            out.append(f"{', '.join(flags)} {'has' if len(flags) == 1 else 'have'} no effect: scene "
                       f"{preset.name!r} has no mirror or glass, so no ray bounces")
    elif not kinds.has("glass_fresnel"):
        flags = given("branching", "slots", "spp")
        if flags:
            out.append(f"{', '.join(flags)} {'has' if len(flags) == 1 else 'have'} no effect: scene "
                       f"{preset.name!r} has no glass_fresnel material, the only one whose rays split")
    elif settings.branching == "tree" and args.spp is not None:
        how = "the scene's setting" if args.branching is None else "--branching tree"
        out.append(f"--spp {args.spp} has no effect with tree branching ({how}: every branch, no sampling); "
                   "add --branching stochastic to average random paths")
    elif settings.branching == "stochastic" and args.slots is not None:
        out.append(f"--slots {args.slots} has no effect with stochastic branching (one path per sample); "
                   "use --spp for more paths")
    if args.exposure and args.out.lower().endswith((".exr", ".npy")):
        out.append(f"--exposure has no effect on {Path(args.out).suffix}: it keeps the rendered linear "
                   "values; write a .png for an exposed picture")
    if args.frames and args.tile_size is not None:
        out.append("--tile-size has no effect with --frames (frames are rendered in whole batches)")
    return out


def _with_meshes(preset, args):
    """The preset with each ``--mesh`` scaled to ``--mesh-size``, standing at ``--mesh-at``."""
    import dataclasses

    import numpy as np

    from .meshes import MeshError, load_mesh
    from .scene import SceneError, add_meshes, make_material

    if len(args.mesh_at) > len(args.mesh):
        raise _UsageError(f"--mesh-at: {len(args.mesh_at)} given for {len(args.mesh)} --mesh; give one per mesh")
    places = []
    for text in args.mesh_at + ["0,1,0"] * (len(args.mesh) - len(args.mesh_at)):
        try:
            at = np.asarray([float(x) for x in text.split(",")])
        except ValueError:
            at = np.zeros(0)
        if at.shape != (3,) or not np.isfinite(at).all():
            raise _UsageError(f"--mesh-at: expected X,Y,Z (three numbers), got {text!r}")
        places.append(at)
    if not (np.isfinite(args.mesh_size) and args.mesh_size > 0):
        raise _UsageError(f"--mesh-size: expected a size > 0 in world units, got {args.mesh_size}")
    pairs = []
    for path, at in zip(args.mesh, places):
        try:
            mesh = load_mesh(path)
        except MeshError as e:
            raise _UsageError(f"--mesh: {e}") from None
        # Files are y-up with their front towards +z; jaxrt's y points down and its camera
        # looks along +z: a half turn about x (no mirroring) stands the model up, facing the camera.
        lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
        s = args.mesh_size / max(float((hi - lo).max()), 1e-30)
        mesh = mesh.transformed(np.diag([s, -s, -s, 1.0]))
        lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
        m = np.eye(4)
        m[:3, 3] = at - np.array([(lo[0] + hi[0]) / 2, hi[1], (lo[2] + hi[2]) / 2])  # lowest point (max y) on at
        mesh = mesh.transformed(m)
        colour = (0.75, 0.75, 0.75) if mesh.face_colour is None else tuple(np.clip(mesh.face_colour.mean(0), 0, 1))
        pairs.append((mesh, make_material("diffuse", colour)))
    try:
        scene = add_meshes(preset.scene, pairs)
    except SceneError as e:
        raise _UsageError(f"--mesh: {e}") from None
    return dataclasses.replace(preset, scene=scene)


def _render(args) -> int:
    from . import io

    _check_before_work(args)
    if args.devices:
        _request_host_devices(args.devices)
    cluster = None
    if distributed_requested(args):
        from . import distributed

        try:
            cluster = distributed.initialize(
                args.coordinator, args.num_processes, args.process_id,
                peer_timeout=args.peer_timeout or distributed.PEER_TIMEOUT)
        except distributed.DistributedError as e:
            raise _UsageError(str(e)) from None
        distributed.Watchdog(cluster).start()  # from here a peer that goes quiet stops this process
    from ._cache import enable_compilation_cache

    if not args.no_cache:
        enable_compilation_cache()
    from .parallel import RenderInterrupted
    from .scenes import get_preset

    path = scene_file(args)
    if path is not None:
        from .loaders import load_scene

        preset = load_scene(path, width=args.width, height=args.height)
    else:
        preset = get_preset(args.scene, args.width, args.height)
    if args.mesh:
        preset = _with_meshes(preset, args)
    if args.lights:
        preset = _with_lights(preset, args.lights)
    settings = _settings(args, preset)
    for message in ignored_flags(args, preset, settings):
        warn(message)
    import jax

    if cluster is not None:
        return _render_distributed(args, preset, settings, cluster)
    if args.frames:
        return _render_frames(args, preset, settings)
    if args.time_sweep:
        return _render_time_sweep(args, preset, settings)
    if settings.integrator in ("path", "photon"):
        return _render_progressive(args, preset, settings)
    devices = None
    if args.devices:
        devices = jax.devices()[: args.devices]
        if len(devices) < args.devices:
            raise _UsageError(f"--devices: {args.devices} requested but only {len(devices)} available")
    start = time.perf_counter()
    try:
        image = render_tiles(
            preset.scene, preset.camera, settings, progress=False if args.no_progress else None,
            seed=args.seed, devices=devices, tile_size=args.tile_size or DEFAULT_TILE,
        )
    except RenderInterrupted as stop:
        return _save_partial(args, stop)
    seconds = time.perf_counter() - start
    aovs = {}
    if args.aov:
        from .aov import render_aovs

        aovs = render_aovs(preset.scene, preset.camera, args.aov)
    path, extra = _write(args, image, aovs)
    print(f"{preset.name}: {args.width}x{args.height} in {seconds:.2f} s -> {path}{extra}", file=sys.stderr)
    return 0


#: Samples per pixel of one progressive pass at most (``--integrator path``).
PASS_SPP = 16


def pass_spp(total: int) -> int:
    """Samples per pass for ``total`` samples: the largest divisor of ``total`` up to :data:`PASS_SPP`."""
    return max(d for d in range(1, min(total, PASS_SPP) + 1) if total % d == 0)


def _render_progressive(args, preset, settings) -> int:
    """``--integrator path`` or ``photon``: passes with a progress bar (samples per pixel, or the
    photon mapper's passes), ``--time`` as a budget, Ctrl-C writes the estimate so far (a whole
    image of fewer samples or passes); the photon mapper's passes run on ``--devices``."""
    from tqdm.auto import tqdm

    from .progressive import progressive

    mesh = None
    if settings.integrator == "photon":
        total = args.photon_passes if args.photon_passes is not None else (
            None if args.time is not None else settings.photon_passes)
        per, unit = 1, "pass"
        if args.devices:
            from .parallel import make_mesh
            from .scene import SceneError

            try:
                mesh = make_mesh(args.devices)
            except SceneError as e:
                raise _UsageError(f"--devices: {str(e).removeprefix('devices: ')}") from None
    else:
        total = args.spp if args.spp is not None else (None if args.time is not None else settings.spp)
        per, unit = pass_spp(total) if total is not None else min(settings.spp, PASS_SPP), "spp"
        settings = settings.replace(spp=per)
    start = time.perf_counter()
    last = None

    def done(p):
        if settings.integrator == "photon":
            return f"{p.passes} passes of {settings.photons} photons"
        return f"{p.samples} spp"

    with tqdm(total=total, unit=unit, disable=args.no_progress, desc=settings.integrator) as bar:
        try:
            for last in progressive(preset.scene, preset.camera, settings, args.seed, spp=total,
                                    seconds=args.time, mesh=mesh):
                bar.update(per)
        except KeyboardInterrupt:
            if last is None:
                print("jaxrt: interrupted before the first pass was finished; nothing written", file=sys.stderr)
                return 130
            path, _ = _write(args, last.image, {})
            print(f"jaxrt: interrupted: the estimate of {done(last)} -> {path}", file=sys.stderr)
            return 130
    path, _ = _write(args, last.image, {})
    seconds = time.perf_counter() - start
    print(f"{preset.name}: {preset.camera.width}x{preset.camera.height}, {done(last)} in {seconds:.2f} s -> {path}",
          file=sys.stderr)
    return 0


#: Flags that may differ between the processes of one render (the rest must match).
LOCAL_FLAGS = {"out", "devices", "process_id", "no_progress", "no_cache", "peer_timeout", "command", "version"}


def _render_distributed(args, preset, settings, cluster) -> int:
    """One frame, or ``--frames``, over every process; process 0 writes the file(s)."""
    import jax

    from . import distributed, io
    from ._memory import FRAME_BATCH_PIXELS
    from .parallel import RenderInterrupted

    config = {"--" + k.replace("_", "-"): (list(v) if isinstance(v, tuple) else v)
              for k, v in sorted(vars(args).items()) if k not in LOCAL_FLAGS}
    config.update({"settings": repr(settings), "scene and camera": distributed.fingerprint(preset.scene, preset.camera),
                   "jaxrt version": version(), "jax version": jax.__version__})
    problem = None
    if cluster.is_main:
        try:
            for target in output_targets(args):
                io.check_writable(target)
        except io.ImageIOError as e:
            problem = str(e)
    try:
        distributed.check_same(cluster, config, problem)
    except distributed.DistributedError as e:
        cluster.watchdog.stop()
        raise _UsageError(str(e)) from None
    show = not args.no_progress
    if show:
        cluster.log(f"joined at {cluster.coordinator}; settings agree with process 0")
    devices = None
    if args.devices:
        devices = jax.local_devices()[: args.devices]
    start = time.perf_counter()
    try:
        if args.frames:
            cameras = fly_through(preset.camera, args.frames)
            # The single-process batch size: vmap's batch size is part of the program and, with
            # anti-aliasing, changes the last bit of some pixels, so every process keeps it.
            batch = max(1, min(len(cameras), FRAME_BATCH_PIXELS // (args.width * args.height)))
            frames = distributed.render_frames(preset.scene, cameras, settings, cluster, seed=args.seed,
                                               batch=batch, progress=show)
        else:
            image = distributed.render_frame(preset.scene, preset.camera, settings, cluster,
                                             tile_size=args.tile_size or DEFAULT_TILE, progress=show,
                                             seed=args.seed, devices=devices)
    except (KeyboardInterrupt, RenderInterrupted):
        print(f"jaxrt: interrupted ({cluster.name}); a render over several processes writes no partial frame",
              file=sys.stderr, flush=True)
        os._exit(130)  # the others stop when they miss this process
    cluster.watchdog.stop()  # every process took part in the last gather: all alive up to here
    seconds = time.perf_counter() - start
    moved = sum(g[1] for g in cluster.gathers)
    gathering = sum(g[3] for g in cluster.gathers)
    waiting = sum(g[2] for g in cluster.gathers)
    if not cluster.is_main:
        if show:
            cluster.log(f"done in {seconds:.2f} s ({waiting:.2f} s waiting for the others, {gathering:.2f} s "
                        f"gathering {moved / 1e6:.2f} MB); process 0 writes {args.out}")
        return 0
    if args.frames:
        frames = [with_flare(args, f) for f in frames]
        if args.out.lower().endswith(".gif"):
            written = [io.save_animation(args.out, frames, exposure=args.exposure)]
        else:
            written = [io.save_image(p, f, exposure=args.exposure)
                       for p, f in zip(io.frame_paths(args.out, len(frames)), frames)]
        print(f"{preset.name}: {len(frames)} frames of {args.width}x{args.height} over "
              f"{cluster.num_processes} processes in {seconds:.2f} s -> {written[0]}"
              f"{' ...' if len(written) > 1 else ''}", file=sys.stderr)
        return 0
    aovs = {}
    if args.aov:
        from .aov import render_aovs

        aovs = render_aovs(preset.scene, preset.camera, args.aov)
    path, extra = _write(args, image, aovs)
    print(f"{preset.name}: {args.width}x{args.height} over {cluster.num_processes} processes in "
          f"{seconds:.2f} s ({gathering:.2f} s gathering {moved / 1e6:.2f} MB) -> {path}{extra}", file=sys.stderr)
    return 0


def _write(args, image, aovs):
    """The frame (and AOVs: layers of an .exr, else files beside it); ``(path, description of extras)``."""
    from . import io

    image = with_flare(args, image)
    if aovs and io.image_format(args.out) == ".exr":
        path = io.save_layers(args.out, {"RGB": image, **aovs})
        return path, f" (layers {', '.join(aovs)})"
    path = io.save_image(args.out, image, exposure=args.exposure)
    written = [io.save_layers(p, {n: aovs[n]}) for n, p in aov_paths(args.out, aovs).items()]
    return path, f" and {', '.join(map(str, written))}" if written else ""


def with_flare(args, image):
    """``image`` with ``--flare``'s lens flare (:func:`jaxrt.flare.lens_flare`), or unchanged without it."""
    if getattr(args, "flare", None) is None:
        return image
    import numpy as np

    from .flare import lens_flare

    return np.asarray(lens_flare(image, args.flare))


def _save_partial(args, stop) -> int:
    """Ctrl-C: the finished part goes beside ``--out``, which is left as it was."""
    from . import io

    out = Path(args.out)
    kept = f"; {str(out)!r} is unchanged" if out.exists() else ""
    if not stop.done.any():  # e.g. still compiling: an all-magenta file helps nobody
        print(f"jaxrt: interrupted before any tile was finished; nothing written{kept}", file=sys.stderr)
        return 130
    image = stop.image if stop.image.flags.writeable else stop.image.copy()  # no copy of a 12 GiB frame
    image[~stop.done] = UNFINISHED
    if stop.done.all():
        what = f" during anti-aliasing: {int(stop.unsmoothed.sum())} edge pixels keep their one-ray colour"
    else:
        what = f": {int(stop.done.sum())} of {stop.done.size} pixels rendered, the rest are magenta"
    try:
        path = io.save_image(partial_path(out), image, exposure=args.exposure)
    except io.ImageIOError as e:
        print(f"jaxrt: interrupted{what}; the partial frame was not saved: {e}", file=sys.stderr)
        return 130
    print(f"jaxrt: interrupted{what} -> {path} (a partial frame{kept})", file=sys.stderr)
    return 130


def _with_lights(preset, spec: str):
    import dataclasses

    from .lights import parse_grid, with_grid

    from .scene import SceneError

    try:
        nx, ny, jittered = parse_grid(spec)
    except SceneError as e:
        raise _UsageError("--" + str(e)) from None  # "lights: ..." -> "--lights: ..."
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

    from ._memory import FRAME_BATCH_PIXELS
    from .parallel import stack_cameras

    cameras = fly_through(preset.camera, args.frames)
    batch = max(1, min(len(cameras), FRAME_BATCH_PIXELS // (args.width * args.height)))  # ~1M pixels a call
    frames = []
    start = time.perf_counter()
    with tqdm(total=len(cameras), unit="frame", disable=args.no_progress, desc="frames") as bar:
        for k in range(0, len(cameras), batch):
            group = cameras[k : k + batch]
            group += [group[-1]] * (batch - len(group))  # one static batch size: one executable
            out = np.asarray(render_batch(preset.scene, stack_cameras(group), settings, args.seed))
            frames.extend(with_flare(args, f) for f in out[: len(cameras) - k])
            bar.update(min(batch, len(cameras) - k))
    seconds = time.perf_counter() - start
    written = _write_frames(args, frames)
    print(f"{preset.name}: {len(frames)} frames of {args.width}x{args.height} in {seconds:.2f} s -> "
          f"{written[0]}{' ...' if len(written) > 1 else ''}", file=sys.stderr)
    return 0


def _write_frames(args, frames) -> list:
    """Frames to ``args.out``: one animated GIF, or numbered files (``io.frame_paths``); the paths."""
    from . import io

    if args.out.lower().endswith(".gif"):
        return [io.save_animation(args.out, frames, exposure=args.exposure)]
    return [io.save_image(p, f, exposure=args.exposure) for p, f in zip(io.frame_paths(args.out, len(frames)), frames)]


def _render_time_sweep(args, preset, settings) -> int:
    """``--time-sweep``: the scene's waves at N times over ``TIME_SWEEP_SECONDS``, in vmapped batches."""
    import numpy as np
    from tqdm.auto import tqdm

    from ._memory import FRAME_BATCH_PIXELS
    from .parallel import render_times
    from .scene import SceneError
    from .scenes import at_time

    try:
        at_time(preset.scene, 0.0)
    except SceneError as e:
        raise _UsageError(f"--time-sweep: scene {preset.name!r}: {str(e).removeprefix('time: ')}") from None
    times = np.arange(args.time_sweep) * (TIME_SWEEP_SECONDS / args.time_sweep)
    batch = max(1, min(len(times), FRAME_BATCH_PIXELS // (args.width * args.height)))
    frames = []
    start = time.perf_counter()
    with tqdm(total=len(times), unit="frame", disable=args.no_progress, desc="time sweep") as bar:
        for k in range(0, len(times), batch):
            group = list(times[k : k + batch])
            group += [group[-1]] * (batch - len(group))  # one static batch size: one executable
            out = np.asarray(render_times(preset.scene, preset.camera, settings, group, args.seed))
            frames.extend(with_flare(args, f) for f in out[: len(times) - k])
            bar.update(min(batch, len(times) - k))
    seconds = time.perf_counter() - start
    written = _write_frames(args, frames)
    print(f"{preset.name}: {len(frames)} frames of {args.width}x{args.height} over {TIME_SWEEP_SECONDS:g} s "
          f"in {seconds:.2f} s -> {written[0]}{' ...' if len(written) > 1 else ''}", file=sys.stderr)
    return 0


#: Colour of pixels an interrupted render did not reach.
UNFINISHED = (1.0, 0.0, 1.0)


def _request_host_devices(n: int) -> None:
    """Ask for ``n`` CPU devices; must run before JAX starts its backend."""
    import os

    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


def version() -> str:
    """jaxrt's version: the installed distribution's, else ``jaxrt.__version__``, else pyproject.toml's."""
    from importlib import metadata

    try:
        return metadata.version("jaxrt")
    except metadata.PackageNotFoundError:
        pass
    import jaxrt

    if getattr(jaxrt, "__version__", None):
        return jaxrt.__version__
    try:  # a source tree on sys.path, not installed
        import tomllib

        with open(Path(__file__).resolve().parent.parent / "pyproject.toml", "rb") as f:
            return tomllib.load(f)["project"]["version"]
    except (OSError, KeyError, ValueError):
        return "unknown"


def version_line() -> str:
    """``jaxrt 0.1.0 (jax 0.10.2, jaxlib 0.10.2, Python 3.11.7)``: what a bug report needs,
    read without starting JAX."""
    from importlib import metadata
    import platform

    def of(name):
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return "not installed"

    return f"jaxrt {version()} (jax {of('jax')}, jaxlib {of('jaxlib')}, Python {platform.python_version()})"


def main(argv=None) -> int:
    """Run the ``jaxrt`` command with ``argv`` (default ``sys.argv[1:]``); returns the exit status.

    0 on success, 2 for bad arguments (one line on stderr naming the flag and the
    fix), 130 after Ctrl-C (the finished part saved beside the output)."""
    from .io import ImageIOError
    from .scene import SceneError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.version:
            print(version_line())
            return 0
        if args.command == "scenes":
            from .scenes import PRESETS

            width = max(map(len, PRESETS))
            for name, desc in PRESETS.items():
                print(f"{name:<{width}}  {desc}")
            return 0
        if args.command == "integrators":
            from .integrators import REGISTRY

            width = max(map(len, REGISTRY))
            print(f"{'auto':<{width}}  the report's choice: whitted when a material reflects or refracts, else direct")
            for name, integrator in REGISTRY.items():
                print(f"{name:<{width}}  {integrator.description}")
            return 0
        if args.command == "render":
            return _render(args)
        if args.command == "export":
            return _export(args)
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
