"""The benchmarks' helpers that decide what is measured (not their timings)."""

import subprocess
import sys
from pathlib import Path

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
