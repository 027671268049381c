"""Every long option of a command is spelled as the keyword of the Python function that does the same
(issue 26, item 7): the table is derived here from the argparse parsers and the functions' signatures,
and ``docs/cli.md`` holds it (``python tests/test_cli_keywords.py`` writes it again).

An option matches a keyword when its name with ``_`` for ``-`` (``--v-min`` -> ``v_min``; a
``--no-x`` flag -> ``x``) is a parameter of the function, a keyword of its ``**options``, or a
field of the settings object that one of its parameters takes (``--max-lag`` ->
``objective=Objective(max_lag=...)``). The options with no keyword are listed below with why.
"""

import argparse
import dataclasses
import inspect
import re
import sys
from pathlib import Path

import pytest

import pdsc
import pdsc.api
from pdsc.cli import build_parser
from pdsc.errors import PdscError
from pdsc.experiments import settings
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.sweep.driver import run_sweep
from pdsc.experiments.tune.search import ExecutionModel, Objective, SearchSpace

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "cli.md"
BEGIN, END = "<!-- table: tests/test_cli_keywords.py -->", "<!-- end of table -->"

#: command -> (the Python function, its name in the docs, {parameter: settings class it takes}).
TWINS = {
    "study": (pdsc.compare, "pdsc.compare", {}),
    "view": (pdsc.compare, "pdsc.compare", {}),
    "check": (pdsc.check, "pdsc.check", {}),
    "tune": (pdsc.tune, "pdsc.tune", {"execution": ExecutionModel, "objective": Objective, "space": SearchSpace,
                                      "config": settings.study_config}),
    "sweep": (run_sweep, "pdsc.experiments.sweep.driver.run_sweep", {}),
}

_VIEWER = "the viewer is an object in Python: viewer=pdsc.viz.viewer_scene(...), live=pdsc.viz.LiveDrawing(...)"
_SAVE = "Python saves a result when asked: Study.save(out_dir, figures=...)"
#: The options that have no keyword, and why.
NO_KEYWORD = {
    "study": {"--out": _SAVE, "--no-figures": _SAVE, "--quiet": "progress=False",
              "--contour-file": "a Contour in contours: pdsc.read_contour_csv(FILE)",
              "--kp": "gains={'Kp': ...}", "--kd": "gains={'Kd': ...}", "--ks": "gains={'Ks': ...}",
              "--b": "gains={'B': ...}",
              "--meshcat": _VIEWER, "--html": _VIEWER, "--realtime": _VIEWER, "--magnify": _VIEWER, "--host": _VIEWER},
    "view": {"--quiet": "progress=False", "--contour-file": "a Contour in contours: pdsc.read_contour_csv(FILE)",
             "--kp": "gains={'Kp': ...}", "--kd": "gains={'Kd': ...}", "--ks": "gains={'Ks': ...}",
             "--b": "gains={'B': ...}",
             "--meshcat": _VIEWER, "--realtime": _VIEWER, "--magnify": _VIEWER, "--host": _VIEWER, "--html": _VIEWER,
             "--no-serve": "the command's own: Python keeps its scene until scene.close()"},
    "check": {"--json": "the report as JSON: report.to_dict()"},
    "tune": {"--all": "the command's loop over the four controllers and contour kinds: call pdsc.tune per controller",
             "--all-rate": "with --all", "--executions": "with --all", "--report": "with --all",
             "--pareto": "objective='pareto' (with its front written by pdsc.experiments.tune.front)",
             "--no-figures": "Python writes a result when asked: result.write(folder, figures=...)",
             "--quiet": "progress=None",
             "--arm": "config=StudyConfig(urdf=...): the field of a configuration is urdf (a name or a file)"},
    "sweep": {"--params": "a listing: pdsc.experiments.sweep.spec.RunParams", "--quiet": "progress=None",
              "--engine": "the spec's base engine: SweepSpec.from_dict({..., 'base': {'engine': ...}})"},
}


def _long_options(parser):
    """(listed long option, action) of each option of ``parser``; hidden aliases and --help left out."""
    for action in parser._actions:
        if action.help == argparse.SUPPRESS or isinstance(action, argparse._HelpAction) or not action.option_strings:
            continue
        longs = [s for s in action.option_strings if s.startswith("--")]
        assert len(longs) == 1, f"{action.option_strings}: one listed long spelling (the others as hidden aliases)"
        yield longs[0], action


def _subparsers():
    (sub,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return sub.choices


def _keywords(command):
    """{keyword: how it is spelled in Python} of the command's twin."""
    function, _, nested = TWINS[command]
    spelled = {}
    for name, p in inspect.signature(function).parameters.items():
        if p.kind is p.VAR_KEYWORD:
            spelled.update({k: f"{k}=" for k in pdsc.api.OPTIONS})
        elif p.kind is not p.VAR_POSITIONAL:
            spelled[name] = f"{name}="
    for name, cls in nested.items():
        if cls is settings.study_config:
            inner = {k: f"{name}=study_config({k}=...)" for k in settings.KEYWORDS}
        else:
            inner = {f.name: f"{name}={cls.__name__}({f.name}=...)" for f in dataclasses.fields(cls)}
        spelled.update({k: v for k, v in inner.items() if k not in spelled})
    return spelled


def _name(option, action):
    name = option[2:].replace("-", "_")
    if isinstance(action, argparse._StoreFalseAction) or (name.startswith("no_") and action.nargs == 0):
        name = name[3:] if name.startswith("no_") else name
    return name


def table():
    """{command: [(option, keyword spelling or None, why not)]} of every command with a Python twin."""
    rows = {}
    parsers = _subparsers()
    for command in TWINS:
        keywords = _keywords(command)
        rows[command] = []
        for option, action in _long_options(parsers[command]):
            name = _name(option, action)
            reason = NO_KEYWORD[command].get(option)
            keyword = None if reason else keywords.get(name)
            if keyword is not None and name != option[2:].replace("-", "_"):      # a --no-x flag
                keyword += "False"
            rows[command].append((option, keyword, reason))
    return rows


def markdown() -> str:
    lines = []
    for command, rows in table().items():
        lines += [f"### `pdsc {command}` and `{TWINS[command][1]}`", "", "| option | keyword |", "|---|---|"]
        for option, keyword, reason in rows:
            lines.append(f"| `{option}` | " + (f"`{keyword}`" if keyword else f"none: {reason}") + " |")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def test_every_long_option_is_the_keyword_of_the_python_function():
    mismatched = [f"pdsc {c} {option}" for c, rows in table().items() for option, keyword, reason in rows
                  if keyword is None and reason is None]
    assert not mismatched, ("options whose name is no keyword of the Python twin (rename the option or the "
                            f"keyword, or list it in NO_KEYWORD with why): {', '.join(mismatched)}")


def test_the_list_of_options_without_a_keyword_holds_only_such_options():
    parsers = _subparsers()
    for command, reasons in NO_KEYWORD.items():
        options = dict(_long_options(parsers[command]))
        keywords = _keywords(command)
        for option in reasons:
            assert option in options, f"pdsc {command} has no option {option} (NO_KEYWORD is stale)"
            assert _name(option, options[option]) not in keywords, \
                f"pdsc {command} {option} is the keyword {_name(option, options[option])}: not an exception"


def test_the_check_can_fail():
    # A parser with an option that is no keyword of pdsc.compare is reported.
    parser = argparse.ArgumentParser()
    parser.add_argument("--v-minimum", type=float)
    parser.add_argument("--rtol", type=float)
    keywords = _keywords("study")
    names = [_name(o, a) for o, a in _long_options(parser)]
    assert [n in keywords for n in names] == [False, True]


def test_the_docs_page_holds_the_table():
    text = DOC.read_text()
    assert BEGIN in text and END in text, f"{DOC} lacks the table's markers"
    assert text.split(BEGIN)[1].split(END)[0].strip() == markdown().strip(), \
        f"{DOC} is out of date: run python tests/test_cli_keywords.py"


def test_hidden_aliases_parse_as_the_option_and_are_not_listed():
    parsers = _subparsers()
    for command, old, new, value in (("study", "--contour", "--contours", "zigzag"),
                                     ("study", "--controller", "--controllers", "PDSC"),
                                     ("study", "--task", "--task-kind", "position"),
                                     ("study", "--gains", "--gain-source", "rule"),
                                     ("study", "--urdf", "--arm", "ur5"), ("view", "--robot", "--arm", "ur5"),
                                     ("study", "--lock", "--locked-joints", "joint3"),
                                     ("check", "--samples", "--n-samples", "5"), ("check", "--dmdt", "--dmdt-method",
                                                                                  "central"),
                                     ("tune", "--trials", "--n-trials", "7"), ("tune", "--batch", "--batch-size", "3"),
                                     ("tune", "--noise", "--noise-sigma", "0.001"),
                                     ("tune", "--contour", "--contours", "circle")):
        base = ["--controller", "PDSC"] if command == "tune" else []
        a = build_parser().parse_args([command, *base, old, value])
        b = build_parser().parse_args([command, *base, new, value])
        assert vars(a) == vars(b), (command, old)
        help_text = parsers[command].format_help()
        assert re.search(rf"{re.escape(new)}\b", help_text) and not re.search(rf"{re.escape(old)}[ ,\]]", help_text), \
            (command, old)


@pytest.mark.parametrize("argv, keywords", [
    (["--rtol", "1e-7", "--atol", "1e-9", "--method", "BDF", "--engine", "python", "--rate", "500"],
     dict(rtol=1e-7, atol=1e-9, method="BDF", engine="python", rate=500.0)),
    (["--v-min", "0.02", "--elbow", "-1", "--ik-engine", "native", "--t-end", "0.5", "--hold", "0.1"],
     dict(v_min=0.02, elbow=-1, ik_engine="native", t_end=0.5, hold=0.1)),
    (["--scale", "0.5", "--max-scale", "0.8", "--task-kind", "position", "--origin", "0.1", "0", "0.2",
      "--plane-x", "1", "0", "0", "--plane-y", "0", "1", "1"],
     dict(scale=0.5, max_scale=0.8, task_kind="position", origin=(0.1, 0.0, 0.2), plane_x=(1, 0, 0),
          plane_y=(0, 1, 1))),
    (["--placement", "given", "--origin", "0.1", "0", "0.2", "--plane-x", "1", "0", "0", "--plane-y", "0", "0", "1"],
     dict(placement="given", origin=(0.1, 0.0, 0.2), plane_x=(1, 0, 0), plane_y=(0, 0, 1))),
    (["--gain-source", "rule", "--omega-n", "100", "--zeta", "2", "--max-static-error", "0", "--sync-gain", "5",
      "--ks-ratio", "0.1"], dict(gain_source="rule", omega_n=100.0, zeta=2.0, max_static_error=None, sync_gain=5.0,
                                 ks_ratio=0.1)),
    (["--no-friction", "--no-gravity", "--psc-coupling", "integral", "--pd-sampling", "time"],
     dict(friction=False, gravity=False, psc_coupling="integral", pd_sampling="time")),
    (["--friction-smoothing", "0.01", "--stribeck-form", "multiplier", "--reversal-blend", "0.01",
      "--no-merge-segments", "--lookup-margin", "1e-4"],
     dict(friction_smoothing=0.01, stribeck_form="multiplier", reversal_blend=0.01, merge_segments=False,
          lookup_margin=1e-4)),
])
def test_an_option_and_its_keyword_make_the_same_study(argv, keywords):
    from pdsc.cli.study import config_from_args
    args = build_parser().parse_args(["study", "--contours", "zigzag", "--controllers", "PDSC", "--jobs", "1", *argv])
    from_cli = config_from_args(args)
    from_python = pdsc.api._config(pdsc.load_robot(), ("zigzag",), ("PDSC",), keywords)
    default = StudyConfig(contours=("zigzag",), controllers=("PDSC",))
    assert from_cli != default                                   # the options changed something
    # The Python call names its arm's source and frame; the command line leaves them to the arm's default.
    assert from_cli == dataclasses.replace(from_python, urdf=None, ee_frame=None)


def test_a_keyword_sets_its_setting_in_a_run():
    r = pdsc.run("planar_3r", "zigzag", "PDSC", t_end=0.1, rtol=1e-7, v_min=0.03, omega_n=120.0)
    assert (r.config.solver.rtol, r.config.floor.v_min, r.config.gain_rule.omega_n) == (1e-7, 0.03, 120.0)
    with pytest.raises(PdscError, match=r"unknown option\(s\) v_minimum; choose from .*v_min"):
        pdsc.run("planar_3r", "zigzag", "PDSC", v_minimum=0.03)


def _write_doc():
    text = DOC.read_text()
    head, rest = text.split(BEGIN)
    _, tail = rest.split(END)
    DOC.write_text(f"{head}{BEGIN}\n\n{markdown()}\n{END}{tail}")


if __name__ == "__main__":
    _write_doc()
    sys.exit(0)
