"""Files written whole or not at all.

Every file pdsc writes goes through :func:`atomic_write`: the content is written to a
temporary file in the same folder, flushed and fsynced, then renamed over the target
(``os.replace``, atomic on a POSIX file system), and the folder is fsynced, so that the
rename itself survives a power cut (:func:`fsync_folder`). A reader sees the old file or the new
one, never half of one; a write that fails (a full disk, a closed pipe, an error while
the content is made) removes its temporary and raises :class:`~pdsc.errors.OutputError`
naming the file and the cause, e.g. ``no space left on device writing out/metadata.json``.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import tempfile
from pathlib import Path

from pdsc.errors import OutputError, PdscError

__all__ = ["atomic_write", "fsync_folder", "write_text", "write_bytes", "write_json", "json_default", "sha256_file",
           "file_digests", "describe_os_error"]

# The permissions a plain open() gives a new file (mkstemp's are 0600); read once, as
# os.umask can only be read by setting it.
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def describe_os_error(exc: OSError) -> str:
    """The cause of ``exc`` in words, without the file name: ``no space left on device``."""
    if exc.errno:
        return os.strerror(exc.errno).lower()
    return str(exc) or type(exc).__name__


def fsync_folder(folder):
    """fsync the folder ``folder`` (its entries: a file renamed or created in it is then on disk).

    A file system that cannot fsync a folder (``EINVAL``, ``ENOTSUP``: some network
    and FUSE file systems) is left as it is; any other error is raised.
    """
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    except OSError as exc:
        if exc.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EBADF):
            raise
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_write(path, mode="w", *, newline=None, encoding=None):
    """A file object to write ``path`` through; the file appears, whole, when the block ends.

    Parameters
    ----------
    path : path
        The target; its folder must exist.
    mode : {"w", "wb"}
    newline, encoding :
        As :func:`open`'s, for text mode (``encoding`` defaults to UTF-8).

    Raises
    ------
    pdsc.errors.OutputError
        The folder, the temporary or the rename failed (any :class:`OSError` inside the
        block included); the temporary is removed and ``path`` is left as it was. (A
        failed fsync of the folder after the rename is reported the same way; the new
        file is then in place, but may not survive a power cut.)
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write writes a new file: mode 'w' or 'wb', not {mode!r}")
    path = Path(path)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.fchmod(fd, 0o666 & ~_UMASK)
        text = {} if mode == "wb" else {"newline": newline, "encoding": encoding or "utf-8"}
        with os.fdopen(fd, mode, **text) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        tmp = None
        fsync_folder(path.parent)
    except OSError as exc:
        raise OutputError(f"{describe_os_error(exc)} writing {path}") from None
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def write_text(path, text: str, *, newline=None) -> Path:
    """``text`` to ``path`` (UTF-8), atomically; returns ``Path(path)``."""
    with atomic_write(path, "w", newline=newline) as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path, data: bytes) -> Path:
    """``data`` to ``path``, atomically; returns ``Path(path)``."""
    with atomic_write(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def write_json(path, obj, **dumps) -> Path:
    """``json.dumps(obj, **dumps)`` to ``path``, atomically; returns ``Path(path)``."""
    return write_text(path, json.dumps(obj, **dumps))


def json_default(value):
    """``default=`` of :func:`json.dumps` for pdsc's records: a NumPy scalar as its Python value
    (``numpy.bool_`` as ``true``/``false``), an array as nested lists, anything else as ``str``."""
    item = getattr(value, "item", None)
    if callable(item) and getattr(value, "shape", None) == ():
        return item()
    tolist = getattr(value, "tolist", None)
    if callable(tolist):
        return tolist()
    return str(value)


def sha256_file(path, chunk=1 << 20) -> str:
    """The SHA-256 of a file's bytes, as hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(chunk), b""):
            digest.update(block)
    return digest.hexdigest()


_DIGESTS: dict = {}


def file_digests(files: dict) -> dict:
    """``{role: {"path": str, "sha256": hex}}`` of the input files ``{role: path}`` (None
    entries left out): what a resume key holds of the files a run reads.

    A file's digest is computed once per process while its size and modification time
    stay the same.

    Raises
    ------
    pdsc.errors.PdscError
        A file that cannot be read (named, with the cause).
    """
    out = {}
    for role, path in files.items():
        if path is None:
            continue
        path = Path(path)
        try:
            st = path.stat()
            stamp = (str(path.resolve()), st.st_size, st.st_mtime_ns, st.st_ino)
            if stamp not in _DIGESTS:
                _DIGESTS[stamp] = sha256_file(path)
        except OSError as exc:
            raise PdscError(f"{describe_os_error(exc)} reading {path} ({role})") from None
        out[role] = {"path": str(path), "sha256": _DIGESTS[stamp]}
    return out
