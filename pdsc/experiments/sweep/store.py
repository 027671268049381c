"""The results store of a sweep: one small JSON file per finished run, named by the hash
of the run's parameters, written as it arrives (:class:`ResultStore`)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from pdsc.experiments.sweep.spec import SweepSpec

__all__ = ["FINAL_STATUSES", "ResultStore"]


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
