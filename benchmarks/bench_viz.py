"""Overhead of the live Meshcat viewer on a study run.

The same study (default: the zigzag, its four controllers, serial) runs bare and
with :func:`pdsc.viz.study_observers` drawing every run live (default
:class:`pdsc.viz.LiveDrawing`: at most 20 redraws per wall second, the whole
trace redrawn when a run ends), alternately ``--repeat`` times; the fastest
wall time of each is kept. Printed: per run and in total, the wall times, the
slowdown ratio (target: under 1.2) and the live redraws; then the one-off cost
of loading the replay animation and exporting the static HTML at the end.

Run: ``.venv/bin/python benchmarks/bench_viz.py [--contour zigzag circle] [--repeat 2]``.
"""

from __future__ import annotations

import argparse
import time

from pdsc.motion.contours import PAPER_CONTOURS
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.study import run_study
from pdsc.viz import MeshcatScene, MeshcatTrace, study_observers
from results import save, table


def timed_study(config, observers_for=None):
    t0 = time.perf_counter()
    cases = run_study(config, observers_for=observers_for, stability=False)
    return time.perf_counter() - t0, cases


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--contour", nargs="+", choices=list(PAPER_CONTOURS), default=["zigzag"])
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args(argv)
    config = StudyConfig(contours=tuple(args.contour), jobs=1)
    bare, live = None, None
    with MeshcatScene() as scene:
        redraws = {}

        def observers_for(contour, controller):
            (trace,) = inner(contour, controller)
            redraws[(contour, controller)] = trace
            return [trace]

        _, inner = study_observers(scene, stream=open("/dev/null", "w"))
        for _ in range(args.repeat):
            b = timed_study(config)
            lv = timed_study(config, observers_for)
            bare = b if bare is None or b[0] < bare[0] else bare
            live = lv if live is None or lv[0] < live[0] else live
        t0 = time.perf_counter()
        scene.replay(play=False)
        replay = time.perf_counter() - t0
        t0 = time.perf_counter()
        size = len(scene.static_html())
        export = time.perf_counter() - t0

    print(f"{'contour':<12} {'controller':<8} {'bare (s)':>9} {'live (s)':>9} {'ratio':>6} {'redraws':>8}")
    for b, lv in zip(bare[1], live[1]):
        trace: MeshcatTrace = redraws[(lv.contour, lv.controller)]
        print(f"{b.contour:<12} {b.controller:<8} {b.wall_time:9.3f} {lv.wall_time:9.3f} "
              f"{lv.wall_time / b.wall_time:6.3f} {trace.redraws:8d}")
    print(f"{'study':<21} {bare[0]:9.3f} {live[0]:9.3f} {live[0] / bare[0]:6.3f}   (fastest of {args.repeat})")
    print(f"at the end: replay animation loaded in {replay:.3f} s, static HTML ({size / 1e6:.1f} MB) "
          f"in {export:.3f} s")
    rows = [(b.contour, b.controller, b.wall_time, lv.wall_time, lv.wall_time / b.wall_time,
             redraws[(lv.contour, lv.controller)].redraws) for b, lv in zip(bare[1], live[1])]
    rows.append(("study", "", bare[0], live[0], live[0] / bare[0], ""))
    save("bench_viz", "Overhead of the live viewer on a study", [
        table(["contour", "controller", "bare [s]", "live [s]", "ratio", "redraws"], rows,
              f"fastest of {args.repeat}; replay loaded in {replay:.3f} s, static HTML ({size / 1e6:.1f} MB) "
              f"in {export:.3f} s")], argv=None if argv is None else ["bench_viz.py", *argv])


if __name__ == "__main__":
    main()
