"""The wheel: built from the checkout, it holds the compiled module and the package data, and works elsewhere.

The wheel is built with ``pip wheel --no-build-isolation``, in the build tree that
``scripts/install`` keeps (``build/``), so only what changed is compiled again. It is
installed into a new virtual environment in a temporary folder, outside the checkout:

- in the default suite without its dependencies, which that venv borrows from the
  suite's own (a ``.pth`` file naming its site-packages): pdsc itself comes from the
  wheel, its dependencies need no download;
- with ``-m wheel`` (``.venv/bin/python -m pytest -m wheel tests/test_wheel.py``), with
  its dependencies and the viewer extra from the package index, as a user installs it.

Each then runs ``pdsc study``, ``pdsc view --html`` and the Python API from a working
directory outside the checkout, and the API's result must equal the checkout's.
"""

import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest

import pdsc

ROOT = Path(__file__).resolve().parent.parent
STUDY = ["study", "--contour", "zigzag", "--controller", "PDSC", "--t-end", "0.2", "--no-figures"]
API = ("import json, pdsc; r = pdsc.run('planar_3r', 'zigzag', 'PDSC', t_end=0.2); "
       "print(json.dumps({'file': pdsc.__file__, 'theta': r.simulation.theta[-1].tolist()}))")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                           "-w", str(out), str(ROOT)], capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (path,) = out.glob("pdsc-*.whl")
    return path


def _env():
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    env["MPLBACKEND"] = "Agg"
    return env


def _venv(folder: Path, *, pip: bool) -> Path:
    args = [sys.executable, "-m", "venv", str(folder)] + ([] if pip else ["--without-pip"])
    subprocess.run(args, check=True, timeout=300)
    return folder / "bin" / "python"


def _site_packages(python: Path) -> Path:
    out = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                         capture_output=True, text=True, check=True, env=_env())
    return Path(out.stdout.strip())


def _runs_outside_the_checkout(python: Path, work: Path):
    """pdsc study, pdsc view --html and the API, run by ``python``'s venv from ``work``."""
    work.mkdir()
    pdsc_exe = python.parent / "pdsc"
    study = subprocess.run([str(pdsc_exe), *STUDY, "--out", "study", "--quiet"], cwd=work, env=_env(),
                           capture_output=True, text=True, timeout=600)
    assert study.returncode == 0, study.stderr
    assert (work / "study" / "summary.csv").read_text().startswith("contour,controller,quantity,joint,mean,sd,max")
    meta = json.loads((work / "study" / "metadata.json").read_text())
    assert "planar_3r" in json.dumps(meta)
    view = subprocess.run([str(pdsc_exe), "view", "--contour", "zigzag", "--controller", "PDSC", "--t-end", "0.2",
                           "--html", "view.html", "--no-serve", "--quiet"], cwd=work, env=_env(),
                          capture_output=True, text=True, timeout=600)
    assert view.returncode == 0, view.stderr
    assert "<html" in (work / "view.html").read_text()[:2000].lower()
    api = subprocess.run([str(python), "-c", API], cwd=work, env=_env(), capture_output=True, text=True, timeout=600)
    assert api.returncode == 0, api.stderr
    got = json.loads(api.stdout.strip().splitlines()[-1])
    # pdsc came from the wheel's install, not from the checkout.
    assert Path(got["file"]).resolve().is_relative_to(python.parent.parent.resolve())
    assert not Path(got["file"]).resolve().is_relative_to(ROOT)
    here = pdsc.run("planar_3r", "zigzag", "PDSC", t_end=0.2).simulation.theta[-1]
    np.testing.assert_array_equal(got["theta"], here)


def test_the_wheel_holds_the_compiled_module_the_urdfs_and_the_paper_data(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    assert any(n.startswith("pdsc/_native") and n.endswith(".so") for n in names), names
    assert "pdsc/model/urdf/planar_3r.urdf" in names
    for data in ("paper_contour_error.csv", "paper_claims.md", "paper_README.md"):
        assert f"pdsc/paper/data/{data}" in names
    assert "pdsc/__init__.py" in names and "pdsc/cli/__init__.py" in names
    assert not any(n.startswith(("tests/", "docs/", "notebooks/", "urdf/")) for n in names)
    meta = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    assert "Requires-Python: >=3.11" in meta
    for extra in ("sweep", "tune", "viewer", "all"):
        assert f"Provides-Extra: {extra}" in meta
    assert any(n.endswith(".dist-info/licenses/LICENSE") or n.endswith(".dist-info/LICENSE") for n in names)


def test_the_wheel_runs_outside_the_checkout(wheel, tmp_path):
    python = _venv(tmp_path / "venv", pip=False)
    site = _site_packages(python)
    # The new venv borrows the suite's dependencies (their folder, and the start-up hooks
    # of its .pth files, e.g. the one that puts Pinocchio on the path), but not the
    # editable install of pdsc: pdsc itself must come from the wheel.
    borrowed = Path(sysconfig.get_paths()["purelib"])
    (site / "borrowed.pth").write_text(f"{borrowed}\n")
    for pth in borrowed.glob("*.pth"):
        if "pdsc" not in pth.name:
            (site / f"zz_{pth.name}").write_text(pth.read_text())
    proc = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q",
                           str(wheel)], capture_output=True, text=True, env=_env(), timeout=600)
    assert proc.returncode == 0, proc.stderr
    _runs_outside_the_checkout(python, tmp_path / "work")


@pytest.mark.wheel
def test_wheel_installs_from_the_index(wheel, tmp_path):
    python = _venv(tmp_path / "venv", pip=True)
    proc = subprocess.run([str(python), "-m", "pip", "install", "-q", f"{wheel}[viewer]"], capture_output=True,
                          text=True, env=_env(), timeout=3600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    _runs_outside_the_checkout(python, tmp_path / "work")
