"""Progress bars that only draw on a terminal.

Every long stage of nmc (decimation, the QS-DRC grid, neural training) reports progress through
:func:`progress_bar`. It returns a :class:`tqdm.tqdm` bar when standard error is a terminal and
progress is wanted; otherwise a disabled bar that draws nothing, so a redirected ``stderr`` gets
no carriage returns. In that case (and unless quiet) the stage is logged instead: one ``INFO``
line on the ``nmc.progress`` logger when the bar closes, with its count and duration.

:func:`stage` is the bar of a search: each :meth:`Stage.step` names the candidate now tried, in
the bar's postfix on a terminal, else as one ``INFO`` line per candidate.

:func:`set_quiet` (the CLI's ``-q``) turns both the bars and the stage lines off.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Iterable
from typing import Any

from tqdm.auto import tqdm

__all__ = ["Stage", "progress_bar", "set_quiet", "is_quiet", "bars_enabled", "stage"]

log = logging.getLogger(__name__)

_QUIET = False


def set_quiet(quiet: bool) -> None:
    """Turn every bar and stage line off (True) or back on (False)."""
    global _QUIET
    _QUIET = bool(quiet)


def is_quiet() -> bool:
    """Whether :func:`set_quiet` turned progress off."""
    return _QUIET


def bars_enabled() -> bool:
    """True when a bar would be drawn: not quiet and standard error is a terminal."""
    if _QUIET:
        return False
    try:
        return bool(sys.stderr.isatty())
    except (AttributeError, ValueError):  # a closed or replaced stream
        return False


class _StageBar(tqdm):
    """A disabled tqdm bar that counts its updates and logs one line when it closes."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._stage = (kwargs.get("desc") or "stage").rstrip(": ")
        self._unit = kwargs.get("unit", "it")
        self._count = 0
        self._t0 = time.perf_counter()
        self._logged = False

    def update(self, n: float = 1) -> None:
        self._count += n
        super().update(n)

    def __iter__(self):
        for obj in super().__iter__():
            self._count += 1
            yield obj

    def close(self) -> None:
        if not self._logged:
            self._logged = True
            total = f"/{self.total:g}" if self.total else ""
            log.info("%s: %g%s %s in %.1f s", self._stage, self._count, total, self._unit,
                     time.perf_counter() - self._t0)
        super().close()


def progress_bar(iterable: Iterable | None = None, total: float | None = None, *,
                 desc: str | None = None, disable: bool = False, **kwargs: Any) -> tqdm:
    """A tqdm bar on a terminal, else a silent bar that logs the stage when closed.

    Parameters
    ----------
    iterable : iterable, optional
        Wrapped as by ``tqdm(iterable)``.
    total : float, optional
        Expected number of updates.
    desc : str, optional
        Stage name, shown on the bar and in the log line.
    disable : bool
        The caller does not want progress at all: no bar and no log line.
    **kwargs
        Passed to :class:`tqdm.tqdm` (``unit``, ``leave``, ...).

    Returns
    -------
    tqdm.tqdm
        Use it as tqdm (``update``, ``set_postfix``, ``close``, ``with``, iteration).
    """
    if disable or _QUIET:
        return tqdm(iterable, total=total, desc=desc, disable=True, **kwargs)
    if bars_enabled():
        return tqdm(iterable, total=total, desc=desc, **kwargs)
    return _StageBar(iterable, total=total, desc=desc, disable=True, **kwargs)


class Stage:
    """One search stage: a bar on a terminal, else a log line per candidate (:func:`stage`)."""

    def __init__(self, desc: str, total: int, disable: bool = False) -> None:
        self.desc = desc
        self.total = total
        self.done = 0
        self.off = disable or _QUIET
        self._bar = (tqdm(total=total, desc=desc, unit="cand", leave=False)
                     if not self.off and bars_enabled() else None)
        self._t0 = time.perf_counter()

    def step(self, name: str) -> None:
        """The candidate ``name`` is tried now."""
        if self.off:
            return
        if self._bar is not None:
            if self.done:
                self._bar.update(1)
            self._bar.set_postfix_str(name)
        else:
            log.info("%s: %s (%d/%d)", self.desc, name, self.done + 1, self.total)
        self.done += 1

    def grow(self, n: int = 1) -> None:
        """``n`` more candidates than the stage announced."""
        self.total += n
        if self._bar is not None:
            self._bar.total = self.total
            self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.update(1)
            self._bar.close()
            self._bar = None

    def __enter__(self) -> Stage:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def stage(desc: str, total: int, *, disable: bool = False) -> Stage:
    """A :class:`Stage` of ``total`` candidates named ``desc`` (``disable``: silent)."""
    return Stage(desc, total, disable)
