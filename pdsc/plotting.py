"""Figures of the study (matplotlib, written as PNG).

Per contour: joint tracking errors, synchronization errors and the contour
error over time for every controller, and the desired against the actual
end-effector path with the error amplified (like the paper's Fig. 14).
"""

from __future__ import annotations

from pathlib import Path


COLORS = {"TDC-PD": "tab:blue", "PSC": "tab:orange", "PDC-PD": "tab:green", "PDSC": "tab:red"}

#: Factor by which the path figures (and, by default, the Meshcat viewer) magnify the
#: distance of the actual path from the desired contour.
MAGNIFICATION = 50.0


def _figure(**kwargs):
    # A bare Figure, not pyplot's: no backend is switched (a Jupyter kernel keeps its
    # inline backend) and nothing is left registered with pyplot after saving.
    from matplotlib.figure import Figure
    return Figure(**kwargs)


def error_figure(cases, quantity, title):
    """One subplot per joint (or one for the contour error), one line per controller.

    Controllers whose errors cover different joints (PSC's synchronization errors
    span all joints, the position-domain ones the slaves) share the subplots by joint.
    """
    series = [getattr(c.metrics, quantity) for c in cases]
    joints = list(dict.fromkeys(j for s in series for j in s.joints))
    fig = _figure(figsize=(8, 2.2 * len(joints) + 0.6))
    axes = fig.subplots(len(joints), 1, sharex=True, squeeze=False)
    for c, s in zip(cases, series):
        for i, j in enumerate(s.joints):
            axes[joints.index(j), 0].plot(c.metrics.t, s.values[:, i], lw=0.8, color=COLORS.get(c.controller),
                                          label=c.controller)
    unit = "m" if quantity == "contour_error" else "rad"
    for i, j in enumerate(joints):
        axes[i, 0].set_ylabel(f"{'joint ' + str(j) if j else 'distance'} [{unit}]")
        axes[i, 0].grid(alpha=0.3)
        axes[i, 0].legend(loc="upper right", fontsize=7, ncol=len(cases))
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def path_figure(cases, contour, amplification=MAGNIFICATION, ax=None):
    """Desired path and each controller's actual path, with the error scaled by ``amplification``.

    Drawn into ``ax`` if given (the figure is then ``ax.figure``), else into a new figure.
    """
    if ax is None:
        ax = _figure(figsize=(6, 6)).subplots()
    fig = ax.figure
    path = contour.sample_path()
    ax.plot(path[:, 0], path[:, 1], "k-", lw=1.5, label="desired")
    for c in cases:
        actual = c.metrics.ee_plane
        near = contour.project(actual)
        amplified = near + amplification * (actual - near)
        ax.plot(amplified[:, 0], amplified[:, 1], lw=0.9, color=COLORS.get(c.controller), label=c.controller)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{contour.name}: actual paths, error x{amplification:g}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def study_figures(results, config, out_dir):
    """Write the figures of every contour of a study to ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name in dict.fromkeys(c.contour for c in results):
        cases = [c for c in results if c.contour == name and c.metrics is not None]
        if not cases:
            continue
        figs = {
            "tracking": error_figure(cases, "tracking_error", f"{name}: joint tracking errors"),
            "sync": error_figure(cases, "sync_error", f"{name}: synchronization errors"),
            "contour_error": error_figure(cases, "contour_error", f"{name}: contour error"),
            "path": path_figure(cases, cases[0].geometry),
        }
        for kind, fig in figs.items():
            p = out / f"{name}_{kind}.png"
            fig.savefig(p, dpi=110)
            written.append(p)
    return written

