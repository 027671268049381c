"""The results store of a sweep: one small JSON file per finished run, named by the hash
of the run's parameters, written as it arrives (:class:`ResultStore`)."""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path


from pdsc.errors import OutputError
from pdsc.experiments.sweep.spec import SweepSpec
from pdsc.util.files import describe_os_error, json_default, write_json

__all__ = ["FINAL_STATUSES", "ResultStore"]


FINAL_STATUSES = ("ok", "diverged", "stalled", "error")


class ResultStore:
    """The results of a sweep on disk, one JSON file per run.

    Layout of ``root``: ``runs/<key>.json`` (written whole or not at all: a temporary
    file, fsynced, renamed into place; :mod:`pdsc.util.files`), ``executions.jsonl`` (one line appended per stored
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
        """The record of run ``key``; None if it is missing or damaged (:meth:`scan` says which)."""
        try:
            return self._read(key)
        except (OSError, ValueError):
            return None

    def _read(self, key) -> dict:
        record = json.loads(self.path(key).read_text())
        if not isinstance(record, dict) or record.get("key") != key or "params" not in record:
            raise ValueError("not the record of a run")
        return record

    def scan(self) -> tuple:
        """Every stored run: ``(records, damaged)``, the records with a final status by key
        (a ``"lost"`` run is not finished), and the damaged files (unreadable, truncated,
        not JSON, not a run's record) as ``{path: reason}``, rerun on resume."""
        records, damaged = {}, {}
        for key in sorted(self.keys()):
            try:
                record = self._read(key)
            except ValueError as exc:
                damaged[self.path(key)] = f"not a run's record ({exc})"
                continue
            except OSError as exc:
                damaged[self.path(key)] = f"unreadable ({describe_os_error(exc)})"
                continue
            if record.get("status") in FINAL_STATUSES:
                records[key] = record
        return records, damaged

    def finished(self) -> set:
        """Keys of runs with a final status (a ``"lost"`` run is not finished)."""
        return set(self.scan()[0])

    def write(self, record: dict):
        self.write_many([record])

    def write_many(self, records):
        """Store finished runs: each run's file, then their lines of the execution log, synced once."""
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        lines = []
        for record in records:
            write_json(self.path(record["key"]), record, default=json_default)
            lines.append(json.dumps({"key": record["key"], "status": record["status"], "worker": record.get("worker"),
                                     "wall_time": record.get("wall_time"), "finished": record.get("finished")}))
        path = self.root / "executions.jsonl"
        try:
            with open(path, "a") as f:
                f.write("".join(line + "\n" for line in lines))
                f.flush()
                os.fsync(f.fileno())
        except OSError as exc:
            raise OutputError(f"{describe_os_error(exc)} writing {path}") from None

    def executions(self) -> list:
        path = self.root / "executions.jsonl"
        if not path.is_file():
            return []
        out = []
        for line in path.read_text().splitlines():
            with contextlib.suppress(ValueError):  # a line cut by a crash while it was appended
                out.append(json.loads(line))
        return out

    def write_spec(self, spec: SweepSpec) -> Path:
        self.root.mkdir(parents=True, exist_ok=True)
        doc = {"name": spec.name, "source": spec.source, "spec": spec.raw,
               "groups": {g: {"varied": list(v), "keys": list(k)} for g, (v, k) in spec.groups.items()},
               "runs": len(spec.runs)}
        return write_json(self.root / "sweep.json", doc, indent=2, default=json_default)



