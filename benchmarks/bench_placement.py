"""The cost of placing each paper contour on an arm (:func:`pdsc.motion.placement.search.place_contour`).

Run: ``.venv/bin/python benchmarks/bench_placement.py [--arms ur5 panda] [--contours ...]
[--screen-engines native python]``.
Printed per arm and contour: the CPU time of this process and the wall time of
the search, the candidates it checked, the scale found (or "none" and the check
that stopped the closest candidate). CPU time is printed beside wall time
because on a shared machine the wall time mostly measures the other work;
with ``--extend-off`` the extended search (``PlacementSearch.extend``) is off,
which changes nothing for contours that the first pass places. ``--screen-engines``: the IK
engines on which the search screens its candidates (``PlacementSearch.screen_engine``), each
contour placed once per engine, one after the other, so that their times stand side by side.
"""

import argparse
import time
from dataclasses import replace

from pdsc.motion.contours import PAPER_CONTOURS, paper_contour
from pdsc.errors import PlacementError
from pdsc.model.kinematics import IK_ENGINES
from pdsc.motion.placement.search import PlacementSearch
from pdsc.model.robot import load_robot
from pdsc.experiments.config import StudyConfig
from results import save, table


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--arms", nargs="+", default=["ur5", "ur10", "panda", "so100"])
    ap.add_argument("--contours", nargs="+", default=list(PAPER_CONTOURS))
    ap.add_argument("--extend-off", action="store_true", help="no extended search")
    ap.add_argument("--screen-engines", nargs="+", default=[PlacementSearch.screen_engine], choices=IK_ENGINES)
    args = ap.parse_args()
    print(f"{'arm':<10} {'contour':<12} {'screen':<7} {'cpu s':>7} {'wall s':>7} {'candidates':>10}  result")
    rows = []
    for arm in args.arms:
        config = StudyConfig(urdf=arm)
        if args.extend_off:
            config = replace(config, placement_search=replace(config.placement_search, extend=False))
        robot = load_robot(arm)
        for c in args.contours:
            for engine in args.screen_engines:
                screened = replace(config, placement_search=replace(config.placement_search, screen_engine=engine))
                t0, c0 = time.perf_counter(), time.process_time()
                try:
                    placed = screened.place(robot, paper_contour(c))
                    result, n = f"scale {placed.scale:.3g}", placed.candidates
                except PlacementError as exc:
                    result, n = f"none ({(exc.closest or exc.failures)[0]['reason']})", exc.candidates
                cpu, wall = time.process_time() - c0, time.perf_counter() - t0
                rows.append((arm, c, engine, cpu, wall, n, result))
                print(f"{arm:<10} {c:<12} {engine:<7} {cpu:7.2f} {wall:7.2f} {n:>10}  {result}", flush=True)
    save("bench_placement", "The placement search per arm and contour", [
        table(["arm", "contour", "screened on", "CPU [s]", "wall [s]", "candidates", "result"], rows,
              "extended search off" if args.extend_off else "")])


if __name__ == "__main__":
    main()
