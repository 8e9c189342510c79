"""The :class:`DriveCycle` value object and its operations.

A drive cycle is a speed trace over time, with an optional road grade, an
optional manual-gearbox gear signal and optional phase labels. It is
immutable: every operation (repeat, concatenate, slice, resample) returns a
new cycle.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Iterable, Mapping, Sequence

import numpy as np

from ems.errors import EmsInputError

#: Differences allowed for :meth:`DriveCycle.acceleration_mps2`.
ACCELERATION_SCHEMES = ("backward", "forward", "central")


def _frozen(array, dtype, label="", source="cycle") -> np.ndarray | None:
    if array is None:
        return None
    raw = np.array(array, copy=True)
    if dtype is np.int64 and raw.dtype.kind == "f":
        # A gear of 2.5 is a mistake to report, not gear 2 (as the CSV and .mat readers say).
        bad = np.flatnonzero(~np.isfinite(raw) | (raw != np.round(raw)))
        if bad.size:
            raise EmsInputError(f"gear {raw.flat[bad[0]]:g} at sample {bad[0]} is not a whole "
                                "number; expected gear numbers 0 (neutral), 1, 2, ...",
                                source=source, column=label)
    try:
        out = raw.astype(dtype)
    except (TypeError, ValueError):
        raise EmsInputError(f"{label} holds values that are not numbers; expected an array "
                            "of numbers", source=source, column=label) from None
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class DriveCycle:
    """A vehicle speed trace.

    Parameters
    ----------
    name : str
        Short name, e.g. ``"NEDC"``.
    time_s : array_like
        Sample times [s], strictly increasing.
    speed_mps : array_like
        Vehicle speed [m/s], finite and non-negative.
    grade_rad : array_like, optional
        Road grade angle [rad], positive uphill. ``None`` means flat.
    gear : array_like of int, optional
        Manual-gearbox gear per sample (0 = neutral), as in QSS-Toolbox
        cycles. ``None`` when the cycle carries no gear signal.
    phase : array_like of str, optional
        Phase label per sample (e.g. WLTC ``low``/``medium``/...).
    provenance : mapping, optional
        Source, licence and how the trace was made (the CSV header lines).
    """

    name: str
    time_s: np.ndarray
    speed_mps: np.ndarray
    grade_rad: np.ndarray | None = None
    gear: np.ndarray | None = None
    phase: np.ndarray | None = None
    provenance: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self):
        set_ = object.__setattr__
        for label, dtype in (("time_s", float), ("speed_mps", float), ("grade_rad", float),
                             ("gear", np.int64), ("phase", object)):
            set_(self, label, _frozen(getattr(self, label), dtype, label, self.name))
        set_(self, "provenance", MappingProxyType(dict(self.provenance)))
        n = self.time_s.size
        if self.time_s.ndim != 1:
            raise EmsInputError(f"time_s has shape {self.time_s.shape}; expected a 1-D array of "
                                "sample times", source=self.name, column="time_s")
        if n < 2:
            raise EmsInputError("a drive cycle needs at least two samples of time_s",
                                source=self.name)
        for label in ("speed_mps", "grade_rad", "gear", "phase"):
            values = getattr(self, label)
            if values is not None and values.shape != (n,):
                raise EmsInputError(f"{label} has shape {values.shape}, expected ({n},) "
                                    "like time_s", source=self.name, column=label)
        if not np.all(np.isfinite(self.time_s)) or np.any(np.diff(self.time_s) <= 0):
            raise EmsInputError("time_s must be finite and strictly increasing",
                                source=self.name, column="time_s")
        if not np.all(np.isfinite(self.speed_mps)) or np.any(self.speed_mps < 0):
            raise EmsInputError("speed_mps must be finite and non-negative",
                                source=self.name, column="speed_mps")
        if self.grade_rad is not None and not np.all(np.abs(self.grade_rad) < np.pi / 4):
            raise EmsInputError("grade_rad must be finite and within +-45 degrees",
                                source=self.name, column="grade_rad")

    # ------------------------------------------------------------------ sizes
    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return int(self.time_s.size)

    @property
    def duration_s(self) -> float:
        """Duration from the first to the last sample [s]."""
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def time_step_s(self) -> np.ndarray:
        """Step lengths between samples [s], ``n_samples - 1`` values."""
        return np.diff(self.time_s)

    @property
    def is_uniform(self) -> bool:
        """True when all time steps are equal (to 1e-9 relative)."""
        h = self.time_step_s
        return bool(np.allclose(h, h[0], rtol=1e-9, atol=0.0))

    @property
    def distance_m(self) -> float:
        """Distance driven [m], trapezoidal integration of the speed."""
        return float(self.cumulative_distance_m()[-1])

    @property
    def max_speed_mps(self) -> float:
        """Highest speed [m/s]."""
        return float(self.speed_mps.max())

    @property
    def mean_speed_mps(self) -> float:
        """Mean speed, distance over duration, standstill included [m/s]."""
        return self.distance_m / self.duration_s

    # --------------------------------------------------------- derived signals
    def cumulative_distance_m(self) -> np.ndarray:
        """Distance from the start at every sample [m] (trapezoidal rule)."""
        v = self.speed_mps
        steps = 0.5 * (v[1:] + v[:-1]) * self.time_step_s
        return np.concatenate(([0.0], np.cumsum(steps)))

    def acceleration_mps2(self, scheme: str = "backward") -> np.ndarray:
        """Acceleration at every sample [m/s^2].

        Parameters
        ----------
        scheme : {"backward", "forward", "central"}
            ``backward``: a[k] = (v[k] - v[k-1]) / (t[k] - t[k-1]), a[0] = 0.
            This is the QSS-Toolbox convention: sample k stands for the
            interval (t[k-1], t[k]], driven at the mean speed of its two ends.
            ``forward``: a[k] = (v[k+1] - v[k]) / (t[k+1] - t[k]), a[-1] = 0
            (the ETH ``D_z`` signal). ``central``: second-order differences
            on the possibly non-uniform grid (``numpy.gradient``).
        """
        v, t = self.speed_mps, self.time_s
        if scheme == "backward":
            return np.concatenate(([0.0], np.diff(v) / np.diff(t)))
        if scheme == "forward":
            return np.concatenate((np.diff(v) / np.diff(t), [0.0]))
        if scheme == "central":
            return np.gradient(v, t)
        raise EmsInputError(f"unknown acceleration scheme {scheme!r}; expected one of "
                            f"{', '.join(ACCELERATION_SCHEMES)}", parameter="scheme")

    def phases(self) -> list[tuple[str, float, float]]:
        """Phase labels with their start and end time [s], in order.

        Sample k stands for the interval ending at t[k], so a phase whose
        first sample is k starts at t[k-1].
        """
        if self.phase is None:
            return []
        out = []
        first = 0
        labels = self.phase
        for k in range(1, self.n_samples + 1):
            if k == self.n_samples or labels[k] != labels[first]:
                start = self.time_s[max(first - 1, 0)]
                out.append((str(labels[first]), float(start), float(self.time_s[k - 1])))
                first = k
        return out

    def summary(self) -> dict:
        """Duration, distance and speeds, with units in the field names."""
        return {
            "name": self.name,
            "duration_s": self.duration_s,
            "distance_km": self.distance_m / 1000.0,
            "max_speed_kmh": self.max_speed_mps * 3.6,
            "mean_speed_kmh": self.mean_speed_mps * 3.6,
            "samples": self.n_samples,
            "has_gear": self.gear is not None,
            "phases": [p[0] for p in self.phases()],
        }

    # -------------------------------------------------------------- operations
    def with_name(self, name: str) -> "DriveCycle":
        """The same trace under another name."""
        return _replace(self, name=name)

    def shifted(self, offset_s: float) -> "DriveCycle":
        """The same trace with ``offset_s`` added to every time [s]."""
        return _replace(self, time_s=self.time_s + offset_s)

    def slice(self, start_s: float, stop_s: float, *, rezero: bool = True) -> "DriveCycle":
        """Samples with ``start_s <= t <= stop_s``.

        Parameters
        ----------
        start_s, stop_s : float
            Window [s] on this cycle's time axis.
        rezero : bool
            Shift the result so that it starts at t = 0.
        """
        keep = (self.time_s >= start_s - 1e-9) & (self.time_s <= stop_s + 1e-9)
        if keep.sum() < 2:
            raise EmsInputError(f"slice [{start_s}, {stop_s}] s holds fewer than two samples "
                                f"of {self.name} (which spans {self.time_s[0]}.."
                                f"{self.time_s[-1]} s)", source=self.name)
        out = _select(self, keep)
        return out.shifted(-out.time_s[0]) if rezero else out

    def resample(self, time_step_s: float) -> "DriveCycle":
        """Uniform resampling at ``time_step_s`` [s].

        Speed and grade are interpolated linearly; gear and phase are held
        from the previous sample (zero-order hold), since they are discrete.
        """
        if not np.isfinite(time_step_s) or time_step_s <= 0:
            raise EmsInputError(f"time step must be positive, got {time_step_s}",
                                parameter="time_step_s")
        t0 = self.time_s[0]
        n = int(np.floor(self.duration_s / time_step_s + 1e-9)) + 1
        if n < 2:
            raise EmsInputError(f"time step {time_step_s} s is longer than the cycle",
                                parameter="time_step_s")
        t = t0 + time_step_s * np.arange(n)
        hold = np.clip(np.searchsorted(self.time_s, t + 1e-9, side="right") - 1,
                       0, self.n_samples - 1)
        return DriveCycle(
            name=self.name,
            time_s=t,
            speed_mps=np.interp(t, self.time_s, self.speed_mps),
            grade_rad=None if self.grade_rad is None else np.interp(t, self.time_s, self.grade_rad),
            gear=None if self.gear is None else self.gear[hold],
            phase=None if self.phase is None else self.phase[hold],
            provenance=self.provenance,
        )

    def repeat(self, times: int, *, name: str | None = None) -> "DriveCycle":
        """This cycle driven ``times`` times in a row (see :func:`concatenate`)."""
        if int(times) != times or times < 1:
            raise EmsInputError(f"repetitions must be a positive integer, got {times}",
                                parameter="times")
        return concatenate([self] * int(times), name=name or
                           (self.name if times == 1 else f"{int(times)}x{self.name}"))

    def repeat_until(self, duration_s: float, *, name: str | None = None) -> "DriveCycle":
        """Repeat the cycle and cut it at ``duration_s`` [s] (e.g. the AGV's 18 h)."""
        times = int(np.ceil(duration_s / self.duration_s + 1e-12))
        cycle = self.repeat(max(times, 1))
        out = cycle.slice(cycle.time_s[0], cycle.time_s[0] + duration_s, rezero=False)
        return out.with_name(name or f"{self.name}_{duration_s / 3600:g}h")

    def to_csv(self, path) -> None:
        """Write the cycle as a CSV with its provenance header (see ``read_csv``)."""
        write_csv(self, path)


def _replace(cycle: DriveCycle, **changes) -> DriveCycle:
    fields = dict(name=cycle.name, time_s=cycle.time_s, speed_mps=cycle.speed_mps,
                  grade_rad=cycle.grade_rad, gear=cycle.gear, phase=cycle.phase,
                  provenance=cycle.provenance)
    fields.update(changes)
    return DriveCycle(**fields)


def _select(cycle: DriveCycle, keep: np.ndarray) -> DriveCycle:
    pick = (lambda a: None if a is None else a[keep])
    return _replace(cycle, time_s=cycle.time_s[keep], speed_mps=cycle.speed_mps[keep],
                    grade_rad=pick(cycle.grade_rad), gear=pick(cycle.gear),
                    phase=pick(cycle.phase))


def concatenate(cycles: Sequence[DriveCycle] | Iterable[DriveCycle], *,
                name: str | None = None) -> DriveCycle:
    """Drive several cycles one after the other.

    Where one cycle ends at the speed the next one starts with (standstill,
    as all standard cycles), the joining samples are the same instant and
    appear once, so durations add: 12 AGV part cycles of 169 s and 240 s of
    standstill give 2268 s. Otherwise the next cycle starts one time step
    (the previous cycle's last step) later.

    Missing optional signals are filled: grade with 0, gear with 0 (neutral)
    when some cycles carry one, phase with the cycle's name.
    """
    cycles = list(cycles)
    if not cycles:
        raise EmsInputError("nothing to concatenate: no cycles given")
    any_grade = any(c.grade_rad is not None for c in cycles)
    any_gear = any(c.gear is not None for c in cycles)
    # Phase labels are kept, or made from the parts' names when these differ.
    any_phase = (any(c.phase is not None for c in cycles)
                 or len({c.name for c in cycles}) > 1)
    times, speeds, grades, gears, phases = [], [], [], [], []
    t_end = None
    for i, c in enumerate(cycles):
        sel = np.ones(c.n_samples, dtype=bool)
        if t_end is None:
            offset = -c.time_s[0]
        elif abs(c.speed_mps[0] - speeds[-1][-1]) <= 1e-9:
            offset = t_end - c.time_s[0]
            sel[0] = False
        else:
            offset = t_end + float(cycles[i - 1].time_step_s[-1]) - c.time_s[0]
        times.append(c.time_s[sel] + offset)
        speeds.append(c.speed_mps[sel])
        grades.append(c.grade_rad[sel] if c.grade_rad is not None else np.zeros(sel.sum()))
        gears.append(c.gear[sel] if c.gear is not None else np.zeros(sel.sum(), np.int64))
        phases.append(c.phase[sel] if c.phase is not None
                      else np.full(sel.sum(), c.name, dtype=object))
        t_end = times[-1][-1]
    merged = {}
    for c in cycles:
        for key, value in c.provenance.items():
            merged.setdefault(key, value)
    merged["made"] = "concatenation of " + ", ".join(c.name for c in cycles)
    return DriveCycle(
        name=name or "+".join(c.name for c in cycles),
        time_s=np.concatenate(times),
        speed_mps=np.concatenate(speeds),
        grade_rad=np.concatenate(grades) if any_grade else None,
        gear=np.concatenate(gears) if any_gear else None,
        phase=np.concatenate(phases) if any_phase else None,
        provenance=merged,
    )


def write_csv(cycle: DriveCycle, path) -> None:
    """Write ``cycle`` in the CSV format of :func:`ems.cycles.io.read_csv` (speed in m/s).

    Here, beside :class:`DriveCycle` (whose ``to_csv`` it is), so that the
    readers in :mod:`ems.cycles.io` import this module and not the reverse.
    """
    path = Path(path)
    header = ["time_s", "speed_mps"]
    cols = [np.round(cycle.time_s, 6), np.round(cycle.speed_mps, 6)]
    if cycle.grade_rad is not None:
        header.append("grade_rad")
        cols.append(cycle.grade_rad)
    if cycle.gear is not None:
        header.append("gear")
        cols.append(cycle.gear)
    if cycle.phase is not None:
        header.append("phase")
        cols.append(cycle.phase)
    provenance = {"name": cycle.name, **{k: v for k, v in cycle.provenance.items() if k != "name"}}
    with path.open("w", newline="") as fh:
        for key, value in provenance.items():
            fh.write(f"# {key}: {value}\n")
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(header)
        for row in zip(*cols):
            writer.writerow([f"{x:.10g}" if isinstance(x, float) else x for x in row])
