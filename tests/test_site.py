"""The documentation site builds strictly, and its generated pages say what the code says.

``mkdocs build --strict`` (mkdocs.yml, docs/_hooks.py) fails on a broken
link, a missing page, an unresolved API cross-reference or a docstring
mkdocstrings cannot read. It never executes a notebook: it shows the
executed copies that tests/test_notebooks.py leaves in build/notebooks/
(that file runs before this one), else the notebooks without outputs. The
build took 28 s of CPU (80 s wall at load average 7-9) on the 2-core
development machine with every notebook's outputs and a cold mkdocs-jupyter
cache, as in CI.
"""

import argparse
import os
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest
import yaml

import jaxrt
from jaxrt.cli import build_parser
from jaxrt.scenes import cornell

ROOT = pathlib.Path(__file__).parent.parent
sys.path.insert(0, str(ROOT / "docs"))
import _hooks  # noqa: E402  (docs/_hooks.py: what the build generates)

# Its tests share module-scoped fixtures: pytest-xdist (--dist loadgroup) keeps them on one worker.
pytestmark = pytest.mark.xdist_group("site")

BUILD_TIMEOUT_S = 600  # a hung build fails; not a speed check


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
               NO_MKDOCS_2_WARNING="1")
    run = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-4000:]
    return out


def test_the_config_is_strict():
    # yaml.safe_load cannot read the !!python tags some configs use; this one has none.
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    assert config["strict"] is True
    assert config["hooks"] == ["docs/_hooks.py"]


def test_home_page_leads_to_the_course_the_api_and_the_howtos(site):
    home = (site / "index.html").read_text()
    for target in ("course/", "api/", "howto/", "cli/", "gallery/"):
        assert f'href="{target}' in home, target


def test_one_api_page_per_public_module(site):
    modules = _hooks.public_modules()
    assert "jaxrt.camera" in modules and "jaxrt.materials" in modules
    for m in modules:
        page = (site / "api" / m / "index.html").read_text()
        assert f'id="{m}' in page or m in page, m
    camera = (site / "api" / "jaxrt.camera" / "index.html").read_text()
    assert 'id="jaxrt.camera.make_camera"' in camera
    assert "Camera" in camera and "float" in camera  # signatures carry their type hints


def test_api_index_lists_every_name_of_jaxrt_all(site):
    page = (site / "api" / "index.html").read_text()
    for name in jaxrt.__all__:
        assert f"<code>{name}</code>" in page, name


def test_cli_page_has_every_flag_of_the_parser(site):
    page = (site / "cli" / "index.html").read_text()
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    flags = [s for p in [parser, *sub.choices.values()] for a in p._actions for s in a.option_strings
             if not isinstance(a, argparse._HelpAction)]  # -h/--help: every command has it
    assert "--max-bounces" in flags
    for flag in flags:
        assert f"<code>{flag}</code>" in page, flag
    for name in sub.choices:
        assert f"jaxrt {name}" in page


def test_every_notebook_is_a_course_page_in_report_order(site):
    names = [p.stem for p in _hooks.notebooks()]
    assert names[0].startswith("00_") and names == sorted(names)
    assert sum("## Exercises" in "".join(c["source"]) for p in _hooks.notebooks()
               for c in _hooks.json.loads(p.read_text())["cells"]) >= 8
    course = (site / "course" / "index.html").read_text()
    positions = [course.index(f'href="{n}/"') for n in names]
    assert positions == sorted(positions)
    for path in _hooks.notebooks():
        page = (site / "course" / path.stem / "index.html").read_text()
        assert "JAXRT_NOTEBOOK_SIZE" in page  # the first code cell is there
        nb, has_outputs = _hooks.notebook_with_outputs(path)
        if has_outputs:  # an executed copy was current: its pictures are shown
            assert "data:image/png;base64," in page, path.name
        if "## Exercises" in "".join(nb["cells"][-1]["source"]):  # the committed text, solutions folded
            assert "<details>" in page and "<summary>Solutions</summary>" in page, path.name


def _table(text: str, heading: str) -> list[list[str]]:
    section = text.split(heading, 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("|")][2:]
    return [[c.strip() for c in r.strip("|").split("|")] for r in rows]


def _numbers(cell: str) -> list[float]:
    cell = cell.replace("−", "-").replace("L", str(cornell.L))
    return [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?", cell)]


def test_the_cornell_box_page_matches_the_scene_jaxrt_builds():
    text = (ROOT / "docs" / "cornell-box.md").read_text()
    corners = _table(text, "## Room and blocks")
    assert [r[0] for r in corners] == [f"`{k}`" for k in "ABCDEFGH"]
    boxes = [np.array([_numbers(r[i]) for r in corners]) for i in (1, 2, 3)]
    order = [r[2] for r in _table(text, "## Triangles and colours")][:5]
    block_faces = re.search(r"own corners:\n(.*?)\n\(", text, re.S).group(1).replace("\n", " ")
    faces = [f.split(", ") for f in order] + [re.findall(r"`(\w{3})`", block_faces)] * 2
    faces = [[f.strip("`") for f in group] for group in faces]
    tris = []
    for box, group in zip([boxes[0]] * 5 + [boxes[1], boxes[2]], faces):
        for face in group:
            tris.append([box["ABCDEFGH".index(k)] for k in face])
    tris = np.asarray(tris) * (2 / cornell.L) - 1
    tris[..., :2] *= -1
    built, names = cornell.cornell_triangles()
    np.testing.assert_array_equal(tris, built)  # exact: the same float64 arithmetic
    colours = [_numbers(r[3]) for r in _table(text, "## Triangles and colours")]
    assert colours == [list(cornell.COLOURS[c]) for _, c in cornell.SURFACES]
    assert f"`({', '.join(f'{x:g}' for x in cornell.LIGHT_POSITION)})`".replace("-", "−") in text
    assert f"`P = {cornell.LIGHT_POWER[0]:g}·(1, 1, 1)`" in text
    assert f"`N = {cornell.AMBIENT[0]:g}·(1, 1, 1)`" in text


def test_the_gallery_shows_every_preset_with_its_command():
    page = (ROOT / "docs" / "gallery.md").read_text()
    for name in jaxrt.PRESETS:
        assert f"](gallery/{name}.png)" in page, name
        assert (ROOT / "docs" / "gallery" / f"{name}.png").exists(), name
        assert f"jaxrt render --scene {name} " in page, name


def test_the_gallery_sets_each_report_figure_beside_its_render():
    """The page is the script's output (not hand-edited), and every figNN row names report fig. NN."""
    import gallery  # docs/gallery.py (docs/ is on sys.path for _hooks)

    page = (ROOT / "docs" / "gallery.md").read_text()
    size = int(re.search(r"rendered at (\d+) ×", page).group(1))
    assert page == gallery.page(list(jaxrt.PRESETS), size), "docs/gallery.md differs: run python docs/gallery.py --page-only"
    rows = {m.group(1): m.group(0) for m in re.finditer(r"^\|.*\]\(gallery/([\w-]+)\.png\).*$", page, re.M)}
    assert set(rows) == set(jaxrt.PRESETS)
    for name in jaxrt.PRESETS:
        m = re.fullmatch(r"fig(\d+)(_\w+)?", name)
        if m and not m.group(2):
            assert gallery.REPORT_FIGURES[name][0] == int(m.group(1)), name
            assert f"**fig. {int(m.group(1))}** (§" in rows[name], name
        elif name not in gallery.REPORT_FIGURES:
            assert "beyond the report" in rows[name], name


def test_outputs_are_reused_while_the_code_cells_are_unchanged(tmp_path, monkeypatch):
    import nbformat
    from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook, new_output

    monkeypatch.setattr(_hooks, "EXECUTED", tmp_path / "executed")
    (tmp_path / "executed").mkdir()
    committed = tmp_path / "nb.ipynb"
    nbformat.write(new_notebook(cells=[new_markdown_cell("# old"), new_code_cell("print(1)")]), committed)
    assert _hooks.notebook_with_outputs(committed)[1] is False  # no executed copy
    ran = nbformat.read(committed, 4)
    ran.cells[1].outputs = [new_output("stream", name="stdout", text="1\n")]
    nbformat.write(ran, tmp_path / "executed" / "nb.ipynb")
    edited = nbformat.read(committed, 4)
    edited.cells[0].source = "# new text"  # markdown edited after the run
    nbformat.write(edited, committed)
    nb, has_outputs = _hooks.notebook_with_outputs(committed)
    assert has_outputs and "".join(nb["cells"][0]["source"]) == "# new text"
    assert "".join(nb["cells"][1]["outputs"][0]["text"]) == "1\n"
    edited.cells[1].source = "print(2)"  # code edited: the outputs are stale
    nbformat.write(edited, committed)
    nb, has_outputs = _hooks.notebook_with_outputs(committed)
    assert not has_outputs and nb["cells"][1]["outputs"] == []
