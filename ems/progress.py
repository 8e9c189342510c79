"""Progress of long commands on stderr: one line per item, with elapsed time and ETA.

Plain text, one complete line each (never a carriage return left hanging), so
the output reads the same in a terminal, a log file or a CI job, and ``--json``
on stdout stays clean. No dependency: tqdm or rich would be one more package
for what one line says.
"""

from __future__ import annotations

import sys
import time


def _clock(seconds: float) -> str:
    """``75.2`` -> ``"1:15"``; ``3725`` -> ``"1:02:05"``."""
    s = int(round(max(seconds, 0.0)))
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """Counts finished items of a known total and prints ``[i/n] what, elapsed, ETA``.

    Parameters
    ----------
    total : int
        Items in all (those already done count, e.g. on ``--resume``).
    what : str
        What is counted, for the lines (``"pairs"``, ``"runs"``).
    done : int
        Items already finished before this run (resumed); the ETA uses only
        the rate of this run's items.
    enabled : bool
        ``False``: print nothing (the library's ``progress=False``).
    min_interval_s : float
        Shortest time between two lines (0: a line per item); the last item
        always gets its line.
    stream : file, optional
        Default ``sys.stderr``.
    weights : sequence of float, optional
        Relative cost of each item, in order (a DP grid's nx * nu): the ETA
        scales by the work left, not by the count left.
    """

    def __init__(self, total: int, what: str = "items", *, done: int = 0, enabled: bool = True,
                 min_interval_s: float = 0.0, stream=None, weights=None):
        self.total = int(total)
        self.what = what
        self.done = int(done)
        self._start_done = int(done)
        self.enabled = enabled
        self.min_interval_s = float(min_interval_s)
        self.stream = stream
        self.t0 = time.perf_counter()
        self._last = -float("inf")
        self._current = ""
        self.weights = None if weights is None else [float(w) for w in weights]
        if self.weights is not None and len(self.weights) != self.total:
            raise ValueError(f"{len(self.weights)} weights for {self.total} items")

    def _print(self, text: str) -> None:
        if self.enabled:
            print(text, file=self.stream or sys.stderr, flush=True)

    def eta_s(self) -> float | None:
        """Seconds left at this run's rate so far (None before the first item)."""
        ran = self.done - self._start_done
        if ran <= 0:
            return None
        elapsed = time.perf_counter() - self.t0
        if self.weights is None:
            return elapsed / ran * (self.total - self.done)
        spent = sum(self.weights[self._start_done:self.done])
        return elapsed / spent * sum(self.weights[self.done:]) if spent > 0 else None

    def status(self) -> str:
        """``"1:05 elapsed, ETA 2:10"`` (no ETA before the first item)."""
        elapsed = time.perf_counter() - self.t0
        eta = self.eta_s()
        return f"{_clock(elapsed)} elapsed" + ("" if eta is None else f", ETA {_clock(eta)}")

    def start(self, item: str) -> None:
        """Say an item begins (for items long enough to look frozen otherwise)."""
        self._current = item
        self._print(f"[{self.done + 1}/{self.total}] {item} ... ({self.status()})")

    def advance(self, item: str = "", count: int = 1) -> None:
        """``count`` more items done; prints a line unless one was printed too recently.

        ``item`` defaults to the one last :meth:`start`-ed.
        """
        self.done += int(count)
        item = item or self._current
        self._current = ""
        now = time.perf_counter()
        if self.done < self.total and now - self._last < self.min_interval_s:
            return
        self._last = now
        label = f" {item}" if item else ""
        self._print(f"[{self.done}/{self.total} {self.what}]{label} done ({self.status()})")
