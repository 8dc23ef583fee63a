"""mkdocs hooks: the generated pages of the site (mkdocs.yml names this file).

Nothing here is hand-maintained, so none of it can go stale:

* **API reference**: one page per public module of ``jaxrt`` (every module or
  package directly under ``jaxrt/`` whose name has no leading underscore),
  each a mkdocstrings ``::: jaxrt.NAME`` block (packages show their
  submodules), and ``api/index.md``, a table of ``jaxrt.__all__`` with each
  name's summary line and a link to where it is documented.
* **CLI reference** (``cli.md``): every subcommand and flag of
  ``jaxrt.cli.build_parser()``, the parser ``jaxrt`` itself runs.
* **Course**: every ``notebooks/*.ipynb`` as ``course/NAME.ipynb`` (rendered
  by mkdocs-jupyter, never executed here). Where the test suite left an
  executed copy in ``build/notebooks/NAME.ipynb`` (``tests/test_notebooks.py``
  writes one) whose code cells are the committed notebook's, its outputs are
  shown with the committed text, so the site shows the outputs without running
  anything; otherwise the notebook is shown without outputs and the build
  says so in its log.
  ``docs/course/index.md``'s ``<!-- notebooks -->`` line becomes the table of
  notebooks.

The "Course" and "API reference" sections of the nav in mkdocs.yml get the
generated pages appended, in file-name order (which is report order).
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import logging
import os
import pathlib
import pkgutil
import re
import sys

from mkdocs.plugins import event_priority
from mkdocs.structure.files import File

ROOT = pathlib.Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
#: Where tests/test_notebooks.py writes executed copies (JAXRT_EXECUTED_NOTEBOOKS overrides).
EXECUTED = pathlib.Path(os.environ.get("JAXRT_EXECUTED_NOTEBOOKS", ROOT / "build" / "notebooks"))

log = logging.getLogger("mkdocs.hooks.jaxrt")


def _jaxrt():
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    import jaxrt

    if pathlib.Path(jaxrt.__file__).resolve().parent != ROOT / "jaxrt":
        log.warning("documenting jaxrt from %s, not from this checkout", jaxrt.__file__)
    return jaxrt


def public_modules() -> list[str]:
    """``jaxrt.NAME`` for every module or package under ``jaxrt/`` without a leading underscore."""
    jaxrt = _jaxrt()
    return sorted(f"jaxrt.{m.name}" for m in pkgutil.iter_modules(jaxrt.__path__) if not m.name.startswith("_"))


def notebooks() -> list[pathlib.Path]:
    return sorted(NOTEBOOKS.glob("*.ipynb"))


def _cells(path: pathlib.Path):
    nb = json.loads(path.read_text())
    return [(c["cell_type"], "".join(c["source"]) if isinstance(c["source"], list) else c["source"])
            for c in nb["cells"]]


def _code(nb: dict) -> list[str]:
    return ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code"]


def notebook_with_outputs(path: pathlib.Path) -> tuple[dict, bool]:
    """The committed notebook, with the outputs of its executed copy where that copy is current.

    Current means the same code cells, in order (markdown may have changed
    since the run: it has no outputs, and the committed text is what is
    shown). Returns ``(notebook, has_outputs)``.
    """
    nb = json.loads(path.read_text())
    executed = EXECUTED / path.name
    if not executed.exists():
        log.info("%s: no executed copy in %s; shown without outputs", path.name, EXECUTED)
        return nb, False
    try:
        run = json.loads(executed.read_text())
        current = _code(run) == _code(nb)
    except (ValueError, KeyError):
        current = False
    if not current:
        log.info("%s: the executed copy in %s is stale; shown without outputs", path.name, EXECUTED)
        return nb, False
    ran = iter(c for c in run["cells"] if c["cell_type"] == "code")
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            done = next(ran)
            cell["outputs"], cell["execution_count"] = done.get("outputs", []), done.get("execution_count")
    if "widgets" in run.get("metadata", {}):
        nb["metadata"]["widgets"] = run["metadata"]["widgets"]
    return nb, True


def _title(path: pathlib.Path) -> str:
    for kind, text in _cells(path):
        if kind == "markdown":
            for line in text.splitlines():
                if line.startswith("# "):
                    return line[2:].strip()
    return path.stem


def _summary(obj) -> str:
    doc = inspect.getdoc(obj) or ""
    return doc.strip().split("\n\n")[0].replace("\n", " ").replace("|", "\\|")


def _identifier(name: str, obj) -> str:
    """The dotted path mkdocstrings documents ``jaxrt.NAME`` under."""
    if inspect.ismodule(obj):
        return obj.__name__
    module = getattr(obj, "__module__", None) or ""
    qual = getattr(obj, "__qualname__", None) or name
    if not module.startswith("jaxrt."):
        return ""
    # Defined in a private module (jaxrt.scenes._presets): documented where the
    # public package re-exports it.
    public = ".".join(p for p in module.split(".") if not p.startswith("_"))
    return f"{public}.{qual}"


def api_index() -> str:
    jaxrt = _jaxrt()
    lines = [
        "# API reference",
        "",
        "One page per public module (left). `import jaxrt` gives the names below, each",
        "documented on the page of the module that defines it. Generated from the",
        "docstrings and type hints by mkdocstrings; `tests/test_docstrings.py` fails",
        "when a public name has no docstring.",
        "",
        "| name | what it is |",
        "|---|---|",
    ]
    for name in sorted(jaxrt.__all__, key=str.lower):
        obj = getattr(jaxrt, name)
        ident = _identifier(name, obj)
        link = f"[`{name}`][{ident}]" if ident else f"`{name}`"
        summary = _summary(obj) if (inspect.ismodule(obj) or inspect.isclass(obj) or callable(obj)) else ""
        if not summary and not callable(obj):
            summary = f"`{type(obj).__name__}` of {len(obj)} entries" if hasattr(obj, "__len__") else ""
        lines.append(f"| {link} | {summary} |")
    lines += ["", "Modules:", ""]
    lines += [f"* [`{m}`]({m}.md): {_summary(importlib.import_module(m))}" for m in public_modules()]
    return "\n".join(lines) + "\n"


def module_page(module: str) -> str:
    return f"# `{module}`\n\n::: {module}\n    options:\n      show_root_heading: false\n"


def _flag_row(action: argparse.Action) -> str:
    names = ", ".join(f"`{s}`" for s in action.option_strings) or f"`{action.dest}`"
    if action.metavar:
        value = f"`{action.metavar}`"
    elif action.choices:
        value = " \\| ".join(f"`{c}`" for c in action.choices)
    elif action.nargs == 0:
        value = ""
    else:
        value = f"`{action.dest.upper()}`"
    default = "" if action.default in (None, False, argparse.SUPPRESS) else f"`{action.default}`"
    if action.required:
        default = "required"
    help_text = (action.help or "").replace("|", "\\|").replace("%%", "%")
    return f"| {names} | {value} | {default} | {help_text} |"


def _sentence(text: str) -> str:
    return (text[:1].upper() + text[1:] + ".") if text else ""


def cli_page() -> str:
    _jaxrt()
    from jaxrt.cli import build_parser

    os.environ["COLUMNS"] = "80"  # argparse wraps usage lines at the terminal width
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in sub._choices_actions}
    out = [
        "# Command-line reference",
        "",
        "Generated from `jaxrt.cli.build_parser()`, the parser the `jaxrt` command runs",
        "(installed with the package). Bad values are refused with one line naming the",
        "flag and the fix, before any work ([reliability](reliability.md)).",
        "",
        "```text",
        parser.format_usage().strip(),
        "```",
        "",
        parser.description or "",
        "",
        "| flag | value | default | what it does |",
        "|---|---|---|---|",
    ]
    out += [_flag_row(a) for a in parser._actions
            if a.option_strings and not isinstance(a, argparse._HelpAction)]
    for name, p in sub.choices.items():
        out += ["", f"## `jaxrt {name}`", "", _sentence(helps.get(name) or ""), "",
                "```text", p.format_usage().strip(), "```", ""]
        actions = [a for a in p._actions if not isinstance(a, argparse._HelpAction)]
        if actions:
            out += ["| flag | value | default | what it does |", "|---|---|---|---|"]
            out += [_flag_row(a) for a in actions]
        else:
            out += ["No flags."]
    return "\n".join(out) + "\n"


def course_table() -> str:
    rows = ["| notebook | covers |", "|---|---|"]
    for path in notebooks():
        rows.append(f"| [{path.stem}]({path.name}) | {_title(path)} |")
    return "\n".join(rows)


def on_config(config):
    nav = config.nav or []
    for section in nav:
        if not isinstance(section, dict):
            continue
        if "Course" in section:
            section["Course"] = [p for p in section["Course"] if not str(p).endswith(".ipynb")]
            section["Course"] += [{_title(p): f"course/{p.name}"} for p in notebooks()]
        if "API reference" in section:
            section["API reference"] += [{m.removeprefix("jaxrt."): f"api/{m}.md"} for m in public_modules()]
    return config


@event_priority(100)  # before mkdocs-jupyter turns .ipynb files into pages
def on_files(files, config):
    def add(uri, content):
        files.append(File.generated(config, uri, content=content))

    add("api/index.md", api_index())
    for m in public_modules():
        add(f"api/{m}.md", module_page(m))
    add("cli.md", cli_page())
    # mkdocs-jupyter wraps a File and needs it on disk under its src_dir, so the
    # chosen copy of each notebook is staged as STAGE/course/NAME.ipynb.
    stage = ROOT / "build" / "docs-stage"
    (stage / "course").mkdir(parents=True, exist_ok=True)
    for path in notebooks():
        staged = stage / "course" / path.name
        staged.write_text(json.dumps(notebook_with_outputs(path)[0], indent=1))
        files.append(File(f"course/{path.name}", str(stage), config.site_dir, config.use_directory_urls))
    return files


def on_page_markdown(markdown, page, config, files):
    if page.file.src_uri == "course/index.md":
        return markdown.replace("<!-- notebooks -->", course_table())
    return markdown


_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|data|mod|attr|exc|obj|const):(?=<code>)")


def on_page_content(html, page, config, files):
    # The docstrings cross-reference in Sphinx's style (:class:`Scene`), which
    # mkdocstrings leaves as text: keep the code span, drop the role.
    if page.file.src_uri.startswith("api/"):
        return _ROLE.sub("", html)
    return html
