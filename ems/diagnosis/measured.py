"""Measured data: the CSV format, its reader and the data-quality checks.

Format (``docs/measured-data.md``): ``#`` header lines ``key: value`` with
the run's metadata (``vehicle``, ``initial_soc``, ``impose``, ...), then a
header row and one row per sample. ``time_s`` and ``speed_mps`` (or
``speed_kmh``) are required; every other column of :data:`SIGNALS` is
optional. A sidecar ``<file>.toml`` next to the CSV may hold the same
metadata keys (the header lines win).

The reader never averages over a problem silently. It reports (in
:attr:`MeasuredData.issues`) and handles:

* unsorted timestamps (sorted), duplicated timestamps (identical rows
  dropped, conflicting rows: the first kept), irregular sampling (resampled
  onto the nominal grid by linear interpolation), gaps (speed interpolated
  so the model keeps running, every measured signal masked there);
* empty or non-numeric cells, values outside the physical range, one-sample
  spikes, stuck sensors (masked); a signal more than half masked is
  reported as a broken sensor and left out of the comparison.

Missing required columns, a non-numeric or missing time or speed, and
negative speeds are errors (:class:`~ems.errors.EmsInputError` naming the
file, line and column).
"""

from __future__ import annotations

import csv
import difflib
import io
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ems.cycles.io import parse_comment_header
import ems.diagnosis.data_checks as data_checks
# A finding's type lives below the reader and its checks (both report in it); importable here.
from ems.diagnosis.issue import Issue  # noqa: F401
from ems.errors import EmsInputError, header_for_message

#: Known measured columns: name -> (description with unit, physical range).
SIGNALS = {
    "battery_voltage_v": ("battery terminal voltage [V]", (1e-3, 2000.0)),
    "battery_current_a": ("battery current, positive = discharge [A]", (-5000.0, 5000.0)),
    "battery_power_w": ("battery terminal power, positive = discharge [W]", (-1e6, 1e6)),
    "battery_temp_c": ("battery temperature [degC]", (-50.0, 120.0)),
    "soc": ("state of charge reported by the BMS [-]", (0.0, 1.0)),
    "fc_power_w": ("fuel-cell system net power [W]", (-1e3, 1e6)),
    "fc_current_a": ("fuel-cell stack current [A]", (-1.0, 5000.0)),
    "fc_voltage_v": ("fuel-cell stack voltage [V]", (0.0, 2000.0)),
    "fc_command_w": ("fuel-cell power command of the supervisor [W]", (0.0, 1e6)),
    "h2_rate_gps": ("hydrogen mass flow [g/s]", (0.0, 100.0)),
    "h2_mass_g": ("hydrogen used since the start [g]", (0.0, 1e6)),
    "fuel_rate_gps": ("fuel mass flow [g/s]", (0.0, 100.0)),
    "fuel_mass_g": ("fuel used since the start [g]", (0.0, 1e7)),
    "apu_power_w": ("APU (genset) electrical power [W]", (-1e3, 1e6)),
    "apu_command_w": ("APU power command of the supervisor [W]", (0.0, 1e6)),
    "engine_on": ("engine (APU) on, 0/1 [-]", (0.0, 1.0)),
    "aux_power_w": ("auxiliary electrical load [W]", (0.0, 1e6)),
    "ambient_temp_c": ("ambient temperature [degC]", (-50.0, 60.0)),
    "elevation_m": ("road elevation [m]", (-500.0, 9000.0)),
    "engine_speed_rad_s": ("engine crankshaft speed [rad/s]", (0.0, 1500.0)),
    "gear": ("gear engaged, 1-based, 0 neutral [-]", (0.0, 12.0)),
    "coolant_temp_c": ("engine coolant (or oil) temperature [degC]", (-50.0, 150.0)),
}
SPEED_COLUMNS = {"speed_mps": 1.0, "speed_kmh": 1 / 3.6}
#: Inputs, not compared with the model: commands and the environment.
INPUT_SIGNALS = ("fc_command_w", "apu_command_w", "ambient_temp_c", "elevation_m", "gear",
                 "coolant_temp_c")
#: Metadata keys of the header or sidecar.
META_KEYS = {
    "vehicle": "preset name or vehicle TOML path (relative to the CSV)",
    "initial_soc": "SOC at the first sample [-] (default: the first soc sample, else the "
                   "vehicle's)",
    "initial_temp_c": "battery temperature at the first sample [degC]",
    "initial_warmth": "engine warmth at the first sample, 0 (cold soak) .. 1 (hot start) [-] "
                      "(engine-only vehicles; default 0 when a warm-up is fitted)",
    "impose": "column that drives the APU (fc_power_w, apu_power_w, fc_command_w, "
              "apu_command_w) or 'none'",
    "strategy": "supervisor to run when nothing is imposed (registered name)",
    "strategy_params": "its parameters, 'name=value,name=value'",
    "sample_time_s": "nominal logging interval [s] (default: the median interval)",
    "cycle": "name of the driven cycle (informative)",
    "description": "free text", "source": "free text", "effect": "free text (synthetic data)",
    "noise": "free text (synthetic data)", "seed": "free text (synthetic data)",
}
_NA = ("", "nan", "na", "n/a", "null", "none", "-")
# Signals for which one-sample spikes are checked: slowly varying quantities
# whose real transients last longer than a sample (a voltage follows every
# current step, so it is not checked for spikes; a dropout to 0 V is out of range).
_SPIKE_CHECKED = ("soc", "battery_temp_c", "ambient_temp_c", "elevation_m")
_STUCK_CHECKED = ("battery_voltage_v", "battery_current_a", "battery_power_w", "fc_voltage_v")
GAP_FACTOR = 2.5
#: Smallest gap threshold (intervals) when the log is regular: one missing sample is a gap.
MIN_GAP_FACTOR = 1.5
STUCK_SAMPLES = 60
BROKEN_FRACTION = 0.5


@dataclass(frozen=True, eq=False)
class MeasuredData:
    """A measured run on a uniform time grid, with masks and the quality report.

    Attributes
    ----------
    source : str
        File it was read from.
    meta : dict
        Header / sidecar metadata (strings, see :data:`META_KEYS`).
    time_s : ndarray
        Uniform sample times [s], starting at 0.
    speed_mps : ndarray
        Vehicle speed [m/s] (gaps interpolated).
    signals : dict of str -> ndarray
        Measured signals on the grid (units as in their names); NaN where
        masked.
    valid : dict of str -> ndarray of bool
        Where each signal is usable.
    issues : list of Issue
    sample_time_s : float
        Grid interval [s].
    resolution : dict of str -> float
        Quantisation step of each signal as logged (0 when not on a grid).
    """

    source: str
    meta: dict
    time_s: np.ndarray
    speed_mps: np.ndarray
    signals: dict
    valid: dict
    issues: list = field(default_factory=list)
    sample_time_s: float = 1.0
    resolution: dict = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        return int(self.time_s.size)

    @property
    def compared(self) -> list[str]:
        """Measured signals that can be compared with the model (not inputs, not broken)."""
        return [name for name in self.signals if name not in INPUT_SIGNALS
                and name != self.impose and self.valid[name].any()]

    @property
    def impose(self) -> str | None:
        """The column imposed as the APU input, or None (see :func:`choose_impose`)."""
        return choose_impose(self.meta, self.signals)

    def quality_rows(self) -> list[dict]:
        return [i.as_dict() for i in self.issues]

    def slice_samples(self, start: int, stop: int) -> "MeasuredData":
        """Samples ``start:stop`` as a new run (time restarting at 0)."""
        sl = slice(start, stop)
        t = self.time_s[sl] - self.time_s[start]
        return MeasuredData(self.source, dict(self.meta), t, self.speed_mps[sl].copy(),
                            {k: v[sl].copy() for k, v in self.signals.items()},
                            {k: v[sl].copy() for k, v in self.valid.items()},
                            list(self.issues), self.sample_time_s, dict(self.resolution))


def choose_impose(meta: dict, signals: dict) -> str | None:
    """Which column drives the APU: the ``impose`` key, else a command, else a measured output."""
    key = meta.get("impose")
    if key is not None:
        key = key.strip()
        if key.lower() == "none":
            return None
        data_checks.check_impose_name(key)
        return key
    for name in ("fc_command_w", "apu_command_w", "fc_power_w", "apu_power_w"):
        if name in signals:
            return name
    return None


def _read_sidecar(path: Path) -> dict:
    side = path.with_suffix(".toml")
    if not side.exists():
        return {}
    try:
        with side.open("rb") as fh:
            data = tomllib.load(fh)
    except (tomllib.TOMLDecodeError, OSError) as exc:
        raise EmsInputError(f"sidecar metadata is not valid TOML: {exc}",
                            source=str(side)) from None
    return {k: (v if isinstance(v, str) else str(v)) for k, v in data.items()}


def read_measured(path, *, sample_time_s: float | None = None) -> MeasuredData:
    """Read, check and resample a measured-data CSV (see the module docstring).

    Parameters
    ----------
    path : path-like
        The CSV file.
    sample_time_s : float, optional
        Grid interval [s]; default the ``sample_time_s`` header key, else the
        median interval of the file.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise EmsInputError("file not found", source=str(path)) from None
    except UnicodeDecodeError as exc:
        raise EmsInputError(f"not a UTF-8 text file (byte {exc.start})",
                            source=str(path)) from None
    except OSError as exc:
        raise EmsInputError(f"cannot read file ({exc.strerror})", source=str(path)) from None
    meta = _read_sidecar(path)
    data = parse_measured_text(text, source=str(path), meta=meta, sample_time_s=sample_time_s)
    vehicle = data.meta.get("vehicle")
    if vehicle and vehicle.lower().endswith(".toml") and not Path(vehicle).is_absolute():
        data.meta["vehicle"] = str((path.parent / vehicle).resolve())
    return data


def parse_measured_text(text: str, *, source: str = "<text>", meta: dict | None = None,
                        sample_time_s: float | None = None) -> MeasuredData:
    """Parse measured-data CSV text (see :func:`read_measured`)."""
    lines = text.splitlines()
    header_meta, header_index = parse_comment_header(lines)
    meta = {**(meta or {}), **header_meta}
    if header_index is None:
        raise EmsInputError("empty file: no header row and no data", source=source)
    for key in meta:
        if key not in META_KEYS:
            hint = difflib.get_close_matches(key, list(META_KEYS), n=1)
            tip = f"; did you mean '{hint[0]}'?" if hint else ""
            raise EmsInputError(f"unknown header key '{key}'{tip} Known: "
                                f"{', '.join(META_KEYS)}", source=source, parameter=key)
    header = [h.strip() for h in next(csv.reader([lines[header_index]]))]
    line_no = header_index + 1
    issues: list[Issue] = []
    known = ("time_s", *SPEED_COLUMNS, *SIGNALS)
    columns: dict[str, int] = {}
    for index, name in enumerate(header):
        if name in columns:
            raise EmsInputError(f"column '{name}' appears twice", source=source, row=line_no,
                                column=name)
        if name not in known:
            hint = difflib.get_close_matches(name, known, n=1)
            tip = f" (did you mean '{hint[0]}'?)" if hint else ""
            issues.append(Issue("ignored_column", name, 0, np.nan,
                                f"unknown column '{name}' ignored{tip}"))
            continue
        columns[name] = index
    if "time_s" not in columns:
        raise EmsInputError(f"missing column 'time_s' ({header_for_message(header)})",
                            source=source, row=line_no)
    speeds = [k for k in columns if k in SPEED_COLUMNS]
    if len(speeds) != 1:
        raise EmsInputError("expected exactly one speed column (speed_mps or speed_kmh), "
                            f"found {len(speeds)}", source=source, row=line_no)
    raw: dict[str, list[str]] = {k: [] for k in columns}
    rows: list[int] = []
    reader = csv.reader(io.StringIO("\n".join(lines[header_index + 1:])))
    for offset, row in enumerate(reader):
        row_no = line_no + 1 + offset
        if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
            continue
        if len(row) != len(header):
            raise EmsInputError(f"{len(row)} cells, expected {len(header)}", source=source,
                                row=row_no)
        rows.append(row_no)
        for key, index in columns.items():
            raw[key].append(row[index].strip())
    if len(rows) < 3:
        raise EmsInputError(f"{len(rows)} data rows; a measured run needs at least three",
                            source=source)
    row_arr = np.asarray(rows)
    t = _required_numeric(raw["time_s"], row_arr, source, "time_s")
    speed_key = speeds[0]
    v = _required_numeric(raw[speed_key], row_arr, source, speed_key) * SPEED_COLUMNS[speed_key]
    values = {}
    for name in columns:
        if name in SIGNALS:
            values[name] = _soft_numeric(raw[name], row_arr, t, name, issues)
    bad_v = np.flatnonzero(v < -0.05)
    if bad_v.size:
        k = bad_v[0]
        raise EmsInputError(f"negative speed {v[k] / SPEED_COLUMNS[speed_key]:g}; the model "
                            "drives forwards only", source=source, row=int(row_arr[k]),
                            column=speed_key)
    if np.any(v < 0):
        n_neg = int(np.sum(v < 0))
        issues.append(Issue("negative_speed", speed_key, n_neg, float(t[np.argmax(v < 0)]),
                            f"{n_neg} slightly negative speeds (> -0.05 m/s, sensor noise at "
                            "standstill) set to 0"))
        v = np.maximum(v, 0.0)
    order = np.argsort(t, kind="stable")
    if np.any(np.diff(t) < 0):
        n_back = int(np.sum(np.diff(t) < 0))
        issues.append(Issue("unsorted", "time_s", n_back, float(t[np.argmax(np.diff(t) < 0) + 1]),
                            f"timestamps not in order ({n_back} steps back in time); rows "
                            "sorted by time"))
    t, v, row_arr = t[order], v[order], row_arr[order]
    values = {k: a[order] for k, a in values.items()}
    t, v, values = _drop_duplicates(t, v, values, row_arr, issues)
    if t.size < 3 or t[-1] - t[0] <= 0:
        raise EmsInputError("fewer than three distinct timestamps", source=source,
                            column="time_s")
    dt_raw = np.diff(t)
    if sample_time_s is not None and not (np.isfinite(sample_time_s) and sample_time_s > 0):
        raise EmsInputError(f"sample time must be > 0, got {sample_time_s}", source=source,
                            parameter="sample_time_s")
    header_dt = data_checks.parse_sample_time(meta, source=source)
    nominal = float(sample_time_s or header_dt or np.median(dt_raw))
    if not sample_time_s and not header_dt:
        nominal = _snap(nominal)
    # Robust spread of the intervals (a deleted row must not widen it), and the gap
    # threshold from it: a missing sample in a 3 %-jittered 1 s log is a 2 s interval.
    jitter = float(np.std(dt_raw[dt_raw < GAP_FACTOR * nominal]) / nominal)
    robust_jitter = float(1.4826 * np.median(np.abs(dt_raw / nominal - 1.0)))
    gap_factor = min(GAP_FACTOR, max(MIN_GAP_FACTOR, 1.0 + 8.0 * robust_jitter))
    if jitter > 0.01 or abs(np.median(dt_raw) - nominal) > 0.01 * nominal:
        issues.append(Issue("irregular", "time_s", int(t.size), float(t[0]),
                            f"irregular sampling (interval {np.median(dt_raw):.3g} s median, "
                            f"{100 * jitter:.1f} % standard deviation); resampled by linear "
                            f"interpolation onto a {nominal:g} s grid"))
    grid = t[0] + nominal * np.arange(int(np.floor((t[-1] - t[0]) / nominal + 1e-9)) + 1)
    in_gap = np.zeros(grid.size, bool)
    for k in np.flatnonzero(dt_raw > gap_factor * nominal):
        a, b = t[k], t[k + 1]
        inside = (grid > a) & (grid < b)
        in_gap |= inside
        issues.append(Issue("gap", "", int(inside.sum()), float(a),
                            f"gap of {b - a:.3g} s from t = {a - t[0]:.6g} s: speed interpolated "
                            f"linearly so the model keeps running; every measured signal masked "
                            f"({int(inside.sum())} samples)"))
    speed = np.interp(grid, t, v)
    signals, valid, resolution = {}, {}, {}
    for name, raw_values in values.items():
        ok_raw = np.isfinite(raw_values)
        lo, hi = SIGNALS[name][1]
        out = ok_raw & ((raw_values < lo) | (raw_values > hi))
        if out.any():
            issues.append(Issue("out_of_range", name, int(out.sum()),
                                float(t[np.argmax(out)] - t[0]),
                                f"{int(out.sum())} values outside [{lo:g}, {hi:g}] "
                                f"({SIGNALS[name][0]}); masked"))
        ok_raw &= ~out
        if name in _SPIKE_CHECKED:
            ok_raw &= ~_spikes(name, t, raw_values, ok_raw, issues)
        if name in _STUCK_CHECKED:
            ok_raw &= ~_stuck(name, t, raw_values, ok_raw, issues)
        resolution[name] = _resolution(raw_values[ok_raw])
        sig, ok = _resample(t, raw_values, ok_raw, grid, name in ("engine_on", "gear"))
        ok &= ~in_gap
        if ok.mean() < 1 - BROKEN_FRACTION:
            issues.append(Issue("broken_sensor", name, int((~ok).sum()), float(grid[0] - t[0]),
                                f"{100 * (1 - ok.mean()):.0f} % of the samples unusable: "
                                "broken sensor, left out of the comparison"))
            ok[:] = False
        signals[name] = np.where(ok, sig, np.nan)
        valid[name] = ok
    data = MeasuredData(source, meta, grid - grid[0], speed, signals, valid, issues, nominal,
                        resolution)
    data_checks.check_impose_name(meta.get("impose", "").strip() or None, source=source)
    imp = data.impose
    raw_range = {k: (float(np.nanmin(a)), float(np.nanmax(a))) for k, a in values.items()
                 if np.isfinite(a).any()}
    data_checks.run_checks(data, speed_column=speed_key, raw_range=raw_range)
    if imp is not None:
        data_checks.impose_usable(data)
        if imp not in signals:
            raise EmsInputError(f"impose names column '{imp}', which the file does not have",
                                source=source, parameter="impose")
        if not valid[imp].all():
            filled = np.interp(data.time_s, data.time_s[valid[imp]], signals[imp][valid[imp]]) \
                if valid[imp].any() else np.zeros(grid.size)
            issues.append(Issue("missing", imp, int((~valid[imp]).sum()), np.nan,
                                f"the imposed input {imp} has {int((~valid[imp]).sum())} unusable "
                                "samples; filled by linear interpolation to drive the model"))
            signals[imp] = filled
    return data


def _resolution(x) -> float:
    """The quantisation step of logged values (0 when they are not on a grid)."""
    u = np.unique(x[np.isfinite(x)])
    if u.size < 10:
        return 0.0
    steps = np.diff(u)
    q = float(np.min(steps))
    if q <= 1e-9 * (np.abs(u).max() + 1e-300):
        return 0.0
    on_grid = np.abs(steps / q - np.round(steps / q)) < 1e-3
    return q if on_grid.mean() > 0.95 else 0.0


def _snap(interval: float) -> float:
    """A jittered median interval snapped to the nearest 1, 2 or 5 x 10^k within 2 %."""
    if not interval > 0:
        return interval
    exp = np.floor(np.log10(interval))
    for base in (1.0, 2.0, 5.0, 10.0):
        nice = base * 10 ** exp
        if abs(interval - nice) <= 0.02 * nice:
            return float(nice)
    return float(interval)


def _required_numeric(cells, rows, source, column):
    out = np.empty(len(cells))
    for k, c in enumerate(cells):
        try:
            out[k] = float(c)
        except ValueError:
            raise EmsInputError(f"{c!r} is not a number", source=source, row=int(rows[k]),
                                column=column) from None
        if not np.isfinite(out[k]):
            raise EmsInputError(f"{c!r}: {column} must be finite in every row", source=source,
                                row=int(rows[k]), column=column)
    return out


def _soft_numeric(cells, rows, t, column, issues):
    out = np.full(len(cells), np.nan)
    missing, text = [], []
    for k, c in enumerate(cells):
        if c.lower() in _NA:
            missing.append(k)
            continue
        try:
            out[k] = float(c)
        except ValueError:
            text.append(k)
        if not np.isfinite(out[k]) and k not in text:
            missing.append(k)
    if missing:
        issues.append(Issue("missing", column, len(missing), float(t[missing[0]] - t[0]),
                            f"{len(missing)} empty or NaN cells (first at line "
                            f"{int(rows[missing[0]])}); masked"))
    if text:
        issues.append(Issue("non_numeric", column, len(text), float(t[text[0]] - t[0]),
                            f"{len(text)} non-numeric cells (first {cells[text[0]]!r} at line "
                            f"{int(rows[text[0]])}); masked"))
    return out


def _drop_duplicates(t, v, values, rows, issues):
    same = np.flatnonzero(np.diff(t) == 0) + 1
    if not same.size:
        return t, v, values
    conflicting = 0
    for k in same:
        a = np.array([v[k - 1]] + [values[n][k - 1] for n in values])
        b = np.array([v[k]] + [values[n][k] for n in values])
        if not np.allclose(a, b, equal_nan=True):
            conflicting += 1
    keep = np.ones(t.size, bool)
    keep[same] = False
    msg = f"{same.size} duplicated timestamps (first at line {int(rows[same[0]])}): "
    msg += ("identical rows dropped" if not conflicting else
            f"{same.size - conflicting} identical rows dropped, {conflicting} with different "
            "values: the first row kept, the others dropped (not averaged)")
    issues.append(Issue("duplicate", "time_s", int(same.size), float(t[same[0]] - t[0]), msg))
    return t[keep], v[keep], {n: a[keep] for n, a in values.items()}


def _spikes(name, t, x, ok, issues):
    """One- or two-sample outliers against a running median (10 robust deviations)."""
    bad = np.zeros(x.size, bool)
    idx = np.flatnonzero(ok)
    if idx.size < 7:
        return bad
    y = x[idx]
    pad = np.pad(y, 3, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(pad, 7)
    med = np.median(windows, axis=1)
    dev = np.abs(y - med)
    scale = 1.4826 * np.median(np.abs(np.diff(y))) / np.sqrt(2) + 1e-9 * (np.abs(y).mean() + 1)
    spike = dev > 10 * max(scale, 1e-6 * (np.ptp(y) + 1e-12))
    if name == "soc":
        spike &= dev > 0.02
    if spike.any():
        bad[idx[spike]] = True
        issues.append(Issue("spike", name, int(spike.sum()), float(t[idx[spike][0]] - t[0]),
                            f"{int(spike.sum())} isolated outliers (more than 10 robust standard "
                            "deviations from the running median): masked"))
    return bad


def _stuck(name, t, x, ok, issues):
    """Runs of identical non-zero values longer than STUCK_SAMPLES (a frozen sensor)."""
    bad = np.zeros(x.size, bool)
    if ok.sum() < 2 * STUCK_SAMPLES or np.nanstd(x[ok]) == 0:
        return bad
    same = np.concatenate(([False], (x[1:] == x[:-1]) & ok[1:] & ok[:-1]))
    k = 0
    n = x.size
    runs = 0
    while k < n:
        if same[k]:
            j = k
            while j < n and same[j]:
                j += 1
            if j - k + 1 >= STUCK_SAMPLES and x[k] != 0:
                bad[k - 1:j] = True
                runs += 1
            k = j
        else:
            k += 1
    if runs:
        first = float(t[np.argmax(bad)] - t[0])
        issues.append(Issue("stuck", name, int(bad.sum()), first,
                            f"{runs} runs of {STUCK_SAMPLES}+ identical readings (frozen "
                            "sensor): masked"))
    return bad


def _resample(t, x, ok, grid, nearest):
    if not ok.any():
        return np.full(grid.size, np.nan), np.zeros(grid.size, bool)
    idx = np.flatnonzero(ok)
    # A grid point is valid when both raw samples around it are valid.
    right = np.clip(np.searchsorted(t, grid, side="left"), 0, t.size - 1)
    left = np.clip(right - 1, 0, t.size - 1)
    exact = t[right] == grid
    usable = np.where(exact, ok[right], ok[left] & ok[right])
    if nearest:
        near = np.where(np.abs(t[right] - grid) <= np.abs(grid - t[left]), right, left)
        values = x[near]
    else:
        values = np.interp(grid, t[idx], x[idx])
    return values, usable & np.isfinite(values)


def write_measured(path, time_s, speed_mps, signals: dict, meta: dict, *,
                   precision: dict | None = None) -> Path:
    """Write a measured-data CSV in the documented format (used by ``ems synth``).

    Parameters
    ----------
    signals : dict of str -> ndarray
        Columns (names from :data:`SIGNALS`); NaN is written as an empty cell.
    meta : dict
        Header keys (see :data:`META_KEYS`).
    precision : dict, optional
        Column -> number of decimals (default 6 significant digits).
    """
    path = Path(path)
    precision = precision or {}
    for key in meta:
        if key not in META_KEYS:
            raise EmsInputError(f"unknown header key '{key}'", parameter=key)
    names = list(signals)
    with path.open("w", newline="") as fh:
        for key, value in meta.items():
            fh.write(f"# {key}: {value}\n")
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(["time_s", "speed_mps"] + names)
        cols = [np.asarray(time_s, float), np.asarray(speed_mps, float)] + \
            [np.asarray(signals[n], float) for n in names]
        fmts = ["{:.4f}", "{:.3f}"] + [("{:.%df}" % precision[n]) if n in precision else "{:.6g}"
                                       for n in names]
        for k in range(cols[0].size):
            writer.writerow(["" if not np.isfinite(c[k]) else f.format(c[k])
                             for c, f in zip(cols, fmts)])
    return path
