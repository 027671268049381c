"""Joint friction, Eq. (42), against a hand computation and finite differences."""

import math

import numpy as np
import pytest

from pdsc.errors import PdscError
from pdsc.model.friction import NoFriction, StribeckFriction


def eq42(v, f_c=3.0, f_s=5.0, f_t=100.0, b=1.5, d=2.0):
    """Eq. (42) with the true sign, written out with the math module."""
    v = float(v)
    sgn = (v > 0) - (v < 0)
    return (f_c + (f_s - f_c) * math.exp(-((abs(v) / f_t) ** d))) * sgn + b * v


VELOCITIES = [-150.0, -20.0, -0.7, 0.3, 2.0, 50.0, 100.0, 260.0]


@pytest.mark.parametrize("v", VELOCITIES)
def test_paper_values_match_eq42_away_from_zero(v):
    # |v| >> v_smooth: tanh(v / v_smooth) = sgn(v) to machine precision.
    F = StribeckFriction()
    assert F.torque(np.array([v]))[0] == pytest.approx(eq42(v), rel=1e-12)


def test_stribeck_dip_with_a_small_stribeck_velocity():
    # With f_t = 0.2 rad/s the dip from f_s to f_c is inside the range of the test.
    F = StribeckFriction(f_c=1.0, f_s=4.0, f_t=0.2, b=0.5, d=1.5, v_smooth=1e-6)
    v = np.array([0.05, 0.2, 0.6, -0.2, -3.0])
    expected = [eq42(x, 1.0, 4.0, 0.2, 0.5, 1.5) for x in v]
    np.testing.assert_allclose(F.torque(v), expected, rtol=1e-12)
    # At v = f_t the Stribeck term has fallen to exp(-1) of its static excess.
    assert F.torque(np.array([0.2]))[0] == pytest.approx(1.0 + 3.0 / math.e + 0.5 * 0.2, rel=1e-12)


def test_per_joint_parameters():
    F = StribeckFriction(f_c=(1.0, 2.0, 3.0), f_s=(2.0, 4.0, 6.0), f_t=(0.5, 1.0, 2.0), b=(0.1, 0.2, 0.3))
    v = np.array([0.4, -1.1, 2.5])
    expected = [eq42(v[j], (1, 2, 3)[j], (2, 4, 6)[j], (0.5, 1, 2)[j], (0.1, 0.2, 0.3)[j]) for j in range(3)]
    np.testing.assert_allclose(F.torque(v), expected, rtol=1e-12)


def test_stribeck_form_multiplier():
    # f_t read as a multiplier of |v|: exp(-(f_t |v|)^d) is eq42 with the Stribeck velocity 1 / f_t.
    F = StribeckFriction(stribeck_form="multiplier", v_smooth=1e-7)
    v = np.array([-0.5, -0.012, 0.004, 0.01, 0.03, 2.0])
    np.testing.assert_allclose(F.torque(v), [eq42(x, f_t=0.01) for x in v], rtol=1e-12)
    # Past the dip (|v| >> 0.01 rad/s) only Coulomb and viscous friction are left.
    assert F.torque(np.array([1.0]))[0] == pytest.approx(3.0 + 1.5, rel=1e-12)
    with pytest.raises(PdscError, match="stribeck_form 'speed'"):
        StribeckFriction(stribeck_form="speed")


@pytest.mark.parametrize("params", [
    {},
    {"stribeck_form": "multiplier", "f_t": 20.0, "v_smooth": 0.01},
    {"f_c": 1.0, "f_s": 4.0, "f_t": 0.2, "b": 0.5, "d": 1.5, "v_smooth": 0.01},
    {"f_c": 1.0, "f_s": 4.0, "f_t": 0.3, "b": 0.0, "d": 2.0, "v_smooth": 0.05},
])
def test_derivative_matches_finite_differences(params):
    F = StribeckFriction(**params)
    vs = params.get("v_smooth", 1e-3)
    # Around zero (within a few v_smooth), across the Stribeck dip, and at speed.
    v = np.concatenate([np.linspace(-3 * vs, 3 * vs, 13), [-2.0, -0.25, 0.1, 0.31, 1.7, 40.0]])
    v = v[np.abs(v) > 1e-9]
    h = 1e-4 * vs
    fd = (F.torque(v + h) - F.torque(v - h)) / (2 * h)
    np.testing.assert_allclose(F.derivative(v), fd, rtol=1e-6, atol=1e-6)


def test_smoothing_parameter():
    b, f_s = 1.5, 5.0
    for vs in (1e-4, 1e-3, 1e-2):
        F = StribeckFriction(v_smooth=vs)
        # Odd, zero at rest, tanh(1) of the static level at v = v_smooth.
        assert F.torque(np.array([0.0]))[0] == 0.0
        v = np.array([0.3 * vs, vs, 7 * vs])
        np.testing.assert_allclose(F.torque(-v), -F.torque(v), rtol=1e-14)
        stribeck = 3.0 + 2.0 * math.exp(-((vs / 100.0) ** 2))
        assert F.torque(np.array([vs]))[0] == pytest.approx(stribeck * math.tanh(1.0) + b * vs, rel=1e-12)
        # Slope at rest: the steep viscous law that replaces sticking, f_s / v_smooth + b.
        assert F.derivative(np.array([0.0]))[0] == pytest.approx(f_s / vs + b, rel=1e-12)
    # Shrinking v_smooth approaches the discontinuous Eq. (42) at any fixed v != 0.
    v = 0.002
    gaps = [abs(StribeckFriction(v_smooth=vs).torque(np.array([v]))[0] - eq42(v)) for vs in (2e-3, 1e-3, 5e-4, 2e-4)]
    assert all(g2 < g1 for g1, g2 in zip(gaps, gaps[1:]))
    assert gaps[-1] < 1e-6


@pytest.mark.parametrize("name, value", [("f_c", -1.0), ("f_s", -0.1), ("b", -1.5), ("f_t", 0.0), ("d", -2.0),
                                         ("v_smooth", 0.0), ("f_c", (1.0, -2.0, 3.0))])
def test_invalid_parameters_raise(name, value):
    with pytest.raises(PdscError, match=rf"friction parameter {name} = .* must be"):
        StribeckFriction(**{name: value})


def test_describe_and_no_friction():
    d = StribeckFriction(v_smooth=2e-3).describe()
    assert (d["f_c"], d["f_s"], d["f_t"], d["b"], d["d"]) == (3.0, 5.0, 100.0, 1.5, 2.0)
    assert "tanh" in d["sign_smoothing"] and "0.002" in d["sign_smoothing"]
    v = np.array([-1.0, 0.0, 2.0])
    assert np.all(NoFriction().torque(v) == 0) and np.all(NoFriction().derivative(v) == 0)


@pytest.mark.parametrize("d", [0.5, 1.0, 2.0])
def test_derivative_at_rest_is_finite_for_any_exponent(d):
    # d(stribeck * tanh)/dv at 0 is stribeck(0) / v_smooth + b whatever d (for d < 1 the
    # Stribeck term's slope is infinite at 0 but multiplied by tanh(0) = 0).
    F = StribeckFriction(d=d, f_t=0.5)
    # For d = 0.5 the difference quotient converges only like sqrt(h): a tiny step.
    h = 1e-12
    fd = (F.torque(np.array([h])) - F.torque(np.array([-h])))[0] / (2 * h)
    assert F.derivative(np.array([0.0]))[0] == pytest.approx(5.0 / 1e-3 + 1.5, rel=1e-12)
    assert fd == pytest.approx(5.0 / 1e-3 + 1.5, rel=1e-5)
