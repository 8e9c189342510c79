"""Reading and writing drive-cycle files.

CSV format
----------
Optional ``#`` comment lines at the top carry provenance as ``key: value``.
Then a header row and one row per sample::

    # name: NEDC
    # source: UNECE R83 ...
    time_s,speed_kmh,gear
    0,0,0
    1,0,0

Columns: ``time_s`` (required); exactly one of ``speed_mps``, ``speed_kmh``,
``speed_mph``; optional ``grade_rad`` or ``grade_percent``, ``gear``
(integer, 0 = neutral) and ``phase`` (text). The QSS-Toolbox CSV names
``t_s``, ``v_mps``, ``a_mps2`` are accepted too (the acceleration column is
ignored: ems derives acceleration from the speed itself), and so are
FASTSim's cycle CSVs (``time_seconds``, ``speed_meters_per_second``, and
``grade`` as rise over run when ``time_seconds`` names the file as FASTSim's;
``road_type`` is ignored). Any other column that is not a near miss of a
known name is ignored with a note (a :class:`UserWarning` and the
provenance key ``ignored_columns``); a near miss (``speed_kph``) is refused
with the suggestion, since it is most likely a typo.

Every problem is reported as a :class:`~ems.errors.CycleFileError` naming the
file, the line and the column.
"""

from __future__ import annotations

import csv
import difflib
import io
from pathlib import Path

import numpy as np

# write_csv lives beside DriveCycle (DriveCycle.to_csv calls it); importable from here.
from ems.cycles.drive_cycle import DriveCycle, write_csv  # noqa: F401
from ems.errors import (CycleFileError, header_for_message, looks_like_column_name,
                        refuse_special_file)

SPEED_UNITS = {"speed_mps": 1.0, "speed_kmh": 1 / 3.6, "speed_mph": 0.44704}
GRADE_COLUMNS = ("grade_rad", "grade_percent", "grade_fraction")
ALIASES = {"t_s": "time_s", "v_mps": "speed_mps", "time_seconds": "time_s",
           "speed_meters_per_second": "speed_mps"}
#: FASTSim's grade (rise over run) is read as such only in a FASTSim file.
FASTSIM_ALIASES = {"grade": "grade_fraction"}
IGNORED = ("a_mps2", "acceleration_mps2", "distance_m", "road_type")
KNOWN = ("time_s", *SPEED_UNITS, *GRADE_COLUMNS, "gear", "phase", *ALIASES, *IGNORED)

#: Unit plausibility limits, see :func:`check_speed_units`.
MAX_PLAUSIBLE_SPEED_MPS = 70.0
MAX_PLAUSIBLE_SPECIFIC_POWER_W_PER_KG = 120.0
MIN_PLAUSIBLE_SPECIFIC_POWER_W_PER_KG = 1.0


def read_csv(path, *, name: str | None = None, check_units: bool = True) -> DriveCycle:
    """Read a drive cycle from a CSV file.

    Parameters
    ----------
    path : str or path-like
        CSV file in the format described in this module.
    name : str, optional
        Cycle name; default: the ``# name:`` header line, else the file stem.
    check_units : bool
        Reject speed columns whose values look like another unit
        (see :func:`check_speed_units`).

    Raises
    ------
    CycleFileError
        For a missing or unreadable file, missing or unknown columns,
        non-numeric, NaN or infinite cells, time not strictly increasing,
        negative speeds, implausible units or speeds, fewer than two samples,
        or a trace that never moves.
    """
    path = Path(path)
    refuse_special_file(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise CycleFileError("file not found", source=str(path)) from None
    except OSError as exc:
        raise CycleFileError(f"cannot read file ({exc.strerror})", source=str(path)) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CycleFileError(f"not a UTF-8 text file (byte {exc.start})",
                             source=str(path)) from None
    return parse_csv_text(text, source=str(path), name=name or path.stem,
                          check_units=check_units)


def parse_comment_header(lines) -> tuple[dict[str, str], int | None]:
    """``# key: value`` lines before the header row, and the header row's index.

    Blank lines are skipped; ``None`` when no non-comment line follows.
    Shared by the cycle reader and the measured-data reader.
    """
    meta: dict[str, str] = {}
    for i, line in enumerate(lines):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            key, sep, value = stripped.lstrip("#").partition(":")
            if sep and key.strip():
                meta[key.strip()] = value.strip()
            continue
        return meta, i
    return meta, None


def parse_csv_text(text: str, *, source: str = "<text>", name: str = "cycle",
                   check_units: bool = True) -> DriveCycle:
    """Parse the CSV text of a drive cycle (see :func:`read_csv`)."""
    if "\x00" in text:
        raise CycleFileError("file contains NUL bytes: not a text CSV", source=source)
    lines = text.splitlines()
    provenance, header_index = parse_comment_header(lines)
    if header_index is None:
        raise CycleFileError("empty file: no header row and no data", source=source)

    header = [h.strip() for h in next(csv.reader([lines[header_index]]))]
    line_no = header_index + 1
    ignored: list[str] = []
    columns = _resolve_columns(header, source, line_no, ignored)
    if ignored:
        import warnings
        warnings.warn(f"{source}: columns {', '.join(ignored)} are not cycle columns and were "
                      "ignored", UserWarning, stacklevel=3)
        provenance["ignored_columns"] = ", ".join(ignored)

    values: dict[str, list] = {key: [] for key in columns}
    rows_line: list[int] = []
    reader = csv.reader(io.StringIO("\n".join(lines[header_index + 1:])))
    for offset, row in enumerate(reader):
        row_no = line_no + 1 + offset
        if not row or all(not cell.strip() for cell in row):
            continue
        if row[0].lstrip().startswith("#"):
            continue
        if len(row) != len(header):
            raise CycleFileError(f"{len(row)} cells, expected {len(header)} "
                                 f"({', '.join(header)})", source=source, row=row_no)
        rows_line.append(row_no)
        for key, index in columns.items():
            values[key].append(row[index].strip())
    if len(rows_line) < 2:
        raise CycleFileError(f"{len(rows_line)} data rows; a drive cycle needs at least two",
                             source=source)

    rows = np.asarray(rows_line)
    time_s = _numeric(values["time_s"], rows, source, columns_name(header, columns, "time_s"))
    speed_key = next(k for k in columns if k in SPEED_UNITS)
    speed_raw = _numeric(values[speed_key], rows, source, columns_name(header, columns, speed_key))
    _check_time(time_s, rows, source, columns_name(header, columns, "time_s"))
    negative = np.flatnonzero(speed_raw < 0)
    if negative.size:
        k = negative[0]
        raise CycleFileError(f"negative speed {speed_raw[k]:g}; speeds must be >= 0",
                             source=source, row=int(rows[k]), column=speed_key)
    speed_mps = speed_raw * SPEED_UNITS[speed_key]
    if check_units:
        check_speed_units(time_s, speed_mps, declared=speed_key, source=source)
    check_moves(speed_mps, source=source, column=columns_name(header, columns, speed_key))

    grade = None
    for key in GRADE_COLUMNS:
        if key in columns:
            g = _numeric(values[key], rows, source, key)
            grade = g if key == "grade_rad" else np.arctan(
                g / 100.0 if key == "grade_percent" else g)
            bad = np.flatnonzero(np.abs(grade) >= np.pi / 4)
            if bad.size:
                raise CycleFileError(f"grade {g[bad[0]]:g} is beyond 45 degrees; expected a "
                                     f"road grade", source=source, row=int(rows[bad[0]]),
                                     column=key)
    gear = None
    if "gear" in columns:
        g = _numeric(values["gear"], rows, source, "gear")
        bad = np.flatnonzero((g != np.round(g)) | (g < 0))
        if bad.size:
            raise CycleFileError(f"gear {g[bad[0]]:g} is not a non-negative integer",
                                 source=source, row=int(rows[bad[0]]), column="gear")
        gear = g.astype(np.int64)
    phase = np.array(values["phase"], dtype=object) if "phase" in columns else None

    name = provenance.get("name", name)
    return DriveCycle(name=name, time_s=time_s, speed_mps=speed_mps, grade_rad=grade,
                      gear=gear, phase=phase, provenance=provenance)


def columns_name(header, columns, key):
    """The column's name as written in the file (aliases included)."""
    return header[columns[key]]


def _resolve_columns(header, source, line_no, ignored=None) -> dict[str, int]:
    columns: dict[str, int] = {}
    aliases = {**ALIASES, **FASTSIM_ALIASES} if "time_seconds" in header else ALIASES
    for index, raw in enumerate(header):
        key = aliases.get(raw, raw)
        if raw in IGNORED:
            continue
        if key not in KNOWN:
            hint = difflib.get_close_matches(raw, KNOWN, n=1)
            if raw and not looks_like_column_name(raw):
                # Described, not quoted: this may not be a cycle file at all.
                raise CycleFileError(f"header field {index + 1} is not a column name (letters, "
                                     "digits and _ . - ( ) [ ] % / # ° only, at most 64 "
                                     "characters); is this a drive-cycle CSV?",
                                     source=source, row=line_no)
            if hint or not raw or ignored is None:
                tip = f"; did you mean '{hint[0]}'?" if hint else ""
                raise CycleFileError(f"unknown column '{raw}'{tip} Known columns: time_s, "
                                     f"speed_mps|speed_kmh|speed_mph, "
                                     f"grade_rad|grade_percent|grade_fraction, gear, phase",
                                     source=source, row=line_no, column=raw or "?")
            ignored.append(raw)
            continue
        if key in columns:
            raise CycleFileError(f"column '{raw}' appears twice", source=source, row=line_no,
                                 column=raw)
        columns[key] = index
    if "time_s" not in columns:
        raise CycleFileError(f"missing column 'time_s' ({header_for_message(header)})",
                             source=source, row=line_no)
    speeds = [k for k in columns if k in SPEED_UNITS]
    if len(speeds) != 1:
        raise CycleFileError("expected exactly one speed column (speed_mps, speed_kmh or "
                             f"speed_mph), found {len(speeds)}", source=source, row=line_no)
    if sum(k in columns for k in GRADE_COLUMNS) > 1:
        raise CycleFileError("give grade either as grade_rad or as grade_percent, not both",
                             source=source, row=line_no)
    return columns


def _numeric(cells, rows, source, column) -> np.ndarray:
    out = np.empty(len(cells))
    for k, cell in enumerate(cells):
        try:
            out[k] = float(cell)
        except ValueError:
            shown = cell if cell else "an empty cell"
            raise CycleFileError(f"'{shown}' is not a number", source=source,
                                 row=int(rows[k]), column=column) from None
        if not np.isfinite(out[k]):
            raise CycleFileError(f"{cell} is not a finite number", source=source,
                                 row=int(rows[k]), column=column)
    return out


def _check_time(time_s, rows, source, column):
    steps = np.diff(time_s)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = bad[0] + 1
        what = "duplicated" if steps[bad[0]] == 0 else "goes backwards"
        raise CycleFileError(f"time {time_s[k]:g} s {what} (previous row {time_s[k - 1]:g} s); "
                             "time must be strictly increasing", source=source,
                             row=int(rows[k]), column=column)
    k = int(np.argmax(steps))
    if steps[k] > MAX_QUIET_STEP_S:
        import warnings
        # Not refused (a coarse trace is a valid trace), but every result over it is coarse.
        warnings.warn(f"{source}: time steps up to {steps[k]:g} s (line {int(rows[k + 1])}); "
                      "the quasi-static plant holds one acceleration over each step, so "
                      f"results over steps above {MAX_QUIET_STEP_S:g} s are rough (drive "
                      "cycles are sampled at 1-10 Hz)", stacklevel=3)


#: Longest time step of a cycle file read without a note [s].
MAX_QUIET_STEP_S = 10.0


def check_moves(speed_mps, *, source: str = "<cycle>", column: str = "speed") -> None:
    """Refuse a trace that never moves: every per-km figure of it would be 0/0.

    Raises
    ------
    CycleFileError
        When every speed is zero.
    """
    if not np.any(np.asarray(speed_mps) > 0):
        raise CycleFileError("the speed is zero throughout: the vehicle never moves, so "
                             "consumption per km is undefined; a drive cycle must move",
                             source=source, column=column)


def check_neutral(speed_mps, gear, *, source: str = "<cycle>", rows=None,
                  fix: str = "give the gear engaged, or leave the gear column out") -> None:
    """Refuse a gear signal in neutral (0) while the vehicle speeds up.

    Neutral while moving at constant speed or slowing down is a gear change
    or coasting (the regulation cycles have it); speeding up in neutral has
    nothing driving the wheels, and a gearbox following the signal would
    report it as driven on 0 J. (Files of automatic-gearbox cycles may
    carry 0 for "no gear given": the check belongs where a gearbox follows
    the signal, :func:`ems.powertrains.demand.cycle_demand`.)

    Raises
    ------
    CycleFileError
        Naming the first such sample.
    """
    v = np.asarray(speed_mps, float)
    g = np.asarray(gear)
    bad = np.flatnonzero((g[1:] == 0) & (v[1:] > v[:-1] + 1e-9)) + 1
    if bad.size:
        k = int(bad[0])
        raise CycleFileError(
            f"gear 0 (neutral) while the speed rises from {v[k - 1]:g} to {v[k]:g} m/s "
            f"({bad.size} such samples): nothing drives the wheels in neutral; {fix}",
            source=source, row=None if rows is None else int(rows[k]), column="gear")


def check_speed_units(time_s, speed_mps, *, declared: str = "speed_mps",
                      source: str = "<cycle>") -> None:
    """Reject a speed trace whose values look like another unit.

    The test is on physics, not on the values alone: a road vehicle does not
    exceed 70 m/s (252 km/h), and the specific acceleration power v * a
    (W per kg of vehicle) stays under about 120 W/kg even on US06 (about
    60 W/kg). km/h read as m/s inflates v * a by 3.6^2 = 13, m/s read as
    km/h shrinks it by 13, and a trace with a peak v * a under 1 W/kg (less
    than walking-pace starts) is taken as that case. The test cannot catch
    every mistake (a slow urban cycle in km/h may pass as m/s); it catches
    the common ones.

    Raises
    ------
    CycleFileError
        When the trace is implausible in its declared unit.
    """
    v_max = float(np.max(speed_mps))
    with np.errstate(over="ignore", invalid="ignore"):  # 1e300 m/s: refused below, no warning
        power = np.diff(speed_mps) / np.diff(time_s) * 0.5 * (speed_mps[1:] + speed_mps[:-1])
    p_max = float(np.nanmax(power)) if power.size and not np.all(np.isnan(power)) else 0.0
    if v_max > 1e4:
        # Not a unit mix-up (km/h is only 3.6 times m/s): say so, with a short number.
        raise CycleFileError(f"speed peaks at {v_max:.3g} m/s, beyond any vehicle whatever the "
                             "unit; expected a road speed",
                             source=source, column=declared)
    if declared == "speed_kmh" and v_max > MAX_PLAUSIBLE_SPEED_MPS:
        raise CycleFileError(
            f"speed declared as km/h peaks at {v_max * 3.6:.0f} km/h, above the "
            f"{MAX_PLAUSIBLE_SPEED_MPS * 3.6:.0f} km/h a road vehicle reaches; check the "
            "unit and the values (or pass check_units=False)", source=source, column=declared)
    if declared != "speed_kmh" and (v_max > MAX_PLAUSIBLE_SPEED_MPS
                                    or p_max > MAX_PLAUSIBLE_SPECIFIC_POWER_W_PER_KG):
        raise CycleFileError(
            f"speed declared as {declared} peaks at {v_max:.1f} m/s ({v_max * 3.6:.0f} km/h) "
            f"with an acceleration power v*a of {p_max:.0f} W/kg; these look like km/h. "
            "Name the column speed_kmh (or pass check_units=False)",
            source=source, column=declared)
    if declared == "speed_kmh" and v_max > 0 and p_max < MIN_PLAUSIBLE_SPECIFIC_POWER_W_PER_KG \
            and time_s[-1] - time_s[0] > 60:
        raise CycleFileError(
            f"speed declared as km/h peaks at {v_max * 3.6:.1f} km/h with an acceleration "
            f"power v*a of only {p_max:.2f} W/kg; these look like m/s. Name the column "
            "speed_mps (or pass check_units=False)", source=source, column=declared)


def read_qss_mat(path, *, name: str | None = None, speed_unit: str = "mps") -> DriveCycle:
    """Read a QSS-Toolbox cycle ``.mat`` file (variables ``T_z``, ``V_z``, ``G_z``).

    Parameters
    ----------
    path : str or path-like
        The ``.mat`` file.
    name : str, optional
        Cycle name; default: the file stem.
    speed_unit : {"mps", "kmh"}
        Unit of ``V_z``. The toolbox stores m/s, except its
        ``WLTC_CLASS_3.mat``, which stores km/h.

    Notes
    -----
    ``D_z`` (the toolbox's forward-difference acceleration) is not read:
    ems derives acceleration from the speed. A duplicated first time sample
    (``T_z`` = 0, 0, 1, ... in ``WLTC_CLASS_3.mat``) is dropped; every other
    problem (empty, text or mismatched variables, a NaN, time not increasing,
    a gear that is not a non-negative integer) is refused with the variable
    and the sample named.
    """
    from scipy.io import loadmat

    path = Path(path)
    source = str(path)
    if speed_unit not in ("mps", "kmh"):
        raise CycleFileError(f"speed_unit must be 'mps' or 'kmh', got {speed_unit!r}",
                             source=source)
    if not path.is_file():
        raise CycleFileError("file not found" if not path.exists() else "not a file",
                             source=source)
    try:
        data = loadmat(path)
    except FileNotFoundError:
        raise CycleFileError("file not found", source=source) from None
    except Exception as exc:  # scipy raises several types for a broken file
        raise CycleFileError(f"not a readable MATLAB file ({' '.join(str(exc).split())})",
                             source=source) from None
    for key in ("T_z", "V_z"):
        if key not in data:
            raise CycleFileError(f"variable {key} missing (found: "
                                 f"{', '.join(k for k in data if not k.startswith('__'))})",
                                 source=source, column=key)
    t = _mat_vector(data, "T_z", source)
    v = _mat_vector(data, "V_z", source) * (1 / 3.6 if speed_unit == "kmh" else 1.0)
    gear = _mat_vector(data, "G_z", source) if "G_z" in data else None
    for key, values in (("V_z", v), ("G_z", gear)):
        if values is not None and values.size != t.size:
            raise CycleFileError(f"{key} has {values.size} samples, T_z has {t.size}; they "
                                 "must be the same length", source=source, column=key)
    if t.size < 2:
        raise CycleFileError(f"T_z has {t.size} samples; a drive cycle needs at least two",
                             source=source, column="T_z")
    for key, values in (("T_z", t), ("V_z", v), ("G_z", gear)):
        if values is not None and not np.all(np.isfinite(values)):
            k = int(np.flatnonzero(~np.isfinite(values))[0])
            raise CycleFileError(f"sample {k + 1} is {values[k]}, not a finite number",
                                 source=source, column=key)
    # The toolbox's WLTC_CLASS_3.mat starts T_z = 0, 0, 1, ...: that one duplicated first
    # sample is dropped; any other time that does not increase is refused.
    if t[1] == t[0]:
        t, v = t[1:], v[1:]
        gear = gear[1:] if gear is not None else None
    if t.size < 2:
        raise CycleFileError(f"T_z has {t.size} distinct time sample(s); a drive cycle needs at "
                             "least two", source=source, column="T_z")
    steps = np.diff(t)
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise CycleFileError(f"T_z sample {k + 1} ({t[k]:g} s) does not increase on the one "
                             f"before ({t[k - 1]:g} s); time must be strictly increasing",
                             source=source, column="T_z")
    if np.any(v < 0):
        k = int(np.flatnonzero(v < 0)[0])
        raise CycleFileError(f"sample {k + 1} is a negative speed ({v[k]:g}); speeds must be "
                             ">= 0", source=source, column="V_z")
    if gear is not None:
        bad = np.flatnonzero((gear != np.round(gear)) | (gear < 0))
        if bad.size:
            raise CycleFileError(f"sample {bad[0] + 1}: gear {gear[bad[0]]:g} is not a "
                                 "non-negative integer", source=source, column="G_z")
        gear = gear.astype(np.int64)
    check_speed_units(t, v, declared="speed_mps" if speed_unit == "mps" else "speed_kmh",
                      source=source)
    check_moves(v, source=source, column="V_z")
    return DriveCycle(name=name or path.stem, time_s=t, speed_mps=v, gear=gear,
                      provenance={"source": f"QSS-Toolbox file {path.name}"})


def _mat_vector(data, key, source) -> np.ndarray:
    """A numeric vector variable of a .mat file (a row or a column), checked."""
    raw = np.asarray(data[key])
    if raw.dtype.kind not in "biuf":
        raise CycleFileError(f"holds {raw.dtype.kind == 'U' and 'text' or raw.dtype}, "
                             "expected numbers", source=source, column=key)
    if raw.ndim > 2 or (raw.ndim == 2 and min(raw.shape) > 1):
        raise CycleFileError(f"has shape {raw.shape}, expected a vector", source=source,
                             column=key)
    values = raw.astype(float).ravel()
    if values.size == 0:
        raise CycleFileError("is empty", source=source, column=key)
    return values
