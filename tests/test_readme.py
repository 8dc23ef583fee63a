"""README's quick start and .ci/run stay in step."""

import pathlib
import re

ROOT = pathlib.Path(__file__).parent.parent


def _quick_start_commands():
    text = (ROOT / "README.md").read_text()
    section = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return [line.strip() for line in section.splitlines() if line.startswith("    ")]


def test_quick_start_is_two_commands_install_and_render_then_install_and_test():
    render, test = _quick_start_commands()
    assert render.startswith("pip install -e .") and "jaxrt render" in render and "--out" in render
    assert test.startswith('pip install -e ".[test]"') and "pytest" in test


def test_ci_runs_the_readme_test_command_verbatim():
    _, test = _quick_start_commands()
    ci = (ROOT / ".ci" / "run").read_text()
    assert re.search(rf"^{re.escape(test)}$", ci, re.M), "the README's test command is not a line of .ci/run"
