"""The bundled drive-cycle library: names, aliases and loading."""

from __future__ import annotations

import re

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
    """The bundled cycles: the installed ``ems._cycle_data``, or a checkout's ``cycles/``.

    ``ems._cycle_data`` exists only in an installed package (pyproject maps
    the top-level ``cycles/`` folder onto it); Python started in a checkout's
    root imports the checkout's ``ems`` instead, whose cycles are in
    ``cycles/`` beside it.
    """
    try:
        return resources.files("ems._cycle_data")
    except ModuleNotFoundError:
        checkout = Path(__file__).resolve().parents[2] / "cycles"
        if checkout.is_dir():
            return checkout
        raise EmsInputError("the bundled drive cycles are missing: neither the package data "
                            f"ems._cycle_data nor {checkout} exists; reinstall ems",
                            parameter="cycle") from None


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


#: Largest repetition prefix (``8xUDC``): beyond it a typo would allocate a huge cycle.
MAX_REPEAT = 1000


@lru_cache(maxsize=64)
def _load_bundled(name: str) -> DriveCycle:
    data = _data_dir()
    if isinstance(data, Path):
        return read_csv(data / f"{name}.csv", name=name)
    with resources.as_file(data / f"{name}.csv") as path:
        return read_csv(path, name=name)


def _looks_like_a_number(text: str) -> bool:
    return re.fullmatch(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?", text) is not None


def load(name_or_path) -> DriveCycle:
    """A drive cycle by bundled name (or alias) or by file path.

    Parameters
    ----------
    name_or_path : str or path-like
        ``"NEDC"``, ``"udc"``, ``"WLTC"``, ... or the path of a CSV file
        (see :func:`ems.cycles.read_csv`) or a QSS-Toolbox ``.mat`` file.
        A repetition prefix works for names: ``"8xUDC"``.

    A bundled name wins over a same-named file or folder in the working
    directory unless the argument looks like a path (``./NEDC``, ``x.csv``,
    ``data/NEDC``).
    """
    import os
    if isinstance(name_or_path, DriveCycle):
        return name_or_path
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise EmsInputError(f"expected a cycle name or file path, got "
                            f"{type(name_or_path).__name__} {name_or_path!r}", parameter="cycle")
    text = str(name_or_path)
    path = Path(text)
    path_like = ("/" in text or "\\" in text or text.startswith((".", "~"))
                 or path.suffix != "")
    if not text.strip():
        raise EmsInputError("empty cycle name; give a bundled name (ems cycles) or a file",
                            parameter="cycle")
    head, sep, rest = text.partition("x")
    if sep and rest and not path.exists() and _looks_like_a_number(head) and not head.isdigit():
        # "2.5xNEDC", "-1xUDC": a repetition, miswritten (and no such file).
        raise EmsInputError(f"{text!r}: repeat count must be a whole number 1 to {MAX_REPEAT}",
                            parameter="cycle")
    if not path_like:
        if sep and head.isdigit() and rest:
            count = int(head)
            if not 1 <= count <= MAX_REPEAT:
                raise EmsInputError(f"{text!r}: repeat count must be 1 to {MAX_REPEAT}",
                                    parameter="cycle")
            return load(rest).repeat(count, name=f"{count}x{canonical_name(rest)}")
        try:
            return _load_bundled(canonical_name(text))
        except EmsInputError:
            if not path.exists():
                raise
    if path.suffix.lower() == ".mat":
        return read_qss_mat(path)
    if path.is_dir():
        raise EmsInputError(f"{text} is a folder, not a cycle file", parameter="cycle")
    return read_csv(path)
