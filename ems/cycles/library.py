"""The bundled drive-cycle library: names, aliases and loading."""

from __future__ import annotations

import difflib
from functools import lru_cache
from importlib import resources
from pathlib import Path

from ems.cycles.drive_cycle import DriveCycle
from ems.cycles.io import read_csv, read_qss_mat
from ems.errors import EmsInputError

#: Other names users type for the bundled cycles (compared case-insensitively,
#: ignoring '-', '_' and spaces).
ALIASES = {
    "UDC": "ECE15", "ECE": "ECE15", "ECER15": "ECE15",
    "FTP": "FTP75", "FTPHIGHWAY": "HWFET", "HFET": "HWFET", "HWY": "HWFET",
    "FTP72": "UDDS", "LA4": "UDDS",
    "WLTC": "WLTC3B", "WLTC3": "WLTC3B", "WLTP": "WLTC3B", "WLTCCLASS3B": "WLTC3B",
    "ARTEMISURBAN": "ARTEMIS_URBAN", "CADCURBAN": "ARTEMIS_URBAN",
    "ARTEMISRURAL": "ARTEMIS_RURAL", "CADCROAD": "ARTEMIS_RURAL",
    "ARTEMISMOTORWAY": "ARTEMIS_MOTORWAY", "CADCMOTORWAY130": "ARTEMIS_MOTORWAY",
}


def _data_dir():
    return resources.files("ems._cycle_data")


def available() -> list[str]:
    """Names of the bundled cycles, sorted."""
    return sorted(p.name[:-4] for p in _data_dir().iterdir() if p.name.endswith(".csv"))


def _key(name: str) -> str:
    return "".join(ch for ch in name.upper() if ch not in "-_ .")


def canonical_name(name: str) -> str:
    """The bundled cycle a name or alias refers to.

    Raises
    ------
    EmsInputError
        If no bundled cycle has that name; the message suggests the closest.
    """
    names = available()
    by_key = {_key(n): n for n in names}
    key = _key(name)
    if key in by_key:
        return by_key[key]
    if key in ALIASES:
        return by_key[_key(ALIASES[key])]
    hint = difflib.get_close_matches(name.upper(), names + list(ALIASES), n=1, cutoff=0.5)
    tip = f" Did you mean '{ALIASES.get(hint[0], hint[0])}'?" if hint else ""
    raise EmsInputError(f"unknown drive cycle '{name}'.{tip} Bundled: {', '.join(names)}; "
                        "or give the path of a .csv or QSS .mat file", parameter="cycle")


@lru_cache(maxsize=64)
def _load_bundled(name: str) -> DriveCycle:
    with resources.as_file(_data_dir() / f"{name}.csv") as path:
        return read_csv(path, name=name)


def load(name_or_path) -> DriveCycle:
    """A drive cycle by bundled name (or alias) or by file path.

    Parameters
    ----------
    name_or_path : str or path-like
        ``"NEDC"``, ``"udc"``, ``"WLTC"``, ... or the path of a CSV file
        (see :func:`ems.cycles.read_csv`) or a QSS-Toolbox ``.mat`` file.
        A repetition prefix works for names: ``"8xUDC"``.
    """
    text = str(name_or_path)
    path = Path(text)
    if path.suffix.lower() in (".csv", ".mat") or path.exists():
        if path.suffix.lower() == ".mat":
            return read_qss_mat(path)
        return read_csv(path)
    head, sep, rest = text.partition("x")
    if sep and head.isdigit() and rest:
        return load(rest).repeat(int(head), name=f"{int(head)}x{canonical_name(rest)}")
    return _load_bundled(canonical_name(text))
