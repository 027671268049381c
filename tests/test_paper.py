"""The paper's tables shipped in pdsc/paper/data, against the shared copy; the claim checks on made-up summaries."""

import csv
from pathlib import Path

import pytest

from pdsc.paper.claims import CLAIMS, Claim, check_claims, claims_text, contour_error_table, data_file

REPO = Path(__file__).resolve().parent.parent


def shared_paper_dir():
    """``<clone>/../shared/paper`` (as CI lays it out); from a git worktree, beside the main checkout."""
    candidates = [REPO.parent / "shared" / "paper"]
    git = REPO / ".git"
    if git.is_file():  # a worktree: "gitdir: <main>/.git/worktrees/<name>"
        gitdir = Path(git.read_text().split("gitdir:", 1)[1].strip())
        main = next((p.parent for p in gitdir.parents if p.name == ".git"), None)
        if main is not None:
            candidates.append(main.parent / "shared" / "paper")
    return next((c for c in candidates if (c / "contour_error.csv").is_file()), None)


def test_packaged_tables_are_the_shared_copy():
    shared = shared_paper_dir()
    if shared is None:
        pytest.skip("no shared/paper/ beside the clone: comparison.csv is checked against the packaged copy only")
    with open(shared / "contour_error.csv", newline="") as f:
        expected = list(csv.DictReader(f))
    got = contour_error_table()
    assert len(got) == len(expected) == 16
    for g, e in zip(got, expected):
        assert (g["table"], g["contour"], g["controller"]) == (int(e["table"]), e["contour"], e["controller"])
        assert g["mean_m"] == pytest.approx(float(e["mean_m"]), rel=0, abs=1e-12)
        assert g["sd_m"] == pytest.approx(float(e["sd_m"]), rel=0, abs=1e-12)
    assert claims_text() == (shared / "claims.md").read_text()
    assert data_file("paper_README.md").read_text() == (shared / "README.md").read_text()


def test_packaged_table_layout():
    rows = contour_error_table()
    assert {(r["contour"], r["controller"]) for r in rows} == {
        (c, k) for c in ("zigzag", "diamond", "circle", "epitrochoid") for k in ("TDC-PD", "PSC", "PDC-PD", "PDSC")}
    # Table 7 read so that each controller's mean and SD sit together (the data README).
    circle = {r["controller"]: (r["mean_m"], r["sd_m"]) for r in rows if r["contour"] == "circle"}
    assert circle["PDSC"] == (5.34616e-05, 2.27127e-05)


def summary_of(contour_means, contour="circle", tracking=None):
    out = {(contour, k, "contour_error", ""): (m, m / 2) for k, m in contour_means.items()}
    for (k, j), v in (tracking or {}).items():
        out[(contour, k, "tracking_error", str(j))] = (v, v)
    return out


def test_lower_claim_reports_our_percentage_and_direction():
    claim = Claim("circle", "contour", "PDSC 32 % below PSC", "lower", ("PDSC",), ("PSC",), paper_pct=32)
    (held,) = check_claims(summary_of({"PDSC": 0.6, "PSC": 1.0}), [claim])
    assert held.holds is True and held.ours == "40.0 % lower"
    (failed,) = check_claims(summary_of({"PDSC": 1.25, "PSC": 1.0}), [claim])
    assert failed.holds is False and failed.ours == "25.0 % higher"
    assert failed.row()["holds"] == "does not hold" and failed.row()["paper_pct"] == 32


def test_rank_order_and_missing_runs():
    means = {"TDC-PD": 4.0, "PSC": 1.0, "PDC-PD": 0.5, "PDSC": 0.2}
    rank = Claim("circle", "contour", "PSC second best", "rank", ("PSC",), rank=2)
    order = Claim("circle", "contour", "order of magnitude", "order", ("PDC-PD", "PDSC"), ("TDC-PD", "PSC"))
    r, o = check_claims(summary_of(means), [rank, order])
    assert r.holds is False and "ranks 3 of 4" in r.ours
    # 0.5 / 1.0 is above 10^-0.5: not an order of magnitude; 0.3 / 1.0 is.
    assert o.holds is False
    assert check_claims(summary_of({**means, "PDC-PD": 0.3}), [order])[0].holds is True
    missing = {k: v for k, v in summary_of(means).items() if k[1] != "PSC"}
    assert check_claims(missing, [rank])[0].holds is None


def test_tracking_without_a_joint_is_the_mean_over_joints():
    claim = Claim("circle", "tracking", "A below B", "lower", ("PDSC",), ("PSC",), quantity="tracking_error")
    tracking = {("PDSC", 1): 1.0, ("PDSC", 2): 2.0, ("PDSC", 3): 3.0, ("PSC", 1): 4.0, ("PSC", 2): 4.0, ("PSC", 3): 4.0}
    (c,) = check_claims(summary_of({}, tracking=tracking), [claim])
    assert c.values == {"PDSC": 2.0, "PSC": 4.0} and c.holds is True


def test_every_claim_names_known_controllers_and_contours():
    for c in CLAIMS:
        assert c.contour in ("zigzag", "diamond", "circle", "epitrochoid")
        assert set(c.a + c.b) <= {"TDC-PD", "PSC", "PDC-PD", "PDSC"} and c.a
        assert c.kind in ("lower", "all_lower", "order", "rank")
        # Every percentage is one the shipped claims.md states.
        if c.paper_pct is not None:
            assert f"{c.paper_pct:g} %" in claims_text()
