"""The position-domain runs against an independent reproduction's figures (issue 12).

The reference values are external: an independent implementation of the paper's
set-up (numpy and scipy, no code shared with pdsc) reported them in issue 12, as
contour error mean / max in mm, with the statistics sampled in time at 1 kHz
(``pd_sampling="time"``), PSC with Sun's integral coupling, and a lookup that holds
the slaves at a segment's end values beyond its range (tanh band of 2e-5 rad).
They are rounded to three significant digits, which is why the tolerance is 1 %
and not tighter. Before the chain-rule fix of the lookup, pdsc gave 0.214 / 2.12,
0.249 / 2.21, 0.146 / 0.366 and 0.186 / 0.573: every mean was off by 13-90 %.
"""

import pytest

from pdsc.experiments.config import StudyConfig
from pdsc.experiments.study import run_study

#: (contour, controller) -> (mean, max) contour error in mm, from issue 12.
INDEPENDENT = {
    ("zigzag", "PDC-PD"): (0.246, 0.584),
    ("zigzag", "PDSC"): (0.162, 0.639),
    ("diamond", "PDC-PD"): (0.127, 0.687),
    ("diamond", "PDSC"): (0.0975, 0.618),
}


@pytest.fixture(scope="module")
def runs():
    config = StudyConfig(contours=("zigzag", "diamond"), controllers=("PDC-PD", "PDSC"), pd_sampling="time",
                         psc_coupling="integral", jobs=2)
    return {(c.contour, c.controller): c for c in run_study(config)}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(INDEPENDENT), ids=lambda c: f"{c[0]}-{c[1]}")
def test_contour_error_agrees_with_the_independent_reproduction(runs, case):
    run = runs[case]
    assert run.error is None, run.error
    ce = run.metrics.contour_error
    mean_mm, max_mm = ce.mean[0] * 1e3, ce.max[0] * 1e3
    ref_mean, ref_max = INDEPENDENT[case]
    assert mean_mm == pytest.approx(ref_mean, rel=0.01), f"{case}: mean {mean_mm:.4f} mm vs {ref_mean}"
    assert max_mm == pytest.approx(ref_max, rel=0.01), f"{case}: max {max_mm:.4f} mm vs {ref_max}"
