"""``pdsc reproduce`` on a shortened study (runs cut at T_END, three readings): its files, recomputed.

The committed report (docs/reproduction.md) comes from the full command; this
checks what the command writes and that every number it reports is the one its
files hold, at a cost CI can pay.
"""

import base64
import csv
import json
import re
import subprocess
import sys
from dataclasses import fields

import numpy as np
import pytest

from pdsc.paper.claims import CLAIMS, contour_error_table
from pdsc.paper.reproduce import COMPARISON_COLUMNS, alternative_readings, select_readings
from pdsc.experiments.case import run_case
from pdsc.experiments.config import StudyConfig

T_END = 1.6
READINGS = ("psc=integral", "merge=off", "friction=off")
CONTOURS = ("zigzag", "diamond", "circle", "epitrochoid")
CONTROLLERS = ("TDC-PD", "PSC", "PDC-PD", "PDSC")


def read(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    proc = subprocess.run([sys.executable, "-m", "pdsc", "reproduce", "--out", str(out), "--t-end", str(T_END),
                           "--reading", *READINGS, "--quiet"], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


@pytest.mark.slow
def test_comparison_holds_the_paper_and_our_values(out):
    with open(out / "comparison.csv", newline="") as f:
        assert next(csv.reader(f)) == COMPARISON_COLUMNS
    rows = read(out / "comparison.csv")
    paper = {(r["contour"], r["controller"]): r for r in contour_error_table()}
    assert len(rows) == 16 and {(r["contour"], r["controller"]) for r in rows} == set(paper)
    summary = {(r["contour"], r["controller"]): r for r in read(out / "summary.csv")
               if r["quantity"] == "contour_error"}
    for r in rows:
        p = paper[(r["contour"], r["controller"])]
        assert abs(float(r["paper_mean"]) - p["mean_m"]) <= 1e-12 and abs(float(r["paper_sd"]) - p["sd_m"]) <= 1e-12
        s = summary[(r["contour"], r["controller"])]
        assert float(r["ours_mean"]) == pytest.approx(float(s["mean"]), rel=1e-9)
        assert float(r["ours_sd"]) == pytest.approx(float(s["sd"]), rel=1e-9)
        assert float(r["ratio"]) == pytest.approx(float(r["ours_mean"]) / float(r["paper_mean"]), rel=1e-8)


@pytest.mark.slow
def test_our_values_are_those_of_a_run_made_here(out):
    rows = {(r["contour"], r["controller"]): r for r in read(out / "comparison.csv")}
    for contour, controller in (("circle", "PDSC"), ("zigzag", "PSC")):
        case = run_case(StudyConfig(t_end=T_END, contours=(contour,)), contour, controller)
        ce = case.metrics.contour_error
        # Not bit for bit: the study's workers run single-threaded BLAS, this process may not
        # (measured: 4e-8 relative), far below the solver's own tolerance (rtol 1e-6).
        assert float(rows[(contour, controller)]["ours_mean"]) == pytest.approx(ce.mean[0], rel=1e-6)


@pytest.mark.slow
def test_sensitivity_ratios_and_what_each_reading_touches(out):
    rows = read(out / "sensitivity.csv")
    default = {(r["contour"], r["controller"]): float(r["ours_mean"]) for r in read(out / "comparison.csv")}
    assert [r["reading"] for r in rows] == [k for k in READINGS for _ in range(16)]
    for r in rows:
        assert r["status"] == "ok"
        case = (r["contour"], r["controller"])
        assert float(r["default_mean_m"]) == pytest.approx(default[case], rel=1e-9)
        assert float(r["ratio"]) == pytest.approx(float(r["mean_m"]) / default[case], rel=1e-8)
        ratio = float(r["ratio"])
        # A reading leaves untouched the runs it does not concern, to the last digit.
        if r["reading"] == "psc=integral":
            assert (ratio == 1.0) == (r["controller"] != "PSC"), r
        elif r["reading"] == "merge=off":
            # Only the diamond has same-direction segments to merge, and only the position domain looks them up.
            assert (ratio == 1.0) == (r["contour"] != "diamond" or r["controller"] in ("TDC-PD", "PSC")), r
        else:
            assert ratio != 1.0, r


@pytest.mark.slow
def test_claims_are_checked_on_the_summary(out):
    rows = read(out / "claims.csv")
    assert len(rows) == len(CLAIMS)
    comparison = {(r["contour"], r["controller"]): float(r["ours_mean"]) for r in read(out / "comparison.csv")}
    # By hand: "PDSC 32 % below PSC" on the circle, and PDSC's rank on each contour.
    row = next(r for r in rows if r["contour"] == "circle" and r["claim"] == "PDSC 32 % below PSC")
    pct = 100 * (1 - comparison[("circle", "PDSC")] / comparison[("circle", "PSC")])
    assert row["holds"] == ("holds" if pct > 0 else "does not hold")
    assert row["ours"] == (f"{pct:.1f} % lower" if pct >= 0 else f"{-pct:.1f} % higher")
    for contour in CONTOURS:
        best = min(CONTROLLERS, key=lambda k: comparison[(contour, k)])
        row = next(r for r in rows if r["contour"] == contour and r["claim"].startswith("PDSC gives the lowest"))
        assert row["holds"] == ("holds" if best == "PDSC" else "does not hold")


def markdown_tables(text):
    """{heading: rows} of the '### contour' tables of report.md."""
    out = {}
    for block in re.split(r"\n### ", text)[1:]:
        name, body = block.split("\n", 1)
        out[name.strip()] = [[c.strip() for c in line.strip("|").split("|")]
                             for line in body.splitlines() if line.startswith("| ") and "controller" not in line]
    return out


@pytest.mark.slow
def test_report_numbers_come_from_the_files(out):
    md = (out / "report.md").read_text()
    comparison = read(out / "comparison.csv")
    tables = markdown_tables(md)
    assert set(tables) == set(CONTOURS)
    for r in comparison:
        line = next(t for t in tables[r["contour"]] if t[0] == r["controller"])
        assert float(line[1]) == pytest.approx(float(r["paper_mean"]) * 1e3, rel=1e-3)
        assert float(line[3]) == pytest.approx(float(r["ours_mean"]) * 1e3, rel=1e-3)
        assert float(line[5]) == pytest.approx(float(r["ratio"]), rel=6e-3)
    for contour in CONTOURS:
        ours = {r["controller"]: float(r["ours_mean"]) for r in comparison if r["contour"] == contour}
        assert f"ours {' < '.join(sorted(ours, key=ours.get))}" in md
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["default"]["readings"]["t_end"] == T_END and [a["key"] for a in meta["alternatives"]] == list(READINGS)
    assert f"runs cut at t = {T_END:g} s" in md
    held = sum(r["holds"] == "holds" for r in read(out / "claims.csv"))
    assert f"{held} of {len(CLAIMS)} claims hold" in md
    for reading in READINGS:
        assert f"| {reading} |" in md


@pytest.mark.slow
def test_html_is_standalone_with_the_figures_embedded(out):
    page = (out / "report.html").read_text()
    images = re.findall(r'<img [^>]*src="([^"]+)"', page)
    assert len(images) == 2 and all(src.startswith("data:image/png;base64,") for src in images)
    for src, name in zip(images, ("contour_error.png", "sensitivity.png")):
        png = base64.b64decode(src.split(",", 1)[1])
        assert png == (out / "figures" / name).read_bytes() and png[:8] == b"\x89PNG\r\n\x1a\n"
    assert "<h3>circle</h3>" in page and "http" not in page.replace("http-equiv", "")


def test_each_reading_changes_the_recorded_readings():
    base = StudyConfig()
    readings = alternative_readings(base)
    keys = [r.key for r in readings]
    assert len(set(keys)) == len(keys)
    for r in readings:
        changed = [f.name for f in fields(StudyConfig) if getattr(r.config, f.name) != getattr(base, f.name)]
        assert changed, r.key
        # What a reading changes is in the metadata of its study.
        assert r.config.readings() != base.readings(), r.key
    assert {"v_min=0.01", "v_min=0.2", "elbow", "psc=integral", "sampling=time", "margin=0.001", "f_t=multiplier",
            "merge=off", "gravity=off", "friction=off"} <= set(keys)
    assert [r.kind for r in readings if r.kind == "diagnostic"] == ["diagnostic", "diagnostic"]


def test_unknown_reading_is_an_error_naming_the_choices(tmp_path):
    with pytest.raises(Exception, match="unknown reading 'v_min=9'; choose from elbow"):
        select_readings(alternative_readings(), ["v_min=9"])
    proc = subprocess.run([sys.executable, "-m", "pdsc", "reproduce", "--out", str(tmp_path), "--reading", "bogus"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "unknown reading 'bogus'" in proc.stderr and "Traceback" not in proc.stderr


def test_skipped_contours_are_recorded_with_their_reason(monkeypatch):
    from pdsc.paper import reproduce as rp
    from pdsc.errors import PdscError
    from pdsc.experiments.study import StudyResults
    monkeypatch.setattr(rp, "run_study", lambda config, step, stability, executor: StudyResults(
        [], {"zigzag": PdscError("no placement fits")}))
    steps = []
    run = rp.run_one("x", StudyConfig(contours=("zigzag",)), steps.append)
    assert list(run.cases) == [("zigzag", k) for k in CONTROLLERS] and steps == [None] * 4
    assert all(np.isnan(v[0]) and v[3] == "not run: no placement fits" for v in run.cases.values())
