"""The benchmarks' helpers that decide what is measured (not their timings)."""

import importlib
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tree(tmp_path, name):
    # A source tree whose pdsc says where it was imported from, and what it was asked.
    cli = tmp_path / name / "pdsc" / "cli"
    cli.mkdir(parents=True)
    (cli.parent / "__init__.py").write_text("")
    (cli / "__init__.py").write_text(
        "import sys, pdsc\n"
        "def main(argv):\n"
        "    print(pdsc.__file__, argv)\n"
        "    return 7\n")
    return tmp_path / name


def test_run_tree_runs_that_trees_pdsc_not_the_installed_one(tmp_path):
    tree = _tree(tmp_path, "old")
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "run_tree.py"), str(tree), "study", "--jobs", "2"],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 7, proc.stderr
    assert proc.stdout.split()[0] == str(tree / "pdsc" / "__init__.py")
    assert "['study', '--jobs', '2']" in proc.stdout


def test_run_tree_refuses_a_tree_without_pdsc(tmp_path):
    (tmp_path / "empty").mkdir()
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "run_tree.py"), str(tmp_path / "empty"), "study"],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode != 0
    assert "not from" in proc.stderr and str(tmp_path / "empty") in proc.stderr


def test_cpu_timeline_follows_the_processes_a_command_starts():
    # A parent that starts a child burning CPU for a while, then waits for it and exits 3.
    child = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.6: pass\n"
    parent = f"import subprocess, sys, time\ntime.sleep(0.3)\nsubprocess.run([sys.executable, '-c', {child!r}])\nsys.exit(3)\n"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "cpu_timeline.py"), "--interval", "0.05",
                           "--every", "1", "--", sys.executable, "-c", parent], capture_output=True, text=True)
    assert proc.returncode == 3, proc.stderr
    seen = [line for line in proc.stdout.splitlines() if line.startswith("pid ")]
    assert len(seen) == 2, proc.stdout
    parent_cpu, child_cpu = (float(line.split(", ")[1].split()[0]) for line in seen)
    first_seen = [float(line.split("seen from ")[1].split()[0]) for line in seen]
    assert child_cpu >= 0.4 and parent_cpu < child_cpu, proc.stdout
    assert first_seen[1] >= 0.25, proc.stdout  # the child appears after the parent's sleep
    assert any(line.startswith("wall ") and "exit status 3" in line for line in proc.stdout.splitlines()), proc.stdout


def test_cpu_timeline_wants_a_command():
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "cpu_timeline.py"), "--"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "no command given" in proc.stderr


def _bench(name):
    """The benchmark script ``benchmarks/<name>.py`` as a module."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))


def _bench_main_job():
    return _bench("bench_main_job")


def test_a_baseline_with_this_checkouts_cpp_runs_on_its_compiled_module_byte_compiled(tmp_path):
    bench_main_job = _bench_main_job()
    with bench_main_job.worktree("HEAD") as tree:
        tree = Path(tree)
        assert [p.name for p in (tree / "pdsc").glob("_native*.so")], "the compiled module was not lent (do src/ or CMakeLists.txt differ from HEAD here?)"
        assert list((tree / "pdsc" / "experiments" / "__pycache__").glob("study.*.pyc")), "the tree was not byte-compiled"
        cmd = bench_main_job.study_command("planar_3r", 1, str(tmp_path / "out"), ["--contour", "zigzag", "--controller",
                                           "TDC-PD", "--no-figures", "--t-end", "0.05"], tree=str(tree))
        assert "--quiet" in cmd
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        runs = json.loads((tmp_path / "out" / "metadata.json").read_text())["runs"]
        assert [r["solver_stats"]["engine"] for r in runs] == ["native"]
    assert not tree.exists()


def test_a_baseline_with_other_cpp_sources_is_refused_by_name():
    bench_main_job = _bench_main_job()
    last = subprocess.run(["git", "-C", str(ROOT), "rev-list", "-1", "HEAD", "--", "src"], capture_output=True,
                          text=True, check=True).stdout.strip()
    before = f"{last}~1"  # the commit before the last change to the C++ sources
    worktrees = subprocess.run(["git", "-C", str(ROOT), "worktree", "list"], capture_output=True, text=True).stdout
    with pytest.raises(SystemExit, match=re.escape(f"the C++ sources of {before} (") + ".* differ"):
        with bench_main_job.worktree(before):
            pass
    assert subprocess.run(["git", "-C", str(ROOT), "worktree", "list"], capture_output=True, text=True).stdout == worktrees


def _bench_ratios():
    return _bench("bench_ratios")


def test_ratios_are_the_median_of_the_pairs_ratios_not_the_ratio_of_medians():
    # Pairs (A, B): ratios 2, 3, 10; the ratio of the medians (4 / 2 = 2) would differ from the median ratio (3).
    found = {"this": {"figures": [(2.0, 1.0), (6.0, 2.0), (4.0, 0.4)]}}
    r = _bench_ratios().summary(found)["this"]["figures"]
    assert r["ratio_median"] == 3.0
    assert (r["cpu_a_median_s"], r["cpu_b_median_s"]) == (4.0, 1.0)
    assert r["pairs"] == [[2.0, 1.0], [6.0, 2.0], [4.0, 0.4]]


def test_ratios_count_the_cpu_of_the_processes_a_study_reaps(monkeypatch, tmp_path):
    # A stand-in study that burns CPU in a child it waits for: its CPU must be counted.
    bench_ratios = _bench_ratios()
    child = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.4: pass\n"
    parent = f"import subprocess, sys\nsubprocess.run([sys.executable, '-c', {child!r}])\n"
    monkeypatch.setattr(bench_ratios, "study_command", lambda *a, **k: [sys.executable, "-c", parent])
    assert bench_ratios.cpu_of("planar_3r", (), None) >= 0.35
