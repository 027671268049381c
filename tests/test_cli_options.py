"""Every option of every ``pdsc`` command is checked at the door.

The parser is walked: each numeric option must have a validating type (one of
:mod:`pdsc.cli._args`, or ``int`` with choices), and each is given bad values
(not a number, NaN, and out of its range); the command must stop with status 2
and two lines (the error naming the option, and where the help is) before
anything runs.
"""

import argparse
import subprocess
import sys

import pytest

from pdsc.cli import build_parser, main

#: Values each type refuses (the option's own range comes from the type's name).
BAD = {"positive_float": ["0", "-1"], "nonnegative_float": ["-1"], "positive_int": ["0", "1.5"],
       "nonnegative_int": ["-1"], "fraction": ["1.5"], "finite_float": ["inf"], "float": [], "int": []}


def _commands(parser, prefix=()):
    """(argv prefix, parser) of every (sub)command."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield prefix, parser
    for sub in subs:
        for name, p in sub.choices.items():
            yield from _commands(p, prefix + (name,))


def _numeric_options():
    cases = []
    for prefix, parser in _commands(build_parser()):
        for action in parser._actions:
            if not action.option_strings or action.type is None:
                continue
            name = getattr(action.type, "__name__", "")
            if action.type in (float, int) or name in BAD:
                cases.append(pytest.param(prefix, action, id=f"{' '.join(prefix)} {action.option_strings[-1]}"))
    return cases


NUMERIC = _numeric_options()


def test_there_are_numeric_options_to_check():
    assert len(NUMERIC) > 30


@pytest.mark.parametrize("prefix, action", NUMERIC)
def test_numeric_option_has_a_validating_type(prefix, action):
    """Plain float takes 'nan', '-1' and 'inf'; plain int is fine only with a list of choices."""
    assert action.type is not float, f"{action.option_strings[-1]}: use a type of pdsc.cli._args"
    if action.type is int:
        assert action.choices, f"{action.option_strings[-1]}: use a type of pdsc.cli._args"


def _positionals(prefix):
    # A value for every required positional argument, so that the option is what fails.
    return {("urdf", "planar"): ["3"]}.get(prefix, [])


@pytest.mark.parametrize("prefix, action", NUMERIC)
def test_bad_values_of_each_numeric_option_stop_the_command(prefix, action, capsys):
    opt = action.option_strings[-1]
    n = action.nargs if isinstance(action.nargs, int) else 1
    name = getattr(action.type, "__name__", "")
    for bad in ["abc", "nan"] + BAD.get(name, []):
        values = [bad] + ["1"] * (n - 1)
        argv = [*prefix, *_positionals(prefix), *([f"{opt}={bad}"] if n == 1 else [opt, *values])]
        code = main(argv)
        out, err = capsys.readouterr()
        assert code == 2, (argv, out, err)
        assert out == ""
        assert f"error: argument {opt}" in err and "Traceback" not in err, (argv, err)
        assert len(err.strip().splitlines()) == 2, err   # the error, and where the help is


@pytest.mark.parametrize("argv, message", [
    (["study", "--rtol", "-1"], "argument --rtol: must be a finite number > 0, got -1.0"),
    (["study", "--t-end", "-5"], "argument --t-end: must be a finite number > 0, got -5.0"),
    (["study", "--contour", "square"], "argument --contour: invalid choice: 'square' (choose from"),
    (["study", "--controller", "PID"], "argument --controller: invalid choice: 'PID'"),
    (["check", "--samples", "0"], "argument --samples: must be an integer >= 1, got 0"),
    (["stability", "--rate", "0"], "argument --rate: must be a finite number > 0, got 0.0"),
    (["sweep", "--workers", "0"], "argument --workers: must be an integer >= 1, got 0"),
    (["urdf", "planar", "11"], "argument N: must be an integer >= 2 and <= 10, got 11"),
    (["view", "--realtime", "0"], "argument --realtime: must be a finite number > 0, got 0.0"),
])
def test_messages_name_the_option_and_the_value(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_output_folder_that_cannot_be_created(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    for argv in (["study", "--out", str(blocker / "out")], ["stability", "--out", str(blocker / "out")],
                 ["sweep", "spec.yaml", "--out", str(blocker / "out")],
                 ["check", "--json", str(blocker / "r.json")], ["view", "--html", str(blocker / "v.html")],
                 ["urdf", "planar", "3", "--out", str(blocker / "arm.urdf")]):
        code = main(argv)
        err = capsys.readouterr().err
        assert code == 2, argv
        assert str(blocker) in err and ("is a file" in err or "not a folder" in err), err


@pytest.mark.parametrize("argv, parts", [
    (["check", "--ee-frame", "hand"], ["end-effector frame 'hand' does not exist", "body frames:", "ee"]),
    (["check", "--master", "elbow"], ["master joint 'elbow' not found", "joints: joint1, joint2, joint3"]),
    (["check", "ur7"], ["URDF file not found: ur7", "registry name", "ur5"]),
    (["stability", "--K", "-3"], ["--K must be a number > 0"]),
    (["study", "--plane-x", "0", "0", "0", "--plane-y", "0", "1", "0"], ["--plane-x and --plane-y must be non-zero"]),
])
def test_unknown_names_are_listed_with_the_valid_ones(argv, parts, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    for part in parts:
        assert part in err, (part, err)


def test_bad_option_in_a_fresh_process_has_no_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pdsc", "study", "--t-end", "-5", "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "pdsc study: error: argument --t-end: must be a finite number > 0, got -5.0",
        "(all options: pdsc study --help)"]
    assert "Traceback" not in proc.stderr and not (tmp_path / "o").exists()


def test_viewer_host_option(capsys, no_leftover_processes):
    """--host reaches the server (a loopback address other than the default); a host that cannot be used stops
    the command with its name."""
    assert main(["view", "--contour", "zigzag", "--controller", "PDSC", "--t-end", "0.1", "--no-serve", "--quiet",
                 "--host", "127.0.0.2"]) == 0
    out = capsys.readouterr().out
    assert "Meshcat viewer: http://127.0.0.2:" in out
    assert main(["view", "--t-end", "0.1", "--no-serve", "--host", "no-such-host.invalid"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == ("pdsc view: error: meshcat server host 'no-such-host.invalid': not an address "
                           "(Name or service not known)")
