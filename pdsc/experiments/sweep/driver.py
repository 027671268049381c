"""Parameter sweeps over the closed loop, run in parallel, stored run by run.

A sweep is a spec (YAML, a Python file, or a dict) of parameter levels;
expanding it gives a list of :class:`RunParams`, each one closed-loop run. Runs
execute on worker processes on this machine (:mod:`pdsc.experiments.workers.local`: forked on
Linux, after this process has prepared what the runs share), on a Dask cluster
(the scheduler at a given address, or a given client: :mod:`pdsc.experiments.workers.cluster`),
or serially in this process.

Nothing is lost: the driver writes every finished run to the results store
(:class:`ResultStore`, one small JSON file per run, named by a hash of the
run's parameters) as soon as it arrives, so an interrupted sweep (Ctrl-C, a
killed worker or driver, a crashed run) resumes without redoing finished runs.
The runs go out in chunks, many runs per task, and arrive, and are stored, when
their chunk is done. A run that diverges or raises is stored with its status
and error; it does not stop the sweep. When a worker dies, its unfinished runs
are run again (by the local pool, made again; on Dask, elsewhere); a run whose
workers keep dying is stored as ``"lost"`` and rerun on resume. Each worker
keeps what its runs share (arm, placement, trajectory, reference, plants)
between runs; runs that share a plant go out together.

The results are one tidy table (``results.csv``, and ``results.parquet`` when
pyarrow is installed): one row per run and error quantity/joint, as in
:meth:`pdsc.sim.metrics.RunMetrics.rows`, with every run parameter as a column,
plus ``status``, ``error`` and ``wall_time``; and per-group summaries
(``summary.md``, ``figures/``): the contour error against each varied level,
one line per controller.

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
import importlib.util
import itertools
import json
import os
import time
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from pdsc.motion.contours import PAPER_CONTOURS
from pdsc.control.laws import CONTROLLERS, Gains, MasterRateFloor
from pdsc.errors import PdscError
from pdsc.sim.perturbations import (SATURATIONS, VELOCITY_ESTIMATES, BandLimitedNoise, Measurement, ModelError,
                            NoiseDisturbance, Perturbation, Quantizer, SineDisturbance, StepDisturbance, TorqueLimit)
from pdsc.model.robot import PLANAR_NAME, REGISTRY
from pdsc.sim.engine import ENGINES, SOLVERS, SolverOptions
from pdsc.experiments.sweep.execute import execute, execute_chunk, in_cache_order, worker_info
from pdsc.util.validation import check_number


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
    def key(self) -> str:
        """A hash of every parameter: the run's name in the results store."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def check(self, where="<run>"):
        """Check the arm is known, and build the run's parts that need no robot (perturbation, solver,
        floor): their own checks refuse combinations that each value alone cannot show."""
        if self.urdf is not None and not (self.urdf in REGISTRY or PLANAR_NAME.fullmatch(self.urdf)
                                          or os.path.isfile(self.urdf)):
            raise PdscError(f"{where}: parameter urdf = {self.urdf!r} is neither a URDF file nor an arm's name "
                            f"({', '.join(sorted(REGISTRY))}, planar_<N>r)")
        try:
            self.perturbation()
            self.solver()
            MasterRateFloor(self.v_min, self.floor_form)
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


# ------------------------------------------------------------------------ the spec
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


# ------------------------------------------------------------------------ the store
FINAL_STATUSES = ("ok", "diverged", "stalled", "error")


class ResultStore:
    """The results of a sweep on disk, one JSON file per run.

    Layout of ``root``: ``runs/<key>.json`` (written atomically: a temporary file
    renamed into place), ``executions.jsonl`` (one line appended per stored
    record, after its file: the audit of what ran, and how often), ``sweep.json``
    (the spec and its groups).
    """

    def __init__(self, root):
        self.root = Path(root)
        self.runs_dir = self.root / "runs"

    def path(self, key):
        return self.runs_dir / f"{key}.json"

    def keys(self) -> set:
        if not self.runs_dir.is_dir():
            return set()
        return {p.stem for p in self.runs_dir.glob("*.json")}

    def load(self, key) -> dict | None:
        try:
            return json.loads(self.path(key).read_text())
        except FileNotFoundError:
            return None

    def finished(self) -> set:
        """Keys of runs with a final status (a ``"lost"`` run is not finished)."""
        return {k for k in self.keys() if (self.load(k) or {}).get("status") in FINAL_STATUSES}

    def write(self, record: dict):
        self.write_many([record])

    def write_many(self, records):
        """Store finished runs: each run's file, then their lines of the execution log, synced once."""
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        lines = []
        for record in records:
            tmp = self.runs_dir / f".{record['key']}.{os.getpid()}.tmp"
            tmp.write_text(json.dumps(record, default=_json_default))
            os.replace(tmp, self.path(record["key"]))
            lines.append(json.dumps({"key": record["key"], "status": record["status"], "worker": record.get("worker"),
                                     "wall_time": record.get("wall_time"), "finished": record.get("finished")}))
        with open(self.root / "executions.jsonl", "a") as f:
            f.write("".join(line + "\n" for line in lines))
            f.flush()
            os.fsync(f.fileno())

    def executions(self) -> list:
        path = self.root / "executions.jsonl"
        if not path.is_file():
            return []
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]

    def write_spec(self, spec: SweepSpec):
        self.root.mkdir(parents=True, exist_ok=True)
        doc = {"name": spec.name, "source": spec.source, "spec": spec.raw,
               "groups": {g: {"varied": list(v), "keys": list(k)} for g, (v, k) in spec.groups.items()},
               "runs": len(spec.runs)}
        (self.root / "sweep.json").write_text(json.dumps(doc, indent=2, default=_json_default))


def _json_default(obj):
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)


# ------------------------------------------------------------------------ the table
RESULT_COLUMNS = ["key", "status", "error", "wall_time", "t_simulated", "worker", "quantity", "joint", "mean", "sd",
                  "max"]


def results_frame(spec: SweepSpec, store: ResultStore, stored=None):
    """The tidy table of every stored run of ``spec``, in spec order.

    One row per run and error quantity/joint (a run without metrics has one row
    with empty quantity); parameter columns first. A per-joint parameter given as
    a list is a JSON string in its column. ``stored``: records just written to
    ``store``, by key, taken as they are instead of read back.
    """
    import pandas as pd
    names = RunParams.names()
    rows = []
    stored = stored or {}
    for params in spec.runs:
        rec = stored.get(params.key) or store.load(params.key)
        if rec is None:
            continue
        pvals = [json.dumps(list(v)) if isinstance(v, (list, tuple)) else v for v in
                 (rec["params"][n] for n in names)]
        meta = [rec["key"], rec["status"], rec["error"], rec["wall_time"], rec["t_simulated"], rec["worker"]]
        for q, j, mean, sd, mx in rec["rows"] or [[None, None, np.nan, np.nan, np.nan]]:
            rows.append(pvals + meta + [q, j, mean, sd, mx])
    frame = pd.DataFrame(rows, columns=names + RESULT_COLUMNS)
    frame["joint"] = frame["joint"].astype("Int64")
    for n in (f.name for f in fields(RunParams) if f.metadata["kind"].startswith("vec")):
        # A column holding lists somewhere holds JSON text everywhere (one type per column, for Parquet);
        # only a per-joint parameter can hold a list.
        if frame[n].map(lambda v: isinstance(v, str) and v.startswith("[")).any():
            frame[n] = frame[n].map(lambda v: v if isinstance(v, str) or v is None else json.dumps(v))
    return frame


def write_table(frame, out_dir) -> list:
    """``results.csv`` and, if pyarrow is installed, ``results.parquet``; returns the paths written."""
    out = Path(out_dir)
    paths = [out / "results.csv"]
    frame.to_csv(paths[0], index=False)
    if importlib.util.find_spec("pyarrow") is None:
        return paths
    frame.to_parquet(out / "results.parquet", index=False)
    paths.append(out / "results.parquet")
    return paths


def group_summary(spec: SweepSpec, frame, group: str, quantity="contour_error"):
    """Mean of ``quantity`` (mean over the run) per level of the group's varied axis and controller.

    Returns a DataFrame indexed by (contour, level) with one column per
    controller; levels averaged over seeds (and over any other varied axis of the
    group) unless the seed is the group's only axis. A failed run's cell is NaN.
    ``frame.attrs["axis"]`` names the axis.
    """
    axes, keys = spec.groups[group]
    # A group varying only the seed shows one row per seed: the spread a noise realisation makes.
    axis = next((a for a in axes if a not in ("controller", "contour", "seed")), "seed" if "seed" in axes else None)
    sel = frame[frame["key"].isin(keys) & (frame["quantity"] == quantity)].copy()
    sel.loc[sel["status"] != "ok", "mean"] = np.nan
    by = ["contour"] + ([axis] if axis else [])
    table = sel.groupby(by + ["controller"], dropna=False)["mean"].mean().unstack("controller")
    table = table[[c for c in CONTROLLERS if c in table.columns]]
    table.attrs["axis"] = axis
    return table


def summary_markdown(spec: SweepSpec, frame) -> str:
    """Per group and contour, a Markdown table of the mean contour error (mm) per level and controller."""
    out = [f"# Sweep {spec.name}: mean contour error (mm)\n"]
    for group in spec.groups:
        table = group_summary(spec, frame, group)
        if table.empty:
            continue
        axis = table.attrs["axis"]
        for contour in table.index.get_level_values("contour").unique():
            sub = table.xs(contour, level="contour") if axis else table.loc[[contour]]
            out.append(f"## {group}: {contour}" + (f", against {axis}" if axis else "") + "\n")
            head = f"| {axis or 'contour'} | " + " | ".join(sub.columns) + " |"
            out += [head, "|" + "---|" * (len(sub.columns) + 1)]
            for level, row in sub.iterrows():
                cells = " | ".join("failed" if not np.isfinite(v) else f"{v * 1e3:.4f}" for v in row.values)
                out.append(f"| {level:g} | {cells} |" if isinstance(level, float) else f"| {level} | {cells} |")
            out.append("")
    n_bad = frame.drop_duplicates("key")["status"].ne("ok").sum()
    if n_bad:
        out.append(f"{n_bad} run(s) did not finish ok; see the status and error columns of results.csv.\n")
    return "\n".join(out)


def summary_figures(spec: SweepSpec, frame, out_dir) -> list:
    """Contour error against each group's varied level, one line per controller; one PNG per group and contour."""
    from pdsc.plotting import COLORS, _figure
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for group in spec.groups:
        table = group_summary(spec, frame, group)
        axis = table.attrs["axis"]
        if table.empty or axis is None or not np.issubdtype(frame[axis].dtype, np.number):
            continue
        for contour in table.index.get_level_values("contour").unique():
            sub = table.xs(contour, level="contour")
            fig = _figure(figsize=(6, 4))
            ax = fig.subplots()
            for ctrl in sub.columns:
                ax.plot(sub.index, sub[ctrl] * 1e3, "o-", color=COLORS.get(ctrl), label=ctrl)
            x = np.asarray(sub.index, dtype=float)
            positive = x[x > 0]
            if len(positive) and x.min() >= 0 and x.max() / positive.min() >= 100:
                ax.set_xscale("symlog", linthresh=positive.min())
            unit = dict((f.name, f.metadata["unit"]) for f in fields(RunParams)).get(axis, "")
            ax.set_xlabel(f"{axis} [{unit}]" if unit else axis)
            ax.set_ylabel("mean contour error [mm]")
            ax.set_title(f"{spec.name}/{group}: {contour}")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
            fig.tight_layout()
            path = out / f"{group}_{contour}_{axis}.png"
            fig.savefig(path, dpi=110)
            written.append(path)
    return written


# ------------------------------------------------------------------------ the driver
@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    spec : SweepSpec
    out : Path
    frame : pandas.DataFrame, the table (also written to ``out``)
    n_runs : int, runs in the spec
    n_skipped : int, already in the store (resume)
    n_executed : int, stored by this call
    n_failed : int, runs of the spec whose stored status is not "ok"
    wall_time : float
    """

    spec: SweepSpec
    out: Path
    frame: object
    n_runs: int
    n_skipped: int
    n_executed: int
    n_failed: int
    wall_time: float

    def to_frame(self):
        return self.frame

    def summary(self) -> str:
        return summary_markdown(self.spec, self.frame)


def run_sweep(spec: SweepSpec, out, *, scheduler=None, workers=None, client=None, serial=False, resume=False,
              progress=None, figures=True, max_in_flight=None, worker_timeout=60.0,
              chunk_size=None) -> SweepOutcome:
    """Run every run of ``spec`` not yet in the store at ``out``, then write the table and summaries.

    Parameters
    ----------
    spec : SweepSpec
    out : path
        The results folder (the store and the outputs).
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``); its workers need pdsc installed.
    workers : int, optional
        Worker processes of the local pool (default: the CPU count), used when
        neither ``scheduler`` nor ``client`` is given (:func:`pdsc.experiments.workers.local.run_local`).
    client : dask.distributed.Client, optional
        Run on this client's Dask cluster (not closed here), e.g. one of a
        ``LocalCluster`` for Dask's dashboard.
    serial : bool
        Run in this process, one run after another.
    resume : bool
        Continue a sweep whose store is not empty: skip every stored run with a
        final status; without it a non-empty store is an error (nothing is overwritten).
    progress : callable, optional
        ``progress(done, total, record, elapsed)`` after each stored run.
    max_in_flight : int, optional
        Runs submitted ahead of the results (default 4 chunks per worker thread), so
        a long sweep does not flood the scheduler.
    worker_timeout : float
        Dask: seconds to wait for a first worker, and for it to run a first task; the
        error then says which of the two did not happen (or the workers' own
        error when they cannot import pdsc).
    chunk_size : int, optional
        Runs per task, stored together when the task returns (default: at most
        :data:`pdsc.experiments.workers.local.MAX_CHUNK`, and small enough for
        :data:`~pdsc.experiments.workers.local.CHUNKS_PER_THREAD` tasks per worker, so that
        the last tasks do not leave workers idle).

    Raises
    ------
    KeyboardInterrupt
        Passed on after outstanding runs are cancelled; what finished is stored.
    """
    t0 = time.perf_counter()
    worker_timeout = check_number("worker_timeout", worker_timeout, low=0.0, low_open=True)
    if chunk_size is not None:
        chunk_size = check_number("chunk_size", chunk_size, low=1, integer=True)
    store = ResultStore(out)
    existing = store.keys()
    if existing and not resume:
        raise PdscError(f"{store.root} already holds {len(existing)} stored run(s); pass --resume (resume=True) "
                        "to continue that sweep, or choose another output folder")
    if serial and (scheduler or client or workers):
        raise PdscError("serial=True runs in this process: it does not go with scheduler, client or workers")
    if workers is not None and (scheduler or client):
        raise PdscError("workers sizes the local pool: it does not go with scheduler or client")
    if workers is not None:
        workers = check_number("workers", workers, low=1, integer=True)
    done = store.finished()
    todo = in_cache_order([p for p in spec.runs if p.key not in done])
    n_skipped = len(spec.runs) - len(todo)
    store.write_spec(spec)
    n_stored, just_stored = 0, {}

    def stored(records):
        nonlocal n_stored
        store.write_many(records)
        just_stored.update((record["key"], record) for record in records)
        for record in records:
            n_stored += 1
            if progress:
                progress(n_skipped + n_stored, len(spec.runs), record, time.perf_counter() - t0)

    try:
        if serial:
            for params in todo:
                stored([execute(params)])
        elif todo and (scheduler or client):
            from pdsc.experiments.workers.cluster import run_distributed
            run_distributed(todo, stored, execute_chunk, worker_info, scheduler=scheduler, client=client,
                            max_in_flight=max_in_flight, worker_timeout=worker_timeout, chunk_size=chunk_size)
        elif todo:
            from pdsc.experiments.workers.pool import START_METHOD
            from pdsc.experiments.workers.local import run_local
            if START_METHOD == "fork":
                # The workers, forked, inherit what a run here prepares: the first run of
                # each arm, contour and elbow runs in this process.
                first = {}
                for params in todo:
                    first.setdefault((params.urdf, params.contour, params.elbow), params)
                for params in first.values():
                    stored([execute(params)])
                warm = {params.key for params in first.values()}
                todo = [params for params in todo if params.key not in warm]
            run_local(todo, stored, execute, workers=workers or os.cpu_count() or 1, max_in_flight=max_in_flight,
                      chunk_size=chunk_size)
    finally:
        frame = results_frame(spec, store, just_stored)
        write_table(frame, store.root)
        (store.root / "summary.md").write_text(summary_markdown(spec, frame))
    if figures:
        summary_figures(spec, frame, store.root / "figures")
    n_failed = int(frame.drop_duplicates("key")["status"].ne("ok").sum())
    return SweepOutcome(spec, store.root, frame, len(spec.runs), n_skipped, n_stored, n_failed,
                        time.perf_counter() - t0)
