"""Make the gallery: every preset rendered small through the ``jaxrt`` command.

    python docs/gallery.py                 # 96 x 96, writes docs/gallery/*.png and docs/gallery.md
    python docs/gallery.py --size 128 --only fig14 fig29
    python docs/gallery.py --page-only     # rewrite docs/gallery.md only, from the committed images

Each image is made by ``jaxrt.cli.main`` with the arguments of the command
printed under it on the page (the command's own code path, run in this one
process so that JAX starts once), so the page shows what that command
gives. The page lists the presets in ``jaxrt.PRESETS`` order with their
one-line descriptions; a preset added to the package appears on the next
run.

The report's own images are not in the repository (its text is), so each
row puts, beside jaxrt's render, the report figure's number and section and
what the report says that figure shows (``REPORT_FIGURES``, written in our
own words from the report's text), with the render time the report gives
where it gives one. Presets that are not report figures say so. The images are committed (a few kB each) so that the site build never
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


#: preset -> (report figure, section, what the report says the figure shows, the
#: report's render time or ""), paraphrased from the report's text; its images are
#: not in the repository. A preset missing here is marked "beyond the report".
REPORT_FIGURES: dict[str, tuple[int, str, str, str]] = {
    "cornell": (14, "4.3", "the default room as the later sections start from it: point light, hard shadows, ambient constant", ""),
    "fig02": (2, "2", "the first picture: each pixel takes the colour of the nearest triangle, with no light at all", ""),
    "fig03": (3, "3", "the camera stepped back, the box smaller in the frame", ""),
    "fig04": (4, "3", "the camera turned to the right and shifted right", ""),
    "fig05": (5, "3", "the camera turned and shifted to the left", ""),
    "fig06": (6, "3", "the camera stepped forward into the box", ""),
    "fig07": (7, "4.1", "direct light alone (eq. 4) on colourless surfaces: brightness falls off with distance and angle, no shadows", ""),
    "fig08": (8, "4.1", "as fig. 7 with the light moved down", ""),
    "fig09": (9, "4.1", "as fig. 7 with the light moved forward", ""),
    "fig10": (10, "4.1", "direct light times each surface's colour: the coloured room, still without shadows", ""),
    "fig11": (11, "4.1", "as fig. 10 with the light moved down", ""),
    "fig12": (12, "4.1", "as fig. 10 with the light moved forward", ""),
    "fig13": (13, "4.2", "shadow rays added: the blocks cast black, sharp shadows", ""),
    "fig14": (14, "4.3", "a constant indirect term (eq. 5) lifts the shadows out of black", ""),
    "fig15": (15, "5", "two diffuse spheres in the room, shaded with the normal of eq. 6", "930 ms"),
    "fig16": (16, "7", "mirrors: a sphere in the right wall and the tall block; reflections of reflections, and black where a ray leaves the scene", ""),
    "fig17": (17, "8", "the short block turned to glass, refraction only; a total internal reflection shows the yellow wall, and the top looks green because the refracted share is not yet applied", "430 ms"),
    "fig17_smoked": (17, "8", "the smoked-glass variant described after fig. 17: 5 % of the refracted light lost on entering", ""),
    "fig22": (22, "9.4", "a close-up of the mirror with no anti-aliasing: jagged edges", ""),
    "fig23": (23, "9.4", "the same close-up with 8 extra rays on the border of each edge pixel", ""),
    "fig24": (24, "9.4", "the same close-up with 8 jittered rays per edge pixel", ""),
    "fig25": (25, "9.4", "the same close-up with 16 jittered rays per edge pixel, the smoothest edges", ""),
    "fig27": (27, "9.4", "the whole fig. 17 room without anti-aliasing", "430 ms"),
    "fig28": (28, "9.4", "the whole room with jittered 16x anti-aliasing of the edge pixels", "1450 ms"),
    "fig29": (29, "10", "glass that reflects and refracts, semi-specular walls (eq. 13), new colours, 20 bounces, jittered 16x anti-aliasing", "8500 ms"),
    "fig31": (31, "11.1", "an area light as a 4 x 4 grid of point lights at cell centres: the shadows split into 16 overlapping copies", "8700 ms"),
    "fig32": (32, "11.1", "the same with an 8 x 8 grid", "30 600 ms"),
    "fig33": (33, "11.1", "the same with a 16 x 16 grid: smoother, the grid still visible in the penumbrae", "118 500 ms"),
    "fig35": (35, "11.2", "16 lights, each jittered inside its cell anew for every shaded point: noisy soft shadows", "9400 ms"),
    "fig36": (36, "11.2", "the same with 64 jittered lights", "33 600 ms"),
    "fig37": (37, "11.2", "the same with 256 jittered lights: smooth penumbrae", "128 600 ms"),
    "fig38": (38, "12.1", "not a picture in the report but its thread-scaling plot; this is the room it was timed on (250 x 250, one light, 15 bounces)", ""),
    "fig39": (39, "12", "the final scene: the closed room with the light fixture, 256 jittered lights, 20 bounces, a 1e-4 weight cut-off and jittered 16x anti-aliasing, rendered at 2000 x 2000", "55 min on 8 threads"),
}


def report_cell(name: str) -> str:
    """The gallery's "report" column for preset ``name`` (figure, section, what it shows, time)."""
    if name not in REPORT_FIGURES:
        return "beyond the report"
    number, section, shows, ms = REPORT_FIGURES[name]
    time_ = f" The report's time: {ms}." if ms else ""
    return f"**fig. {number}** (§{section}): {shows}.{time_}"


def command(name: str, size: int) -> list[str]:
    """The ``jaxrt`` arguments that render preset ``name`` for the gallery."""
    return ["render", "--scene", name, "--width", str(size), "--height", str(size),
            "--out", f"docs/gallery/{name}.png", "--no-progress"]


def page(names: list[str], size: int) -> str:
    """The Markdown of ``docs/gallery.md``: one table row per preset, report beside jaxrt."""
    lines = [
        "---",
        "hide:",
        "  - toc",  # the table needs the width
        "---",
        "",
        "# Gallery",
        "",
        "Every preset of `jaxrt scenes`, rendered at "
        f"{size} × {size} by the command in its row (run from the repository root).",
        "Most presets are the report's figures, in order; [scenes](scenes.md) says",
        "what each one changes from the default room and why. Full-size renders",
        "take the same command without `--width`/`--height`.",
        "",
        "The report's own images are not part of this repository, only its text.",
        "So beside each render the *report* column gives the figure's number and",
        "section, what the report says the figure shows (in our words) and the",
        "render time it quotes, where it quotes one. Compare the two by reading",
        "that column against the picture; where jaxrt deliberately differs from",
        "the report, the section's page and notebook say so.",
        "",
        "This page and its images are made by `python docs/gallery.py`",
        "(`--page-only` rewrites this page from the committed images); rerun it",
        "after a change that alters the images or the presets.",
        "",
        "| the report | jaxrt | the preset and its command |",
        "|---|---|---|",
    ]
    for name in names:
        cmd = " ".join(["jaxrt"] + command(name, size)[:-1])
        desc = jaxrt.PRESETS[name].replace("|", "\\|")
        lines.append(
            f"| {report_cell(name)} "
            f'| ![{name}](gallery/{name}.png){{ width="{int(1.5 * size)}" }} '
            f"| **{name}**: {desc}<br>`{cmd}` |"
        )
    lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=96, help="image side in pixels (default 96)")
    ap.add_argument("--only", nargs="*", default=None, help="render only these presets (the page lists all)")
    ap.add_argument("--page-only", action="store_true", help="rewrite docs/gallery.md without rendering")
    args = ap.parse_args(argv)
    names = list(jaxrt.PRESETS)
    OUT.mkdir(parents=True, exist_ok=True)
    for name in [] if args.page_only else (args.only or names):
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
