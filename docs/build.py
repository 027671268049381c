"""Build pdsc's documentation site: ``python docs/build.py OUT [--executed DIR] [--source DIR]``.

The pages of ``docs/`` are staged in a temporary folder together with what is
generated, and Sphinx builds the staged copy into ``OUT`` with warnings as errors
(``-W --keep-going``), so that nothing is written into the checkout:

- ``notebooks/``: the notebooks of the repository's ``notebooks/``, executed by
  MyST-NB at build time with ``PDSC_QUICK=1``; with ``--executed DIR`` the
  notebooks of that folder (already executed, e.g. by the test suite) are used
  as they are and none is run again;
- ``api/``: one page per module of pdsc, its ``__all__`` rendered by autodoc and
  numpydoc, and one page for the flat namespace ``pdsc`` (``pdsc.__all__``);
- ``performance.md``: ``docs/performance.md`` with the tables of every result file
  in ``benchmarks/results/`` and the machine each was measured on.

``--source DIR`` builds another folder of pages (with this ``conf.py`` when it has
none); the tests use it to show that a broken cross-reference fails the build.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import os
import pkgutil
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

__all__ = ["api_pages", "benchmark_markdown", "build", "main", "modules", "stage"]

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
RESULTS = ROOT / "benchmarks" / "results"
#: The line of docs/performance.md that the benchmark tables replace.
PERFORMANCE_MARK = "<!-- benchmark results -->"


def modules() -> list[str]:
    """Every module of pdsc that has an ``__all__`` (private ones, ``_name``, excluded), sorted."""
    import pdsc

    names = ["pdsc"]
    for info in pkgutil.walk_packages(pdsc.__path__, "pdsc."):
        if any(part.startswith("_") for part in info.name.split(".")[1:]):
            continue
        names.append(info.name)
    return sorted(n for n in names if hasattr(importlib.import_module(n), "__all__"))


def api_pages(target: Path) -> list[str]:
    """Write ``target/index.md`` and one page per module; return the module names."""
    target.mkdir(parents=True, exist_ok=True)
    names = modules()
    for name in names:
        module = importlib.import_module(name)
        if name == "pdsc":
            head = ("The flat public namespace: `import pdsc`, then `pdsc.run`, `pdsc.compare`, ... "
                    "Each name is imported on first use from the module that defines it.")
            # The gain search's names are reached through the namespace too (pdsc.tune, ...).
            extra = [n for n in getattr(module, "_GAIN_SEARCH", ()) if n not in module.__all__]
            body = "".join(_flat_entry(module, n) for n in module.__all__)
            if extra:
                body += "## The gain search\n\n" + "".join(_flat_entry(module, n) for n in extra)
            module_doc = "```{eval-rst}\n.. automodule:: pdsc\n   :no-members:\n```\n\n"
            (target / "pdsc.md").write_text(f"# `pdsc`\n\n{head}\n\n{module_doc}{body}")
            continue
        if name == "pdsc.api":  # its names are documented where users import them, as pdsc.<name>
            directive = ".. py:module:: pdsc.api\n\n.. automodule:: pdsc.api\n   :no-index:\n"
            note = "The names of this module are documented where users import them: {doc}`pdsc`.\n\n"
        else:
            directive, note = f".. automodule:: {name}\n", ""
            # A name of the package's __all__ that is also one of its modules' (the function
            # stability.lyapunov of the module stability.lyapunov) is documented in that module.
            clashes = [n for n in module.__all__ if f"{name}.{n}" in names]
            if clashes:
                directive += f"   :exclude-members: {', '.join(clashes)}\n"
            # autodoc documents a module's data only where it has a doc comment; the rest of
            # the __all__ data is listed explicitly, so that every public name has its entry.
            directive += "".join(f"\n.. autodata:: {name}.{n}\n" for n in _undocumented_data(name, module))
        (target / f"{name}.md").write_text(f"# `{name}`\n\n{note}```{{eval-rst}}\n{directive}```\n")
    toc = "\n".join(names)
    (target / "index.md").write_text(
        "# API reference\n\nEvery public name of pdsc: the flat namespace `pdsc` and, module by module, "
        "each module's `__all__`, rendered from the docstrings.\n\n"
        f"```{{toctree}}\n:maxdepth: 1\n\n{toc}\n```\n")
    return names


def _undocumented_data(name, module) -> list[str]:
    """The names of ``module.__all__`` that are data (no class, function or method) without a doc comment."""
    from sphinx.pycode import ModuleAnalyzer

    try:
        documented = {attr for _, attr in ModuleAnalyzer.for_module(name).find_attr_docs()}
    except Exception:  # no source to analyse: nothing has a doc comment
        documented = set()
    return [n for n in module.__all__ if n not in documented
            and not inspect.isclass(getattr(module, n)) and not inspect.isroutine(getattr(module, n))]


def _flat_entry(module, name) -> str:
    """The autodoc directive of ``pdsc.<name>``: a class with its members, a function, or data."""
    obj = getattr(module, name)
    if isinstance(obj, type):
        return f"```{{eval-rst}}\n.. autoclass:: pdsc.{name}\n   :members:\n```\n\n"
    kind = "autofunction" if callable(obj) else "autodata"
    return f"```{{eval-rst}}\n.. {kind}:: pdsc.{name}\n```\n\n"


def benchmark_markdown(results: Path = RESULTS) -> str:
    """The Markdown of every benchmark result file in ``results``: machine, command, tables.

    Raises
    ------
    ValueError
        If a file lacks the machine it was measured on or a table, naming the file.
    """
    parts = []
    for path in sorted(results.glob("*.json")):
        data = json.loads(path.read_text())
        machine, tables = data.get("machine"), data.get("tables")
        if not machine or not tables:
            raise ValueError(f"{path}: a benchmark result needs 'machine' and 'tables'")
        load = ", ".join(f"{x:.2f}" for x in machine.get("load_average", []))
        parts.append(
            f"## {data['title']}\n\n"
            f"Measured {machine['date']} on {machine['cpu']} ({machine['cores']} cores, {machine['platform']}), "
            f"Python {machine['python']}, pdsc {machine['pdsc']}; load average before the run {load or 'unknown'}. "
            f"Command: `{data['command']}` (result file `benchmarks/results/{path.name}`).\n")
        if data.get("notes"):
            parts.append(data["notes"] + "\n")
        for table in tables:
            if table.get("title"):
                parts.append(f"**{table['title']}**\n")
            parts.append("| " + " | ".join(table["columns"]) + " |\n|" + "---|" * len(table["columns"]))
            parts += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in table["rows"]]
            parts.append("")
    return "\n".join(parts) if parts else "No benchmark has written a result file yet.\n"


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def stage(staging: Path, *, source: Path = DOCS, executed: Path | None = None) -> Path:
    """Copy the pages of ``source`` into ``staging`` with the generated ones (module docstring)."""
    shutil.copytree(source, staging, ignore=shutil.ignore_patterns("_build", "__pycache__"), dirs_exist_ok=True)
    if not (staging / "conf.py").exists():
        shutil.copy(DOCS / "conf.py", staging / "conf.py")
    if source != DOCS:
        return staging
    notebooks = staging / "notebooks"
    notebooks.mkdir(exist_ok=True)
    for nb in sorted((executed or ROOT / "notebooks").glob("*.ipynb")):
        shutil.copy(nb, notebooks / nb.name)
    api_pages(staging / "api")
    # The tuning's table (written by `pdsc tune --all`) starts with its caption, not a title.
    table = staging / "tune" / "table.md"
    if table.exists() and not table.read_text().startswith("# "):
        table.write_text("# Tuned gains: the table of `pdsc tune --all`\n\n" + table.read_text())
    performance = staging / "performance.md"
    text = performance.read_text()
    if PERFORMANCE_MARK not in text:
        raise ValueError(f"{DOCS / 'performance.md'}: the line {PERFORMANCE_MARK!r} is missing")
    performance.write_text(text.replace(PERFORMANCE_MARK, benchmark_markdown()))
    return staging


def build(out: Path, *, source: Path = DOCS, executed: Path | None = None) -> subprocess.CompletedProcess:
    """Stage the pages and run ``sphinx-build -W --keep-going`` into ``out``; the finished process."""
    out = Path(out).resolve()
    with tempfile.TemporaryDirectory(prefix="pdsc-docs-") as tmp:
        staging = stage(Path(tmp) / "src", source=Path(source), executed=executed)
        env = dict(os.environ, PDSC_QUICK="1", PDSC_DOCS_ROOT=str(ROOT),
                   PDSC_DOCS_NB_EXECUTION="off" if executed else "force")
        env.pop("MPLBACKEND", None)  # the notebooks draw inline, whatever backend the caller uses
        return subprocess.run([sys.executable, "-m", "sphinx", "-b", "html", "-W", "--keep-going", "-q",
                               "-d", str(Path(tmp) / "doctrees"), str(staging), str(out)],
                              env=env, cwd=tmp, capture_output=True, text=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="folder the HTML site is written to")
    ap.add_argument("--executed", type=Path, default=None, help="folder of notebooks already executed")
    ap.add_argument("--source", type=Path, default=DOCS, help="folder of pages (default docs/)")
    args = ap.parse_args(argv)
    proc = build(args.out, source=args.source, executed=args.executed)
    sys.stdout.write(proc.stdout)
    sys.stderr.write(proc.stderr)
    if proc.returncode == 0:
        print(f"docs: site written to {args.out}/index.html")
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main())
