"""The closed loop: analytic Jacobian, energy conservation, an independent integration, tolerances, failures."""

import re
import zlib
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from pdsc.motion.contours import paper_contour
from pdsc.control.laws import CONTROLLERS, Controller, gain_preset, make_controller
from pdsc.errors import SimulationError
from pdsc.model.friction import NoFriction, StribeckFriction
from pdsc.motion.reference import PositionDomainReference
from pdsc.model.robot import load_robot
from pdsc.sim.closed_loop import ClosedLoop
from pdsc.sim.engine import SolverOptions, simulate
from pdsc.experiments.case import prepare, run_case
from pdsc.experiments.config import StudyConfig
from pdsc.motion.trajectory import JointTrajectory


@pytest.fixture(scope="module")
def robot():
    return load_robot()


@pytest.fixture(scope="module")
def contours(robot):
    out = {}
    for name in ("zigzag", "circle"):
        traj = JointTrajectory(robot, paper_contour(name))
        out[name] = (traj, PositionDomainReference(traj))
    return out


class ZeroTorque(Controller):
    """tau = 0: the open-loop arm."""

    name = "zero"

    def torque(self, t, theta, theta_dot, z):
        return np.zeros(len(theta))

    def partials(self, t, theta, theta_dot, z):
        n = len(theta)
        return np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, 0))

    def describe(self):
        return {"controller": self.name}


def eq42_smoothed(v, v_smooth=1e-3):
    return (3.0 + 2.0 * np.exp(-((np.abs(v) / 100.0) ** 2))) * np.tanh(v / v_smooth) + 1.5 * v


# ------------------------------------------------------------------ analytic Jacobian
def jacobian_cases():
    for name in CONTROLLERS:
        for contour in ("zigzag", "circle"):
            yield name, contour, {}
    yield "PSC", "circle", {"psc_coupling": "integral"}


@pytest.mark.parametrize("name, contour, kw", list(jacobian_cases()))
@pytest.mark.parametrize("friction", [StribeckFriction(), StribeckFriction(v_smooth=0.05), NoFriction()],
                         ids=["stribeck", "stribeck-smooth", "nofriction"])
def test_jacobian_matches_finite_differences_of_rhs(robot, contours, name, contour, kw, friction):
    traj, ref = contours[contour]
    gains = gain_preset("linear" if contour == "zigzag" else "nonlinear")
    ctrl = make_controller(name, gains, traj, ref, **kw)
    loop = ClosedLoop(robot, ctrl, friction)
    # a seed of its own per case, the same in every process (str hashes are salted per process)
    rng = np.random.default_rng(zlib.crc32(f"{name}/{contour}".encode()))
    n = 2 * robot.nv + ctrl.n_internal
    for t in rng.uniform(0.05, traj.duration - 0.05, 3):
        q, v, _ = traj.at(t)
        x = np.concatenate([q + 0.02 * rng.standard_normal(3), v + 0.2 * rng.standard_normal(3),
                            1e-3 * rng.standard_normal(ctrl.n_internal)])
        J = loop.jacobian(t, x)
        # well below the lookup's saturation band, whose derivatives scale as 1 / margin^k
        h = 1e-3 * ref.margin
        fd = np.empty((n, n))
        for i in range(n):
            xp, xm = x.copy(), x.copy()
            xp[i] += h
            xm[i] -= h
            fd[:, i] = (loop.rhs(t, xp) - loop.rhs(t, xm)) / (2 * h)
        scale = np.abs(fd).max()
        np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-6 * scale)


# ------------------------------------------------------------------ open loop: energy
def test_open_loop_conserves_energy_without_friction(robot, contours):
    traj, _ = contours["zigzag"]
    opts = SolverOptions(rtol=1e-10, atol=1e-12, max_error=1e9, max_velocity=1e9)
    res = simulate(robot, ZeroTorque(), traj, NoFriction(), opts, t_end=1.5)
    model, data = robot.model, robot.model.createData()
    ke, pe = [], []
    for th, thd in zip(res.theta, res.theta_dot):
        q = pin.integrate(model, pin.neutral(model), th)
        ke.append(pin.computeKineticEnergy(model, data, q, thd))
        pe.append(pin.computePotentialEnergy(model, data, q))
    ke, pe = np.array(ke), np.array(pe)
    energy = ke + pe
    # The arm falls and swings: a large exchange between the two forms...
    assert ke.max() > 1.0 and np.ptp(pe) > 1.0
    # ...with a total that stays put.
    assert np.abs(energy - energy[0]).max() < 1e-9 * ke.max()


def test_open_loop_loses_energy_with_friction(robot, contours):
    traj, _ = contours["zigzag"]
    opts = SolverOptions(rtol=1e-8, atol=1e-10, max_error=1e9, max_velocity=1e9)
    res = simulate(robot, ZeroTorque(), traj, StribeckFriction(), opts, t_end=1.0)
    model, data = robot.model, robot.model.createData()
    energy = np.array([pin.computeKineticEnergy(model, data, th, thd) + pin.computePotentialEnergy(model, data, th)
                       for th, thd in zip(res.theta, res.theta_dot)])
    # Friction only dissipates, at the rate F(qd) . qd.
    assert np.all(np.diff(energy) < 0)
    power = np.einsum("ij,ij->i", eq42_smoothed(res.theta_dot), res.theta_dot)
    dissipated = np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(res.t))
    assert energy[0] - energy[-1] == pytest.approx(dissipated, rel=1e-3)


# ------------------------------------------------------------------ an independent integration
def test_tdc_pd_agrees_with_an_independent_tight_integration(robot, contours):
    traj, _ = contours["zigzag"]
    g = gain_preset("linear")
    Kp, Kd = np.array(g.Kp), np.array(g.Kd)
    model, data = robot.model, robot.model.createData()

    def rhs(t, x):
        th, thd = x[:3], x[3:]
        q_d, v_d, _ = traj.at(t)
        tau = Kp * (q_d - th) + Kd * (v_d - thd)
        return np.concatenate([thd, pin.aba(model, data, pin.integrate(model, pin.neutral(model), th), thd,
                                            tau - eq42_smoothed(thd))])

    res = simulate(robot, make_controller("TDC-PD", g, traj), traj)
    # Logged at 1 kHz from rest on the desired initial configuration.
    np.testing.assert_allclose(res.t, np.arange(len(res.t)) * 1e-3, atol=1e-12)
    assert res.t[-1] == pytest.approx(traj.duration)
    np.testing.assert_allclose(res.theta[0], traj.at(0.0)[0], atol=0)
    assert np.all(res.theta_dot[0] == 0)
    x0 = np.concatenate([traj.at(0.0)[0], np.zeros(3)])
    ref = solve_ivp(rhs, (0.0, traj.duration), x0, method="LSODA", rtol=1e-10, atol=1e-12, t_eval=res.t)
    assert ref.success
    th_ref, thd_ref = ref.y[:3].T, ref.y[3:].T
    e_scale = np.abs(res.theta_d - th_ref).max()
    assert e_scale > 1e-4  # the errors being compared are not trivially small
    # The default tolerances: states within 0.1 % of the tracking error's size.
    assert np.abs(res.theta - th_ref).max() < 1e-3 * e_scale
    assert np.abs(res.theta_dot - thd_ref).max() < 1e-3 * np.abs(res.theta_dot_d - thd_ref).max()
    # The logged torque is the law at the logged state.
    tau_ref = Kp * (res.theta_d - res.theta) + Kd * (res.theta_dot_d - res.theta_dot)
    np.testing.assert_allclose(res.tau, tau_ref, rtol=1e-9, atol=1e-9)
    # Tightened, the two integrations agree to the tight tolerance.
    tight = simulate(robot, make_controller("TDC-PD", g, traj), traj, options=SolverOptions().tightened(1e4),
                     t_end=1.5)
    n = len(tight.t)
    assert np.abs(tight.theta - th_ref[:n]).max() < 1e-8


# ------------------------------------------------------------------ default tolerances
@pytest.mark.slow
@pytest.mark.parametrize("contour, controllers", [
    ("zigzag", CONTROLLERS),
    ("epitrochoid", CONTROLLERS),
    # Merged master segments: the position-domain lookup switches pieces at a junction.
    ("diamond", ("PDC-PD", "PDSC")),
], ids=["zigzag", "epitrochoid", "diamond-position-domain"])
def test_statistics_stable_when_tolerances_are_tightened_100x(contour, controllers):
    config = StudyConfig()
    prepared = prepare(config, contour)
    tight = replace(config, solver=config.solver.tightened(100.0))
    for name in controllers:
        a = run_case(config, contour, name, prepared=prepared)
        b = run_case(tight, contour, name, prepared=prepared)
        assert a.error is None and b.error is None
        assert b.simulation.stats["rtol"] == pytest.approx(config.solver.rtol / 100)
        rows_a, rows_b = a.metrics.rows(), b.metrics.rows()
        assert [r[:4] for r in rows_a] == [r[:4] for r in rows_b]
        for ra, rb in zip(rows_a, rows_b):
            for k, stat in enumerate(("mean", "sd", "max")):
                assert abs(ra[4 + k] - rb[4 + k]) < 5e-3 * abs(rb[4 + k]), (name, ra[2], ra[3], stat)


# ------------------------------------------------------------------ failures
def test_zoh_at_1khz_diverges_with_a_clear_error(robot, contours):
    traj, _ = contours["zigzag"]
    ctrl = make_controller("TDC-PD", gain_preset("linear"), traj)
    with pytest.raises(SimulationError) as exc:
        simulate(robot, ctrl, traj, options=SolverOptions(zoh_rate=1000.0), t_end=0.5)
    err = exc.value
    msg = str(err)
    assert msg.startswith("TDC-PD on zigzag: ")
    assert any(f"joint {j!r}" in msg for j in robot.joint_names)
    assert f"t = {err.t:.6f} s" in msg and "state theta = " in msg
    assert 0 < err.t < 0.05  # within a few milliseconds
    res = err.result
    assert res.status == "diverged" and res.message == msg
    assert len(res.t) >= 2 and res.t[-1] <= err.t + 1e-12 and err.t - res.t[-1] <= 1e-3
    assert np.all(np.isfinite(res.theta)) and res.theta.shape == (len(res.t), 3)
    assert err.state.shape == (6,)
    # Not raised: the same partial result, with its status.
    again = simulate(robot, make_controller("TDC-PD", gain_preset("linear"), traj), traj,
                     options=SolverOptions(zoh_rate=1000.0), t_end=0.5, raise_on_failure=False)
    assert again.status == "diverged" and len(again.t) == len(res.t)


def test_zoh_converges_to_the_continuous_loop_at_a_high_rate(robot, contours):
    # The ZOH mode is the continuous loop's limit: at 200 kHz TDC-PD is stable and close.
    traj, _ = contours["zigzag"]
    g = gain_preset("linear")
    cont = simulate(robot, make_controller("TDC-PD", g, traj), traj, t_end=0.02)
    zoh = simulate(robot, make_controller("TDC-PD", g, traj), traj, options=SolverOptions(zoh_rate=2e5), t_end=0.02)
    assert zoh.status == "ok"
    e = np.abs(cont.tracking_error).max()
    assert np.abs(zoh.theta - cont.theta).max() < 0.05 * e


def test_absurd_gains_diverge_naming_time_and_joint(robot, contours):
    # Gains far too small to hold the arm against gravity: without friction (whose static
    # level would hold it) it falls off its path.
    traj, ref = contours["zigzag"]
    g = replace(gain_preset("linear"), Kp=(1e-3,) * 3, Kd=(1e-3,) * 3)
    for name in ("TDC-PD", "PDSC"):
        res = simulate(robot, make_controller(name, g, traj, ref), traj, NoFriction(), raise_on_failure=False)
        assert res.status == "diverged"
        assert "rad off its desired angle at t = " in res.message and "limit 1" in res.message
        assert any(f"joint {j!r}" in res.message for j in robot.joint_names)
        assert 0.1 < res.t[-1] < 2.0
        # The time named is where the run stopped, and the log reaches it.
        t_msg = float(re.search(r"at t = ([0-9.]+) s", res.message).group(1))
        assert t_msg == pytest.approx(res.stats["t_end"], abs=1e-6)
        assert res.t[-1] <= t_msg + 1e-9 < res.t[-1] + 1e-3
        assert np.abs(res.tracking_error[-1]).max() > 0.5


def test_stall_is_reported(robot, contours):
    traj, _ = contours["zigzag"]
    with pytest.raises(SimulationError, match=r"stalled|max_steps") as exc:
        simulate(robot, make_controller("TDC-PD", gain_preset("linear"), traj), traj,
                 options=SolverOptions(max_steps=5))
    assert exc.value.result.status == "stalled" and "5 solver steps by t = " in str(exc.value)


def test_unknown_solver():
    with pytest.raises(ValueError, match="unknown solver 'RK45'"):
        SolverOptions(method="RK45")


# ------------------------------------------------------------------ observers
class Recorder:
    def __init__(self):
        self.calls = []

    def on_start(self, robot, path, label):
        self.calls.append(("start", path, label))

    def on_log(self, t, theta):
        self.calls.append(("log", np.array(t), np.array(theta)))

    def on_finish(self, t, theta):
        self.calls.append(("finish", np.array(t), np.array(theta)))


def test_observers_see_growing_chunks(robot, contours):
    traj, ref = contours["zigzag"]
    rec = Recorder()
    res = simulate(robot, make_controller("PDSC", gain_preset("linear"), traj, ref), traj, observers=[rec],
                   t_end=0.4)
    kinds = [c[0] for c in rec.calls]
    assert kinds[0] == "start" and kinds[-1] == "finish" and set(kinds[1:-1]) == {"log"}
    _, path, label = rec.calls[0]
    assert label == "PDSC" and path.shape[1] == 3 and len(path) > 100
    chunks = [c for c in rec.calls if c[0] == "log"]
    assert len(chunks) > 5
    ends = [c[1][-1] for c in chunks]
    assert all(b > a for a, b in zip(ends, ends[1:]))
    np.testing.assert_array_equal(np.concatenate([c[1] for c in chunks]), res.t)
    np.testing.assert_array_equal(np.concatenate([c[2] for c in chunks]), res.theta)
    np.testing.assert_array_equal(rec.calls[-1][1], res.t)


def test_result_frame_and_npz(robot, contours, tmp_path):
    traj, _ = contours["zigzag"]
    res = simulate(robot, make_controller("TDC-PD", gain_preset("linear"), traj), traj, t_end=0.1)
    df = res.to_frame()
    assert len(df) == len(res.t) == 101
    np.testing.assert_array_equal(df["e2"].to_numpy(), res.theta_d[:, 1] - res.theta[:, 1])
    res.save_npz(tmp_path / "r.npz")
    with np.load(tmp_path / "r.npz") as f:
        np.testing.assert_array_equal(f["theta"], res.theta)
        assert str(f["controller"]) == "TDC-PD" and str(f["status"]) == "ok"
