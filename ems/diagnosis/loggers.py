"""Other loggers' files: ANL D3 dynamometer tests and any CSV with a column map.

A measured file that is not in the ems format (``docs/measured-data.md``) is
translated here into it, then read by :func:`ems.diagnosis.measured.parse_measured_text`,
so every data-quality check applies unchanged.

* Headers ``Name[unit]`` (Argonne D3's convention: ``Dyno_Spd[mph]``,
  ``Eng_FuelFlow_Direct_DI[ccps]``), or plain names with the unit given in
  the column map.
* Tab- or comma-separated (sniffed from the header row); any file name.
* Units converted at this edge to the SI unit of the ems signal: speed
  mph, kph, km/h, m/s; fuel flow ccps, cc/s, ml/s, l/h (times the fuel
  density), g/s, gps, mg/s, kg/h; engine speed rpm, rad/s; temperatures
  degC, K, degF; power W, kW; voltage V; current A; time s, ms.
* The column map (``--column-map NAME=signal[:unit],...`` or a ``[columns]``
  table in the sidecar ``<file>.toml``) names each logger column's ems
  signal (``ignore`` to drop it). D3's usual channel names are mapped
  without one (:data:`D3_COLUMNS`). A column neither mapped nor ignored is
  an error that lists every such column, unless ``ignore_unmapped`` is set.
* The fuel density (``--fuel-density-g-per-cc`` or ``fuel_density_g_per_cc``
  in the sidecar) is needed for volumetric fuel flow; it is never guessed.

Sidecar example (``61811012 Test Data.toml`` beside the file)::

    vehicle = "camry_2018"
    fuel_density_g_per_cc = 0.745
    cycle = "UDDS hot"
    [columns]
    "Eng_FuelFlow_Direct_DI" = "fuel_rate_gps"
"""

from __future__ import annotations

import csv
import difflib
import io
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from ems.diagnosis.measured import META_KEYS, SIGNALS, SPEED_COLUMNS, MeasuredData, \
    parse_measured_text
from ems.errors import EmsInputError, header_for_message, quoted_column

#: D3 channel names (without the unit) -> ems signal.
D3_COLUMNS = {
    "time": "time_s",
    "dyno_spd": "speed_mps",
    "eng_fuelflow_direct_di": "fuel_rate_gps",
    "eng_fuelflow_direct": "fuel_rate_gps",
    "eng_fuelflow": "fuel_rate_gps",
    "eng_spd": "engine_speed_rad_s",
    "eng_speed": "engine_speed_rad_s",
    "eng_coolant_temp": "coolant_temp_c",
    "eng_clnt_temp": "coolant_temp_c",
    "trans_gear": "gear",
    "gear": "gear",
    "amb_temp": "ambient_temp_c",
    "cell_temp": "ambient_temp_c",
}
#: The quantity of each ems signal (what units it accepts).
_QUANTITY = {"time_s": "time", "speed_mps": "speed", "fuel_rate_gps": "mass_flow",
             "h2_rate_gps": "mass_flow", "engine_speed_rad_s": "rotation",
             "coolant_temp_c": "temperature", "ambient_temp_c": "temperature",
             "battery_temp_c": "temperature", "gear": "count", "engine_on": "count",
             "soc": "fraction", "fuel_mass_g": "mass", "h2_mass_g": "mass",
             "elevation_m": "length"}
for _name in SIGNALS:
    _QUANTITY.setdefault(_name, {"_v": "voltage", "_a": "current", "_w": "power"}.get(
        _name[_name.rfind("_"):], "none"))
_VOLUME_FLOW = {"ccps": 1.0, "cc/s": 1.0, "ml/s": 1.0, "mlps": 1.0, "l/h": 1000.0 / 3600.0,
                "lph": 1000.0 / 3600.0}
#: quantity -> {unit (lower case): (factor, offset)}: SI = value * factor + offset.
UNITS = {
    "time": {"s": (1, 0), "sec": (1, 0), "ms": (1e-3, 0)},
    "speed": {"mph": (0.44704, 0), "kph": (1 / 3.6, 0), "km/h": (1 / 3.6, 0),
              "kmh": (1 / 3.6, 0), "m/s": (1, 0), "mps": (1, 0)},
    "mass_flow": {"g/s": (1, 0), "gps": (1, 0), "mg/s": (1e-3, 0), "kg/h": (1 / 3.6, 0),
                  "kg/s": (1e3, 0)},
    "rotation": {"rpm": (2 * math.pi / 60, 0), "rad/s": (1, 0), "1/min": (2 * math.pi / 60, 0)},
    "temperature": {"degc": (1, 0), "c": (1, 0), "°c": (1, 0), "k": (1, -273.15),
                    "degf": (5 / 9, -32 * 5 / 9), "f": (5 / 9, -32 * 5 / 9)},
    "power": {"w": (1, 0), "kw": (1e3, 0)},
    "voltage": {"v": (1, 0)}, "current": {"a": (1, 0)},
    "count": {"": (1, 0), "-": (1, 0), "#": (1, 0), "n": (1, 0)},
    "fraction": {"": (1, 0), "-": (1, 0), "%": (0.01, 0)},
    "mass": {"g": (1, 0), "kg": (1e3, 0)}, "length": {"m": (1, 0), "ft": (0.3048, 0)},
    "none": {"": (1, 0)},
}
_HEADER = re.compile(r"^(?P<name>.*?)\s*\[(?P<unit>[^\]]*)\]\s*$")
IGNORE = "ignore"


@dataclass(frozen=True)
class ColumnSpec:
    """How one logger column becomes an ems signal."""

    column: str
    signal: str
    unit: str
    factor: float
    offset: float


def parse_column_map(text: str | None, *, parameter: str = "--column-map") -> dict:
    """``NAME=signal[:unit],NAME=signal`` -> {NAME: (signal, unit or None)}."""
    out: dict = {}
    for item in filter(None, (s.strip() for s in (text or "").split(","))):
        name, sep, target = item.partition("=")
        if not sep or not name.strip() or not target.strip():
            raise EmsInputError(f"expected NAME=signal[:unit], got {item!r}", parameter=parameter)
        signal, _, unit = target.strip().partition(":")
        out[name.strip()] = (signal.strip(), unit.strip() or None)
    return out


def is_native(header: list[str]) -> bool:
    """True when every column is an ems measured-data column (no translation needed)."""
    known = {"time_s", *SPEED_COLUMNS, *SIGNALS}
    return bool(header) and all(h in known for h in header)


def _sniff(line: str) -> str:
    return "\t" if line.count("\t") > line.count(",") else ","


def _read_sidecar(path: Path) -> dict:
    side = path.with_suffix(".toml")
    if not side.exists():
        return {}
    try:
        with side.open("rb") as fh:
            return tomllib.load(fh)
    except (tomllib.TOMLDecodeError, OSError) as exc:
        raise EmsInputError(f"sidecar is not valid TOML: {exc}", source=str(side)) from None


def _spec(column: str, signal: str, unit: str, density, source) -> ColumnSpec:
    if signal not in _QUANTITY and signal not in ("time_s", "speed_mps"):
        hint = difflib.get_close_matches(signal, list(_QUANTITY), n=1)
        tip = f"; did you mean '{hint[0]}'?" if hint else ""
        raise EmsInputError(f"column '{column}' is mapped to '{signal}', not an ems signal{tip} "
                            f"(known: time_s, speed_mps, {', '.join(SIGNALS)})", source=source,
                            column=column, parameter="--column-map")
    quantity = _QUANTITY[signal]
    u = unit.strip().lower()
    if quantity == "mass_flow" and u in _VOLUME_FLOW:
        if density is None:
            raise EmsInputError(f"column '{column}' is a volumetric fuel flow [{unit}]; give the "
                                "fuel density (--fuel-density-g-per-cc, or fuel_density_g_per_cc "
                                "in the sidecar; US Tier 3 E10 gasoline is about 0.745)",
                                source=source, column=column,
                                parameter="--fuel-density-g-per-cc")
        return ColumnSpec(column, signal, unit, _VOLUME_FLOW[u] * density, 0.0)
    table = UNITS[quantity]
    if u not in table:
        accepted = sorted(table) + (sorted(_VOLUME_FLOW) if quantity == "mass_flow" else [])
        raise EmsInputError(f"column '{column}': unit [{unit}] is not a {quantity.replace('_', ' ')}"
                            f" unit ems converts to {signal} (accepted: "
                            f"{', '.join(repr(a) for a in accepted)})", source=source,
                            column=column)
    factor, offset = table[u]
    return ColumnSpec(column, signal, unit, factor, offset)


def logger_specs(header: list[str], column_map: dict, *, density=None, ignore_unmapped=False,
                 source="<text>") -> list[ColumnSpec | None]:
    """One :class:`ColumnSpec` (or None: dropped) per header cell; unknown columns are an error."""
    specs: list[ColumnSpec | None] = []
    unknown = []
    lower_map = {k.lower(): v for k, v in column_map.items()}
    for cell in header:
        m = _HEADER.match(cell)
        name, unit = (m["name"].strip(), m["unit"]) if m else (cell.strip(), "")
        target = column_map.get(cell) or column_map.get(name) or lower_map.get(name.lower())
        if target is not None:
            signal, map_unit = target
            if signal == IGNORE:
                specs.append(None)
                continue
            unit = map_unit if map_unit is not None else unit
        elif name.lower() in D3_COLUMNS:
            signal = D3_COLUMNS[name.lower()]
        elif name in ("time_s", *SPEED_COLUMNS, *SIGNALS):
            signal = name
            if name == "speed_kmh":
                signal, unit = "speed_mps", unit or "km/h"
        else:
            if ignore_unmapped:
                specs.append(None)
            else:
                unknown.append(cell)
            continue
        if not unit and signal in ("time_s", "speed_mps") and name == signal:
            unit = {"time_s": "s", "speed_mps": "m/s"}[signal]
        if not unit and signal in SIGNALS and name == signal:
            specs.append(ColumnSpec(cell, signal, "", 1.0, 0.0))  # already in the ems unit
            continue
        specs.append(_spec(cell, signal, unit, density, source))
    if unknown:
        raise EmsInputError(f"{len(unknown)} column(s) ems does not know: "
                            f"{', '.join(quoted_column(u) for u in unknown)}; map each with --column-map "
                            f"NAME=signal[:unit] (signals: time_s, speed_mps, {', '.join(SIGNALS)}) "
                            "or NAME=ignore, or set ignore_unmapped = true in the sidecar",
                            source=source)
    targets = [s.signal for s in specs if s is not None]
    for need in ("time_s", "speed_mps"):
        if need not in targets:
            raise EmsInputError(f"no column is mapped to {need} ({header_for_message(header)}); "
                                f"give --column-map NAME={need}", source=source)
    dup = sorted({t for t in targets if targets.count(t) > 1})
    if dup:
        cols = [s.column for s in specs if s is not None and s.signal == dup[0]]
        raise EmsInputError(f"columns {', '.join(cols)} are all mapped to {dup[0]}; ignore all "
                            "but one (NAME=ignore)", source=source, column=cols[1])
    return specs


def translate(text: str, *, source: str = "<text>", column_map: dict | None = None,
              density=None, ignore_unmapped=False) -> str:
    """A logger file's text as ems measured-data CSV text (header and units converted)."""
    lines = text.splitlines()
    first = next((i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")),
                 None)
    if first is None:
        raise EmsInputError("empty file: no header row and no data", source=source)
    delimiter = _sniff(lines[first])
    rows = csv.reader(io.StringIO("\n".join(lines[first:])), delimiter=delimiter)
    header = [h.strip() for h in next(rows)]
    specs = logger_specs(header, column_map or {}, density=density,
                         ignore_unmapped=ignore_unmapped, source=source)
    out = io.StringIO()
    out.writelines(ln + "\n" for ln in lines[:first] if ln.lstrip().startswith("#"))
    writer = csv.writer(out, lineterminator="\n")
    keep = [(i, s) for i, s in enumerate(specs) if s is not None]
    writer.writerow([s.signal for _, s in keep])
    for row in rows:
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            writer.writerow(row)  # the ems reader names the line and the cell count
            continue
        cells = []
        for i, s in keep:
            c = row[i].strip()
            try:
                x = float(c)
            except ValueError:
                cells.append(c)  # the ems reader reports it (non-numeric, masked or an error)
                continue
            cells.append(repr(x * s.factor + s.offset) if (s.factor, s.offset) != (1, 0) else c)
        writer.writerow(cells)
    return out.getvalue()


def read_any(path, *, column_map: dict | None = None, fuel_density_g_per_cc: float | None = None,
             sample_time_s: float | None = None) -> MeasuredData:
    """Read an ems measured CSV, a D3 test file or a mapped logger CSV (module docstring).

    Parameters
    ----------
    path : path-like
    column_map : dict, optional
        {logger column: (ems signal or 'ignore', unit or None)} (:func:`parse_column_map`);
        entries override the sidecar's ``[columns]``.
    fuel_density_g_per_cc : float, optional
        Fuel density [g/cc] for volumetric fuel flows; overrides the sidecar's.
    """
    from ems.diagnosis.measured import read_measured
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise EmsInputError("file not found", source=str(path)) from None
    except UnicodeDecodeError as exc:
        raise EmsInputError(f"not a UTF-8 text file (byte {exc.start})", source=str(path)) from None
    except OSError as exc:
        raise EmsInputError(f"cannot read file ({exc.strerror})", source=str(path)) from None
    side = _read_sidecar(path)
    lines = text.splitlines()
    first = next((ln for ln in lines if ln.strip() and not ln.lstrip().startswith("#")), "")
    header = [h.strip() for h in next(csv.reader([first], delimiter=_sniff(first)))] if first \
        else []
    logger_keys = {"columns", "fuel_density_g_per_cc", "ignore_unmapped"}
    if is_native(header) and not column_map and not (logger_keys & set(side)):
        return read_measured(path, sample_time_s=sample_time_s)
    mapping = {}
    for name, target in (side.get("columns") or {}).items():
        if not isinstance(target, str):
            raise EmsInputError(f"[columns] {name!r} must be a string 'signal' or "
                                "'signal:unit'", source=str(path.with_suffix(".toml")),
                                parameter=f"columns.{name}")
        sig, _, unit = target.partition(":")
        mapping[name] = (sig.strip(), unit.strip() or None)
    mapping.update(column_map or {})
    density = fuel_density_g_per_cc if fuel_density_g_per_cc is not None else \
        side.get("fuel_density_g_per_cc")
    if density is not None and not (isinstance(density, (int, float)) and 0.3 < density < 1.5):
        raise EmsInputError(f"fuel density {density!r} g/cc is not a liquid fuel's (0.3-1.5)",
                            parameter="--fuel-density-g-per-cc")
    meta = {k: (v if isinstance(v, str) else str(v)) for k, v in side.items()
            if k not in logger_keys}
    for key in meta:
        if key not in META_KEYS:
            hint = difflib.get_close_matches(key, list(META_KEYS) + sorted(logger_keys), n=1)
            tip = f"; did you mean '{hint[0]}'?" if hint else ""
            raise EmsInputError(f"unknown sidecar key '{key}'{tip}",
                                source=str(path.with_suffix(".toml")), parameter=key)
    ems_text = translate(text, source=str(path), column_map=mapping, density=density,
                         ignore_unmapped=bool(side.get("ignore_unmapped", False)))
    data = parse_measured_text(ems_text, source=str(path), meta=meta, sample_time_s=sample_time_s)
    vehicle = data.meta.get("vehicle")
    if vehicle and vehicle.lower().endswith(".toml") and not Path(vehicle).is_absolute():
        data.meta["vehicle"] = str((path.parent / vehicle).resolve())
    return data
