"""One writer per output folder, resume keys by content, stores that survive damage (issue 30, rules 3-5).

The lock tests use real processes and no sleeps: the folder is held by this process, or
by a child that says so on a pipe and then waits on its stdin.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import warnings

import pytest

from pdsc.cli import main
from pdsc.errors import FolderBusyError
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.sweep.driver import run_sweep
from pdsc.experiments.sweep.spec import RunParams, SweepSpec
from pdsc.experiments.tune.search import tune
from pdsc.model.robot import bundled_urdf
from pdsc.util.folder import LOCK, OutputFolder

HOLD = textwrap.dedent("""
    import sys
    from pdsc.util.folder import OutputFolder
    with OutputFolder(sys.argv[1], "holder"):
        print("held", flush=True)
        sys.stdin.read()
""")


def _busy_line(folder, pid):
    return (f"{folder} is being written by another pdsc process (PID {pid}); wait for it to finish or choose "
            "another output folder")


@pytest.fixture
def held_by_child(tmp_path):
    """A child process that holds ``tmp_path / "out"`` until its stdin closes (or it is killed)."""
    out = tmp_path / "out"
    child = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                             text=True)
    assert child.stdout.readline() == "held\n"
    yield out, child
    if child.poll() is None:
        child.kill()
    child.wait(timeout=60)


# ------------------------------------------------------------------ rule 3: one writer per folder
def test_a_folder_held_by_another_process_is_refused_at_once_naming_it_and_the_pid(held_by_child):
    out, child = held_by_child
    with pytest.raises(FolderBusyError) as info:
        with OutputFolder(out):
            pass
    assert str(info.value) == _busy_line(out, child.pid)


@pytest.mark.parametrize("command", [
    ["study", "--contour", "zigzag", "--controller", "TDC-PD", "--t-end", "0.2", "--jobs", "1"],
    ["sweep", "SPEC", "--serial"],
    ["tune", "--controller", "TDC-PD", "--trials", "1", "--t-end", "0.2"],
    ["reproduce", "--reading", "friction=off", "--t-end", "0.2"],
])
def test_every_writing_command_stops_with_one_line_on_a_held_folder(held_by_child, tmp_path, command):
    out, child = held_by_child
    spec = tmp_path / "spec.yaml"
    spec.write_text("base: {t_end: 0.2}\n")
    argv = [str(spec) if a == "SPEC" else a for a in command]
    proc = subprocess.run([sys.executable, "-m", "pdsc", *argv, "--out", str(out)], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"pdsc {command[0]}: error: {_busy_line(out, child.pid)}"]
    assert sorted(p.name for p in out.iterdir()) == [LOCK, LOCK + ".pid"]


def test_the_lock_goes_with_a_killed_holder(held_by_child):
    out, child = held_by_child
    child.send_signal(signal.SIGKILL)
    child.wait(timeout=60)
    with OutputFolder(out) as folder:
        assert (out / (LOCK + ".pid")).read_text() == f"{os.getpid()}\n"
        assert folder.root == out


def test_two_sweeps_on_one_folder_one_runs_the_other_stops(tmp_path):
    # The second sweep starts while the first holds the folder (a child that stopped in
    # the first run's progress callback and waits on its stdin).
    spec = tmp_path / "spec.yaml"
    spec.write_text("base: {t_end: 0.2, controller: TDC-PD}\n")
    out = tmp_path / "sweep"
    first = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys
        from pdsc.experiments.sweep.driver import run_sweep
        from pdsc.experiments.sweep.spec import SweepSpec
        def progress(*args):
            print("running", flush=True)
            sys.stdin.readline()
        run_sweep(SweepSpec.from_file({str(spec)!r}), {str(out)!r}, serial=True, figures=False, progress=progress)
        print("done", flush=True)
    """)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert first.stdout.readline() == "running\n"
        second = subprocess.run([sys.executable, "-m", "pdsc", "sweep", str(spec), "--serial", "--out", str(out)],
                                capture_output=True, text=True, timeout=600)
        assert second.returncode == 2 and f"PID {first.pid}" in second.stderr
        first.stdin.write("\n")
        first.stdin.close()
        assert first.stdout.read() == "done\n"
        assert first.wait(timeout=600) == 0
    finally:
        if first.poll() is None:
            first.kill()
            first.wait(timeout=60)
    executions = [json.loads(line) for line in (out / "executions.jsonl").read_text().splitlines()]
    assert len(executions) == 1


# ------------------------------------------------------------------ rule 4: resume keys by content
def _arm(tmp_path, mass_factor=1.0):
    """The bundled 3R arm's URDF in ``tmp_path/arm.urdf``, its first link's mass times ``mass_factor``."""
    import re
    text = bundled_urdf().read_text()
    first = re.search(r'<mass value="([0-9.eE+-]+)"', text)
    mass = float(first.group(1)) * mass_factor
    text = text[:first.start(1)] + repr(mass) + text[first.end(1):]
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    return path


def _contour_mean(outcome):
    frame = outcome.frame
    return float(frame.loc[frame["quantity"] == "contour_error", "mean"].iloc[0])


def test_an_edited_urdf_reruns_its_runs_on_resume_and_says_so(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _arm(tmp_path)
    spec = SweepSpec.from_dict({"base": {"urdf": "arm.urdf", "t_end": 0.3, "controller": "PDSC"}})
    before = run_sweep(spec, tmp_path / "sweep", serial=True, figures=False)
    _arm(tmp_path, mass_factor=3.0)
    edited = SweepSpec.from_dict(spec.raw)
    assert edited.runs[0].key != spec.runs[0].key
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        resumed = run_sweep(edited, tmp_path / "sweep", serial=True, resume=True, figures=False)
    assert (resumed.n_executed, resumed.n_skipped) == (1, 0)
    notes = [str(w.message) for w in caught]
    assert any(n.startswith("arm.urdf (urdf) changed since its runs were stored") and "1 run(s) run again" in n
               for n in notes), notes
    fresh = run_sweep(edited, tmp_path / "fresh", serial=True, figures=False)
    assert _contour_mean(resumed) == _contour_mean(fresh) != _contour_mean(before)
    # The same file again: nothing to run.
    again = run_sweep(edited, tmp_path / "sweep", serial=True, resume=True, figures=False)
    assert (again.n_executed, again.n_skipped) == (0, 1)


def test_a_run_key_holds_the_urdfs_digest_not_its_path(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    shutil.copy(bundled_urdf(), a / "arm.urdf")
    shutil.copy(bundled_urdf(), b / "arm.urdf")
    ra, rb = RunParams(urdf=str(a / "arm.urdf")), RunParams(urdf=str(b / "arm.urdf"))
    assert ra.inputs["urdf"]["sha256"] == rb.inputs["urdf"]["sha256"]
    assert ra.key != RunParams(urdf=str(a / "arm.urdf"), t_end=1.0).key
    (b / "arm.urdf").write_text((b / "arm.urdf").read_text() + "\n")
    assert RunParams(urdf=str(b / "arm.urdf")).inputs != rb.inputs


def test_a_tuning_resumed_on_an_edited_urdf_starts_again_and_says_so(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _arm(tmp_path)
    kwargs = dict(config=StudyConfig(urdf="arm.urdf", t_end=0.2), n_trials=1, out=tmp_path / "tune")
    first = tune("TDC-PD", ("zigzag",), **kwargs)
    _arm(tmp_path, mass_factor=3.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        again = tune("TDC-PD", ("zigzag",), resume=True, **kwargs)
    notes = [str(w.message) for w in caught]
    assert any(n.startswith("arm.urdf (urdf) changed since the tuning was stored") and "starts again" in n
               for n in notes), notes
    assert len(again.study.trials) == 1
    assert again.study.trials[0].value != first.study.trials[0].value
    assert again.settings["inputs"]["urdf"]["sha256"] != first.settings["inputs"]["urdf"]["sha256"]


# ------------------------------------------------------------------ rule 5: damaged stores
def test_a_truncated_run_file_is_named_and_run_again_on_resume(tmp_path):
    spec = SweepSpec.from_dict({"base": {"t_end": 0.2}, "grid": {"controller": ["TDC-PD", "PSC"]}})
    whole = run_sweep(spec, tmp_path, serial=True, figures=False)
    damaged = tmp_path / "runs" / f"{spec.runs[0].key}.json"
    damaged.write_text(damaged.read_text()[:40])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        resumed = run_sweep(spec, tmp_path, serial=True, resume=True, figures=False)
    notes = [str(w.message) for w in caught if str(damaged) in str(w.message)]
    assert len(notes) == 1 and notes[0].startswith(f"{damaged}: not a run's record (")
    assert notes[0].endswith("); the run is run again")
    assert (resumed.n_executed, resumed.n_skipped) == (1, 1)
    cols = ["key", "quantity", "joint", "mean"]
    assert resumed.frame[cols].equals(whole.frame[cols])
    json.loads(damaged.read_text())


@pytest.mark.parametrize("content", [b"this is not a database" * 100, b""])
def test_an_unreadable_tuning_database_is_one_line_naming_it(tmp_path, capsys, content):
    out = tmp_path / "tune"
    db = out / "continuous" / "TDC-PD_zigzag" / "optuna.db"
    db.parent.mkdir(parents=True)
    db.write_bytes(content)
    status = main(["tune", "--controller", "TDC-PD", "--trials", "1", "--t-end", "0.2", "--quiet", "--resume",
                   "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    if content:
        assert status == 2
        assert len(err) == 1 and err[0].startswith(f"pdsc tune: error: {db}: the tuning's Optuna storage cannot be "
                                                   "used (")
        assert err[0].endswith("move it away to start again, or choose another output folder")
    else:
        assert status == 0  # an empty file is a new SQLite database


# ------------------------------------------------------------------ the tuning's manifest
def test_tune_lists_its_files_replaces_its_reports_and_keeps_its_tunings_and_the_users(tmp_path):
    from pdsc.util.folder import MANIFEST, read_manifest
    out = tmp_path / "tune"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    tuning = "continuous/TDC-PD_zigzag"
    assert main(["tune", "--controller", "TDC-PD", "--n-trials", "1", "--t-end", "0.2", "--no-figures", "--quiet",
                 "--out", str(out)]) == 0
    listed = read_manifest(out)
    assert json.loads((out / MANIFEST).read_text())["complete"] is True
    # Every file pdsc wrote there is listed (the tuning's own, as its manifest lists them), nothing else.
    inner = [f"{tuning}/{name}" for name in read_manifest(out / tuning)]
    assert {"gains.json", "trials.csv", "tune.json"} <= {name.rsplit("/", 1)[-1] for name in inner}
    assert listed == sorted(["command.json", "gains.json", f"{tuning}/{MANIFEST}", *inner])
    # A report of what is stored (no tuning) writes table.md: the last run's command.json is
    # stale and removed; the tuning and the gains file stay listed; the user's file stays.
    assert main(["tune", "--all", "--report", "--n-trials", "1", "--out", str(out), "--quiet"]) == 0
    assert read_manifest(out) == sorted(["gains.json", "table.md", f"{tuning}/{MANIFEST}", *inner])
    assert not (out / "command.json").exists()
    assert all((out / name).is_file() for name in read_manifest(out))
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / tuning / "optuna.db").is_file()  # the store, written by Optuna, is never removed
