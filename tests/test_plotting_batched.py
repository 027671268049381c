"""The caching canvas's drawing of an axis's ticks (grid lines and tick marks of equal style drawn
as one), of a legend at the "best" place (searched once per drawing) and of texts from kept glyph
bitmaps: pixel for pixel what matplotlib's own Agg canvas draws of the same figure, including
ticks whose style differs."""

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pdsc import plotting


def make_figure(changes):
    """Two subplots (one on a log scale, with minor ticks and their grid), lines and legends placed at
    "best"; ``changes(fig)`` restyles some of it."""
    x = np.linspace(0.0, 3.0, 400)
    fig = Figure(figsize=(5, 4), dpi=plotting.DPI)
    top, bottom = fig.subplots(2, 1)
    for k in range(3):
        top.plot(x, np.sin(x + k), lw=0.8, label=f"sin {k}")
        bottom.plot(x, np.exp(-k * x) + 1e-3, lw=0.8, label=f"exp {k}")
    bottom.set_yscale("log")
    top.grid(alpha=0.3)
    bottom.grid(True, which="both", alpha=0.3)
    top.legend(loc="best", fontsize=7)
    bottom.legend(loc="best", fontsize=7)
    changes(fig)
    return fig


def _recolour_a_tick_mark(fig):
    fig.axes[0].xaxis.get_major_ticks()[2].tick1line.set_markeredgecolor("red")


def _hide_a_grid_line(fig):
    fig.axes[0].yaxis.get_major_ticks()[1].gridline.set_visible(False)


def _thicken_a_grid_line(fig):
    fig.axes[1].xaxis.get_major_ticks()[3].gridline.set_linewidth(2.5)


def _ticks_on_both_sides(fig):
    fig.axes[1].tick_params(which="both", right=True, top=True)


def stock_pixels(fig):
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.array(canvas.buffer_rgba())


@pytest.mark.parametrize("changes", [lambda fig: None, _recolour_a_tick_mark, _hide_a_grid_line,
                                     _thicken_a_grid_line, _ticks_on_both_sides])
def test_the_batched_axes_are_the_stock_renderers(changes):
    expected = stock_pixels(make_figure(changes))
    fig = make_figure(changes)
    canvas = plotting.agg_canvas(fig)
    canvas.draw()
    assert np.array_equal(np.array(canvas.buffer_rgba()), expected)
    canvas.draw()  # the tick lines' own data are given back after each drawing
    assert np.array_equal(np.array(canvas.buffer_rgba()), expected)


def test_alike_tick_lines_are_drawn_as_one(monkeypatch):
    """Each axis's visible tick marks of one side and size are one draw_markers call, not one per tick;
    a tick mark of another colour is drawn on its own."""
    fig = make_figure(_recolour_a_tick_mark)
    canvas = plotting.agg_canvas(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    calls = []
    original = renderer.draw_markers

    def counted(gc, marker_path, marker_trans, path, trans, rgbFace=None):
        calls.append((gc.get_rgb(), len(path.vertices)))
        return original(gc, marker_path, marker_trans, path, trans, rgbFace)

    monkeypatch.setattr(renderer, "draw_markers", counted, raising=False)
    canvas.draw()
    red = [c for c in calls if c[0][:3] == (1.0, 0.0, 0.0)]
    assert red == [((1.0, 0.0, 0.0, 1.0), 1)]
    # Far fewer calls than marks drawn: one per run of alike marks of an axis.
    assert len(calls) <= 16 and sum(n for _, n in calls) >= 30, calls


def test_a_best_placed_legend_is_searched_for_once_per_drawing(monkeypatch):
    from matplotlib.legend import Legend
    calls = []
    original = Legend._find_best_position

    def counted(self, width, height, renderer):
        calls.append(id(self))
        return original(self, width, height, renderer)

    monkeypatch.setattr(Legend, "_find_best_position", counted)
    fig = make_figure(lambda fig: None)
    stock_pixels(fig)
    assert max(calls.count(k) for k in set(calls)) > 1  # what the caching canvas saves
    calls.clear()
    plotting.agg_canvas(fig).draw()
    assert sorted(calls) == sorted(id(ax.get_legend()) for ax in fig.axes)


def text_figure():
    """Texts whose glyphs repeat at positions that differ by whole and by fractions of a pixel,
    rotated, and not antialiased."""
    fig = Figure(figsize=(4, 3), dpi=plotting.DPI)
    ax = fig.add_subplot()
    for k in range(12):
        ax.text(0.05 + 0.071 * k, 0.1 + 0.061 * k, "0.25 abc", fontsize=7 + k % 3, rotation=30 * (k % 4))
    ax.text(0.1, 0.9, "no antialiasing 123", antialiased=False)
    ax.set_ylabel("joint 2 [rad]")
    return fig


def test_kept_glyph_bitmaps_are_the_stock_renderers():
    """Glyphs drawn from the renderer's kept bitmaps (a second drawing, and repeated glyphs within the
    first) are pixel for pixel the stock renderer's."""
    expected = stock_pixels(text_figure())
    fig = text_figure()
    canvas = plotting.agg_canvas(fig)
    canvas.draw()
    assert np.array_equal(np.array(canvas.buffer_rgba()), expected)
    kept = len(canvas.get_renderer()._bitmaps)
    canvas.draw()
    assert np.array_equal(np.array(canvas.buffer_rgba()), expected)
    assert 0 < kept == len(canvas.get_renderer()._bitmaps)  # the second drawing rendered no glyph
