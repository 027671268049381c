"""The study's figures drawn into reused figures (pdsc.plotting.FigureCache): pixel for pixel the
figures drawn afresh, and every margin wide enough for what it holds."""

import io

import numpy as np
import pytest

from pdsc import plotting
from pdsc.plotting import FigureCache, error_figure, path_figure, save_png
from pdsc.plotting import stability_axes
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.study import run_study


@pytest.fixture(scope="module")
def cases():
    # Two contours whose errors differ in size and sign, so that the second drawing into a
    # reused figure must rescale its axes, relabel its ticks and move its legends.
    config = StudyConfig(contours=("zigzag", "circle"), controllers=("TDC-PD", "PSC", "PDSC"), t_end=0.4)
    results = run_study(config)
    return {name: [c for c in results if c.contour == name] for name in config.contours}


def pixels(fig):
    import matplotlib.image as mpimg
    buf = io.BytesIO()
    save_png(fig, buf)
    buf.seek(0)
    return mpimg.imread(buf, format="png")


DRAWINGS = {
    "tracking": (lambda cs, fig: error_figure(cs, "tracking_error", "t", fig),
                 lambda cs: plotting._error_axes(len(plotting._error_joints(cs, "tracking_error")))),
    "contour_error": (lambda cs, fig: error_figure(cs, "contour_error", "c", fig), lambda cs: plotting._error_axes(1)),
    "path": (lambda cs, fig: path_figure(cs, cs[0].geometry, ax=fig.axes[0]), lambda cs: plotting._path_axes()),
    "stability": (lambda cs, fig: next(c for c in cs if c.stability).stability["run"].plot("s", fig=fig),
                  lambda cs: stability_axes(pyplot=False)),
}


@pytest.mark.parametrize("kind", sorted(DRAWINGS))
def test_a_reused_figure_is_the_fresh_figure(cases, kind):
    draw, make = DRAWINGS[kind]
    cache = FigureCache()
    first = draw(cases["zigzag"], cache.figure(kind, lambda: make(cases["zigzag"])))
    pixels(first)
    reused = draw(cases["circle"], cache.figure(kind, lambda: make(cases["circle"])))
    assert reused is first
    fresh = draw(cases["circle"], make(cases["circle"]))
    a, b = pixels(reused), pixels(fresh)
    assert a.shape == b.shape
    assert np.array_equal(a, b), f"{np.mean(np.any(a != b, axis=2)):.2%} of the pixels differ"
    # The comparison can fail: the zigzag's drawing differs from the circle's.
    assert not np.array_equal(pixels(draw(cases["zigzag"], make(cases["zigzag"]))), b)


#: The key under which pdsc.plotting.warm_up builds each figure, for the 3-joint arm.
WARM_KEYS = {"tracking": ("errors", 3), "contour_error": ("errors", 1), "path": "path", "stability": "stability"}


@pytest.mark.parametrize("kind", sorted(DRAWINGS))
def test_a_warmed_up_figure_is_the_fresh_figure(cases, kind):
    """What warm_up builds and draws empty is then drawn into as a fresh figure would be."""
    draw, make = DRAWINGS[kind]
    cache = FigureCache()
    plotting.warm_up(3, cache)
    warmed = cache.figure(WARM_KEYS[kind], lambda: pytest.fail("warm_up did not build this figure"))
    a = pixels(draw(cases["circle"], warmed))
    b = pixels(draw(cases["circle"], make(cases["circle"])))
    assert np.array_equal(a, b), f"{np.mean(np.any(a != b, axis=2)):.2%} of the pixels differ"


@pytest.mark.parametrize("kind", sorted(DRAWINGS))
def test_fixed_margins_hold_every_label(cases, kind):
    """No tick label, axis label, title or legend reaches beyond the figure: the fixed margins
    replace tight_layout, which would have made room."""
    draw, make = DRAWINGS[kind]
    for cs in cases.values():
        fig = draw(cs, make(cs))
        fig.set_dpi(plotting.DPI)
        renderer = fig.canvas.get_renderer() if hasattr(fig.canvas, "get_renderer") else None
        if renderer is None:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            renderer = FigureCanvasAgg(fig).get_renderer()
        box = fig.bbox
        for ax in fig.axes:
            tight = ax.get_tightbbox(renderer)
            assert tight.x0 >= box.x0 - 0.5 and tight.y0 >= box.y0 - 0.5, (kind, tight, box)
            assert tight.x1 <= box.x1 + 0.5 and tight.y1 <= box.y1 + 0.5, (kind, tight, box)


def test_the_path_figure_draws_from_the_metrics_nearest_points(cases):
    """The nearest points kept by the metrics are the contour's projection of the measured path,
    so the path figure need not search them again."""
    for cs in cases.values():
        for c in cs:
            np.testing.assert_array_equal(c.metrics.ee_nearest, c.geometry.project(c.metrics.ee_plane))


@pytest.mark.parametrize("kind", sorted(DRAWINGS))
def test_the_png_writer_writes_the_file_save_png_writes(cases, kind, tmp_path):
    """Drawn here, encoded in the writer's thread: byte for byte save_png's PNG, also for a
    figure whose resolution is not the study's (the writer draws at DPI and leaves it as it was)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    draw, make = DRAWINGS[kind]
    fig = draw(cases["circle"], make(cases["circle"]))
    FigureCanvasAgg(fig)  # as the study's figures (FigureCache): else the writer leaves it to savefig
    fig.set_dpi(72)
    with plotting.PngWriter() as writer:
        written = save_png(fig, tmp_path / "threaded.png", writer)
        # drawn into again at once: the file holds what was drawn when it was saved
        draw(cases["zigzag"], plotting.clear_data(fig))
    assert fig.dpi == 72
    draw(cases["circle"], plotting.clear_data(fig))
    save_png(fig, tmp_path / "direct.png")
    assert written == tmp_path / "threaded.png"
    assert (tmp_path / "threaded.png").read_bytes() == (tmp_path / "direct.png").read_bytes()


def test_the_png_writer_raises_a_failed_write(cases, tmp_path):
    draw, make = DRAWINGS["contour_error"]
    fig = draw(cases["circle"], FigureCache().figure("contour_error", lambda: make(cases["circle"])))
    writer = plotting.PngWriter()
    save_png(fig, tmp_path / "missing" / "folder" / "x.png", writer)
    with pytest.raises(FileNotFoundError):
        writer.close()


def test_an_axis_works_out_its_ticks_once_per_drawing(cases, monkeypatch):
    """The caching canvas's drawing evaluates each axis's ticks once; matplotlib's own, several times."""
    from matplotlib.axis import Axis
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    calls = {}
    original = Axis._update_ticks

    def counted(self):
        calls[id(self)] = calls.get(id(self), 0) + 1
        return original(self)

    monkeypatch.setattr(Axis, "_update_ticks", counted)
    draw, make = DRAWINGS["tracking"]
    fig = draw(cases["circle"], FigureCache().figure("tracking", lambda: make(cases["circle"])))
    axes = [a for ax in fig.axes for a in (ax.xaxis, ax.yaxis)]
    fig.canvas.draw()
    assert sorted(calls) == sorted(id(a) for a in axes) and set(calls.values()) == {1}, calls
    calls.clear()
    FigureCanvasAgg(fig).draw()
    assert max(calls.values()) > 1  # what the caching canvas saves


def test_the_caching_renderer_lays_out_a_text_once(cases):
    """Drawn again, a figure's texts are laid out from the renderer's cache, and its pixels are the same."""
    draw, make = DRAWINGS["tracking"]
    fig = draw(cases["circle"], FigureCache().figure("tracking", lambda: make(cases["circle"])))
    first = pixels(fig)
    layouts = fig.canvas.get_renderer()._layouts
    kept = dict(layouts)
    assert kept
    assert np.array_equal(pixels(fig), first)
    assert layouts.keys() == kept.keys() and all(layouts[k] is kept[k] for k in kept)
