"""The compiled engine against the Python one: each piece at fixed states, then whole runs."""

from dataclasses import replace

import numpy as np
import pytest

from pdsc.sim import native
from pdsc.motion.contours import paper_contour
from pdsc.control.laws import CONTROLLERS, Controller, gain_preset, make_controller
from pdsc.errors import SimulationError
from pdsc.model.friction import NoFriction, StribeckFriction
from pdsc.sim.perturbations import (BandLimitedNoise, Measurement, ModelError, NoiseDisturbance, Perturbation,
                                Quantizer, SineDisturbance, StepDisturbance, TorqueLimit)
from pdsc.motion.reference import PositionDomainReference
from pdsc.sim.closed_loop import ClosedLoop
from pdsc.sim.engine import SolverOptions, simulate
from pdsc.motion.trajectory import JointTrajectory

PY = SolverOptions(engine="python")
NATIVE = SolverOptions(engine="native")


@pytest.fixture(scope="module")
def diamond(robot):
    # Merged master segments: a lookup with several pieces and junctions.
    traj = JointTrajectory(robot, paper_contour("diamond"))
    return traj, PositionDomainReference(traj)


def test_the_extension_loads():
    assert native.available()


#: The algorithms the extension calls, each as Pinocchio's library compiles it (src/pdsc/model/robot.hpp,
#: ConstRef). A call with other argument types compiles the algorithm into the extension instead
#: (minutes of build per file) and no longer imports it.
LIBRARY_ALGORITHMS = ("aba", "crba", "integrate", "neutral", "forwardKinematics", "computeFrameJacobian",
                      "getFrameJacobianTimeVariation", "computeJointJacobiansTimeVariation", "computeABADerivatives",
                      "computeCoriolisMatrix", "computeGeneralizedGravity")


def test_the_extension_links_pinocchios_compiled_algorithms():
    import re
    import shutil
    import subprocess

    import pdsc._native
    nm = shutil.which("nm")
    assert nm, "nm (binutils, installed with g++) is needed to read the extension's imports"
    out = subprocess.run([nm, "-D", "-C", "--undefined-only", pdsc._native.__file__], capture_output=True, text=True,
                         check=True).stdout
    imported = set(re.findall(r"pinocchio::(?:impl::)?(\w+)<", out))
    assert not set(LIBRARY_ALGORITHMS) - imported, sorted(set(LIBRARY_ALGORITHMS) - imported)


# ------------------------------------------------------------------ pieces at fixed states
@pytest.mark.parametrize("friction", [StribeckFriction(), StribeckFriction(f_c=(1.0, 2.0, 3.0), f_t=0.3, d=0.7,
                                                                           v_smooth=0.05, b=(0.5, 1.0, 2.0)),
                                      StribeckFriction(stribeck_form="multiplier"),
                                      StribeckFriction(f_t=(100.0, 3.0, 0.5), stribeck_form="multiplier")])
def test_friction_matches_python(friction):
    f = native.pack_friction(friction, 3)
    for v in ([0.0, 0.0, 0.0], [1e-4, -2e-3, 0.5], [-3.0, 40.0, -150.0], [1e-9, -1e-12, 7.0]):
        v = np.array(v)
        np.testing.assert_allclose(f.torque(v), friction.torque(v), rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(f.derivative(v), friction.derivative(v), rtol=1e-12, atol=1e-12)


def test_desired_motion_matches_python(zigzag):
    traj, _ = zigzag
    tr = native.pack_trajectory(traj)
    b = traj.contour.boundaries
    times = np.concatenate([np.linspace(-0.1, traj.duration + 0.1, 97), b, b - 1e-9, b + 1e-9])
    for t in times:
        for got, want in zip(tr.at(float(t)), traj.at(float(t))):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_lookup_matches_python_inside_and_beyond_the_range(zigzag, diamond):
    for _, ref in (zigzag, diamond):
        r = native.pack_reference(ref)
        for seg in ref.segments:
            t = 0.5 * (seg.t_start + seg.t_end)
            w = ref.margin
            # inside, at the ends, inside the band, far beyond it on both sides
            xs = np.concatenate([np.linspace(seg.q_min, seg.q_max, 41),
                                 [seg.q_min - 0.3 * w, seg.q_max + 0.7 * w, seg.q_min - 3 * w, seg.q_max + 5 * w,
                                  seg.q_min - 0.2, seg.q_max + 0.2]])
            for piece in range(len(seg.pieces)):
                for x in xs:
                    _, v, d, dd = ref.lookup(t, float(x), piece)
                    got = r.lookup(t, float(x), piece)
                    np.testing.assert_allclose(got[0], v, rtol=1e-12, atol=1e-12)
                    np.testing.assert_allclose(got[1], d, rtol=1e-11, atol=1e-11)
                    np.testing.assert_allclose(got[2], dd, rtol=1e-10, atol=1e-8)


def perturbations():
    noise = BandLimitedNoise(sigma=1e-4, bandwidth=30.0, n_components=64, seed=3)
    yield "none", Perturbation()
    yield "noise", Perturbation(measurement=Measurement(noise=noise))
    yield "quantised", Perturbation(measurement=Measurement(noise=noise, quantizer=Quantizer.from_bits(14)))
    # (with an encoder as well, the filtered loop is stiff enough to stall both engines alike)
    yield "filtered", Perturbation(measurement=Measurement(velocity="filtered", velocity_cutoff=150.0))
    yield "limited", Perturbation(torque_limit=TorqueLimit((40.0, 30.0, 5.0)))
    yield "tanh-limited", Perturbation(torque_limit=TorqueLimit(20.0, form="tanh"))
    yield "disturbed", Perturbation(disturbances=(StepDisturbance((1.0, -2.0, 0.5), t_on=0.3, rise_time=0.1),
                                                  SineDisturbance(0.7, frequency=3.0, phase=0.2),
                                                  NoiseDisturbance(BandLimitedNoise(0.5, n_components=32, seed=1))))


def law_cases():
    for name in CONTROLLERS:
        yield name, {}
    yield "PSC", {"psc_coupling": "integral"}


@pytest.mark.parametrize("pname, perturbation", list(perturbations()), ids=[p[0] for p in perturbations()])
@pytest.mark.parametrize("name, kw", list(law_cases()), ids=[n + str(k) for n, k in law_cases()])
def test_rhs_jacobian_and_torque_match_python(robot, zigzag, diamond, name, kw, pname, perturbation):
    rng = np.random.default_rng(7)
    for traj, ref in (zigzag, diamond):
        gains = gain_preset("linear")
        plant, ctrl, friction = perturbation.apply(robot, make_controller(name, gains, traj, ref, **kw),
                                                   StribeckFriction())
        loop = ClosedLoop(plant, ctrl, friction)
        nx = 2 * robot.nv + ctrl.n_internal
        spec = native.pack(plant, ctrl, traj, friction, NATIVE, np.zeros(nx), np.zeros(1), [0.0, traj.duration])
        for _ in range(6):
            t = float(rng.uniform(0, traj.duration))
            th = traj.at(t)[0] + rng.normal(0, 2e-3, robot.nv)
            x = np.concatenate([th, rng.normal(0, 0.5, robot.nv), rng.normal(0, 1e-3, ctrl.n_internal)])
            pieces = 0
            ctrl.reset()
            if name in ("PDSC", "PDC-PD"):
                # the mode the simulator would be in at this master angle
                while (g := ctrl.switching_surface(t, th)) is not None and g >= 0:
                    ctrl.switch(t)
                    pieces += 1
            probe = native._native.Probe(spec)
            probe.set_pieces(t, pieces)
            np.testing.assert_allclose(probe.torque(t, x), ctrl.torque(t, *loop.split(x)), rtol=1e-10, atol=1e-8)
            np.testing.assert_allclose(probe.rhs(t, x), loop.rhs(t, x), rtol=1e-9, atol=1e-7)
            J, Jp = probe.jacobian(t, x), loop.jacobian(t, x)
            np.testing.assert_allclose(J, Jp, rtol=1e-9, atol=1e-7 * np.abs(Jp).max())


@pytest.mark.parametrize("name", ["PDSC", "PDC-PD"])
def test_the_hand_over_at_a_reversal_matches_python(robot, diamond, name):
    """Inside the lookup's hand-over between the diamond's segments (t = 3 s), master short of the turn."""
    traj, _ = diamond
    ref = PositionDomainReference(traj, reversal_blend=0.02)
    ctrl = make_controller(name, gain_preset("linear"), traj, ref)
    loop = ClosedLoop(robot, ctrl, StribeckFriction())
    spec = native.pack(robot, ctrl, traj, StribeckFriction(), NATIVE, np.zeros(2 * robot.nv), np.zeros(1),
                       [0.0, traj.duration])
    probe = native._native.Probe(spec)
    ctrl.reset()
    ctrl.switch(1.0)  # the first segment's junction passed, as in a run
    probe.set_pieces(1.0, 1)
    rng = np.random.default_rng(3)
    t_k, tau = ref.segments[1].t_start, ref.reversal_blend
    for u in (0.0, 1e-3, 0.25, 0.5, 0.8, 1.0):
        t = t_k + u * tau
        th = traj.at(t)[0] + rng.normal(0, 2e-3, robot.nv)
        th[0] = ref.segments[0].q_min + 6e-4
        x = np.concatenate([th, rng.normal(0, 0.02, robot.nv)])
        np.testing.assert_allclose(probe.torque(t, x), ctrl.torque(t, *loop.split(x)), rtol=1e-10, atol=1e-8)
        np.testing.assert_allclose(probe.rhs(t, x), loop.rhs(t, x), rtol=1e-9, atol=1e-7)
        J, Jp = probe.jacobian(t, x), loop.jacobian(t, x)
        np.testing.assert_allclose(J, Jp, rtol=1e-9, atol=1e-7 * np.abs(Jp).max())
        # ... and the Python Jacobian is the derivative of its right-hand side (the r_t terms included).
        h = 1e-7
        fd = np.column_stack([(loop.rhs(t, x + h * e) - loop.rhs(t, x - h * e)) / (2 * h) for e in np.eye(len(x))])
        np.testing.assert_allclose(Jp, fd, rtol=1e-5, atol=1e-5 * np.abs(Jp).max())


# ------------------------------------------------------------------ whole runs
def assert_runs_agree(a, b, rel=5e-3):
    """The two engines' logs: same samples; errors within ``rel`` of their largest value.

    Torques are compared in RMS over the run: where the master stops, the slaves'
    torque divides by the master-rate floor (Kd / v_min ~ 1e5 N m s/rad), so a
    single sample can differ by far more than the runs do.
    """
    assert a.status == b.status == "ok"
    np.testing.assert_array_equal(a.t, b.t)
    e_scale = np.abs(b.tracking_error).max(axis=0)
    assert np.all(np.abs(a.tracking_error - b.tracking_error).max(axis=0) <= rel * e_scale)
    rms = lambda x: np.sqrt(np.mean(x ** 2, axis=0))  # noqa: E731
    assert np.all(rms(a.tau - b.tau) <= rel * rms(b.tau))


@pytest.mark.parametrize("name, kw", list(law_cases()), ids=[n + str(k) for n, k in law_cases()])
def test_a_run_agrees_between_engines(robot, diamond, name, kw):
    traj, ref = diamond
    runs = [simulate(robot, make_controller(name, gain_preset("linear"), traj, ref, **kw), traj, options=o,
                     t_end=2.5) for o in (NATIVE, PY)]
    assert runs[0].stats["engine"] == "native" and runs[0].stats["integrator"] == "radau5"
    assert runs[1].stats["engine"] == "python" and "engine_reason" not in runs[1].stats
    assert_runs_agree(*runs)
    if name in ("PDSC", "PDC-PD"):
        assert runs[0].stats["events"] >= 1  # the diamond's junctions were crossed as events


@pytest.mark.parametrize("pname, perturbation", list(perturbations())[1:], ids=[p[0] for p in perturbations()][1:])
def test_perturbed_runs_agree_between_engines(robot, zigzag, pname, perturbation):
    traj, ref = zigzag
    # Each quantum crossing is a discontinuity that the step control resolves: the Python
    # engine needs about a minute for a quantised second, so that case runs 0.3 s.
    t_end = 0.3 if pname == "quantised" else 1.0
    runs = []
    # At the default tolerances the solvers' own error in the disturbed run reaches the torque
    # threshold (RMS 0.028-0.030 N m on joint 2 against 0.028, shifting with any change of the
    # steps); at a tenth of them it is 0.002, so a difference of the engines stands out.
    for o in (NATIVE.tightened(10), PY.tightened(10)):
        plant, ctrl, fr = perturbation.apply(robot, make_controller("PDSC", gain_preset("linear"), traj, ref),
                                             StribeckFriction())
        runs.append(simulate(plant, ctrl, traj, fr, options=o, t_end=t_end))
    assert runs[0].stats["engine"] == "native"
    assert_runs_agree(*runs)


def test_model_error_plant_agrees_between_engines(robot, zigzag):
    traj, ref = zigzag
    me = Perturbation(model_error=ModelError(payload_mass=0.5, payload_radius=0.02, mass_scale=(1.1, 0.9, 1.2),
                                             friction_scale=1.3))
    runs = []
    for o in (NATIVE, PY):
        plant, ctrl, fr = me.apply(robot, make_controller("TDC-PD", gain_preset("linear"), traj), StribeckFriction())
        runs.append(simulate(plant, ctrl, traj, fr, options=o, t_end=1.0))
    assert_runs_agree(*runs)
    nominal = simulate(robot, make_controller("TDC-PD", gain_preset("linear"), traj), traj, t_end=1.0)
    # The plant really is the perturbed model: the nominal run differs by far more than the engines do.
    assert np.abs(nominal.tracking_error - runs[0].tracking_error).max() > 0.05 * np.abs(runs[0].tracking_error).max()


def test_zoh_agrees_and_diverges_like_python(robot, zigzag):
    traj, _ = zigzag
    runs = [simulate(robot, make_controller("TDC-PD", gain_preset("linear"), traj), traj,
                     options=replace(o, zoh_rate=2e5), t_end=0.02) for o in (NATIVE, PY)]
    assert_runs_agree(*runs, rel=1e-2)
    errs = []
    for o in (NATIVE, PY):
        with pytest.raises(SimulationError) as exc:
            simulate(robot, make_controller("TDC-PD", gain_preset("linear"), traj), traj,
                     options=replace(o, zoh_rate=1000.0), t_end=0.5)
        errs.append(exc.value)
    for e in errs:
        assert str(e).startswith("TDC-PD on zigzag: joint ") and e.result.status == "diverged"
        assert 0 < e.t < 0.05 and len(e.result.t) >= 2
    assert errs[0].t == pytest.approx(errs[1].t, abs=2e-3)


def test_divergence_is_reported_alike(robot, zigzag):
    traj, ref = zigzag
    g = replace(gain_preset("linear"), Kp=(1e-3,) * 3, Kd=(1e-3,) * 3)
    res = [simulate(robot, make_controller("PDSC", g, traj, ref), traj, NoFriction(), options=o,
                    raise_on_failure=False) for o in (NATIVE, PY)]
    for r in res:
        assert r.status == "diverged" and "rad off its desired angle at t = " in r.message
    a, b = (r.message.split(" is ")[0] for r in res)
    assert a == b  # the same joint, worded the same
    assert res[0].stats["t_end"] == pytest.approx(res[1].stats["t_end"], abs=5e-3)
    assert len(res[0].t) == pytest.approx(len(res[1].t), abs=5)


def test_max_steps_stall_is_reported(robot, zigzag):
    traj, _ = zigzag
    with pytest.raises(SimulationError) as exc:
        simulate(robot, make_controller("TDC-PD", gain_preset("linear"), traj), traj,
                 options=SolverOptions(max_steps=5))
    assert exc.value.result.status == "stalled" and "5 solver steps by t = " in str(exc.value)
    assert exc.value.result.stats["engine"] == "native"


class HalfPD(Controller):
    """A user's controller written in Python: it must run on the Python engine."""

    name = "half-PD"

    def __init__(self, traj):
        self.traj = traj

    def torque(self, t, theta, theta_dot, z):
        qd, vd, _ = self.traj.at(t)
        return 4000.0 * (qd - theta) + 4000.0 * (vd - theta_dot)

    def partials(self, t, theta, theta_dot, z):
        n = len(theta)
        return -4000.0 * np.eye(n), -4000.0 * np.eye(n), np.zeros((n, 0))


def test_python_controller_runs_on_the_python_engine_and_says_so(robot, zigzag):
    traj, _ = zigzag
    res = simulate(robot, HalfPD(traj), traj, t_end=0.2)
    assert res.status == "ok" and res.stats["engine"] == "python"
    assert "'half-PD' (HalfPD) is written in Python" in res.stats["engine_reason"]
    bdf = simulate(robot, make_controller("TDC-PD", gain_preset("linear"), traj), traj,
                   options=SolverOptions(method="BDF"), t_end=0.1)
    assert bdf.stats["engine"] == "python" and "'BDF' is a scipy solver" in bdf.stats["engine_reason"]


def test_unknown_engine():
    with pytest.raises(ValueError, match="unknown engine 'fortran'"):
        SolverOptions(engine="fortran")


@pytest.mark.slow
def test_the_study_summary_agrees_between_engines():
    # All 16 runs (4 paper contours x 4 controllers): every statistic of summary.csv within 0.5 %.
    from pdsc.experiments.config import StudyConfig
    from pdsc.experiments.outputs import summary_rows
    from pdsc.experiments.study import run_study
    rows = {}
    for engine in ("native", "python"):
        config = StudyConfig(solver=SolverOptions(engine=engine), jobs=2)
        results = run_study(config)
        assert all(c.error is None and c.simulation.stats["engine"] == engine for c in results)
        rows[engine] = summary_rows(results)
    assert len(rows["native"]) == len(rows["python"]) > 16
    for a, b in zip(rows["native"], rows["python"]):
        assert a[:4] == b[:4]
        for stat, x, y in zip(("mean", "sd", "max"), a[4:], b[4:]):
            assert abs(x - y) <= 5e-3 * abs(y), (a[:4], stat, x, y)
