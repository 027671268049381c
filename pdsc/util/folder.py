"""An output folder written by one process at a time, with a manifest of what pdsc wrote there.

:class:`OutputFolder` is what a study, a sweep, a tuning and a reproduction write through:

* **one writer**: entering it takes an exclusive OS file lock on the folder
  (``.pdsc.lock``, :mod:`filelock`'s ``flock``, released by the operating system when the
  process ends, however it ends) and writes the holder's PID beside it (``.pdsc.lock.pid``).
  A second process stops at once with :class:`~pdsc.errors.FolderBusyError`, naming the
  folder and that PID.
* **no stale outputs**: the manifest (``.pdsc-manifest.json``) lists the files pdsc wrote
  in the folder (paths relative to it). When the block ends, the files of the previous
  manifest that this run did not write again are removed, and the manifest lists this
  run's files (also when the run failed after it recorded a first file; its ``complete``
  is then false). A file pdsc did not write (not in a manifest) is never touched.

Usage::

    with OutputFolder(out, "pdsc study") as folder:
        write_text(folder.path("summary.md"), text)   # folder.path records the name
        folder.record("runs/zigzag_PDSC.npz")         # a file another process writes

The files themselves are written atomically (:mod:`pdsc.util.files`).
"""

from __future__ import annotations

import contextlib
import glob
import json
import os
from pathlib import Path

from pdsc.errors import FolderBusyError, OutputError
from pdsc.util.files import describe_os_error, write_json, write_text

__all__ = ["MANIFEST", "LOCK", "OutputFolder", "read_manifest"]

MANIFEST = ".pdsc-manifest.json"
LOCK = ".pdsc.lock"
_PID = LOCK + ".pid"
_FORMAT = "pdsc-manifest"


def read_manifest(root) -> list:
    """The files (relative paths) the manifest of ``root`` lists; [] without a readable one."""
    try:
        doc = json.loads((Path(root) / MANIFEST).read_text())
    except (OSError, ValueError):
        return []
    if not isinstance(doc, dict) or doc.get("format") != _FORMAT or not isinstance(doc.get("files"), list):
        return []
    return [f for f in doc["files"] if isinstance(f, str)]


class OutputFolder:
    """An output folder, locked while the ``with`` block runs; its manifest renewed when it ends.

    Parameters
    ----------
    root : path
        The folder (made if missing).
    command : str
        Who writes (for the manifest and the busy message), e.g. ``"pdsc study"``.
    lock : bool
        Take the folder's lock (False: a folder inside one whose lock this process holds).
    manifest : bool
        Renew the manifest when the block ends (False: only the lock, e.g. while a store
        in the folder is written).
    """

    def __init__(self, root, command="pdsc", lock=True, manifest=True):
        self.root = Path(root)
        self.command = command
        self._lock_wanted = lock
        self._manifest = manifest
        self._lock = None
        self.previous = []
        self.written = {}
        self.complete = False

    # ------------------------------------------------------------------ the lock
    def __enter__(self):
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{describe_os_error(exc)} making the folder {self.root}") from None
        if self._lock_wanted:
            self._acquire()
        self.previous = read_manifest(self.root)
        return self

    def _acquire(self):
        from filelock import FileLock, Timeout
        lock = FileLock(str(self.root / LOCK))
        try:
            lock.acquire(timeout=0)
        except Timeout:
            raise FolderBusyError(f"{self.root} is being written by another pdsc process ({self._holder()}); "
                                  "wait for it to finish or choose another output folder") from None
        except OSError as exc:
            raise OutputError(f"{describe_os_error(exc)} locking {self.root / LOCK}") from None
        self._lock = lock
        with contextlib.suppress(OutputError):
            write_text(self.root / _PID, f"{os.getpid()}\n")

    def _holder(self) -> str:
        try:
            pid = (self.root / _PID).read_text().strip()
        except OSError:
            pid = ""
        return f"PID {pid}" if pid.isdigit() else "PID unknown"

    def __exit__(self, exc_type, exc, tb):
        try:
            self.complete = exc_type is None
            # A run that failed before it recorded a file (bad input found after the lock was
            # taken) leaves the folder as it found it.
            if self._manifest and (self.complete or self.written):
                self.finish()
        finally:
            if self._lock is not None:
                self._lock.release()
                self._lock = None

    # ------------------------------------------------------------------ the manifest
    def path(self, name) -> Path:
        """``root / name``, recorded as written by this run (its folder made)."""
        path = self.root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        self.record(name)
        return path

    def record(self, *names):
        """Record files as written by this run: each a name relative to ``root`` (a ``str``,
        ``"runs/zigzag_PDSC.npz"``) or the path of a file inside it (a :class:`~pathlib.Path`)."""
        for name in names:
            if isinstance(name, Path):
                name = os.path.relpath(os.path.abspath(name), os.path.abspath(self.root))
            self.written[Path(name).as_posix()] = True

    def checkpoint(self):
        """Write the manifest listing the previous run's files and this one's so far.

        For a run that may be killed: whatever it wrote (or is about to write: record
        it first) is then listed, and the next run removes what it does not write again.
        """
        self._write_manifest(list(dict.fromkeys(self.previous + list(self.written))), complete=False)

    def stale(self) -> list:
        """The previous run's files this run has not written (so far)."""
        return [f for f in self.previous if f not in self.written]

    def finish(self):
        """Remove :meth:`stale` files and write the manifest of this run's files (also done on exit).

        The temporaries a killed writer left beside a listed file (``.NAME.*.tmp``,
        :func:`pdsc.util.files.atomic_write`) go too.
        """
        for name in dict.fromkeys(self.previous + list(self.written)):
            path = self.root / name
            for tmp in path.parent.glob(f".{glob.escape(path.name)}.*.tmp") if path.parent.is_dir() else ():
                with contextlib.suppress(OSError):
                    tmp.unlink()
        for name in self.stale():
            path = self.root / name
            with contextlib.suppress(FileNotFoundError):
                if path.is_file() or path.is_symlink():
                    path.unlink()
            _remove_empty_parents(path.parent, self.root)
        self.previous = list(self.written)
        self._write_manifest(list(self.written), self.complete)

    def _write_manifest(self, files, complete):
        write_json(self.root / MANIFEST, {"format": _FORMAT, "version": 1, "command": self.command,
                                          "complete": bool(complete), "files": sorted(files)}, indent=1)


def _remove_empty_parents(folder: Path, root: Path):
    """Remove ``folder`` and its parents up to ``root`` (excluded) while they are empty."""
    while folder != root and root in folder.parents:
        try:
            folder.rmdir()
        except OSError:
            return
        folder = folder.parent
