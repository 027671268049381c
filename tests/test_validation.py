"""The shared value checks (pdsc.util.validation) and the argparse types built on them (pdsc.cli._args)."""

import argparse
import math
import os

import numpy as np
import pytest

from pdsc.util import validation
from pdsc.cli import _args
from pdsc.errors import GainError, PdscError


@pytest.mark.parametrize("value", [-1.0, 0.0, math.nan, math.inf, -math.inf, "1", None, True])
def test_positive_refuses(value):
    with pytest.raises(PdscError, match=r"rtol must be a finite number > 0, got"):
        validation.positive("rtol", value)


@pytest.mark.parametrize("value", [1e-300, 1, np.float64(2.5), np.int64(3)])
def test_positive_accepts_and_converts(value):
    out = validation.positive("rtol", value)
    assert isinstance(out, float) and out == float(value)


def test_bounds_open_and_closed_and_error_class():
    assert validation.check_number("p", 1.0, low=0, high=1) == 1.0
    with pytest.raises(PdscError, match=r"p must be a finite number >= 0 and < 1, got 1.0"):
        validation.check_number("p", 1.0, low=0, high=1, high_open=True)
    assert validation.nonnegative("sigma", 0) == 0.0
    with pytest.raises(GainError):
        validation.positive("Kp", -1, error=GainError)


def test_integer():
    assert validation.check_number("n", 3.0, integer=True, low=1) == 3
    for bad in (2.5, "3", True, 0):
        with pytest.raises(PdscError, match="n must be an integer >= 1"):
            validation.check_number("n", bad, integer=True, low=1)


def test_choice_lists_the_valid_ones():
    assert validation.check_choice("solver", "BDF", ["Radau", "BDF"]) == "BDF"
    with pytest.raises(PdscError, match=r"unknown solver 'RK4'; choose one of Radau, BDF"):
        validation.check_choice("solver", "RK4", ["Radau", "BDF"])


def test_creatable_dir(tmp_path):
    assert validation.creatable_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert not (tmp_path / "a").exists()  # nothing is created by the check
    (tmp_path / "f").write_text("x")
    with pytest.raises(PdscError, match="cannot be created: .*f' is a file"):
        validation.creatable_dir(tmp_path / "f" / "sub")
    with pytest.raises(PdscError, match="exists and is not a folder"):
        validation.creatable_dir(tmp_path / "f")
    made = validation.make_dir(tmp_path / "a" / "b")
    assert made.is_dir()
    with pytest.raises(PdscError, match="is a folder"):
        validation.writable_file(tmp_path / "a")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_creatable_dir_read_only(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(PdscError, match="not writable"):
            validation.creatable_dir(ro / "x")
    finally:
        ro.chmod(0o700)


def _parse(type_, text):
    p = argparse.ArgumentParser(prog="pdsc x", exit_on_error=False)
    p.add_argument("--v", type=type_)
    return p.parse_args(["--v", text]).v


@pytest.mark.parametrize("type_, good, bad", [
    (_args.positive_float, ("1e-6", 1e-6), ["0", "-1", "nan", "inf", "abc"]),
    (_args.nonnegative_float, ("0", 0.0), ["-0.5", "nan"]),
    (_args.finite_float, ("-3", -3.0), ["inf", "nan", "x"]),
    (_args.fraction, ("1", 1.0), ["1.01", "-0.1"]),
    (_args.positive_int, ("2", 2), ["0", "1.5", "x"]),
    (_args.nonnegative_int, ("0", 0), ["-1"]),
    (_args.float_in(0, 1, high_open=True), ("0", 0.0), ["1"]),
    (_args.int_in(2, 10), ("10", 10), ["1", "11"]),
])
def test_argparse_types(type_, good, bad):
    assert _parse(type_, good[0]) == good[1]
    for text in bad:
        with pytest.raises(argparse.ArgumentError, match="must be"):
            _parse(type_, text)


def test_argparse_message_names_the_option(capsys):
    p = argparse.ArgumentParser(prog="pdsc study")
    p.add_argument("--rtol", type=_args.positive_float)
    with pytest.raises(SystemExit) as exc:
        p.parse_args(["--rtol", "-1"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "pdsc study: error: argument --rtol: must be a finite number > 0, got -1.0" in err


def test_path_types(tmp_path):
    (tmp_path / "f").write_text("x")
    assert _parse(_args.creatable_dir, str(tmp_path / "new")) == tmp_path / "new"
    with pytest.raises(argparse.ArgumentError, match="is a file"):
        _parse(_args.creatable_dir, str(tmp_path / "f" / "out"))
    assert _parse(_args.writable_file, str(tmp_path / "d" / "r.json")) == tmp_path / "d" / "r.json"
    with pytest.raises(argparse.ArgumentError, match="f' exists and is not a folder"):
        _parse(_args.writable_file, str(tmp_path / "f" / "r.json"))
    assert _parse(_args.existing_file, str(tmp_path / "f")) == tmp_path / "f"
    with pytest.raises(argparse.ArgumentError, match="no such file"):
        _parse(_args.existing_file, str(tmp_path / "nope"))
