"""The notebooks in notebooks/ run top to bottom, and are stored without outputs; the docs site renders them.

Each notebook is executed with nbclient in a fresh kernel, with ``PDSC_QUICK=1`` so
that its long runs are shortened (every notebook reads the variable in its first
cell). A notebook fails its test if any cell raises, or if it draws nothing: a
figure that does not render, or a viewer that does not export, leaves no rich
output behind. The kernel must be the interpreter running the tests (the venv's
python), else the notebooks would test whatever pdsc another Python has installed.

The notebooks are executed once per test run (the module fixture ``executed``); the
documentation site is built from those executed copies (``docs/build.py --executed``),
with warnings as errors, so that the suite runs no notebook twice.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import sys
from pathlib import Path

import nbformat
import pytest
from jupyter_client.kernelspec import KernelSpecManager
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOK_DIR = ROOT / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))

#: The notebooks the documentation promises (issue 6); a missing one is a failure,
#: not a silently shorter parametrisation.
EXPECTED = {
    "01_dynamics_and_properties.ipynb",
    "02_paper_study.ipynb",
    "03_swap_urdf.ipynb",
    "04_meshcat_live.ipynb",
    "05_your_own.ipynb",
}

#: Notebooks whose figures must show without a ``%matplotlib`` magic (pyplot-managed figures).
WITHOUT_MAGIC = {"05_your_own.ipynb"}

KERNEL = "python3"

#: Per-cell limit (s); a cell that waits on something (a viewer's browser, a server)
#: must fail here rather than hang the suite.
CELL_TIMEOUT = 300

#: Output types that show a notebook drew something: inline figures and exported scenes.
RICH = ("image/png", "image/svg+xml", "text/html")


def _execute(nb, path=NOTEBOOK_DIR):
    client = NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name=KERNEL,
                            resources={"metadata": {"path": str(path)}})
    client.execute()
    return nb


def test_the_expected_notebooks_are_there():
    assert EXPECTED <= {p.name for p in NOTEBOOKS}, f"missing: {sorted(EXPECTED - {p.name for p in NOTEBOOKS})}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    dirty = [i for i, cell in enumerate(nb.cells)
             if cell.cell_type == "code" and (cell.outputs or cell.execution_count is not None)]
    assert not dirty, f"{path.name}: code cells {dirty} are stored with outputs or an execution count"
    assert nb.metadata.get("kernelspec", {}).get("name") == KERNEL, f"{path.name}: kernelspec is not {KERNEL!r}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_reads_the_quick_flag_in_its_first_cell(path):
    nb = nbformat.read(path, as_version=4)
    first = next(cell for cell in nb.cells if cell.cell_type == "code")
    assert 'os.environ.get("PDSC_QUICK")' in first.source, f"{path.name}: the first code cell does not read PDSC_QUICK"


def test_the_kernel_is_this_interpreter():
    """The "python3" kernel spec resolves to the interpreter that runs the tests."""
    spec = KernelSpecManager().get_kernel_spec(KERNEL)
    assert spec.language == "python"
    nb = nbformat.v4.new_notebook()
    nb.cells.append(nbformat.v4.new_code_cell("import sys, pdsc\nprint(sys.prefix)\nprint(pdsc.__file__)"))
    _execute(nb)
    prefix, pdsc_file = nb.cells[0].outputs[0].text.split()
    import pdsc
    assert Path(prefix).resolve() == Path(sys.prefix).resolve()
    assert Path(pdsc_file).resolve() == Path(pdsc.__file__).resolve()


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """Every notebook executed with ``PDSC_QUICK=1``: its name -> the executed notebook, or the error it raised."""
    saved = {k: os.environ.get(k) for k in ("PDSC_QUICK", "MPLBACKEND")}
    os.environ["PDSC_QUICK"] = "1"
    # The kernel inherits this process's environment; an inherited backend (e.g. the
    # CLI's Agg) must not decide whether the notebooks' figures are rendered.
    os.environ.pop("MPLBACKEND", None)
    out = {}
    try:
        for path in NOTEBOOKS:
            try:
                out[path.name] = _execute(nbformat.read(path, as_version=4))
            except Exception as exc:  # reported by the notebook's own test
                out[path.name] = exc
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    return out


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_top_to_bottom(path, executed):
    nb = executed[path.name]
    if isinstance(nb, Exception):
        raise nb
    kinds = {key for cell in nb.cells if cell.cell_type == "code"
             for out in cell.outputs if out.output_type in ("display_data", "execute_result") for key in out.data}
    assert kinds & set(RICH), f"{path.name} displayed no figure or scene (output types: {sorted(kinds)})"
    if path.name in WITHOUT_MAGIC:
        assert not any("%matplotlib" in cell.source for cell in nb.cells if cell.cell_type == "code")
        assert "image/png" in kinds, f"{path.name}: its pyplot figures did not show (output types: {sorted(kinds)})"
    if any("MeshcatScene(" in cell.source for cell in nb.cells if cell.cell_type == "code"):
        # A notebook that starts a viewer must stop its server itself (the kernel's exit
        # would too, later): its last cell reports the server's state after close().
        last = [cell for cell in nb.cells if cell.cell_type == "code"][-1]
        text = "".join(out.get("text", "") for out in last.outputs if out.output_type == "stream")
        assert "server running: False" in text, f"{path.name}: the last cell does not show the server stopped: {text!r}"


def _public_names():
    """(page, name) of every public name: pdsc.__all__ on the page of pdsc, each module's __all__ on its own."""
    import importlib
    import pdsc
    spec = importlib.util.spec_from_file_location("docs_build", ROOT / "docs" / "build.py")
    build = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build)
    pairs, modules = [], build.modules()
    for module in modules:
        page = "pdsc" if module in ("pdsc", "pdsc.api") else module
        for n in importlib.import_module(module).__all__:
            full = f"pdsc.{n}" if page == "pdsc" else f"{module}.{n}"
            # A name that is also a module's (stability.lyapunov) is documented in that module.
            pairs.append((full, f"{full}.{n}") if full in modules else (page, full))
    return build, pairs


@pytest.mark.slow
def test_the_docs_site_builds_with_the_api_and_the_executed_notebooks(executed, tmp_path):
    failed = [name for name, nb in executed.items() if isinstance(nb, Exception)]
    assert not failed, f"notebooks that did not run: {failed}"
    folder = tmp_path / "executed"
    folder.mkdir()
    for name, nb in executed.items():
        nbformat.write(nb, folder / name)
    build, names = _public_names()
    proc = build.build(tmp_path / "site", executed=folder)
    assert proc.returncode == 0, proc.stderr[-5000:]
    site = tmp_path / "site"
    index = (site / "index.html").read_text()
    for page in ("getting-started", "guide-model", "guide-motion", "guide-control", "guide-simulation",
                 "guide-experiments", "readings", "results", "reproduction/report", "robustness", "tune/table",
                 "performance", "api/index"):
        assert f'href="{page}.html"' in index, page
    # Every page of docs/ is in the site (the glob toctree), and the readings' anchors the docstrings cite exist.
    for md in (p for p in (ROOT / "docs").glob("*.md") if p.name != "index.md"):
        assert (site / f"{md.stem}.html").exists(), md.name
        assert f'href="{md.stem}.html"' in index, md.name
    readings = (site / "readings.html").read_text()
    for anchor in ("master-rate-floor", "friction-values", "friction-sign-smoothing", "elbow-branch"):
        assert f'id="{anchor}"' in readings, anchor
    # The API reference: an entry for every public name.
    missing = [name for page, name in names
               if f'id="{name}"' not in (site / "api" / f"{page}.html").read_text()]
    assert not missing, missing
    # The notebooks with their outputs: the figures are images of the pages.
    images = 0
    for path in NOTEBOOKS:
        html = (site / "notebooks" / f"{path.stem}.html").read_text()
        assert "cell_output" in html, path.name
        images += len(re.findall(r'<img [^>]*src="[^"]*_images/[^"]+\.png"', html))
    assert images >= 8, images
    # The performance page is generated from the benchmarks' result files.
    performance = (site / "performance.html").read_text()
    for result in (ROOT / "benchmarks" / "results").glob("*.json"):
        assert json.loads(result.read_text())["title"] in performance, result.name
