"""The documents a user reads: the README, LICENSE, CITATION.cff, and the docs build's own checks.

The whole site is built in ``tests/test_notebooks.py`` (from the notebooks that file
executes, so that they run once); here tiny sites show that the build fails on a
broken cross-reference and on a docstring that does not render, and the generated
performance page is checked against the result files it is made from.
"""

import importlib.util
import json
import re
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
spec = importlib.util.spec_from_file_location("docs_build", ROOT / "docs" / "build.py")
docs_build = importlib.util.module_from_spec(spec)
spec.loader.exec_module(docs_build)


def test_the_readme_is_short_and_names_no_commit_or_date():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    assert not re.findall(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}\b", text)
    assert not re.findall(r"\b20\d\d-\d\d-\d\d\b", text)
    assert "load average" not in text


def test_the_readme_install_is_the_two_commands_ci_runs():
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)```", text.split("\n## Install", 1)[1].split("\n## ", 1)[0], re.S)
    commands = [line.split("#")[0].strip() for line in blocks[0].splitlines()]
    assert commands == ["./scripts/study", "./scripts/test"]
    assert "exec ./scripts/test" in (ROOT / ".ci" / "run").read_text()


def test_the_readme_links_resolve():
    text = (ROOT / "README.md").read_text()
    targets = [t.split("#")[0] for t in re.findall(r"\]\(([^)\s]+)\)", text) if "://" not in t]
    assert targets and all((ROOT / t).exists() for t in targets), [t for t in targets if not (ROOT / t).exists()]


def test_the_readme_table_is_the_reproduction_beside_the_paper():
    """Each cell 'paper / pdsc' equals comparison.csv's means in mm, to the digits shown."""
    import pandas as pd
    frame = pd.read_csv(ROOT / "docs" / "reproduction" / "comparison.csv")
    text = (ROOT / "README.md").read_text()
    rows = re.findall(r"^\| (zigzag|diamond|circle|epitrochoid) \|(.*)\|$", text, re.M)
    assert len(rows) == 4
    controllers = ["TDC-PD", "PSC", "PDC-PD", "PDSC"]
    for contour, cells in rows:
        for controller, cell in zip(controllers, cells.split("|")):
            paper, ours = (float(x.strip(" *")) for x in cell.split("/"))
            row = frame[(frame.contour == contour) & (frame.controller == controller)].iloc[0]
            for shown, value in ((paper, row.paper_mean * 1e3), (ours, row.ours_mean * 1e3)):
                assert shown == pytest.approx(float(f"{value:.3g}"), rel=1e-9), (contour, controller)
        ours = [float(c.split("/")[1].strip(" *")) for c in cells.split("|")]
        bold = [i for i, c in enumerate(cells.split("|")) if "**" in c]
        assert bold == [ours.index(min(ours))], contour


def test_license_is_the_bsd_3_clause_text_pyproject_declares():
    import tomllib
    assert tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["license"] == "BSD-3-Clause"
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("BSD 3-Clause License")
    assert "Neither the name of the copyright holder nor the names of its" in text
    assert text.count("\n\n") >= 6  # the three conditions and the disclaimer are all there


def test_citation_cff_cites_the_software_and_the_paper():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0"
    for key in ("message", "title", "authors", "version", "license"):
        assert cff[key], key
    import pdsc
    assert cff["version"] == pdsc.__version__
    paper = cff["preferred-citation"]
    assert paper["type"] == "article" and paper["year"] == 2014 and paper["volume"] == 136 and paper["issue"] == 2
    assert [a["family-names"] for a in paper["authors"]] == ["Ouyang", "Pano"]
    assert paper["title"] == "Position Domain Synchronization Control of Multi-Degrees of Freedom Robotic Manipulator"
    spec_page = ROOT.parent / "shared" / "spec" / "pdsc-method.md"
    if spec_page.exists():  # the project's copy of the paper's reference
        assert " ".join(spec_page.read_text().split()).count(paper["title"]) >= 1
        assert paper["doi"] in spec_page.read_text()


def test_changelog_keeps_a_changelog():
    text = (ROOT / "CHANGELOG.md").read_text()
    assert text.startswith("# Changelog") and "## [Unreleased]" in text and "keepachangelog.com" in text


# ---------------------------------------------------------------- the build's own checks
def _tiny_site(folder: Path, page: str) -> Path:
    folder.mkdir()
    (folder / "index.md").write_text(page)
    return folder


def test_a_tiny_site_builds(tmp_path):
    proc = docs_build.build(tmp_path / "out", source=_tiny_site(tmp_path / "ok", "# Tiny\n\nSome text.\n"))
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "out" / "index.html").exists()


def test_a_broken_cross_reference_fails_the_build(tmp_path):
    proc = docs_build.build(tmp_path / "out", source=_tiny_site(tmp_path / "bad",
                                                                "# Tiny\n\nSee {func}`pdsc.no_such_function`.\n"))
    assert proc.returncode != 0
    assert "pdsc.no_such_function" in proc.stderr


def test_a_docstring_that_does_not_render_fails_the_build(tmp_path, monkeypatch):
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "broken_doc.py").write_text(
        '"""A module.\n\nIts ``literal is never closed.\n"""\n\n__all__ = []\n')
    monkeypatch.setenv("PYTHONPATH", str(tmp_path / "lib"))
    page = "# Tiny\n\n```{eval-rst}\n.. automodule:: broken_doc\n```\n"
    proc = docs_build.build(tmp_path / "out", source=_tiny_site(tmp_path / "bad", page))
    assert proc.returncode != 0
    assert "broken_doc" in proc.stderr and "Inline literal" in proc.stderr


# ---------------------------------------------------------------- the performance page
def _result(folder: Path, name="bench_x", **changes):
    data = {"benchmark": name, "title": "A benchmark", "command": ".venv/bin/python benchmarks/bench_x.py --n 2",
            "machine": {"cpu": "Some CPU", "cores": 2, "platform": "Linux x", "python": "3.11.7", "pdsc": "0.1.0",
                        "date": "2026-01-01 00:00 UTC", "load_average": [1.0, 2.0, 3.0]},
            "tables": [{"title": "runs", "columns": ["arm", "wall [s]"], "rows": [["ur5", 1.23456], ["panda", 2]]}],
            "notes": ""}
    data.update(changes)
    folder.mkdir(exist_ok=True)
    (folder / f"{name}.json").write_text(json.dumps(data))


def test_the_performance_page_shows_each_result_with_its_machine(tmp_path):
    _result(tmp_path)
    text = docs_build.benchmark_markdown(tmp_path)
    assert "## A benchmark" in text
    assert "Some CPU (2 cores, Linux x), Python 3.11.7, pdsc 0.1.0" in text and "1.00, 2.00, 3.00" in text
    assert "`.venv/bin/python benchmarks/bench_x.py --n 2`" in text
    assert "| arm | wall [s] |" in text and "| ur5 | 1.235 |" in text and "| panda | 2 |" in text


def test_a_result_without_its_machine_is_refused(tmp_path):
    _result(tmp_path, machine=None)
    with pytest.raises(ValueError, match=r"bench_x\.json: a benchmark result needs 'machine'"):
        docs_build.benchmark_markdown(tmp_path)


def test_the_benchmarks_write_their_result_files(tmp_path):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import results
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    path = results.save("bench_y", "Y", [results.table(["a", "b"], [(1, 2.5)], "t")], argv=["bench_y.py", "--k", "3"],
                        folder=tmp_path)
    data = json.loads(path.read_text())
    assert data["command"] == ".venv/bin/python benchmarks/bench_y.py --k 3"
    assert data["machine"]["cores"] >= 1 and len(data["machine"]["load_average"]) == 3
    assert data["tables"] == [{"title": "t", "columns": ["a", "b"], "rows": [[1, 2.5]]}]
    assert "## Y" in docs_build.benchmark_markdown(tmp_path)
    with pytest.raises(ValueError, match="a row has 1 cells for 2 columns"):
        results.table(["a", "b"], [(1,)])
    # Every benchmark of benchmarks/ writes one (bench_main_job.py and the helpers excepted).
    for bench in sorted((ROOT / "benchmarks").glob("bench_*.py")):
        if bench.name != "bench_main_job.py":
            assert "save(" in bench.read_text(), bench.name
    for path in sorted((ROOT / "benchmarks" / "results").glob("*.json")):
        assert json.loads(path.read_text())["machine"]["cpu"], path.name
