"""The study's figures as a study writes them (figures reused from contour to contour, drawn by
the caching Agg canvas, each axis's ticks worked out once per drawing, encoded by pypng in the
PNG writer's thread) against the same figures drawn into new figures and saved by matplotlib's
own ``savefig`` (stock Agg renderer, Pillow's PNG writer): per figure, the mean absolute difference
of each channel and the structural similarity (SSIM) of every window within a small tolerance.

The reference is the pixels the study wrote before the figures' speed-ups: then, too, its
figures were drawn by the stock renderer (and ``tests/test_plotting.py`` shows a reused figure
the same as a new one)."""

import io

import numpy as np
import pytest
from PIL import Image
from scipy.ndimage import gaussian_filter

from pdsc import plotting
from pdsc.experiments.config import StudyConfig
from pdsc.experiments.study import run_study

#: Largest mean absolute difference of any channel, in levels of 255.
MAX_MEAN_ABS = 0.25
#: Smallest structural similarity of any window of any channel.
MIN_SSIM = 0.98


def ssim_map(x, y, sigma=1.5, data_range=255.0, k1=0.01, k2=0.03):
    """Structural similarity of two images (2-D arrays) at each pixel, Wang et al. (2004), Eq. (13):
    ((2 mu_x mu_y + C1)(2 sigma_xy + C2)) / ((mu_x^2 + mu_y^2 + C1)(sigma_x^2 + sigma_y^2 + C2)),
    the local statistics weighted by a circular Gaussian window of ``sigma`` (11 x 11 taps),
    C1 = (k1 L)^2, C2 = (k2 L)^2 with L the ``data_range``."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)

    def mean(a):
        return gaussian_filter(a, sigma, truncate=3.5, mode="reflect")

    c1, c2 = (k1 * data_range) ** 2, (k2 * data_range) ** 2
    mx, my = mean(x), mean(y)
    vx, vy, cxy = mean(x * x) - mx * mx, mean(y * y) - my * my, mean(x * y) - mx * my
    return ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2))


def difference(a, b):
    """(largest mean absolute difference of a channel in levels, smallest SSIM of a window) of two
    RGBA images of the same shape."""
    assert a.shape == b.shape, (a.shape, b.shape)
    mean_abs = np.abs(a.astype(float) - b.astype(float)).mean(axis=(0, 1)).max()
    return mean_abs, min(ssim_map(a[..., k], b[..., k]).min() for k in range(a.shape[2]))


def read_png(source):
    return np.asarray(Image.open(source).convert("RGBA"))


def stock_png(fig):
    """The pixels of ``fig`` saved by matplotlib's savefig (the figure has no canvas of pdsc's)."""
    buf = io.BytesIO()
    fig.savefig(buf, dpi=plotting.DPI, format="png", pil_kwargs=plotting.PNG_OPTIONS)
    buf.seek(0)
    return read_png(buf)


def fresh_figure(cases, kind):
    """Figure ``kind`` of one contour's runs drawn into a new bare figure (no reuse, no caching canvas)."""
    if kind == "stability":
        return cases[0].stability["run"].plot(
            title=f"{cases[0].contour}, PDSC: Lyapunov function and Eq. (39) bounds, "
                  f"K = {cases[0].stability['K']:.4g} I", fig=plotting.stability_axes(pyplot=False))
    if kind == "path":
        return plotting.path_figure(cases, cases[0].geometry, ax=plotting._path_axes().axes[0])
    quantity, title = plotting._ERROR_FIGURES[kind]
    fig = plotting._error_axes(len(plotting._error_joints(cases, quantity)))
    return plotting.error_figure(cases, quantity, f"{cases[0].contour}: {title}", fig)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """The runs of two contours and the figures a study writes of them, in that order (the second
    contour's figures drawn into the first's)."""
    # The whole runs: over a shorter time the stability figure has no samples to draw.
    config = StudyConfig(contours=("zigzag", "circle"), controllers=("TDC-PD", "PSC", "PDSC"))
    results = run_study(config)
    out = tmp_path_factory.mktemp("figures")
    jobs = []
    with plotting.PngWriter() as writer:
        for name in config.contours:
            cases = [c for c in results if c.contour == name and c.metrics is not None]
            jobs += plotting.figure_jobs(cases)
            plotting.contour_figures(cases, out, writer)
    return jobs, out


def test_ssim_is_its_closed_forms():
    """1 for an image against itself; for two uniform images a and b, (2ab + C1) / (a^2 + b^2 + C1);
    for an image and the same shifted by a constant, the luminance term alone."""
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 255, (40, 50))
    np.testing.assert_allclose(ssim_map(x, x), 1.0, rtol=0, atol=1e-12)
    a, b, c1 = 200.0, 90.0, (0.01 * 255) ** 2
    np.testing.assert_allclose(ssim_map(np.full((20, 20), a), np.full((20, 20), b)),
                               (2 * a * b + c1) / (a * a + b * b + c1), rtol=1e-12)
    smooth = gaussian_filter(x, 4.0)
    mx = gaussian_filter(smooth, 1.5, truncate=3.5)
    expected = (2 * mx * (mx + 30) + c1) / (mx ** 2 + (mx + 30) ** 2 + c1)
    np.testing.assert_allclose(ssim_map(smooth, smooth + 30), expected, rtol=1e-9)


def test_the_study_figures_are_the_stock_renderers(study):
    jobs, out = study
    assert len(jobs) == 10
    for cases, kind in jobs:
        written = read_png(out / plotting.figure_name(cases[0].contour, kind))
        mean_abs, ssim = difference(written, stock_png(fresh_figure(cases, kind)))
        assert mean_abs <= MAX_MEAN_ABS and ssim >= MIN_SSIM, (cases[0].contour, kind, mean_abs, ssim)


def _move_a_line(fig):
    line = fig.axes[-1].lines[0]
    y = np.asarray(line.get_ydata(), dtype=float)
    line.set_ydata(y + 0.02 * np.ptp(fig.axes[-1].get_ylim()))  # about two pixels up


def _remove_a_label(fig):
    fig.axes[0].set_ylabel("")


def _remove_a_tick_label(fig):
    fig.axes[-1].yaxis.get_major_ticks()[2].label1.set_visible(False)


@pytest.mark.parametrize("change", [_move_a_line, _remove_a_label, _remove_a_tick_label])
@pytest.mark.parametrize("kind", ["tracking", "contour_error", "path", "stability"])
def test_a_visibly_changed_figure_fails_the_comparison(study, kind, change):
    """The comparison can fail: a line moved by about two pixels, an axis label or a single tick
    label removed from the stock rendering of a figure sets it beyond the tolerance."""
    jobs, out = study
    cases = next(cs for cs, k in jobs if k == kind and cs[0].contour == "circle")
    written = read_png(out / plotting.figure_name("circle", kind))
    fig = fresh_figure(cases, kind)
    fig.set_dpi(plotting.DPI)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    FigureCanvasAgg(fig).draw()  # ticks as they are drawn, for the tick label to remove
    change(fig)
    mean_abs, ssim = difference(written, stock_png(fig))
    assert ssim < MIN_SSIM, (kind, change.__name__, mean_abs, ssim)
