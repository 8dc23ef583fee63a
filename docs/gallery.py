"""Make the gallery: every preset rendered small through the ``jaxrt`` command.

    python docs/gallery.py                 # 96 x 96, writes docs/gallery/*.png and docs/gallery.md
    python docs/gallery.py --size 128 --only fig14 fig29

Each image is made by ``jaxrt.cli.main`` with the arguments of the command
printed under it on the page (the command's own code path, run in this one
process so that JAX starts once), so the page shows what that command
gives. The page lists the presets in ``jaxrt.PRESETS`` order with their
one-line descriptions; a preset added to the package appears on the next
run. The images are committed (a few kB each) so that the site build never
renders; rerun this script after a change that alters the images.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import jaxrt  # noqa: E402  (before JAX)
from jaxrt import cli  # noqa: E402

OUT = ROOT / "docs" / "gallery"
PAGE = ROOT / "docs" / "gallery.md"


def command(name: str, size: int) -> list[str]:
    """The ``jaxrt`` arguments that render preset ``name`` for the gallery."""
    return ["render", "--scene", name, "--width", str(size), "--height", str(size),
            "--out", f"docs/gallery/{name}.png", "--no-progress"]


def page(names: list[str], size: int) -> str:
    lines = [
        "# Gallery",
        "",
        "Every preset of `jaxrt scenes`, rendered at "
        f"{size} × {size} by the command under it (run from the repository root).",
        "The presets are the report's figures in order; [scenes](scenes.md) says",
        "what each one changes from the default room and why. Full-size renders",
        "take the same command without `--width`/`--height`.",
        "",
        "This page and its images are made by `python docs/gallery.py`; rerun it",
        "after a change that alters the images.",
        "",
        '<div class="grid" markdown>',
        "",
    ]
    for name in names:
        cmd = " ".join(["jaxrt"] + command(name, size)[:-1])
        lines += [
            f'<figure markdown="span">',
            f"  ![{name}](gallery/{name}.png){{ width=\"{2 * size}\" }}",
            f"  <figcaption><b>{name}</b>: {jaxrt.PRESETS[name]}<br><code>{cmd}</code></figcaption>",
            "</figure>",
            "",
        ]
    lines += ["</div>", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=96, help="image side in pixels (default 96)")
    ap.add_argument("--only", nargs="*", default=None, help="render only these presets (the page lists all)")
    args = ap.parse_args(argv)
    names = list(jaxrt.PRESETS)
    OUT.mkdir(parents=True, exist_ok=True)
    for name in args.only or names:
        t0 = time.perf_counter()
        status = cli.main(command(name, args.size))
        if status:
            print(f"{name}: jaxrt exited with {status}", file=sys.stderr)
            return status
        print(f"{name}: {time.perf_counter() - t0:6.1f} s", flush=True)
    PAGE.write_text(page(names, args.size))
    return 0


if __name__ == "__main__":
    sys.exit(main())
