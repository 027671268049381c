"""``pdsc study``: the paper's simulation study from one command."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from pdsc.motion.contours import PAPER_CONTOURS
from pdsc.control.laws import CONTROLLERS, MasterRateFloor
from pdsc.errors import PdscError
from pdsc.model.friction import StribeckFriction
from pdsc.model.kinematics import IK_ENGINES, TASKS
from pdsc.motion.placement.search import PlacementSearch
from pdsc import plotting
from pdsc.util.extras import require_extra
from pdsc.util.folder import OutputFolder
from pdsc.util.progress import add_quiet_argument, progress_bar, study_callback
from pdsc.sim.engine import ENGINES, SolverOptions
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.settings import DEFAULT_TUNED, KEYWORDS, study_config
from pdsc.motion.trajectory import IKOptions
from pdsc.control.gain_rule import GAIN_NAMES, GainRule
from pdsc.cli._args import (alias, creatable_dir, existing_file, finite_float, master_joint, nonnegative_float,
                            positive_float, positive_int)
from pdsc.cli._viewer import add_viewer_arguments, close_viewer, export_viewer, viewer

__all__ = [
    "EXIT_CODES",
    "register",
    "add_run_arguments",
    "add_arm_arguments",
    "add_arm_argument",
    "study_contours",
    "DEFAULT_TUNED",
    "gain_source",
    "config_from_args",
    "run",
]


EXIT_CODES = """exit status:
  0  every contour placed and every run finished
  1  a run diverged or stalled (its error is printed; the results are written)
  2  an error: bad input, no contour could be placed, or (with --strict) one could not
  3  some contours were skipped because no placement fits them (a short report is
     printed, the full one is in metadata.json, "skipped"); the others ran and finished"""


def register(sub):
    p = sub.add_parser("study", help="run the paper's simulation study (contours x controllers) and write its results",
                       description="Run the contours x controllers of Ouyang & Pano (2014), Sec. 5, print one table "
                                   "per contour and write summary.csv, metadata.json, stability.json, figures/ and "
                                   "runs/ to --out.",
                       epilog=EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=creatable_dir, default="results/study", help="output folder (default: results/study)")
    p.add_argument("--jobs", type=positive_int, default=2, help="local worker processes (default 2; 1 with --meshcat)")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--strict", action="store_true",
                   help="stop at the first contour that no placement fits (default: skip it, run the others, exit 3)")
    add_quiet_argument(p)
    add_run_arguments(p, list(PAPER_CONTOURS))
    add_viewer_arguments(p)
    add_arm_arguments(p)
    p.set_defaults(func=run, default_contours=list(PAPER_CONTOURS))


def add_arm_argument(p):
    """``--arm NAME_OR_URDF`` (also ``--urdf``, ``--robot``) and ``--locked-joints`` (also ``--lock``)."""
    alias(p, p.add_argument("--arm", default=None, metavar="NAME_OR_URDF",
                            help="URDF file or registry name (ur5, panda, planar_<N>r, ...; default: the bundled "
                                 "3R arm)"), "--urdf", "--robot")
    alias(p, p.add_argument("--locked-joints", nargs="+", default=[], metavar="JOINT",
                            help="joints of the URDF locked at their neutral angle (e.g. a gripper's); also --lock"),
          "--lock")


def study_contours(args, default):
    """The contours of ``--contour`` and ``--contour-file`` (default ``default``): names and Contours."""
    from pdsc.motion.contours import read_contour_csv
    names = args.contours if args.contours is not None else ([] if args.contour_file else list(default))
    return tuple(names) + tuple(read_contour_csv(f) for f in args.contour_file)


def add_run_arguments(p, contours):
    """Which runs, on which arm, with which readings and solver; shared with ``pdsc view``."""
    alias(p, p.add_argument("--contours", nargs="+", choices=list(PAPER_CONTOURS), default=None,
                            help=f"the paper's contours to run (default: {' '.join(contours)}, or none with "
                                 "--contour-file; also --contour)"), "--contour")
    p.add_argument("--contour-file", nargs="+", type=existing_file, default=[], metavar="CSV",
                   help="a contour of your own: waypoints x,y or x,y,phi in the contour plane (m, rad), optionally "
                        "a duration column (s per segment, on the row it ends at)")
    alias(p, p.add_argument("--controllers", nargs="+", choices=list(CONTROLLERS), default=list(CONTROLLERS),
                            help="controllers to run (default: all four; also --controller)"), "--controller")
    add_arm_argument(p)
    p.add_argument("--ee-frame", default=None)
    p.add_argument("--master", type=master_joint, default=0, help="master joint: index (0-based) or name")
    p.add_argument("--engine", default=SolverOptions.engine, choices=list(ENGINES),
                   help="closed-loop engine: the compiled loop (native) or the scipy reference loop (python)")
    p.add_argument("--method", default="Radau", choices=["Radau", "BDF", "LSODA"],
                   help="scipy solver of the python engine (another than Radau runs on the python engine)")
    p.add_argument("--rtol", type=positive_float, default=SolverOptions.rtol)
    p.add_argument("--atol", type=positive_float, default=SolverOptions.atol)
    p.add_argument("--v-min", type=positive_float, default=MasterRateFloor.v_min,
                   help="floor of the master's progress rate in the relative derivative (rad/s)")
    p.add_argument("--psc-coupling", default="proportional", choices=["proportional", "integral"])
    p.add_argument("--elbow", type=int, default=1, choices=[1, -1], help="elbow branch: +1 (q2 >= 0) or -1")
    p.add_argument("--ik-engine", default=IKOptions.engine, choices=list(IK_ENGINES),
                   help="where the joint paths' DLS IK runs: python (default) or the compiled steps (native: "
                        "faster, equal to about 1e-14 rad, not bit for bit)")
    p.add_argument("--pd-sampling", default="master", choices=["master", "time"])
    p.add_argument("--lookup-margin", type=positive_float, default=StudyConfig.lookup_margin,
                   help="width of the smooth saturation of the master lookup beyond a segment's range (rad)")
    p.add_argument("--no-merge-segments", dest="merge_segments", action="store_false",
                   help="one position-domain segment per contour segment (default: merge same-direction ones)")
    p.add_argument("--reversal-blend", type=nonnegative_float, default=StudyConfig.reversal_blend,
                   help="duration (s) of the lookup's hand-over between segments at a master reversal; 0: at the instant")
    p.add_argument("--friction-smoothing", type=positive_float, default=StribeckFriction.v_smooth,
                   help="v_smooth of the friction's tanh(qd / v_smooth) sign (rad/s)")
    p.add_argument("--stribeck-form", default=StribeckFriction.stribeck_form, choices=["velocity", "multiplier"],
                   help="f_t of Eq. (42) as the Stribeck velocity (|qd| / f_t) or as a multiplier (f_t |qd|)")
    p.add_argument("--no-friction", dest="friction", action="store_false", help="diagnostic: a plant without friction")
    p.add_argument("--no-gravity", dest="gravity", action="store_false", help="diagnostic: a plant without gravity")
    p.add_argument("--t-end", type=positive_float, default=None,
                   help="cut every run at this time (a shortened study; past the contour's end only with --hold)")
    p.add_argument("--hold", type=nonnegative_float, default=0.0, metavar="SECONDS",
                   help="hold each contour's end for SECONDS after it (default 0: runs end with the contour)")
    p.add_argument("--rate", type=positive_float, default=None, metavar="HZ",
                   help="run the controller sampled at HZ behind a zero-order hold (default: continuous time)")


def add_arm_arguments(p):
    """Task, placement and gain options, shared with ``pdsc view``."""
    place = p.add_argument_group("task and contour placement (pdsc.motion.placement.search)")
    alias(place, place.add_argument(
        "--task-kind", choices=TASKS, default=None,
        help="end-effector coordinates the contour prescribes (default: planar for a planar arm with >= 3 joints, "
             "planar_position with 2, pose for a spatial arm with >= 6, else position; also --task)"), "--task")
    place.add_argument("--placement", choices=["auto", "given"], default="auto",
                       help="auto: search the largest scale and a position that pass every check (the paper's "
                            "placement on the paper's arm); given: the plane of --origin/--plane-x/--plane-y as is")
    place.add_argument("--origin", type=finite_float, nargs=3, metavar=("X", "Y", "Z"), default=None,
                       help="origin of the contour's plane (m, world)")
    place.add_argument("--plane-x", type=finite_float, nargs=3, metavar=("X", "Y", "Z"), default=None,
                       help="direction of the contour's x axis in the world")
    place.add_argument("--plane-y", type=finite_float, nargs=3, metavar=("X", "Y", "Z"), default=None,
                       help="direction of the contour's y axis in the world (made orthogonal to --plane-x)")
    place.add_argument("--scale", type=positive_float, default=None, help="fixed contour scale (about its centre)")
    place.add_argument("--max-scale", type=positive_float, default=PlacementSearch.max_scale)
    place.add_argument("--min-scale", type=positive_float, default=PlacementSearch.min_scale)
    place.add_argument("--duration-power", type=finite_float, default=PlacementSearch.duration_power,
                       help="segment durations scale as scale**P (0 keeps them, 1 keeps the speeds)")
    gains = p.add_argument_group("gains (pdsc.control.gain_rule)")
    alias(gains, gains.add_argument(
        "--gain-source", type=gain_source, default="auto", metavar="SOURCE",
        help="auto: the paper's on the paper's arm, the inertia rule on any other; paper; rule; tuned[:FILE]: per "
             f"controller, from a file of pdsc tune (default {DEFAULT_TUNED}); also --gains"), "--gains")
    gains.add_argument("--omega-n", type=positive_float, default=GainRule.omega_n, help="rule: natural frequency (rad/s)")
    gains.add_argument("--zeta", type=positive_float, default=GainRule.zeta, help="rule: damping ratio")
    gains.add_argument("--max-static-error", type=nonnegative_float, default=GainRule.max_static_error,
                       help="rule: static error under gravity + friction (rad); 0 turns the floor off")
    gains.add_argument("--sync-gain", type=nonnegative_float, default=None, help="rule: B of every joint")
    gains.add_argument("--ks-ratio", type=nonnegative_float, default=None, help="rule: Ks / Kp")
    for name in ("Kp", "Kd", "Ks", "B"):
        # The PD gains must be > 0; Ks and B may be 0 (no coupling), as in pdsc.control.laws.Gains.
        gains.add_argument(f"--{name.lower()}", dest=f"override_{name}", nargs="+", default=None, metavar="V",
                           type=positive_float if name in ("Kp", "Kd") else nonnegative_float,
                           help=f"override {name}: one value for every joint or one per joint")


def gain_source(text):
    """``--gain-source``: auto, paper, rule, tuned or tuned:FILE."""
    if text in ("auto", "paper", "rule", "tuned") or text.startswith("tuned:"):
        if text == "tuned:":
            raise argparse.ArgumentTypeError("tuned: needs a file after the colon (or plain 'tuned')")
        return text
    raise argparse.ArgumentTypeError(f"{text!r}: choose auto, paper, rule, tuned or tuned:FILE")


def config_from_args(args):
    """The study of the options: each passed to :func:`pdsc.experiments.settings.study_config` under its
    keyword (the option's ``dest``), as :func:`pdsc.run` passes its keywords."""
    options = {name: getattr(args, name) for name in KEYWORDS if hasattr(args, name)}
    options.update(
        contours=study_contours(args, getattr(args, "default_contours", PAPER_CONTOURS)),
        controllers=tuple(args.controllers), urdf=args.arm, locked_joints=tuple(args.locked_joints),
        gain_overrides={name: getattr(args, f"override_{name}") for name in GAIN_NAMES
                        if getattr(args, f"override_{name}") is not None} or None)
    return study_config(**options)


def _describe_setup(results) -> str:
    """Placement and gains of each contour, one line each."""
    lines = ["\nplacement and gains per contour:"]
    for case in {c.contour: c for c in results}.values():
        p, g = case.placement.to_dict(), case.gain_info
        normal = np.asarray(p["rotation"])[:, 2]
        lines.append(f"  {case.contour:<12} {p['mode']} placement, {p['task']} task, scale {p['scale']:.4f}, "
                     f"origin {np.round(p['origin'], 4).tolist()}, normal {np.round(normal, 4).tolist()}; "
                     f"gains: {g['source']}, Kp {np.round(g['gains']['Kp'], 1).tolist()}")
    return "\n".join(lines)


def _stability_table(entries) -> str:
    """The theorem along each PDSC run of this study (its stability.json entries): conditions and Eq. (39) vs measured."""
    if not entries:
        return ""
    lines = ["\nstability theorem along the PDSC runs (stability.json; K = k I suggested; "
             "errors over samples with |qd_m| >= 0.1 rad/s):",
             f"{'contour':<12} {'K':>8} {'conditions holding everywhere':<30} {'max|e_s|':>9} {'bound':>8} "
             f"{'max|de_s|':>9} {'bound':>8}   (de_s = e_s', the relative derivative error)"]
    for e in entries:
        conds = e["conditions_along_desired"]["conditions"]
        held = ",".join(c["key"] for c in conds if c["holds"] and c["key"].startswith("C")) or "none"
        r = e["along_run"]

        def f(v):
            return "inf" if v is None else f"{v:.2e}"
        lines.append(f"{e['contour']:<12} {e['K']:8.4g} {held:<30} {f(r['max_e_norm']):>9} "
                     f"{f(r['bound_e_uniform']):>8} {f(r['max_de_norm']):>9} {f(r['bound_de_uniform']):>8}")
    return "\n".join(lines)


def run(args):
    from pdsc.experiments.config import contour_label
    from pdsc.experiments.outputs import format_tables, stability_entries
    if args.meshcat or args.html:  # before the output folder is made
        require_extra("viewer", "meshcat", feature="the Meshcat viewer")
    config = config_from_args(args)
    robot = config.load_robot()
    n = len(config.contours) * len(config.controllers)
    out = Path(args.out)
    args.outputs_written = False
    scene = None
    try:
        with OutputFolder(out, "pdsc study") as folder:
            print(f"pdsc study: {n} runs ({', '.join(map(contour_label, config.contours))} x "
                  f"{', '.join(config.controllers)}), {config.jobs} worker(s); writing to {args.out}", flush=True)
            t0 = time.perf_counter()
            scene, observers_for = viewer(args)
            results = _run_and_write(args, config, folder, observers_for, robot)
            export_viewer(args, scene)
        args.outputs_written = True
        # Printed once every file is written (a closed stdout then loses nothing), from this run's results.
        if results:
            print(format_tables(results, robot.joint_names))
            print(_describe_setup(results))
        if results.skipped:
            print("\n" + results.skipped_table())
        if not results:
            raise PdscError(f"no contour could be placed on {config.urdf} (report above; --strict shows the first "
                            f"in full); metadata.json is in {out}/")
        entries = stability_entries(results)
        print(_stability_table(entries))
        print(f"\nwall time {time.perf_counter() - t0:.1f} s; results in {out}/ (summary.csv, metadata.json, "
              f"{'stability.json, ' if entries else ''}figures/, runs/)", flush=True)
    finally:
        close_viewer(args, scene, export=False)
    if any(c.error for c in results):
        return 1
    return 3 if results.skipped else 0


def _run_and_write(args, config, folder, observers_for, robot):
    """The study's runs on ``robot``, and every file of it written into ``folder`` (the runs' logs and
    figures by the processes that made them, the provenance in metadata.json); returns the results."""
    from pdsc.experiments.case import run_file
    from pdsc.experiments.config import contour_label
    from pdsc.experiments.outputs import write_outputs
    from pdsc.experiments.provenance import command_line, provenance
    from pdsc.experiments.study import run_study
    out = folder.root
    # Listed before the workers write them: a study killed meanwhile leaves them listed. So
    # are the figures each contour may have (the stability figure only when PDSC is analysed).
    folder.record(*(f"runs/{run_file(contour_label(c), k)}" for c in config.contours for k in config.controllers))
    if not args.no_figures:
        folder.record(*(f"figures/{plotting.figure_name(contour_label(c), kind)}" for c in config.contours
                        for kind in ("stability", *plotting.STUDY_FIGURES)))
    folder.checkpoint()
    with progress_bar(len(config.contours) * len(config.controllers), "pdsc study", enabled=not args.quiet) as bar:
        # Figures are drawn as each contour's runs finish (in the workers, when there are some).
        # So are the runs' logs, each in the process that ran it.
        results = run_study(config, study_callback(bar), observers_for, robot=robot,
                            figures_dir=None if args.no_figures else out / "figures", runs_dir=out / "runs")
    folder.written.clear()
    folder.record(*(f"runs/{run_file(c.contour, c.controller)}" for c in results))
    if not args.no_figures:
        folder.record(*(f"figures/{name}" for name in plotting.figure_names(results)))
    write_outputs(config, results, out, figures=False, runs=False, folder=folder,
                  provenance=provenance(robot, command_line()), robot=robot)
    return results
