"""Outputs written whole or not at all, and an output folder's manifest (issue 30, rules 1 and 2).

A full disk is simulated by making ``os.fsync`` (which every write of
:mod:`pdsc.util.files` calls before its rename) fail with ENOSPC for the file at hand:
the file the failure is for is found from the descriptor (``/proc/self/fd``).
"""

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pdsc.cli import main
from pdsc.errors import OutputError, PdscError
from pdsc.util import files
from pdsc.util.files import atomic_write, file_digests, write_json, write_text
from pdsc.util.folder import MANIFEST, OutputFolder, read_manifest

SHORT_STUDY = ["--jobs", "1", "--contour", "zigzag", "--t-end", "0.2", "--no-figures", "--quiet"]


def _fail_fsync_for(monkeypatch, name):
    """``os.fsync`` of pdsc.util.files raises ENOSPC for a temporary of ``name``."""
    real = os.fsync

    def fsync(fd):
        if name in os.readlink(f"/proc/self/fd/{fd}"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd)
    monkeypatch.setattr(files.os, "fsync", fsync)


def _leftovers(folder):
    return sorted(p.name for p in Path(folder).rglob("*.tmp"))


# ------------------------------------------------------------------ rule 1: atomic writes
def test_a_failed_write_leaves_the_old_file_and_no_temporary_and_names_the_file(tmp_path, monkeypatch):
    target = tmp_path / "metadata.json"
    target.write_text("old")
    _fail_fsync_for(monkeypatch, "metadata.json")
    with pytest.raises(OutputError, match=r"^no space left on device writing .*metadata\.json$"):
        write_json(target, {"a": list(range(10000))})
    assert target.read_text() == "old"
    assert _leftovers(tmp_path) == []


def test_the_folder_is_fsynced_after_the_rename(tmp_path, monkeypatch):
    """POSIX durability: a rename is on disk once the folder holding it is fsynced."""
    calls = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        calls.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        return real_fsync(fd)

    def replace(src, dst):
        calls.append(("replace", str(dst)))
        return real_replace(src, dst)
    monkeypatch.setattr(files.os, "fsync", fsync)
    monkeypatch.setattr(files.os, "replace", replace)
    (tmp_path / "sub").mkdir()
    write_text(tmp_path / "sub" / "a.txt", "x")
    assert [c[0] for c in calls] == ["fsync", "replace", "fsync"]
    assert calls[0][1].startswith(str(tmp_path / "sub" / ".a.txt."))  # the temporary's content first
    assert calls[1][1] == str(tmp_path / "sub" / "a.txt")
    assert calls[2][1] == str(tmp_path / "sub")  # then the folder, after the rename


def test_a_folder_fsync_the_file_system_cannot_do_is_skipped_and_other_errors_name_the_file(tmp_path, monkeypatch):
    real = os.fsync
    err = {"no": errno.EINVAL}

    def fsync(fd):
        if os.path.isdir(os.readlink(f"/proc/self/fd/{fd}")):
            raise OSError(err["no"], os.strerror(err["no"]))
        return real(fd)
    monkeypatch.setattr(files.os, "fsync", fsync)
    write_text(tmp_path / "a.txt", "x")
    assert (tmp_path / "a.txt").read_text() == "x"
    err["no"] = errno.EIO
    with pytest.raises(OutputError, match=r"^input/output error writing .*b\.txt$"):
        write_text(tmp_path / "b.txt", "y")
    assert _leftovers(tmp_path) == []


def test_an_error_while_the_content_is_made_leaves_nothing(tmp_path):
    with pytest.raises(ZeroDivisionError):
        with atomic_write(tmp_path / "table.csv") as fh:
            fh.write("half a table\n")
            1 / 0
    assert list(tmp_path.iterdir()) == []


def test_a_written_file_has_the_permissions_of_a_plain_open(tmp_path):
    write_text(tmp_path / "a.txt", "x")
    with open(tmp_path / "b.txt", "w") as fh:
        fh.write("x")
    assert (tmp_path / "a.txt").stat().st_mode == (tmp_path / "b.txt").stat().st_mode


def test_a_runs_log_is_byte_for_byte_what_numpy_writes_to_a_path(tmp_path):
    from pdsc.sim.engine import SimulationResult
    rng = np.random.default_rng(0)
    arrays = {k: rng.normal(size=(50, 3)) for k in ("theta", "theta_dot", "tau", "z", "theta_d", "theta_dot_d")}
    res = SimulationResult(t=np.linspace(0, 1, 50), controller="PDSC", contour="zigzag", **arrays)
    written = res.save_npz(tmp_path / "run")
    assert written == tmp_path / "run.npz"
    np.savez(tmp_path / "direct.npz", t=res.t, theta=res.theta, theta_dot=res.theta_dot, tau=res.tau, z=res.z,
             theta_d=res.theta_d, theta_dot_d=res.theta_dot_d, controller=res.controller, contour=res.contour,
             status=res.status, message=res.message)
    assert written.read_bytes() == (tmp_path / "direct.npz").read_bytes()


def test_study_on_a_full_disk_exits_2_naming_the_file_and_leaves_no_partial_file(tmp_path, monkeypatch, capsys):
    _fail_fsync_for(monkeypatch, "metadata.json")
    out = tmp_path / "study"
    status = main(["study", "--out", str(out), "--controller", "TDC-PD", *SHORT_STUDY])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2
    assert err == [f"pdsc study: error: no space left on device writing {out / 'metadata.json'}"]
    assert not (out / "metadata.json").exists()
    assert _leftovers(out) == []
    # What was written before is whole: the summary parses, with a row per quantity.
    assert (out / "summary.csv").read_text().splitlines()[0] == "contour,controller,quantity,joint,mean,sd,max"


def _study_command(out, *extra):
    return [sys.executable, "-m", "pdsc", "study", "--out", str(out), "--controller", "TDC-PD", *SHORT_STUDY, *extra]


def test_study_into_head_writes_everything_before_it_prints_and_exits_0(tmp_path):
    out = tmp_path / "study"
    proc = subprocess.run(["bash", "-c", " ".join(_study_command(out)) + " | head -1; exit ${PIPESTATUS[0]}"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("pdsc study: 1 runs")
    for name in ("summary.csv", "metadata.json", "runs/zigzag_TDC-PD.npz", MANIFEST):
        assert (out / name).is_file(), name


def test_study_whose_stdout_is_closed_before_its_outputs_are_written_is_an_error(tmp_path):
    out = tmp_path / "study"
    read, write = os.pipe()
    os.close(read)  # nobody reads: the first line printed raises BrokenPipeError
    try:
        proc = subprocess.run(_study_command(out), stdout=write, stderr=subprocess.PIPE, text=True, timeout=600)
    finally:
        os.close(write)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "pdsc study: error: standard output was closed before every output was written (the command stopped; "
        "run it again without closing its output, e.g. > FILE)"]


# ------------------------------------------------------------------ rule 2: no stale outputs
def test_a_new_run_removes_its_own_earlier_files_it_does_not_write_again_and_keeps_the_users(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with OutputFolder(tmp_path, "test") as folder:
        for name in ("a.csv", "runs/x.npz", "runs/y.npz"):
            write_text(folder.path(name), name)
    assert read_manifest(tmp_path) == ["a.csv", "runs/x.npz", "runs/y.npz"]
    (tmp_path / "runs" / "mine.npz").write_text("mine")
    with OutputFolder(tmp_path, "test") as folder:
        write_text(folder.path("a.csv"), "new")
        folder.record(tmp_path / "runs" / "x.npz")  # written by another process, recorded by path
    assert read_manifest(tmp_path) == ["a.csv", "runs/x.npz"]
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()
                  and not p.name.startswith(".")) == ["a.csv", "notes.txt", "runs/mine.npz", "runs/x.npz"]
    assert (tmp_path / "a.csv").read_text() == "new"


def test_a_folder_emptied_of_stale_files_is_removed_and_a_killed_run_leaves_its_files_listed(tmp_path):
    with OutputFolder(tmp_path) as folder:
        write_text(folder.path("figures/a.png"), "a")
    folder = OutputFolder(tmp_path).__enter__()
    folder.record("runs/b.npz")
    folder.checkpoint()  # then the process is killed: the lock goes with it, the manifest stays
    folder._lock.release()
    assert read_manifest(tmp_path) == ["figures/a.png", "runs/b.npz"]
    (tmp_path / "runs").mkdir()
    write_text(tmp_path / "runs" / "b.npz", "b")
    with OutputFolder(tmp_path):
        pass
    assert read_manifest(tmp_path) == []
    assert not (tmp_path / "figures").exists() and not (tmp_path / "runs").exists()


def test_a_damaged_manifest_counts_as_none_and_is_replaced(tmp_path):
    (tmp_path / MANIFEST).write_text("{trunc")
    (tmp_path / "a.csv").write_text("kept: not known to be pdsc's")
    with OutputFolder(tmp_path) as folder:
        write_text(folder.path("b.csv"), "b")
    assert (tmp_path / "a.csv").exists()
    assert json.loads((tmp_path / MANIFEST).read_text())["files"] == ["b.csv"]


def test_a_tdc_pd_study_after_a_pdsc_study_keeps_nothing_of_it_and_prints_no_stability_table(tmp_path, capsys):
    out = tmp_path / "study"
    assert main(["study", "--out", str(out), "--controller", "PDSC", *SHORT_STUDY]) == 0
    assert (out / "stability.json").is_file() and (out / "runs" / "zigzag_PDSC.npz").is_file()
    (out / "my_notes.txt").write_text("mine")
    capsys.readouterr()
    assert main(["study", "--out", str(out), "--controller", "TDC-PD", *SHORT_STUDY]) == 0
    printed = capsys.readouterr().out
    assert "stability theorem" not in printed and "stability.json" not in printed
    assert not (out / "stability.json").exists()
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["zigzag_TDC-PD.npz"]
    assert (out / "my_notes.txt").read_text() == "mine"
    assert sorted(read_manifest(out)) == ["metadata.json", "runs/zigzag_TDC-PD.npz", "summary.csv"]


def test_the_printed_stability_table_is_this_runs_not_a_file_on_disk(tmp_path, capsys):
    out = tmp_path / "study"
    out.mkdir()
    doc = {"runs": [{"contour": "from_disk", "K": 1.0, "conditions_along_desired": {"conditions": []},
                     "along_run": {}}]}
    (out / "stability.json").write_text(json.dumps(doc))
    assert main(["study", "--out", str(out), "--controller", "PDSC", *SHORT_STUDY]) == 0
    printed = capsys.readouterr().out
    assert "from_disk" not in printed
    assert "\nzigzag " in printed.split("stability theorem", 1)[1]


def test_file_digests_follow_the_content(tmp_path):
    f = tmp_path / "arm.urdf"
    f.write_text("<robot/>")
    a = file_digests({"urdf": f, "gains": None})
    assert list(a) == ["urdf"] and len(a["urdf"]["sha256"]) == 64
    f.write_text("<robot name='b'/>")
    assert file_digests({"urdf": f})["urdf"]["sha256"] != a["urdf"]["sha256"]
    with pytest.raises(PdscError, match=r"no such file or directory reading .*missing\.urdf \(urdf\)"):
        file_digests({"urdf": tmp_path / "missing.urdf"})


def test_a_run_that_fails_before_it_writes_anything_leaves_the_folder_as_it_was(tmp_path):
    with OutputFolder(tmp_path) as folder:
        write_text(folder.path("results.csv"), "table")
    with pytest.raises(PdscError, match="bad input"):
        with OutputFolder(tmp_path):
            raise PdscError("bad input")
    assert (tmp_path / "results.csv").read_text() == "table"
    assert read_manifest(tmp_path) == ["results.csv"]


def test_a_sweep_refused_for_a_full_store_keeps_its_tables(tmp_path):
    from pdsc.experiments.sweep.driver import run_sweep
    from pdsc.experiments.sweep.spec import SweepSpec
    spec = SweepSpec.from_dict({"base": {"t_end": 0.2, "controller": "TDC-PD"}})
    run_sweep(spec, tmp_path, serial=True, figures=False)
    table = (tmp_path / "results.csv").read_bytes()
    with pytest.raises(PdscError, match="already holds 1 stored run"):
        run_sweep(spec, tmp_path, serial=True, figures=False)
    assert (tmp_path / "results.csv").read_bytes() == table


def test_names_are_relative_to_the_folder_and_paths_are_paths(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with OutputFolder("runs") as folder:  # a folder whose name is also a subfolder's
        folder.record("runs/a.npz", Path("runs") / "b.npz", (tmp_path / "runs" / "c.npz"))
    assert read_manifest("runs") == ["b.npz", "c.npz", "runs/a.npz"]


def test_a_study_killed_while_it_draws_its_figures_leaves_every_file_listed(tmp_path):
    import time
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "pdsc", "study", "--jobs", "1", "--contour", "zigzag", "diamond",
                             "--t-end", "0.2", "--quiet", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    figures = out / "figures"
    try:
        # Killed at its first figure (the zigzag's), with the diamond's runs and figures still to come.
        deadline = time.monotonic() + 600
        while not (figures.is_dir() and any(figures.glob("*.png"))):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.01)
        proc.kill()
    finally:
        proc.wait(timeout=60)
    assert proc.returncode == -9
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["complete"] is False
    written = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()} - {MANIFEST, ".pdsc.lock",
                                                                                           ".pdsc.lock.pid"}
    finals = {name for name in written if not name.endswith(".tmp")}
    assert finals and finals <= set(manifest["files"])  # every file it wrote is listed
    # A temporary cut short by the kill is that of a listed file.
    for name in written - finals:
        folder, base = name.rsplit("/", 1)
        assert any(f"{folder}/{base[1:].split('.png.')[0]}.png" == f for f in manifest["files"]), name
    # The next study into the folder, without figures, removes them all (and any temporary).
    assert main(["study", *SHORT_STUDY, "--out", str(out)]) == 0
    assert not figures.exists()
    assert set(read_manifest(out)) == {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()} - {
        MANIFEST, ".pdsc.lock", ".pdsc.lock.pid"}


def test_temporaries_a_killed_writer_left_beside_listed_files_are_removed_and_no_others(tmp_path):
    with OutputFolder(tmp_path) as folder:
        write_text(folder.path("figures/a.png"), "a")
    left = tmp_path / "figures" / ".a.png.k3j2x.tmp"   # as atomic_write names them
    left.write_text("half")
    mine = tmp_path / "figures" / ".b.png.k3j2x.tmp"   # beside no file pdsc listed
    mine.write_text("user")
    with OutputFolder(tmp_path) as folder:
        write_text(folder.path("figures/a.png"), "a2")
    assert not left.exists() and mine.read_text() == "user"


def test_json_default_writes_numpy_values_as_their_python_values():
    from pdsc.util.files import json_default
    record = {"ok": np.bool_(True), "bad": np.bool_(False), "n": np.int64(7), "x": np.float32(0.5),
              "v": np.array([[1.0, 2.0]]), "s": np.array(3.0), "p": Path("a/b")}
    back = json.loads(json.dumps(record, default=json_default))
    assert back == {"ok": True, "bad": False, "n": 7, "x": 0.5, "v": [[1.0, 2.0]], "s": 3.0, "p": "a/b"}
    assert type(back["ok"]) is bool and type(back["n"]) is int


def test_a_sweep_record_keeps_numpy_booleans_as_booleans(tmp_path):
    from pdsc.experiments.sweep.store import ResultStore
    store = ResultStore(tmp_path)
    store.write({"key": "k1", "params": {}, "status": "ok", "diverged": np.bool_(False), "steps": np.int32(3)})
    on_disk = json.loads(store.path("k1").read_text())
    assert on_disk["diverged"] is False and on_disk["steps"] == 3
