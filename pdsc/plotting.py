"""Figures of the study (matplotlib, written as PNG).

Per contour: joint tracking errors, synchronization errors and the contour
error over time for every controller, and the desired against the actual
end-effector path with the error amplified (like the paper's Fig. 14).

The figures have fixed margins (:func:`set_margins`), not matplotlib's tight or
constrained layout: either costs about one more drawing of the figure per save.
:func:`study_figures` draws into figures kept from the previous contour
(:class:`FigureCache`): a figure's axes and ticks cost more to build than its
lines to draw. Those figures are drawn by matplotlib's Agg renderer (:func:`agg_canvas`)
keeping the layout of each text (its glyphs and their offsets, the same wherever the
text is drawn) and each font's height metrics, which matplotlib otherwise works out
again for every tick label of every drawing, with each axis's ticks worked out once
per drawing instead of three times, its alike grid lines and tick marks drawn as one
line each (:func:`_draw_axis`), the place of a legend at the "best" location searched
for once per drawing, and each glyph's bitmap rendered once for its font, size and
fraction of a pixel (:func:`_draw_glyphs`); the pixels are Agg's own. Their PNGs are encoded by
pypng (:func:`encode_png`), without PNG's per-row filters: Pillow's adaptive filtering
costs about twice the compression.
"""

from __future__ import annotations

import contextlib
import functools
import os
import threading
from pathlib import Path

__all__ = [
    "COLORS",
    "PALETTE",
    "controller_colors",
    "MAGNIFICATION",
    "DPI",
    "PNG_OPTIONS",
    "PNG_COMPRESSION",
    "set_margins",
    "clear_data",
    "agg_canvas",
    "encode_png",
    "FigureCache",
    "CACHE",
    "save_png",
    "PngWriter",
    "warm_up",
    "error_figure",
    "path_figure",
    "STUDY_FIGURES",
    "study_figures",
    "study_figure",
    "contour_figures",
    "figure_jobs",
    "figure_name",
    "figure_names",
    "draw_figure",
    "stability_figure",
    "stability_axes",
    "pareto_figure",
]


#: The one palette of pdsc's figures and viewer: each built-in controller's colour, apart from
#: the bundled arm's blue, orange and green links (in the viewer) and the dark desired contour ...
COLORS = {"TDC-PD": "#9467bd", "PSC": "#17becf", "PDC-PD": "#e377c2", "PDSC": "#d62728"}
#: ... and the colours of other controllers (a user's), given in the order they first appear.
PALETTE = ("#8c564b", "#bcbd22", "#7f7f7f", "#393b79", "#ad494a", "#637939")


def controller_colors(labels) -> dict:
    """Label -> colour: :data:`COLORS` for the built-in controllers, :data:`PALETTE` (cycled) for the
    others in the order they first appear in ``labels`` (as the viewer gives them, :mod:`pdsc.viz.scene`)."""
    out, others = {}, 0
    for label in labels:
        if label not in out:
            if label in COLORS:
                out[label] = COLORS[label]
            else:
                out[label] = PALETTE[others % len(PALETTE)]
                others += 1
    return out

#: Factor by which the path figures (and, by default, the Meshcat viewer) magnify the
#: distance of the actual path from the desired contour.
MAGNIFICATION = 50.0

#: Resolution of the study's PNG figures (dots per inch).
DPI = 110
#: Pillow's PNG options where a figure has no Agg canvas (:func:`save_png`): zlib level 1
#: encodes in about two thirds of the default's (6) time, for files about 15 % larger.
PNG_OPTIONS = {"compress_level": 1}


def _figure(**kwargs):
    # A bare Figure, not pyplot's: no backend is switched (a Jupyter kernel keeps its
    # inline backend) and nothing is left registered with pyplot after saving.
    from matplotlib.figure import Figure
    return Figure(**kwargs)


def set_margins(fig, left, right, top, bottom, gap=0.0):
    """Place the subplots of ``fig`` (one column) with margins and a vertical ``gap`` between them, in inches."""
    w, h = fig.get_size_inches()
    rows = max(1, len(fig.axes))
    axes_height = (h - top - bottom - (rows - 1) * gap) / rows
    fig.subplots_adjust(left=left / w, right=1 - right / w, top=1 - top / h, bottom=bottom / h,
                        hspace=gap / axes_height)
    return fig


def clear_data(fig):
    """Remove what was drawn into the axes of ``fig`` (lines, collections, patches, texts, legends)
    and reset their data and view limits and colour cycles, keeping the axes, their ticks and scales:
    the figure is then as new for the same drawing code, at a fraction of the cost."""
    from matplotlib.transforms import Bbox
    for ax in fig.axes:
        for artist in [*ax.lines, *ax.collections, *ax.patches, *ax.texts, *ax.images]:
            artist.remove()
        if ax.get_legend() is not None:
            ax.get_legend().remove()
        ax.dataLim.set_points(Bbox.null().get_points())
        ax.ignore_existing_data_limits = True
        # As new (unit, "not mutated"): with no finite data to scale to, autoscaling would keep the old limits.
        ax.viewLim.set_points(Bbox.unit().get_points())
        ax.set_prop_cycle(None)
    return fig


def agg_canvas(fig):
    """Give ``fig`` an Agg canvas (matplotlib's ``FigureCanvasAgg``) whose renderer caches the layout of
    each text and each font's height metrics, and whose drawing works out each axis's ticks
    once; returns the canvas.

    The pixels are those of Agg's own renderer: the cached layout is what Agg lays out for the
    same string, font and resolution (the glyphs are still rendered at each text's position),
    the metrics are the font's, scaled as :class:`matplotlib.text.Text` scales them, and the
    ticks are those matplotlib works out (see :func:`_ticks_once`).
    """
    return _caching_canvas()(fig)


#: Most text layouts a renderer keeps (then it starts again): a study draws a few hundred.
_LAYOUTS_KEPT = 4096


@functools.cache
def _caching_canvas():
    # Built at the first use: this module imports matplotlib only when it draws.
    from matplotlib.backends.backend_agg import FigureCanvasAgg, RendererAgg
    from matplotlib.font_manager import fontManager, get_font
    # Agg lays out a text as glyphs (FreeType's ``_layout``) and renders them one by one in
    # matplotlib >= 3.11; with an older matplotlib, only the metrics are cached.
    lays_out = hasattr(RendererAgg, "_draw_text_glyphs_and_boxes") and hasattr(RendererAgg, "_prepare_font")

    class CachingRenderer(RendererAgg):
        def __init__(self, width, height, dpi):
            super().__init__(width, height, dpi)
            self._heights, self._layouts, self._bitmaps = {}, {}, {}

        def _get_font_height_metrics(self, prop):
            # Text._get_layout asks its renderer for these first: the ascent and descent of
            # the font's OS/2 (else hhea) table, at the text's size and this resolution.
            key = (prop.copy(), self.dpi)
            found = self._heights.get(key)
            if found is None:
                found = self._heights[key] = _font_heights(get_font(fontManager._find_fonts_by_props(prop)),
                                                           prop.get_size_in_points(), self.dpi)
            return found

        if lays_out:
            def draw_text(self, gc, x, y, s, prop, angle, ismath=False, mtext=None):
                if ismath:
                    return self.draw_mathtext(gc, x, y, s, prop, angle)
                from matplotlib.backends.backend_agg import get_hinting_flag
                features = mtext.get_fontfeatures() if mtext is not None else None
                language = mtext.get_language() if mtext is not None else None
                # The fonts are matplotlib's per process and thread (font_manager.get_font).
                key = (s, prop.copy(), self.dpi, features, language, os.getpid(), threading.get_ident())
                glyphs = self._layouts.get(key)
                if glyphs is None:
                    if len(self._layouts) >= _LAYOUTS_KEPT:
                        self._layouts.clear()
                    items = self._prepare_font(prop)._layout(s, flags=get_hinting_flag(), features=features,
                                                             language=language)
                    size = prop.get_size_in_points()
                    glyphs = self._layouts[key] = [(item.ft_object, size, item.glyph_index, 0, 1, item.x, item.y)
                                                   for item in items]
                self._draw_text_glyphs_and_boxes(gc, x, y, angle, glyphs, [])

            def _draw_text_glyphs_and_boxes(self, gc, x, y, angle, glyphs, boxes):
                if boxes:  # math text's rules: matplotlib's own
                    return super()._draw_text_glyphs_and_boxes(gc, x, y, angle, glyphs, boxes)
                _draw_glyphs(self, gc, x, y, angle, glyphs)

    class CachingCanvas(FigureCanvasAgg):
        def draw(self):
            with _ticks_once(self.figure):
                super().draw()

        def get_renderer(self):
            w, h = self.get_width_height(physical=True)
            key = w, h, self.figure.dpi
            if self._lastKey != key:
                self.renderer = CachingRenderer(w, h, self.figure.dpi)
                self._lastKey = key
            return self.renderer

    return CachingCanvas


@contextlib.contextmanager
def _ticks_once(fig):
    # Within one drawing an axis works out its ticks (locator, formatter, labels) and their labels'
    # extents three times: to draw them, to place its label beside them and (through its spine)
    # for the spine's extent. Nothing changes its view limits once the drawing has begun: each is
    # worked out once here, for the drawing's length (instance attributes over the class's methods).
    # Each axis is drawn by _draw_axis (its ticks' lines kind by kind), unless it is rasterized or filtered.
    axes = [axis for ax in fig.axes for axis in getattr(ax, "_axis_map", {}).values()] if _axis_methods() else []
    for axis in axes:
        axis._update_ticks = _once(axis._update_ticks)
        axis._get_ticklabel_bboxes = _once(axis._get_ticklabel_bboxes)
        if not axis.get_rasterized() and axis.get_agg_filter() is None:
            axis.draw = functools.partial(_draw_axis, axis)
    # A legend placed at the "best" location searches for it (every candidate place against every
    # line's points) each time its offset is asked for, two or three times a drawing: once here.
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    legends = [legend for legend in legends if hasattr(legend, "_find_best_position")]
    for legend in legends:
        legend._find_best_position = _once(legend._find_best_position)
    try:
        yield
    finally:
        for axis in axes:
            del axis._update_ticks, axis._get_ticklabel_bboxes
            vars(axis).pop("draw", None)
        for legend in legends:
            del legend._find_best_position


def _draw_axis(axis, renderer):
    # matplotlib's Axis.draw (3.11), but its visible ticks drawn part by part: all grid lines, then all
    # tick marks of each side, then the labels, instead of tick by tick. Alike lines of a part are
    # drawn as one (_draw_alike). Within one axis, the parts of different ticks do not overlap (the
    # grid lines are clipped to the axes, the marks and labels outside them), so the order does not
    # change a pixel.
    if not axis.get_visible():
        return
    ticks = axis._update_ticks()
    tlb1, tlb2 = axis._get_ticklabel_bboxes(ticks, renderer)
    shown = [tick for tick in ticks if tick.get_visible()]
    for part in ("gridline", "tick1line", "tick2line"):
        _draw_alike([getattr(tick, part) for tick in shown], renderer)
    for tick in shown:
        tick.label1.draw(renderer)
        tick.label2.draw(renderer)
        tick.stale = False
    axis._update_label_position(renderer)
    axis.label.draw(renderer)
    axis._update_offset_text_position(tlb1, tlb2)
    axis.offsetText.set_text(axis.major.formatter.get_offset())
    axis.offsetText.draw(renderer)
    axis.stale = False


#: The properties of a Line2D that its drawing reads, apart from its data, its marker and its clip box.
_LINE_STYLE = ("_color", "_alpha", "_linewidth", "_linestyle", "_dash_pattern", "_gapcolor", "_drawstyle",
               "_antialiased", "_solidcapstyle", "_solidjoinstyle", "_dashcapstyle", "_dashjoinstyle",
               "_markersize", "_markeredgewidth", "_markeredgecolor", "_markerfacecolor",
               "_markerfacecoloralt", "_markevery", "_snap", "_sketch", "_path_effects", "_url",
               "_clipon", "_clippath", "_transform", "_rasterized", "_agg_filter")


def _line_style(line):
    # What decides how ``line`` is drawn, but for its data: lines of equal styles differ only in where.
    marker = line._marker
    box = line.clipbox
    return (tuple(getattr(line, name, None) for name in _LINE_STYLE),
            (marker.get_marker(), marker.get_fillstyle(), marker._user_transform, marker._user_capstyle,
             marker._user_joinstyle), None if box is None else tuple(box.get_points().flat))


def _draw_alike(lines, renderer):
    # Draw the visible ``lines`` in their order, each run of lines of equal style (_line_style) as one:
    # the first line given all their points. A run of markers is one Agg draw_markers call over all
    # the points, which renders each marker where each line alone would (at its pixel, from the same
    # rasterized marker); a run of plain lines (two points or more each, no marker) is one path of
    # their segments split by NaN (Agg starts a new subpath there), snapped point by point as each
    # line alone; their strokes do not overlap (grid lines of different ticks).
    run, style = [], None
    for line in lines:
        if not line.get_visible():
            continue
        this = _line_style(line)
        if run and this != style:
            _draw_as_one(run, renderer)
            run = []
        run.append(line)
        style = this
    if run:
        _draw_as_one(run, renderer)


def _draw_as_one(lines, renderer):
    import numpy as np
    first = lines[0]
    markers = first._marker.get_marker() not in (None, "None", "none", " ", "") and first._markersize > 0
    strokes = first._lineStyles[first._linestyle] != "_draw_nothing"
    if len(lines) == 1 or markers == strokes:
        for line in lines:
            line.draw(renderer)
        return
    # A line's x and y are broadcast together when it is drawn (a tick's grid line: one x, two y).
    data = [np.broadcast_arrays(np.asarray(line.get_xdata(orig=True), float),
                                np.asarray(line.get_ydata(orig=True), float)) for line in lines]
    if strokes:
        gap = np.array([np.nan])
        x = np.concatenate([part for xs, _ in data for part in (xs, gap)][:-1])
        y = np.concatenate([part for _, ys in data for part in (ys, gap)][:-1])
    else:
        x, y = np.concatenate([xs for xs, _ in data]), np.concatenate([ys for _, ys in data])
    kept = first.get_xdata(orig=True), first.get_ydata(orig=True)
    first.set_data(x, y)
    try:
        first.draw(renderer)
    finally:
        first.set_data(*kept)
    for line in lines:
        line.stale = False


@functools.cache
def _axis_methods():
    # Whether matplotlib's axes have the methods that _ticks_once evaluates once per drawing.
    from matplotlib.axis import Axis
    return hasattr(Axis, "_update_ticks") and hasattr(Axis, "_get_ticklabel_bboxes")


def _once(method):
    found = {}

    def once(*args):
        # Numbers (a legend's width and height) by value, anything else by identity.
        key = tuple((type(a), a) if isinstance(a, (int, float)) else id(a) for a in args)
        if key not in found:
            found[key] = (method(*args), args)  # the arguments kept: their ids stay theirs
        return found[key][0]
    return once


def _draw_glyphs(renderer, gc, x, y, angle, glyphs):
    # RendererAgg._draw_text_glyphs_and_boxes (matplotlib 3.11) without boxes, each glyph's bitmap kept.
    # FreeType renders a glyph at a position in 1/64 pixels; moved by whole pixels, its outline,
    # and so its bitmap, is the same moved by as many pixels: a bitmap is kept for the glyph, font,
    # size, transform and the position's fraction of a pixel, with its offset from the position's
    # whole pixel.
    import math
    import numpy as np
    from matplotlib.backends.backend_agg import get_hinting_flag
    from matplotlib.ft2font import RenderMode
    cos, sin = math.cos(math.radians(angle)), math.sin(math.radians(angle))
    flags = get_hinting_flag()
    mode = RenderMode.NORMAL if gc.get_antialiased() else RenderMode.MONO
    height, kept, matrices = renderer.height, renderer._bitmaps, {}
    for font, size, glyph_index, slant, extend, dx, dy in glyphs:  # dy is upwards
        matrix = matrices.get((slant, extend))
        if matrix is None:
            matrix = matrices[slant, extend] = (0x10000 * np.array([[cos, -sin], [sin, cos]])
                                                @ [[extend, extend * slant], [0, 1]]).round().astype(int)
        tx, ty = round(0x40 * (x + dx * cos - dy * sin)), round(0x40 * (height - y + dx * sin + dy * cos))
        key = (id(font), size, renderer.dpi, glyph_index, flags, mode, matrix.tobytes(), tx % 64, ty % 64)
        found = kept.get(key)
        if found is None:
            if len(kept) >= _LAYOUTS_KEPT:
                kept.clear()
            font.set_size(size, renderer.dpi)
            font._set_transform(matrix, [tx, ty])
            bitmap = font._render_glyph(glyph_index, flags, mode)
            buffer = np.array(bitmap.buffer)  # a copy: FreeType's bitmap is overwritten by the next glyph
            if mode != RenderMode.NORMAL:
                buffer *= 0xff
            found = kept[key] = (buffer, bitmap.left - tx // 64, bitmap.top - ty // 64, font)
        buffer, left, top, _ = found
        # draw_text_image's y is downwards and the bitmap's bottom side.
        renderer._renderer.draw_text_image(buffer, left + tx // 64, int(height) - (top + ty // 64) + buffer.shape[0],
                                           0, gc)


def _font_heights(font, size, dpi):
    # (ascent, descent, line gap) in pixels, as matplotlib.text.Text._get_layout reads them from
    # the font's tables; (None, None, None): none of them, Text then measures the font itself.
    for table_name, gap, ascent, descent in (("OS/2", "sTypoLineGap", "sTypoAscender", "sTypoDescender"),
                                             ("hhea", "lineGap", "ascent", "descent")):
        table = font.get_sfnt_table(table_name)
        if table is not None:
            scale = 1 / font.get_sfnt_table("head")["unitsPerEm"] * size * dpi / 72  # in Text's order
            return table[ascent] * scale, -table[descent] * scale, table[gap] * scale
    return None, None, None


class FigureCache:
    """Figures drawn into again from one PNG to the next (by :func:`study_figures`).

    ``figure(key, make)`` returns the figure made by ``make()`` for ``key`` the first
    time, and afterwards the same figure emptied by :func:`clear_data`. The figures
    never leave the cache: what it hands out is written and drawn over.
    """

    def __init__(self):
        self._figures = {}

    def figure(self, key, make):
        fig = self._figures.get(key)
        if fig is not None:
            return clear_data(fig)
        fig = self._figures[key] = make()
        agg_canvas(fig)  # one canvas and renderer for every save, not one per save
        fig.set_dpi(DPI)
        return fig


#: The figures that :func:`study_figures` (and the study's stability figures) draw into.
CACHE = FigureCache()


def save_png(fig, path, writer=None):
    """``fig`` as a PNG at :data:`DPI` to ``path`` (or a file object); returns ``path``.

    A figure with an Agg canvas (the study's, :class:`FigureCache`) is drawn and its pixels
    encoded by :func:`encode_png`; another (a new bare figure, or one shown by another
    backend) is saved by ``fig.savefig`` with :data:`PNG_OPTIONS`, which lends it an Agg
    canvas for the save. ``writer``: a :class:`PngWriter` to encode and write the drawn
    pixels in its thread (the same file); default: here and now.
    """
    if writer is not None:
        return writer.save(fig, path)
    rgba = _drawn_pixels(fig)
    if rgba is None:
        fig.savefig(path, dpi=DPI, format="png", pil_kwargs=PNG_OPTIONS)
    else:
        encode_png(rgba, path)
    return Path(path) if isinstance(path, (str, Path)) else path


def _drawn_pixels(fig):
    # A copy of the RGBA pixels of ``fig`` drawn at DPI by its Agg canvas (its resolution left as
    # it was), or None when its canvas is not Agg's.
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    if not isinstance(fig.canvas, FigureCanvasAgg):
        return None
    dpi = fig.dpi
    fig.set_dpi(DPI)
    try:
        fig.canvas.draw()
        return np.array(fig.canvas.buffer_rgba())
    finally:
        fig.set_dpi(dpi)


#: zlib level of :func:`encode_png`: the files are about as large as Pillow's at its level 1.
PNG_COMPRESSION = 1


def encode_png(rgba, path, dpi=DPI):
    """Write the pixels ``rgba`` (an array (height, width, 4) of uint8) as a PNG to ``path`` (or a
    file object), with ``dpi`` in its pHYs chunk, by pypng at zlib level :data:`PNG_COMPRESSION`.

    The rows are not filtered (PNG filter type 0): Pillow chooses a filter for each row, which
    costs about twice the compression itself, for files barely smaller than these.
    """
    import png
    height, width = rgba.shape[:2]
    per_metre = int(dpi / 0.0254 + 0.5)  # as Pillow rounds it
    writer = png.Writer(width, height, greyscale=False, alpha=True, bitdepth=8, compression=PNG_COMPRESSION,
                        x_pixels_per_unit=per_metre, y_pixels_per_unit=per_metre, unit_is_meter=True)
    rows = rgba.reshape(height, width * 4)
    if isinstance(path, (str, Path)):
        with open(path, "wb") as fh:
            writer.write(fh, rows)
    else:
        writer.write(path, rows)


class PngWriter:
    """Figures drawn here, their PNGs encoded and written in a background thread.

    A PNG's encoding runs mostly with Python's lock released: with a thread of its own it
    overlaps the drawing of the next figure (or a worker's run) on another core.
    ``opener``: ``opener(path, "wb")`` gives the file (a context manager) each PNG is
    written into, e.g. one that writes it whole or not at all; default: the path itself.
    ``save`` draws ``fig`` at :data:`DPI` now and copies its pixels (the figure may be drawn
    into again at once); the file is byte for byte what :func:`save_png` writes. ``close()``
    (or leaving a ``with`` block) waits for every file and raises the first error
    of any write.
    """

    def __init__(self, opener=None):
        from concurrent.futures import ThreadPoolExecutor
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pdsc-png")
        self._pending = []
        self._opener = opener

    def save(self, fig, path):
        rgba = _drawn_pixels(fig)
        if rgba is None:
            self._write(path, lambda target: save_png(fig, target))
        else:
            self._pending.append(self._pool.submit(self._write, path, lambda target: encode_png(rgba, target)))
        return Path(path) if isinstance(path, (str, Path)) else path

    def _write(self, path, encode):
        # ``opener(path, "wb")``: a context manager giving the file to encode into (e.g.
        # pdsc.util.files.atomic_write); without one, or for a file object, the path itself.
        if self._opener is None or not isinstance(path, (str, Path)):
            return encode(path)
        with self._opener(path, "wb") as fh:
            encode(fh)

    def close(self):
        pending, self._pending = self._pending, []
        try:
            for future in pending:
                future.result()
        finally:
            self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def warm_up(n_joints, cache=None):
    """Build and draw once, empty, the figures that :func:`study_figures` and the study's
    stability figures draw into for an arm of ``n_joints`` joints (into ``cache``, default
    :data:`CACHE`).

    The first figure a process draws costs several later ones (matplotlib's import, the
    fonts, the text and tick machinery): a process that forks workers to draw figures can
    do this first, so that they inherit the figures and draw a contour's as fast as it does.
    """
    cache = CACHE if cache is None else cache
    for key, make in ((("errors", n_joints), lambda: _error_axes(n_joints)), (("errors", 1), lambda: _error_axes(1)),
                      ("path", _path_axes), ("stability", lambda: stability_axes(False))):
        fig = cache.figure(key, make)
        if key == "stability":
            # Its first two subplots are drawn on log scales (RunStability.plot): their tick
            # labels are math text, whose parser matplotlib builds, at a cost, on the first one.
            for ax in fig.axes[:2]:
                ax.set_yscale("log")
                ax.set_ylim(1e-9, 1e3)
        fig.canvas.draw()
        for ax in fig.axes:
            ax.set_autoscaley_on(True)  # set_ylim turned it off


def _error_joints(cases, quantity):
    return list(dict.fromkeys(j for c in cases for j in getattr(c.metrics, quantity).joints))


def _error_axes(rows):
    fig = _figure(figsize=(8, 2.2 * rows + 0.6))
    fig.subplots(rows, 1, sharex=True, squeeze=False)
    return set_margins(fig, left=1.06, right=0.15, top=0.47, bottom=0.585, gap=0.2)


def error_figure(cases, quantity, title, fig=None):
    """One subplot per joint (or one for the contour error), one line per controller.

    Controllers whose errors cover different joints (PSC's synchronization errors
    span all joints, the position-domain ones the slaves) share the subplots by joint.
    ``fig``: an empty figure of one column with a subplot per joint to draw into
    (default: a new one).
    """
    series = [getattr(c.metrics, quantity) for c in cases]
    joints = _error_joints(cases, quantity)
    fig = fig if fig is not None else _error_axes(len(joints))
    if len(fig.axes) != len(joints):
        raise ValueError(f"error_figure: {len(joints)} joints to draw, the figure has {len(fig.axes)} subplots")
    axes = [[ax] for ax in fig.axes]
    colors = controller_colors([c.controller for c in cases])
    for c, s in zip(cases, series):
        for i, j in enumerate(s.joints):
            axes[joints.index(j)][0].plot(c.metrics.t, s.values[:, i], lw=0.8, color=colors[c.controller],
                                          label=c.controller)
    unit = "m" if quantity == "contour_error" else "rad"
    for i, j in enumerate(joints):
        axes[i][0].set_ylabel(f"{'joint ' + str(j) if j else 'distance'} [{unit}]")
        axes[i][0].grid(alpha=0.3)
    # One legend, in the top subplot, for every controller of the figure (a subplot may miss
    # some: joint 1 has no position-domain synchronization error); a legend per subplot would
    # repeat it and add to the drawing time of every figure.
    handles = {}
    for ax in fig.axes:
        for line in ax.lines:
            handles.setdefault(line.get_label(), line)
    axes[0][0].legend(handles.values(), handles.keys(), loc="upper right", fontsize=7, ncol=len(cases))
    axes[-1][0].set_xlabel("t [s]")
    fig.suptitle(title)
    return fig


def _path_axes():
    fig = _figure(figsize=(6, 6))
    fig.subplots()
    return set_margins(fig, left=0.8, right=0.15, top=0.363, bottom=0.585)


def path_figure(cases, contour, amplification=MAGNIFICATION, ax=None):
    """Desired path and each controller's actual path, with the error scaled by ``amplification``.

    Drawn into ``ax`` if given (the figure is then ``ax.figure``, laid out by the
    caller), else into a new figure.
    """
    if ax is None:
        ax = _path_axes().axes[0]
    fig = ax.figure
    path = contour.sample_path()
    ax.plot(path[:, 0], path[:, 1], "k-", lw=1.5, label="desired")
    colors = controller_colors([c.controller for c in cases])
    for c in cases:
        actual = c.metrics.ee_plane
        # The nearest points found with the contour error, where they are of this contour.
        known = c.metrics.ee_nearest is not None and getattr(c, "geometry", None) == contour
        near = c.metrics.ee_nearest if known else contour.project(actual)
        amplified = near + amplification * (actual - near)
        ax.plot(amplified[:, 0], amplified[:, 1], lw=0.9, color=colors[c.controller], label=c.controller)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{contour.name}: actual paths, error x{amplification:g}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


#: The figures :func:`study_figures` draws for each contour (``<contour>_<kind>.png``).
STUDY_FIGURES = ("tracking", "sync", "contour_error", "path")

_ERROR_FIGURES = {"tracking": ("tracking_error", "joint tracking errors"),
                  "sync": ("sync_error", "synchronization errors"),
                  "contour_error": ("contour_error", "contour error")}


def study_figures(results, config, out_dir, writer=None):
    """Write the figures of every contour of a study to ``out_dir``; returns the paths.

    ``writer``: a :class:`PngWriter` to write them through (see :func:`save_png`)."""
    written = []
    for name in dict.fromkeys(c.contour for c in results):
        cases = [c for c in results if c.contour == name and c.metrics is not None]
        if cases:
            written.extend(study_figure(cases, kind, out_dir, writer) for kind in STUDY_FIGURES)
    return written


def study_figure(cases, kind, out_dir, writer=None):
    """One of the :data:`STUDY_FIGURES` of one contour's runs ``cases``, written to
    ``out_dir/<contour>_<kind>.png``; returns the path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = cases[0].contour
    if kind == "path":
        fig = CACHE.figure("path", _path_axes)
        return save_png(path_figure(cases, cases[0].geometry, ax=fig.axes[0]), out / figure_name(name, kind), writer)
    quantity, title = _ERROR_FIGURES[kind]
    rows = len(_error_joints(cases, quantity))
    fig = CACHE.figure(("errors", rows), lambda: _error_axes(rows))
    return save_png(error_figure(cases, quantity, f"{name}: {title}", fig), out / figure_name(name, kind), writer)


def figure_name(contour, kind) -> str:
    """The file name of a figure of :func:`figure_jobs` (``kind``) of the contour ``contour``."""
    return f"{contour}_PDSC_stability.png" if kind == "stability" else f"{contour}_{kind}.png"


def figure_names(results) -> list:
    """The file names of the figures a study's runs ``results`` draw (:func:`contour_figures`
    of each contour), in that order."""
    names = []
    for contour in dict.fromkeys(c.contour for c in results):
        cases = [c for c in results if c.contour == contour and c.metrics is not None]
        if cases:
            names.extend(figure_name(contour, kind) for _, kind in figure_jobs(cases))
    return names


def contour_figures(cases, figures_dir, writer=None) -> list:
    """The figures of one contour's runs (:class:`pdsc.experiments.case.CaseResult`): the stability
    figure of its PDSC run (when analysed) and the :data:`STUDY_FIGURES`; returns the
    paths written.

    ``writer``: a :class:`PngWriter` to write them through."""
    return [draw_figure(cs, kind, figures_dir, writer) for cs, kind in figure_jobs(cases)]


def figure_jobs(cases):
    """The figures of one contour's runs as ``(cases, kind)`` for :func:`draw_figure`, the
    costliest first (a parallel study hands them out one by one)."""
    return [([c], "stability") for c in cases if c.stability is not None] + [(cases, k) for k in STUDY_FIGURES]


def draw_figure(cases, kind, figures_dir, writer=None):
    """One figure of :func:`figure_jobs`, written to ``figures_dir``; returns its path."""
    if kind == "stability":
        return stability_figure(cases[0], figures_dir, writer)
    return study_figure(cases, kind, figures_dir, writer)


def stability_figure(case, figures_dir, writer=None):
    """``<contour>_PDSC_stability.png``: the theorem along a PDSC run (``case.stability``, as
    :func:`pdsc.experiments.case.case_stability` found it); returns its path."""
    found = case.stability
    fig = found["run"].plot(title=f"{case.contour}, PDSC: Lyapunov function and Eq. (39) bounds, "
                                  f"K = {found['K']:.4g} I", fig=CACHE.figure("stability", lambda: stability_axes(False)))
    path = Path(figures_dir) / figure_name(case.contour, "stability")
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_png(fig, path, writer)


def stability_axes(pyplot=True):
    """The empty figure of :meth:`pdsc.control.stability.RunStability.plot`: four subplots sharing the time axis, fixed margins.

    ``pyplot``: made by pyplot (shown by ``plt.show()``), else a bare Figure.
    """
    if pyplot:
        import matplotlib.pyplot as plt
        fig = plt.figure(figsize=(8, 9))
    else:
        fig = _figure(figsize=(8, 9))
    fig.subplots(4, 1, sharex=True)
    return set_margins(fig, left=0.86, right=0.045, top=0.32, bottom=0.48, gap=0.13)


def pareto_figure(fronts, path, title, others=None, seeds=None):
    """Pareto fronts of contour error (log axis) against RMS joint torque, written to ``path``.

    Parameters
    ----------
    fronts : dict
        Label (a controller) -> array (n, 2) of front points (contour error in m, RMS torque in N m),
        drawn as a staircase with markers, coloured by :data:`COLORS` where the label is a controller.
    path : path
        The PNG to write.
    title : str
    others : array (m, 2), optional
        The other feasible trials, drawn as grey dots.
    seeds : dict, optional
        Label -> list of arrays (n, 2): each seed's front, drawn faint behind the label's front.
    """
    import numpy as np
    fig = _figure(figsize=(6.4, 4.2), dpi=DPI)
    ax = fig.add_subplot()
    if others is not None and len(others):
        o = np.asarray(others, dtype=float)
        ax.scatter(o[:, 1], o[:, 0] * 1e3, s=8, color="0.7", label="other feasible trials", zorder=1)
    for label, points in fronts.items():
        color = COLORS.get(label)
        for p in (seeds or {}).get(label, ()):
            p = np.asarray(p, dtype=float)[np.argsort(np.asarray(p, dtype=float)[:, 1])]
            ax.step(p[:, 1], p[:, 0] * 1e3, where="post", color=color, alpha=0.3, lw=0.8)
        p = np.asarray(points, dtype=float)
        if not len(p):
            continue
        p = p[np.argsort(p[:, 1])]
        ax.step(p[:, 1], p[:, 0] * 1e3, where="post", color=color, lw=1.6, zorder=3)
        ax.plot(p[:, 1], p[:, 0] * 1e3, "o", ms=4, color=color, label=f"{label} ({len(p)} points)", zorder=4)
    torques = [np.asarray(p, dtype=float)[:, 1] for p in fronts.values() if len(p)]
    if torques and np.ptp(np.log10(np.concatenate(torques))) > 1:
        ax.set_xscale("log")  # a linear axis where the fronts span less than a decade of torque
    ax.set_yscale("log")
    ax.set_xlabel("RMS joint torque [N m]")
    ax.set_ylabel("mean contour error [mm]")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no feasible trial", transform=ax.transAxes, ha="center")
    set_margins(fig, 0.8, 0.2, 0.4, 0.6)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save_png(fig, path)
    return fig
