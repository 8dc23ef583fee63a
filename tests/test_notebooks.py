"""Run every course notebook headless, tiny, and fail on any cell error.

Each notebook in ``notebooks/`` is one test (new notebooks are picked up by
the glob). ``JAXRT_NOTEBOOK_SIZE`` makes the renders 32x32, so a notebook
takes a few seconds; most of it is starting the kernel and importing JAX and
VTK. Notebooks are committed without outputs, which is checked too.

A notebook that passes is written, executed, to ``build/notebooks/``
(``JAXRT_EXECUTED_NOTEBOOKS`` moves it): the documentation site
(``docs/_hooks.py``) shows those outputs instead of executing the notebooks
again, and ``tests/test_site.py`` runs after this file.
"""

import os
import pathlib
import warnings

import nbformat
import pytest
from nbclient import NotebookClient
from nbclient.exceptions import CellTimeoutError, DeadKernelError

ROOT = pathlib.Path(__file__).parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
EXECUTED = pathlib.Path(os.environ.get("JAXRT_EXECUTED_NOTEBOOKS", ROOT / "build" / "notebooks"))
#: Seconds one cell may take. Not a speed check (speed is measured in
#: benchmarks/, never asserted): a cell that compiles several kernels on a
#: loaded 2-core CI machine took ~200 s in notebook 09 and failed the old
#: 120 s limit. 900 s still stops a hung kernel well within a CI job.
CELL_TIMEOUT_S = 900
#: The persistent XLA cache the kernels use: the one conftest.py gives the test process.
NOTEBOOK_CACHE = pathlib.Path(os.environ.get("JAXRT_TEST_CACHE", ROOT / ".jax_cache"))


def test_there_are_notebooks():
    assert len(NOTEBOOKS) >= 6, f"expected the course notebooks in notebooks/, found {NOTEBOOKS}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, monkeypatch):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    monkeypatch.setenv("JAXRT_NOTEBOOK_SIZE", "32")
    window = os.environ.get("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    monkeypatch.setenv("VTK_DEFAULT_OPENGL_WINDOW", window)
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    # The kernels share the suite's persistent compilation cache (conftest.py): JAX reads
    # these at start-up. Almost all of a notebook's time is XLA compiling its renders, and
    # many recur (fig17's 20-bounce kernel in notebooks 08 and 09, the Cornell box in 00-06,
    # every notebook again on the next run). Cells still run and count their compilations
    # (jaxrt.compiled_count, _cache_size) as before: only the XLA step is loaded from disk.
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(NOTEBOOK_CACHE))
    monkeypatch.setenv("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    monkeypatch.setenv("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
    for attempt in range(2):
        client = NotebookClient(
            nb, timeout=CELL_TIMEOUT_S, kernel_name="python3",
            resources={"metadata": {"path": str(path.parent)}},
        )
        try:
            client.execute()  # raises CellExecutionError naming the cell on the first error
            break
        except (CellTimeoutError, DeadKernelError, RuntimeError) as e:
            # A kernel that stopped answering (a lost message: kernel and client both idle,
            # seen with ipykernel 7 under xdist), or one that died before it answered at all
            # (jupyter_client picks free ports, then the kernel binds them: another process of
            # the suite took one in between, "ZMQError: Address already in use", seen once
            # here), is not a cell error (those raise CellExecutionError): one fresh kernel more.
            died_starting = type(e) is RuntimeError and "before replying to kernel_info" in str(e)
            if attempt or not (isinstance(e, (CellTimeoutError, DeadKernelError)) or died_starting):
                raise
            warnings.warn(f"{path.name}: {type(e).__name__} ({e}); running the notebook again in a new kernel")
            nb = nbformat.read(path, as_version=4)
    # interactive() prints a callback's traceback into its Output widget instead of raising.
    widgets = nb.metadata.get("widgets", {}).get("application/vnd.jupyter.widget-state+json", {})
    state = widgets.get("state", {})
    widget_outputs = [o for m in state.values() for o in m.get("state", {}).get("outputs", [])]
    cell_outputs = [o for c in nb.cells for o in c.get("outputs", [])]
    errors = [o for o in cell_outputs + widget_outputs if o.get("output_type") == "error"]
    assert not errors, [f"{o['ename']}: {o['evalue']}" for o in errors]
    assert widget_outputs, "no slider widget drew a frame"
    # Every notebook shows at least one picture (the render, the preview).
    images = [o for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
    assert images, "the notebook displayed no image"
    # The first code cell reads the size from the environment: the run was tiny.
    assert "JAXRT_NOTEBOOK_SIZE" in next(c.source for c in nb.cells if c.cell_type == "code")
    # For the site (docs/_hooks.py). Written whole, then renamed: under pytest-xdist the
    # site build (tests/test_site.py) may read this folder while another worker writes it.
    EXECUTED.mkdir(parents=True, exist_ok=True)
    partial = EXECUTED / f".{path.name}.{os.getpid()}.tmp"
    nbformat.write(nb, partial)
    os.replace(partial, EXECUTED / path.name)


def test_cell_timeout_allows_a_slow_cell_under_load():
    assert CELL_TIMEOUT_S >= 900


def test_the_notebooks_extra_installs_nbconvert():
    """``jupyter nbconvert --execute`` (docs/notebooks.md) needs nbconvert, not only nbclient."""
    import tomllib

    pyproject = pathlib.Path(__file__).parent.parent / "pyproject.toml"
    extra = tomllib.loads(pyproject.read_text())["project"]["optional-dependencies"]["notebooks"]
    assert any(req.split(">")[0].split("=")[0].strip() == "nbconvert" for req in extra), extra


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, (
                f"{path.name} cell {i} has outputs; clear them"
            )
    assert "widgets" not in nb.metadata, (
        f"{path.name} carries widget state; clear outputs before committing"
    )
