"""A sweep's spec and its runs: :class:`SweepSpec` (YAML, a Python file, or a dict) of
parameter levels, expanded into :class:`RunParams`, one closed-loop run each.

Spec format::

    name: robustness
    base:                    # every run (a list here is a per-joint vector)
      contour: zigzag
      rtol: 1.0e-5
    grid:                    # the Cartesian product of these levels (each a list)
      controller: [TDC-PD, PSC, PDC-PD, PDSC]
      noise_sigma: [0.0, 1.0e-4, 1.0e-3]
    sweeps:                  # optional: several grids (groups), each over `base`
      - name: payload
        base: {rtol: 1.0e-6}
        grid: {controller: [PDSC], payload_mass: [0.0, 0.5]}

With ``sweeps`` a top-level ``grid`` is one more group (named ``grid``). Runs
with identical parameters in several groups run once. A Python spec file
defines ``SPEC = {...}`` in that format. ``pdsc sweep --params`` lists the
parameters.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from pdsc.control.laws import CONTROLLERS, Gains, MasterRateFloor
from pdsc.errors import PdscError
from pdsc.experiments.config import StudyConfig
from pdsc.model.robot import PLANAR_NAME, REGISTRY, urdf_file
from pdsc.motion.contours import PAPER_CONTOURS, paper_contour
from pdsc.motion.trajectory import IKOptions
from pdsc.sim.engine import ENGINES, SOLVERS, SolverOptions, run_span
from pdsc.sim.perturbations import (
    SATURATIONS,
    VELOCITY_ESTIMATES,
    BandLimitedNoise,
    Measurement,
    ModelError,
    NoiseDisturbance,
    Perturbation,
    Quantizer,
    SineDisturbance,
    StepDisturbance,
    TorqueLimit,
)
from pdsc.util.files import file_digests
from pdsc.util.validation import check_document_size, check_number

__all__ = ["MAX_SPEC_BYTES", "RunParams", "SweepSpec"]

#: The largest sweep spec file read (bytes); what it expands to is bounded too
#: (:func:`pdsc.util.validation.check_document_size`).
MAX_SPEC_BYTES = 1024 * 1024

#: Ranges of the numeric parameters: (low, low excluded, high, high excluded); None for none.
POSITIVE, NONNEGATIVE, OPEN_UNIT = (0.0, True, None, False), (0.0, False, None, False), (0.0, True, 1.0, True)
AT_LEAST_ONE, ANY = (1, False, None, False), None



def _param(default, kind, unit="", doc="", choices=None, bounds=ANY):
    return field(default=default, metadata={"kind": kind, "unit": unit, "doc": doc, "choices": choices,
                                            "bounds": bounds})


@dataclass(frozen=True)
class RunParams:
    """The parameters of one run of a sweep; every field is a table column.

    Kinds: ``float``, ``int``, ``str``, ``vec`` (a scalar for every joint or a
    per-joint list); a trailing ``?`` allows null. Zero levels switch a
    perturbation off. See ``pdsc sweep --params`` for the list with units.
    """

    contour: str = _param("zigzag", "str", "", "paper contour", PAPER_CONTOURS)
    controller: str = _param("PDSC", "str", "", "controller", CONTROLLERS)
    t_end: float | None = _param(None, "float?", "s", "cut the run at this time (null: the whole contour)",
                                 bounds=POSITIVE)
    gain_scale: float = _param(1.0, "float", "", "factor on the study's Kp and Kd (the paper's on its arm)",
                               bounds=POSITIVE)
    kp_scale: float = _param(1.0, "float", "", "further factor on Kp", bounds=POSITIVE)
    kd_scale: float = _param(1.0, "float", "", "further factor on Kd", bounds=POSITIVE)
    B: float | tuple | None = _param(None, "vec?", "", "synchronization gain B (PSC, PDSC; null: the study's)",
                                     bounds=NONNEGATIVE)
    v_min: float = _param(MasterRateFloor.v_min, "float", "rad/s", "master-rate floor of the relative derivative",
                          bounds=POSITIVE)
    floor_form: str = _param(MasterRateFloor.form, "str", "", "master-rate floor form", ("max", "smooth"))
    psc_coupling: str = _param("proportional", "str", "", "PSC coupling", ("proportional", "integral"))
    elbow: int = _param(1, "int", "", "IK elbow branch (+1: q2 >= 0)", (1, -1))
    noise_sigma: float | tuple = _param(0.0, "vec", "rad", "RMS measurement noise on each joint angle",
                                        bounds=NONNEGATIVE)
    noise_bandwidth: float = _param(BandLimitedNoise.bandwidth, "float", "Hz", "measurement noise bandwidth",
                                    bounds=POSITIVE)
    noise_components: int = _param(BandLimitedNoise.n_components, "int", "", "sinusoids per noise channel",
                                   bounds=AT_LEAST_ONE)
    velocity_estimate: str = _param(Measurement.velocity, "str", "", "velocity the controller gets",
                                    VELOCITY_ESTIMATES)
    velocity_cutoff: float = _param(Measurement.velocity_cutoff, "float", "Hz", "filtered-derivative cutoff",
                                    bounds=POSITIVE)
    encoder_bits: int | None = _param(None, "int?", "bits", "encoder resolution (null: no quantisation)",
                                      bounds=AT_LEAST_ONE)
    quantizer_smoothing: float = _param(Quantizer.smoothing, "float", "", "smoothing of the encoder staircase",
                                        bounds=OPEN_UNIT)
    torque_limit: float | tuple | None = _param(None, "vec?", "N m", "actuator torque limit (null: none)",
                                                bounds=POSITIVE)
    saturation: str = _param(TorqueLimit.form, "str", "", "torque saturation form", SATURATIONS)
    step_torque: float | tuple = _param(0.0, "vec", "N m", "step disturbance torque")
    step_time: float = _param(StepDisturbance.t_on, "float", "s", "step disturbance onset", bounds=NONNEGATIVE)
    step_rise: float = _param(StepDisturbance.rise_time, "float", "s", "step disturbance rise time", bounds=POSITIVE)
    sine_torque: float | tuple = _param(0.0, "vec", "N m", "sinusoidal disturbance amplitude")
    sine_frequency: float = _param(SineDisturbance.frequency, "float", "Hz", "sinusoidal disturbance frequency",
                                   bounds=NONNEGATIVE)
    disturbance_sigma: float | tuple = _param(0.0, "vec", "N m", "RMS band-limited torque disturbance",
                                              bounds=NONNEGATIVE)
    disturbance_bandwidth: float = _param(20.0, "float", "Hz", "torque disturbance bandwidth", bounds=POSITIVE)
    payload_mass: float = _param(0.0, "float", "kg", "payload at the end-effector frame", bounds=NONNEGATIVE)
    payload_radius: float = _param(0.0, "float", "m", "payload sphere radius (0: point mass)", bounds=NONNEGATIVE)
    mass_scale: float | tuple = _param(1.0, "vec", "", "factor on link masses (plant only)", bounds=POSITIVE)
    inertia_scale: float | tuple = _param(1.0, "vec", "", "factor on link rotational inertias (plant only)",
                                          bounds=POSITIVE)
    friction_scale: float = _param(1.0, "float", "", "factor on the plant's dry friction f_c, f_s", bounds=NONNEGATIVE)
    viscous_scale: float = _param(1.0, "float", "", "factor on the plant's viscous friction b", bounds=NONNEGATIVE)
    seed: int = _param(0, "int", "", "seed of every random signal of the run", bounds=NONNEGATIVE)
    engine: str = _param(SolverOptions.engine, "str", "", "closed-loop engine", ENGINES)
    method: str = _param(SolverOptions.method, "str", "", "ODE solver of the python engine", tuple(SOLVERS))
    rtol: float = _param(SolverOptions.rtol, "float", "", "solver relative tolerance", bounds=POSITIVE)
    atol: float = _param(SolverOptions.atol, "float", "", "solver absolute tolerance", bounds=POSITIVE)
    max_steps: int = _param(SolverOptions.max_steps, "int", "", "solver steps after which a run is 'stalled'",
                            bounds=AT_LEAST_ONE)
    pd_sampling: str = _param("master", "str", "", "sampling of the position-domain metrics", ("master", "time"))
    urdf: str | None = _param(None, "str?", "", "robot (null: the bundled 3R arm)")

    # ------------------------------------------------------------------ construction
    @classmethod
    def names(cls):
        return [f.name for f in fields(cls)]

    @classmethod
    def from_dict(cls, values: dict, where="<dict>") -> "RunParams":
        """Build from a mapping, checking names, kinds and choices; ``where`` names the source in errors."""
        known = {f.name: f for f in fields(cls)}
        unknown = [k for k in values if k not in known]
        if unknown:
            raise PdscError(f"{where}: unknown sweep parameter {unknown[0]!r}; known: {', '.join(known)}")
        return cls(**{k: _coerce(known[k], v, where) for k, v in values.items()})

    def to_dict(self) -> dict:
        # Every value is a scalar, a string, None or a tuple of numbers: asdict's deep copy is not needed.
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @functools.cached_property
    def inputs(self) -> dict:
        """The files the run reads, with their SHA-256 (:func:`pdsc.util.files.file_digests`): its URDF."""
        return file_digests({"urdf": urdf_file(self.urdf)})

    @functools.cached_property
    def key(self) -> str:
        """A hash of every parameter and of the content of every file the run reads
        (:attr:`inputs`): the run's name in the results store. An edited URDF gives its
        runs new keys, so that a resumed sweep runs them again."""
        digests = {role: f["sha256"] for role, f in self.inputs.items()}
        text = json.dumps({"params": self.to_dict(), "inputs": digests}, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def check(self, where="<run>"):
        """Check the arm is known, and build the run's parts that need no robot (perturbation, solver,
        floor, the run's span on its contour): their own checks refuse combinations that each value
        alone cannot show."""
        if self.urdf is not None and not (self.urdf in REGISTRY or PLANAR_NAME.fullmatch(self.urdf)
                                          or os.path.isfile(self.urdf)):
            raise PdscError(f"{where}: parameter urdf = {self.urdf!r} is neither a URDF file nor an arm's name "
                            f"({', '.join(sorted(REGISTRY))}, planar_<N>r)")
        try:
            self.perturbation()
            self.solver()
            MasterRateFloor(self.v_min, self.floor_form)
            if self.t_end is not None:
                run_span(paper_contour(self.contour).duration, self.solver(), self.t_end)
        except PdscError as exc:
            raise PdscError(f"{where}: {exc}") from None

    # ------------------------------------------------------------------ the parts of the run
    def gains(self, g: Gains) -> Gains:
        """The run's gains from the study's for its arm and contour (the paper's on the paper's arm)."""
        B = g.B if self.B is None else tuple(np.broadcast_to(np.asarray(self.B, dtype=float), (g.n,)))
        return Gains(Kp=tuple(np.asarray(g.Kp) * self.gain_scale * self.kp_scale),
                     Kd=tuple(np.asarray(g.Kd) * self.gain_scale * self.kd_scale), Ks=g.Ks, B=B)

    def perturbation(self) -> Perturbation:
        noise = None
        if np.any(np.asarray(self.noise_sigma) != 0):
            noise = BandLimitedNoise(self.noise_sigma, self.noise_bandwidth, self.noise_components, self.seed)
        quantizer = None if self.encoder_bits is None else Quantizer.from_bits(self.encoder_bits,
                                                                                self.quantizer_smoothing)
        disturbances = []
        if np.any(np.asarray(self.step_torque) != 0):
            disturbances.append(StepDisturbance(self.step_torque, self.step_time, self.step_rise))
        if np.any(np.asarray(self.sine_torque) != 0):
            disturbances.append(SineDisturbance(self.sine_torque, self.sine_frequency))
        if np.any(np.asarray(self.disturbance_sigma) != 0):
            disturbances.append(NoiseDisturbance(BandLimitedNoise(self.disturbance_sigma, self.disturbance_bandwidth,
                                                                  self.noise_components, self.seed)))
        return Perturbation(
            measurement=Measurement(noise, quantizer, self.velocity_estimate, self.velocity_cutoff),
            torque_limit=None if self.torque_limit is None else TorqueLimit(self.torque_limit, self.saturation),
            disturbances=tuple(disturbances),
            model_error=ModelError(self.payload_mass, self.payload_radius, self.mass_scale, self.inertia_scale,
                                   self.friction_scale, self.viscous_scale))

    def study_config(self) -> StudyConfig:
        """The run's settings as a study's (:func:`pdsc.experiments.case.run_case` runs it)."""
        return StudyConfig(contours=(self.contour,), controllers=(self.controller,), urdf=self.urdf,
                           ik=replace(IKOptions(), elbow=self.elbow), solver=self.solver(),
                           floor=MasterRateFloor(self.v_min, self.floor_form), psc_coupling=self.psc_coupling,
                           pd_sampling=self.pd_sampling, t_end=self.t_end)

    def solver(self) -> SolverOptions:
        return SolverOptions(method=self.method, rtol=self.rtol, atol=self.atol, max_steps=self.max_steps,
                             engine=self.engine)


def _coerce(f, value, where):
    """``value`` checked against the field's kind, choices and range; ``where`` names the source."""
    kind, name = f.metadata["kind"], f.name
    if kind.endswith("?"):
        if value is None:
            return None
        kind = kind[:-1]
    label = f"{where}: parameter {name}"
    bad = PdscError(f"{label} = {value!r} must be {_KIND_WORDS[kind]}")
    choices = f.metadata["choices"]
    if kind == "str":
        if not isinstance(value, str):
            raise bad
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, (int, np.integer, float)) or not float(value).is_integer():
            raise bad
        value = _in_range(label, int(value), f.metadata["bounds"], integer=True)
    elif kind == "float" or not isinstance(value, (list, tuple)):
        value = _in_range(label, _number(value, bad), f.metadata["bounds"])
    else:
        if not value:
            raise bad
        value = tuple(_in_range(f"{label}[{i}]", _number(v, bad), f.metadata["bounds"]) for i, v in enumerate(value))
    if choices and value not in choices:
        raise PdscError(f"{label} = {value!r} is not one of {', '.join(map(str, choices))}")
    return value


_KIND_WORDS = {"str": "a string", "int": "an integer", "float": "a number",
               "vec": "a number or a list of numbers (one per joint)"}


def _number(value, bad):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise bad
    return float(value)


def _in_range(label, value, bounds, integer=False):
    low, low_open, high, high_open = bounds or (None, False, None, False)
    return check_number(label, value, low=low, high=high, low_open=low_open, high_open=high_open, integer=integer)


@dataclass(frozen=True)
class SweepSpec:
    """An expanded sweep: its runs (unique, in spec order) and its groups.

    Attributes
    ----------
    name : str
    runs : tuple of RunParams
    groups : dict
        Group name -> (varied parameter names, tuple of run keys).
    source : str
    raw : dict, the spec as given.
    """

    name: str
    runs: tuple
    groups: dict
    source: str
    raw: dict

    @classmethod
    def from_dict(cls, spec: dict, source="<dict>") -> "SweepSpec":
        if not isinstance(spec, dict):
            raise PdscError(f"{source}: a sweep spec is a mapping with 'base', 'grid' and/or 'sweeps'")
        check_document_size(source, spec)
        extra = [k for k in spec if k not in ("name", "description", "base", "grid", "sweeps")]
        if extra:
            raise PdscError(f"{source}: unknown spec key {extra[0]!r}; a spec has name, description, base, grid, sweeps")
        base = _mapping(spec.get("base", {}), f"{source}: base")
        RunParams.from_dict(base, f"{source}: base")
        items = []
        if "grid" in spec or "sweeps" not in spec:
            items.append(("grid", {}, _mapping(spec.get("grid", {}), f"{source}: grid"), source))
        sweeps = spec.get("sweeps", [])
        if not isinstance(sweeps, list):
            raise PdscError(f"{source}: 'sweeps' must be a list of groups")
        for i, item in enumerate(sweeps):
            item = _mapping(item, f"{source}: sweeps[{i}]")
            gname = str(item.get("name", f"sweep{i + 1}"))
            where = f"{source}: sweep {gname!r}"
            extra = [k for k in item if k not in ("name", "base", "grid")]
            if extra:
                raise PdscError(f"{where}: unknown key {extra[0]!r}; a group has name, base, grid")
            gbase = _mapping(item.get("base", {}), f"{where}: base")
            RunParams.from_dict(gbase, f"{where}: base")
            items.append((gname, gbase, _mapping(item.get("grid", {}), f"{where}: grid"), where))
        names = [n for n, _, _, _ in items]
        if len(set(names)) != len(names):
            raise PdscError(f"{source}: group names repeat: {', '.join(names)}")
        # Every value is checked on its own first (so the message names the key where it
        # was written), then every run as a whole, all before the first run starts.
        runs, groups = {}, {}
        for gname, gbase, grid, where in items:
            for k, levels in grid.items():
                if not isinstance(levels, list) or not levels:
                    raise PdscError(f"{where}: grid: levels of {k!r} must be a non-empty list, got {levels!r}")
                for level in levels:
                    RunParams.from_dict({k: level}, f"{where}: grid")
            keys = []
            for combo in itertools.product(*grid.values()):
                params = RunParams.from_dict({**base, **gbase, **dict(zip(grid, combo))}, where)
                params.check(f"{where}: run with " + ", ".join(f"{k}={v!r}" for k, v in zip(grid, combo))
                             if grid else where)
                runs.setdefault(params.key, params)
                keys.append(params.key)
            groups[gname] = (tuple(grid), tuple(dict.fromkeys(keys)))
        name = str(spec.get("name", Path(source).stem if source != "<dict>" else "sweep"))
        return cls(name, tuple(runs.values()), groups, source, spec)

    @classmethod
    def from_file(cls, path) -> "SweepSpec":
        """A YAML spec (``.yaml``/``.yml``) or a Python file defining ``SPEC``."""
        path = Path(path)
        if not path.is_file():
            raise PdscError(f"sweep spec not found: {path}")
        if path.suffix == ".py":
            import runpy
            namespace = runpy.run_path(str(path))
            if "SPEC" not in namespace:
                raise PdscError(f"{path}: a Python sweep spec must define SPEC = {{...}}")
            return cls.from_dict(namespace["SPEC"], str(path))
        if path.suffix not in (".yaml", ".yml"):
            raise PdscError(f"{path}: a sweep spec is a .yaml, .yml or .py file")
        size = path.stat().st_size
        if size > MAX_SPEC_BYTES:
            raise PdscError(f"{path}: a sweep spec may be at most {MAX_SPEC_BYTES // 1024} KiB, this one is "
                            f"{size / 1024:.0f} KiB")
        import yaml
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as exc:
            raise PdscError(f"{path}: not valid YAML: {exc}") from None
        return cls.from_dict(data, str(path))

    def varied(self) -> list:
        """Parameters that take more than one value across the runs."""
        return [n for n in RunParams.names() if len({json.dumps(getattr(r, n)) for r in self.runs}) > 1]


def _mapping(value, where):
    if not isinstance(value, dict):
        raise PdscError(f"{where} must be a mapping of parameter names, got {value!r}")
    return value
