"""The optional dependencies: a command that needs a missing extra says in one line which one to install.

A missing module is simulated in a subprocess by ``sys.modules[name] = None``, which
makes ``import name`` raise ImportError as an uninstalled module does, whatever is
installed in the venv.
"""

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from pdsc.errors import MissingExtraError
from pdsc.util.extras import EXTRAS, require_extra

ROOT = Path(__file__).resolve().parent.parent


def _pdsc_without(modules, args, cwd):
    code = ("import sys\n"
            f"for name in {list(modules)!r}:\n"
            "    sys.modules[name] = None\n"
            "from pdsc.cli import main\n"
            f"sys.exit(main({list(args)!r}))\n")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd, timeout=300)


@pytest.mark.parametrize("modules, args, extra", [
    (["optuna"], ["tune", "--controller", "PDSC", "--trials", "1", "--t-end", "0.1", "--out", "tuned"], "tune"),
    (["pyarrow"], ["tune", "--controller", "PDSC", "--trials", "1", "--t-end", "0.1", "--out", "tuned"], "tune"),
    (["meshcat"], ["view", "--contour", "zigzag", "--controller", "PDSC", "--html", "v.html", "--no-serve"], "viewer"),
    (["meshcat"], ["study", "--contour", "zigzag", "--controller", "PDSC", "--t-end", "0.1", "--no-figures",
                   "--html", "v.html", "--out", "study"], "viewer"),
])
def test_a_command_without_its_extra_exits_2_with_one_line_naming_it(tmp_path, modules, args, extra):
    proc = _pdsc_without(modules, args, tmp_path)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"pdsc {args[0]}: error: ")
    assert f"pip install 'pdsc[{extra}]'" in lines[0] and repr(modules[0]) in lines[0]
    # Nothing was written: the check comes before the command's work.
    assert not any(p.name in ("tuned", "v.html", "study") for p in tmp_path.iterdir())


def test_the_same_command_with_its_extra_goes_past_the_check(tmp_path):
    # Control: with optuna importable, `pdsc tune --report` without a gains file fails
    # later, on the missing file, not on the extra.
    proc = _pdsc_without([], ["tune", "--all", "--report", "--out", str(tmp_path / "none")], tmp_path)
    assert proc.returncode == 2 and "pdsc[tune]" not in proc.stderr, proc.stderr


def test_require_extra_names_the_module_and_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "cmaes", None)
    with pytest.raises(MissingExtraError, match=r"^tuning needs the optional dependency 'cmaes', which is not "
                                                r"installed: pip install 'pdsc\[tune\]'$"):
        require_extra("tune", feature="tuning")
    require_extra("tune", "optuna")  # installed: no error
    with pytest.raises(ValueError, match="unknown extra 'nope'"):
        require_extra("nope")


def test_the_extras_of_pyproject_install_the_modules_that_extras_py_names():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    optional = project["optional-dependencies"]
    distribution = {"dask.distributed": "dask[distributed]", "pyarrow": "pyarrow", "optuna": "optuna",
                    "cmaes": "cmaes", "meshcat": "meshcat", "ipywidgets": "ipywidgets"}
    for extra, modules in EXTRAS.items():
        names = {req.split(">")[0].split("=")[0].split("<")[0] for req in optional[extra]}
        assert {distribution[m] for m in modules} == names, extra
    assert optional["all"] == [f"pdsc[{','.join(EXTRAS)}]"]
    # The README's two commands install everything: the test extra pulls every extra.
    assert any(req.startswith("pdsc[all") for req in optional["test"])
    # No optional module is a mandatory dependency any more.
    mandatory = {req.split(">")[0].split("=")[0].split("[")[0] for req in project["dependencies"]}
    assert not mandatory & {"dask", "pyarrow", "optuna", "cmaes", "meshcat", "ipywidgets"}
