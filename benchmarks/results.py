"""The result files of the benchmarks: what was run, on which machine, and the tables it printed.

Each benchmark ends with :func:`save`, which writes ``benchmarks/results/<name>.json``
(whole or not at all, by :func:`pdsc.util.files.write_json`). ``docs/build.py`` turns
every such file into a section of the documentation's performance page. A file holds:

- ``benchmark``, ``title``, ``command`` (the invocation, arguments included);
- ``machine``: the CPU model, its core count, the platform, Python and pdsc
  versions, the UTC date and the load average just before the benchmark ran;
- ``tables``: each a ``title``, ``columns`` and ``rows``;
- ``notes``: what the figures mean, in words, optional.
"""

import os
import platform
import shlex
import sys
import time
from pathlib import Path

from pdsc.util.files import write_json

__all__ = ["RESULTS", "machine", "save", "table"]

RESULTS = Path(__file__).resolve().parent / "results"
#: The load average when this module was first imported, i.e. before the benchmark's work.
_LOAD_BEFORE = os.getloadavg()


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> dict:
    """The machine this process runs on, with the load average before the benchmark started."""
    import pdsc

    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "platform": f"{platform.system()} {platform.release()} {platform.machine()}",
        "python": platform.python_version(),
        "pdsc": pdsc.__version__,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "load_average": [round(x, 2) for x in _LOAD_BEFORE],
    }


def table(columns, rows, title="") -> dict:
    """One table of a result file: ``columns`` (names) and ``rows`` (lists of the same length)."""
    rows = [list(r) for r in rows]
    bad = [r for r in rows if len(r) != len(columns)]
    if bad:
        raise ValueError(f"table {title!r}: a row has {len(bad[0])} cells for {len(columns)} columns")
    return {"title": title, "columns": list(columns), "rows": rows}


def save(name, title, tables, notes="", argv=None, folder=RESULTS) -> Path:
    """Write ``folder/<name>.json`` (module docstring) and return its path."""
    argv = sys.argv if argv is None else argv
    data = {"benchmark": name, "title": title,
            "command": shlex.join([".venv/bin/python", f"benchmarks/{Path(argv[0]).name}", *argv[1:]]),
            "machine": machine(), "tables": list(tables), "notes": notes}
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = write_json(folder / f"{name}.json", data, indent=1)
    print(f"\nresult file: {path}")
    return path
