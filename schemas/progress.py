"""Progress that suits where it goes: a tqdm bar on a terminal, periodic log lines elsewhere.

Redirected to a file or a CI log, tqdm's redraws (eight nested bars in a pipeline run) turn into
escape-code noise. `progress_bar` therefore draws a bar only when the stream is a terminal; otherwise
it returns a `LogProgress` with the same small interface (update, set_postfix, close) that logs one
line per `interval_s` and one at the end. It lives in `schemas` because both halves use it.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable, Mapping
from typing import Any, Protocol, TextIO

from tqdm import tqdm

logger = logging.getLogger("superflow.progress")

LOG_INTERVAL_S = 30.0  # one progress line per half minute and bar: readable in a log, still alive


class ProgressBar(Protocol):
    def update(self, n: int = 1) -> Any: ...

    def set_postfix(self, ordered_dict: Mapping[str, Any] | None = None, refresh: bool = True, **kwargs: Any) -> Any: ...

    def close(self) -> Any: ...


class LogProgress:
    """A progress counter that logs `desc: n/total unit (pct%), rate unit/s, postfix` periodically."""

    def __init__(self, *, total: int, desc: str = "", unit: str = "it", initial: int = 0,
                 interval_s: float = LOG_INTERVAL_S, clock: Callable[[], float] = time.monotonic) -> None:
        self.total, self.desc, self.unit, self.n = total, desc, unit, initial
        self._initial, self._interval, self._clock = initial, interval_s, clock
        self._start = self._last = clock()
        self._logged_n = initial
        self._postfix: dict[str, Any] = {}
        self._closed = False

    def update(self, n: int = 1) -> None:
        self.n += n
        if self._clock() - self._last >= self._interval:
            self._log()

    def set_postfix(self, ordered_dict: Mapping[str, Any] | None = None, refresh: bool = True, **kwargs: Any) -> None:
        self._postfix = {**(ordered_dict or {}), **kwargs}

    def close(self) -> None:
        if not self._closed and self.n != self._logged_n:
            self._log()
        self._closed = True

    def line(self) -> str:
        """The text of one progress line (what `_log` writes)."""
        elapsed = max(self._clock() - self._start, 1e-9)
        pct = f" ({100.0 * self.n / self.total:.0f}%)" if self.total else ""
        rate = (self.n - self._initial) / elapsed
        extra = "".join(f", {k}={v}" for k, v in self._postfix.items())
        head = f"{self.desc}: " if self.desc else ""
        return f"{head}{self.n}/{self.total} {self.unit}{pct}, {rate:.2f} {self.unit}/s{extra}"

    def _log(self) -> None:
        logger.info("%s", self.line())
        self._last = self._clock()
        self._logged_n = self.n


def progress_bar(*, total: int, desc: str = "", unit: str = "it", initial: int = 0, position: int | None = None,
                 enabled: bool = True, stream: TextIO | None = None, interval_s: float = LOG_INTERVAL_S) -> ProgressBar:
    """A tqdm bar when `stream` (default stderr) is a terminal, else a `LogProgress`; nothing shown
    when not `enabled`."""
    stream = sys.stderr if stream is None else stream
    is_terminal = bool(getattr(stream, "isatty", lambda: False)())
    if enabled and not is_terminal:
        return LogProgress(total=total, desc=desc, unit=unit, initial=initial, interval_s=interval_s)
    return tqdm(total=total, desc=desc or None, unit=unit, initial=initial, position=position, leave=True,
                disable=not enabled, dynamic_ncols=True, file=stream)
