"""Progress bars (pdsc.util.progress) and --quiet on the commands that run many runs."""

import io

import pytest

from pdsc.cli import main
from pdsc.util.progress import progress_bar, study_callback


def test_bar_counts_and_draws_to_its_file():
    out = io.StringIO()
    with progress_bar(4, "runs", file=out) as bar:
        bar.update(1, postfix="zigzag PDSC")
        bar.update_to(4)
    text = out.getvalue()
    assert bar.n == 4 and bar.enabled
    assert "runs" in text and "4/4" in text and "zigzag PDSC" in text


def test_resumed_bar_starts_at_its_initial_count():
    out = io.StringIO()
    with progress_bar(10, "sweep", file=out, initial=7) as bar:
        bar.update_to(8)
    assert bar.n == 8 and "8/10" in out.getvalue() and "1/10" not in out.getvalue()


def test_disabled_bar_draws_nothing_but_still_writes_errors(capsys):
    out = io.StringIO()
    with progress_bar(2, "runs", enabled=False, file=out) as bar:
        bar.update(1)
        bar.write("zigzag PDSC: DIVERGED")
    assert out.getvalue() == "" and bar.n == 1
    assert "DIVERGED" in capsys.readouterr().out


def test_study_callback_reports_a_diverged_run(capsys):
    class Case:
        contour, controller, error = "circle", "PSC", None
    bar = progress_bar(2, "study", enabled=False)
    cb = study_callback(bar)
    cb(1, 2, Case())
    Case.error = "step size fell below 1e-12 at t = 0.5 s"
    cb(2, 2, Case())
    assert bar.n == 2
    assert capsys.readouterr().out.strip() == "circle PSC: DIVERGED: step size fell below 1e-12 at t = 0.5 s"


@pytest.mark.parametrize("quiet", [False, True])
def test_study_command_bar_on_stderr_off_with_quiet(tmp_path, capsys, quiet):
    argv = ["study", "--contour", "circle", "--controller", "TDC-PD", "--t-end", "0.05", "--jobs", "1",
            "--no-figures", "--out", str(tmp_path)]
    assert main(argv + (["--quiet"] if quiet else [])) == 0
    captured = capsys.readouterr()
    assert ("1/1" in captured.err) is not quiet
    assert "circle" in captured.out   # the tables are printed either way
