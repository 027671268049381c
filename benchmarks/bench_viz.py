"""Overhead of drawing a run live in Meshcat.

A stand-in simulation logs the bundled arm's joint sweep at 1 kHz in chunks (as
the integrator's steps deliver them) and spends a fixed wall time per simulated
second; the same run goes once bare and once with a :class:`MeshcatTrace`
observing it (default :class:`LiveDrawing`: at most 20 redraws per wall
second). Printed: wall times, the slowdown ratio, redraws, and the cost of one
redraw and of ``on_finish`` (the full redraw and replay animation), for several
simulation speeds. The redraw rate is bounded per wall second, so the ratio
hardly depends on the speed of the simulation; its target is under 1.2.

Run: ``python benchmarks/bench_viz.py [--duration 10] [--chunk 10]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pdsc.robot import load_robot
from pdsc.viz import LiveDrawing, MeshcatScene, MeshcatTrace


def sweep(duration):
    t = np.linspace(0.0, duration, int(round(duration * 1000)) + 1)
    s = 0.5 * (1.0 - np.cos(np.pi * t / duration))
    theta = np.array([-0.3, 1.8, 0.6]) + np.outer(s, [1.2, -1.2, 1.0])
    return t, theta


def spin(seconds):
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def run(t, theta, chunk, wall_per_sim_s, observer=None, robot=None):
    """Wall time of a stand-in simulation, with the observer's callbacks if given."""
    desired = np.column_stack([np.linspace(0.5, 0.9, 50), np.zeros(50), np.linspace(0.1, 0.4, 50)])
    start = time.perf_counter()
    if observer is not None:
        observer.on_start(robot, desired, "bench")
    for i in range(0, len(t), chunk):
        j = min(i + chunk, len(t))
        spin((t[j - 1] - t[i] + 0.001) * wall_per_sim_s)
        if observer is not None:
            observer.on_log(t[i:j], theta[i:j])
    finish = time.perf_counter()
    if observer is not None:
        observer.on_finish(t, theta)
    end = time.perf_counter()
    return end - start, end - finish


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="simulated seconds (default 5)")
    parser.add_argument("--chunk", type=int, default=10, help="samples per on_log call (default 10)")
    args = parser.parse_args(argv)
    robot = load_robot()
    t, theta = sweep(args.duration)
    print(f"{args.duration:g} s simulated, {len(t)} samples, {args.chunk} per on_log call")
    print(f"{'wall/sim s':>10} {'bare (s)':>9} {'live (s)':>9} {'ratio':>6} {'redraws':>8} "
          f"{'ms/redraw':>10} {'finish (s)':>10}")
    with MeshcatScene() as scene:
        for wall_per_sim_s in (0.2, 0.5, 1.0):
            bare, _ = run(t, theta, args.chunk, wall_per_sim_s)
            observer = MeshcatTrace(scene, LiveDrawing())
            live, finish = run(t, theta, args.chunk, wall_per_sim_s, observer, robot)
            redraws = observer.redraws
            per_redraw = (live - finish - bare) / max(redraws, 1)
            print(f"{wall_per_sim_s:>10.1f} {bare:>9.3f} {live:>9.3f} {live / bare:>6.3f} {redraws:>8d} "
                  f"{1000 * per_redraw:>10.2f} {finish:>10.3f}")


if __name__ == "__main__":
    main()
