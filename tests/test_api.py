"""The public API (pdsc.api, re-exported by pdsc): its docstring examples, its choices, its errors,
the README's quickstart, and what the notebooks import (the modules docs/layout.md lists)."""

import ast
import doctest
import re
import subprocess
import sys
from pathlib import Path

import nbformat
import numpy as np
import pytest

import pdsc
import pdsc.api
import pdsc.api.results
import pdsc.util.progress
from pdsc.control.laws import gain_preset
from pdsc.errors import PdscError
from pdsc.experiments.case import run_case
from pdsc.experiments.config import StudyConfig

ROOT = Path(__file__).resolve().parent.parent


def _run_doctests(module):
    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    tests = [t for t in finder.find(module, module.__name__) if t.examples]
    for t in tests:
        runner.run(t)
    return tests, runner.summarize(verbose=False)


@pytest.mark.parametrize("module", [pdsc.api, pdsc.api.results, pdsc.util.progress], ids=lambda m: m.__name__)
def test_docstring_examples_run(module):
    tests, result = _run_doctests(module)
    assert result.attempted > 0 and result.failed == 0, f"{result.failed} of {result.attempted} examples failed"
    # Every public function and class of the module has an example of its own that runs (not
    # one skipped as a whole); names it re-exports have theirs where they are defined.
    with_examples = {t.name.split(".")[-1] for t in tests
                     if any(not e.options.get(doctest.SKIP) for e in t.examples)}
    own = {n for n in module.__all__ if callable(getattr(module, n))
           and getattr(getattr(module, n), "__module__", None) == module.__name__}
    assert own <= with_examples, sorted(own - with_examples)


def test_the_flat_namespace_is_the_api_and_import_is_light():
    assert pdsc.__all__ == pdsc.api.__all__
    for name in pdsc.__all__:
        assert getattr(pdsc, name) is getattr(pdsc.api, name)
    code = "import sys, pdsc; heavy = [m for m in ('pinocchio', 'scipy', 'numpy', 'pdsc.api') if m in sys.modules]; " \
           "print(heavy)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        pdsc.nope


def test_version_on_the_command_line():
    out = subprocess.run([sys.executable, "-m", "pdsc", "--version"], capture_output=True, text=True, check=True)
    import importlib.metadata
    assert out.stdout.strip() == f"pdsc {importlib.metadata.version('pdsc')}" == f"pdsc {pdsc.__version__}"


def test_run_is_the_study_run_with_the_cli_choices():
    """pdsc.run gives exactly what the study's own functions give for the same case."""
    r = pdsc.run("planar_3r", "diamond", "PDSC", t_end=0.3)
    config = StudyConfig(contours=("diamond",), controllers=("PDSC",), t_end=0.3)
    direct = run_case(config, "diamond", "PDSC")
    np.testing.assert_array_equal(r.simulation.theta, direct.simulation.theta)
    assert r.gains.to_dict() == gain_preset("linear").to_dict()
    assert r.placement.to_dict() == direct.placement.to_dict()
    assert r.config.urdf == "planar_3r" and r.config.ik.elbow == 1


def test_overrides_reach_the_run():
    r = pdsc.run("planar_3r", "zigzag", "PDSC", t_end=0.2, gains={"B": 3.0}, elbow=-1)
    assert r.config.ik.elbow == -1
    np.testing.assert_array_equal(r.gains.B, [3.0, 3.0, 3.0])
    np.testing.assert_array_equal(r.gains.Kp, gain_preset("linear").Kp)
    # elbow -1 is another joint path to the same contour
    default = pdsc.run("planar_3r", "zigzag", "PDSC", t_end=0.2)
    assert np.sign(r.simulation.theta[0, 1]) == -np.sign(default.simulation.theta[0, 1])
    given = gain_preset("linear")
    assert pdsc.run("planar_3r", "zigzag", "TDC-PD", t_end=0.1, gains=given).gains is given


@pytest.mark.parametrize("kwargs, message", [
    (dict(t_stop=1.0), "unknown option(s) t_stop; choose from atol, "),
    (dict(elbow=0), "elbow must be +1 or -1, got 0"),
    (dict(gains={"Kq": 1.0}), "gains must be a pdsc.control.laws.Gains or a dict with keys from Kp, Kd, Ks, B"),
])
def test_bad_options_are_named(kwargs, message):
    with pytest.raises(PdscError, match=re.escape(message)):
        pdsc.run("planar_3r", "zigzag", "PDSC", **kwargs)


def test_bad_controller_and_arm_are_named():
    with pytest.raises(PdscError, match="unknown controller 'PID'"):
        pdsc.run("planar_3r", "zigzag", "PID")
    with pytest.raises(PdscError, match="nope.urdf"):
        pdsc.load_robot("nope.urdf")


def test_an_arm_that_cannot_be_loaded_again_runs_in_workers_too():
    # No file or registry name loads it again: the runs and the worker processes are given the arm itself.
    from pdsc.model.robot import Robot, bundled_urdf
    arm = Robot.from_xml(bundled_urdf().read_text(), ee_frame="ee", name="mine")
    serial = pdsc.compare(arm, "zigzag", ["TDC-PD", "PDSC"], t_end=0.2, progress=False)
    parallel = pdsc.compare(arm, "zigzag", ["TDC-PD", "PDSC"], t_end=0.2, progress=False, jobs=2)
    assert serial.config.urdf == "<URDF string>"
    for a, b in zip(serial, parallel):
        np.testing.assert_array_equal(a.simulation.theta, b.simulation.theta)


def test_study_results_and_reprs(tmp_path):
    s = pdsc.compare(contours=["zigzag", "circle"], controllers=["TDC-PD", "PDSC"], t_end=0.2, progress=False)
    table = s.table()
    assert list(table.index) == [("zigzag", "TDC-PD"), ("zigzag", "PDSC"), ("circle", "TDC-PD"), ("circle", "PDSC")]
    for r in s.runs:
        row = table.loc[(r.contour.name, r.controller)]
        assert row["contour mean [mm]"] == pytest.approx(r.metrics.contour_error.mean * 1e3, rel=1e-12)
        assert row["status"] == "ok"
    assert "<table" in s._repr_html_() and "<table" in s["circle", "PDSC"]._repr_html_()
    assert repr(s).count("(contour error in mm, joint errors in mrad)") == 2
    assert s.plot().axes[1].get_title().startswith("circle")
    with pytest.raises(PdscError, match="choose one contour"):
        s.plot("tracking_error")
    with pytest.raises(KeyError, match="no run of 'PSC' on 'zigzag'"):
        s["zigzag", "PSC"]
    out = s.save(tmp_path / "study", figures=False)
    assert (out / "summary.csv").read_text().count("\n") == len(s.to_frame()) + 1


# ---------------------------------------------------------------------- README and notebooks
def readme_quickstart() -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Quickstart\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1, "the Quickstart section has one python block"
    return blocks[0]


def test_readme_quickstart_runs_verbatim(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = readme_quickstart()
    namespace = {}
    exec(compile(code, "README.md#quickstart", "exec"), namespace)
    assert isinstance(namespace["run"], pdsc.Run) and isinstance(namespace["study"], pdsc.Study)


def _documented_submodules():
    """The pdsc modules docs/layout.md lists (the README points there)."""
    text = (ROOT / "docs" / "layout.md").read_text()
    names = set()
    # One line a room: a module ("pdsc/api.py  ...") or a folder and the modules it holds
    # ("pdsc/sim/  the closed loop: closed_loop.py engine.py ...").
    for room, rest in re.findall(r"^pdsc/(\S*)[ \t]+(.*)$", text, re.M):
        package = "pdsc." + room.rstrip("/").removesuffix(".py").replace("/", ".")
        names.add(package)
        if room.endswith("/"):
            names.update(f"{package}.{m}" for m in re.findall(r"\b(\w+)\.py\b", rest.split(":", 1)[-1]))
    return names


def bad_imports(source, modules, where="") -> list:
    """Imports of pdsc names in ``source`` that are neither in ``pdsc.__all__`` nor a documented submodule."""
    tree = ast.parse("\n".join(line for line in source.splitlines() if not line.lstrip().startswith(("%", "!"))))
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "pdsc":
            if node.module == "pdsc":
                bad += [f"{where}from pdsc import {a.name}" for a in node.names
                        if a.name not in pdsc.__all__ and f"pdsc.{a.name}" not in modules]
            elif node.module not in modules:
                bad.append(f"{where}from {node.module} import ...")
            else:
                bad += [f"{where}{node.module}.{a.name} is private" for a in node.names if a.name.startswith("_")]
        elif isinstance(node, ast.Import):
            bad += [f"{where}import {a.name}" for a in node.names
                    if a.name.split(".")[0] == "pdsc" and a.name != "pdsc" and a.name not in modules]
    return bad


def test_notebooks_import_only_the_public_api():
    modules = _documented_submodules()
    assert {"pdsc.model.robot", "pdsc.viz", "pdsc.experiments.study", "pdsc.api"} <= modules
    bad = []
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        source = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
        assert re.search(r"^import pdsc$", source, re.M), f"{path.name} does not use the public API"
        bad += bad_imports(source, modules, f"{path.name}: ")
    assert not bad, bad


def test_the_notebook_import_check_can_fail():
    modules = {"pdsc.model.robot", "pdsc.viz"}
    source = ("%matplotlib inline\nimport pdsc\nfrom pdsc import run, Secret\nfrom pdsc.model.robot import load_robot, _x\n"
              "from pdsc.hidden import y\nimport pdsc.other\nfrom pdsc import viz\n")
    assert bad_imports(source, modules) == ["from pdsc import Secret", "pdsc.model.robot._x is private",
                                            "from pdsc.hidden import ...", "import pdsc.other"]


@pytest.mark.usefixtures("no_leftover_processes")
def test_show_is_a_static_viewer_cell_and_stops_its_server():
    r = pdsc.run("planar_3r", "circle", "PDSC", t_end=0.1)
    cell = r.show(magnify=1.0)
    assert "<iframe srcdoc=" in cell.data and "octet-binary;base64" in cell.data   # the scene, embedded
    with r.scene(magnify=5.0) as scene:
        assert list(scene.runs) == ["circle/PDSC"] and scene.style.magnify == 5.0
        np.testing.assert_allclose(scene.runs["circle/PDSC"].desired,
                                   r.placement.task.placement.to_world(r.contour.sample_path()))
