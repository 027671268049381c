"""Progress bars for long work: studies, sweeps, reproductions, tuning.

One place decides how progress looks, so that every command and every
notebook call shows the same bar: :mod:`tqdm.auto` (a text bar in a terminal,
a widget in Jupyter), on standard error, switched off by ``progress=False`` in
Python and ``--quiet`` on the command line.

Lines that must be read whatever happens (a diverged run, a failed check) go
through :meth:`Progress.write`, which prints above the bar without breaking it
and still prints when the bar is off.

Examples
--------
>>> from pdsc.util.progress import progress_bar
>>> with progress_bar(3, "runs", enabled=False) as bar:
...     for i in range(3):
...         bar.update(1, postfix=f"run {i}")
>>> bar.n
3
"""

from __future__ import annotations

import sys

__all__ = ["Progress", "progress_bar", "add_quiet_argument", "study_callback"]


class Progress:
    """A tqdm bar that can be off; a context manager.

    Parameters
    ----------
    total : int
        Number of steps.
    desc : str
        Label in front of the bar.
    enabled : bool
        False: nothing is drawn (``n`` still counts).
    unit : str
        What a step is (``"run"``, ``"trial"``, ...).
    file : file-like, optional
        Where the bar is drawn; default standard error.
    initial : int
        Steps already done (e.g. the stored runs of a resumed sweep).

    Examples
    --------
    >>> import io
    >>> out = io.StringIO()
    >>> with Progress(4, "trials", unit="trial", file=out, initial=1) as bar:
    ...     bar.update_to(4, postfix="best 0.12 mm")
    >>> "4/4" in out.getvalue() and "best 0.12 mm" in out.getvalue()
    True
    """

    def __init__(self, total, desc="", enabled=True, unit="run", file=None, initial=0):
        self.total = int(total)
        self.n = int(initial)
        self._file = file
        self._bar = None
        if enabled:
            # tqdm.auto is imported here, not at module import: `import pdsc` stays light.
            from tqdm.auto import tqdm
            self._bar = tqdm(total=self.total, initial=self.n, desc=desc, unit=unit, file=file, dynamic_ncols=True,
                             leave=True)

    @property
    def enabled(self) -> bool:
        return self._bar is not None

    def set_total(self, total):
        """Change the number of steps (e.g. when some turn out to be skipped)."""
        self.total = int(total)
        if self._bar is not None:
            self._bar.total = self.total
            self._bar.refresh()

    def update_to(self, done, postfix=None):
        """Advance to ``done`` steps in all (for callbacks that report a running count)."""
        self.update(done - self.n, postfix)

    def update(self, steps=1, postfix=None):
        """Advance by ``steps``; ``postfix`` (a short string) is shown after the bar."""
        self.n += steps
        if self._bar is not None:
            if postfix is not None:
                self._bar.set_postfix_str(str(postfix), refresh=False)
            self._bar.update(steps)

    def write(self, line):
        """Print ``line`` above the bar (to standard out), bar or not."""
        if self._bar is not None:
            from tqdm.auto import tqdm
            tqdm.write(str(line), file=sys.stdout)
        else:
            print(line, flush=True)

    def close(self):
        if self._bar is not None:
            self._bar.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def progress_bar(total, desc="", enabled=True, unit="run", file=None, initial=0) -> Progress:
    """A :class:`Progress` bar of ``total`` steps (off if ``enabled`` is false).

    Examples
    --------
    >>> bar = progress_bar(2, "trials", enabled=False, unit="trial")
    >>> bar.update(2)
    >>> (bar.n, bar.enabled)
    (2, False)
    >>> bar.close()
    """
    return Progress(total, desc, enabled, unit, file, initial)


def add_quiet_argument(parser):
    """Add ``--quiet`` (no progress bar) to an :mod:`argparse` parser; read it as ``not args.quiet``.

    Examples
    --------
    >>> import argparse
    >>> p = argparse.ArgumentParser()
    >>> add_quiet_argument(p)
    >>> p.parse_args(["--quiet"]).quiet
    True
    """
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def study_callback(bar: Progress):
    """A ``progress(done, total, case)`` callback of :func:`pdsc.experiments.study.run_study` that drives ``bar``.

    Each finished run advances the bar, with its contour and controller as the postfix;
    a diverged run also prints its error through :meth:`Progress.write`.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> bar = progress_bar(1, "study", enabled=False)
    >>> case = SimpleNamespace(contour="zigzag", controller="PDSC", error="diverged at t = 1 s")
    >>> study_callback(bar)(1, 1, case)
    zigzag PDSC: DIVERGED: diverged at t = 1 s
    >>> bar.n
    1
    """
    def callback(done, total, case):
        if total != bar.total:
            # Fewer runs than announced: the study skipped contours it could not place.
            bar.set_total(total)
        bar.update(1, postfix=f"{case.contour} {case.controller}")
        if case.error:
            bar.write(f"{case.contour} {case.controller}: DIVERGED: {case.error}")
    return callback
