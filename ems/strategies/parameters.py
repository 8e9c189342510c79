"""Declared strategy parameters: name, type, unit, range, description; one checking function.

Every registered strategy lists its parameters in a class attribute
``PARAMETERS`` (a tuple of :class:`Param`) and cross-parameter rules in
``PARAMETER_RULES`` (tuples ``(a, "<", b)`` or ``(a, "<=", b)``, checked when
both are given). :func:`check_params` is the one place where ``--param``
values, sweep values and ``get_strategy`` keyword arguments are validated;
``ems strategies show NAME`` prints the declarations.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass

from ems.errors import EmsInputError


@dataclass(frozen=True)
class Param:
    """One strategy parameter.

    Attributes
    ----------
    name : str
        Keyword of the strategy's constructor.
    kind : {"float", "int", "str", "bool", "mapping"}
        Value type (an ``int`` parameter refuses 2.5).
    unit : str
        SI unit, ``-`` for dimensionless.
    low, high : float, optional
        Range ends; ``None`` for none.
    low_open, high_open : bool
        Whether the end itself is excluded (``low_open``: value > low).
    description : str
        What it does.
    default : object
        The constructor's default (``None``: computed from the vehicle).
    choices : tuple of str, optional
        Allowed values of a ``str`` parameter.
    allow_inf : bool
        Whether an infinite value is allowed (``inf``: no limit).
    hint : str
        Added to the message when a value is refused.
    """

    name: str
    kind: str
    unit: str
    description: str
    default: object = None
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple = ()
    allow_inf: bool = False
    hint: str = ""

    def range_text(self) -> str:
        """The range as ``(0, 1]``, ``>= 0`` or the choices."""
        if self.choices:
            return " | ".join(self.choices)
        if self.kind == "bool":
            return "true | false"
        if self.low is not None and self.high is not None:
            return (f"{'(' if self.low_open else '['}{self.low:g}, {self.high:g}"
                    f"{')' if self.high_open else ']'}")
        if self.low is not None:
            return f"{'>' if self.low_open else '>='} {self.low:g}"
        if self.high is not None:
            return f"{'<' if self.high_open else '<='} {self.high:g}"
        return "any"

    def parse(self, text: str):
        """The value of a command-line string (``--param name=text``)."""
        text = text.strip()
        if self.kind == "mapping":
            raise EmsInputError("is set from Python only, not with --param",
                                parameter=self.name)
        if self.kind == "str":
            return text
        if self.kind == "bool":
            if text.lower() in ("true", "1", "yes"):
                return True
            if text.lower() in ("false", "0", "no"):
                return False
            raise EmsInputError(f"{text!r} is not true or false", parameter=self.name)
        try:
            value = float(text)
        except ValueError:
            raise EmsInputError(f"{text!r} is not a number (expected {self.kind} "
                                f"{self.range_text()} [{self.unit}])",
                                parameter=self.name) from None
        return value

    def check(self, value, strategy: str):
        """``value`` converted to the declared type; raises if it is outside the declaration."""
        where = f"strategy '{strategy}'"
        if value is None and self.default is None:
            return None  # "computed from the vehicle", as when not given
        if self.kind == "mapping":
            if not isinstance(value, dict):
                raise EmsInputError(f"{where}: expected a dict (Python API only), got "
                                    f"{value!r}", parameter=self.name)
            return value
        if self.kind == "str":
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                tip = f"; {self.hint}" if self.hint else ""
                raise EmsInputError(f"{where}: {value!r} is not one of "
                                    f"{', '.join(self.choices)}{tip}", parameter=self.name)
            return value
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise EmsInputError(f"{where}: expected true or false, got {value!r}",
                                    parameter=self.name)
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise EmsInputError(f"{where}: expected a number, got {value!r}",
                                parameter=self.name)
        value = float(value)
        if math.isnan(value) or (math.isinf(value) and not self.allow_inf):
            raise EmsInputError(f"{where}: {value} is not a finite number; expected "
                                f"{self.range_text()} [{self.unit}]", parameter=self.name)
        if self.kind == "int":
            if value != round(value):
                raise EmsInputError(f"{where}: {value:g} is not a whole number; expected an "
                                    f"integer {self.range_text()}", parameter=self.name)
            value = int(value)
        bad = ((self.low is not None and (value < self.low or (self.low_open and
                                                               value == self.low)))
               or (self.high is not None and (value > self.high or (self.high_open and
                                                                    value == self.high))))
        if bad:
            raise EmsInputError(f"{where}: {value:g} is out of range; expected "
                                f"{self.range_text()} [{self.unit}] ({self.description})",
                                parameter=self.name)
        return value


def declared(cls) -> tuple[Param, ...]:
    """The parameter declarations of a strategy class (empty for an undeclared one)."""
    return tuple(getattr(cls, "PARAMETERS", ()))


def check_params(cls, params: dict) -> dict:
    """Validate keyword arguments of a strategy against its declaration.

    Parameters
    ----------
    cls : type
        A registered strategy class.
    params : dict
        Parameter name -> value.

    Returns
    -------
    dict
        The values converted to their declared types.

    Raises
    ------
    EmsInputError
        For an unknown name (listing the valid names and the closest), a
        value of the wrong type, outside its range or not finite, or a
        broken rule between two parameters (``soc_on < soc_off``).
    """
    name = getattr(cls, "name", cls.__name__)
    decl = {p.name: p for p in declared(cls)}
    if not decl and not hasattr(cls, "PARAMETERS"):
        return dict(params)  # a user's class without declarations: its constructor decides
    out = {}
    for key, value in params.items():
        if key not in decl:
            valid = sorted(decl)
            hint = difflib.get_close_matches(key, valid, n=1)
            tip = f" Did you mean '{hint[0]}'?" if hint else ""
            raise EmsInputError(f"strategy '{name}' has no parameter '{key}'.{tip} Valid: "
                                f"{', '.join(valid) if valid else '(none)'} "
                                f"(see 'ems strategies show {name}')", parameter=key)
        out[key] = decl[key].check(value, name)
    for a, op, b in getattr(cls, "PARAMETER_RULES", ()):
        va = out.get(a, decl[a].default)
        vb = out.get(b, decl[b].default)
        if va is None or vb is None or (a not in out and b not in out):
            continue
        ok = va < vb if op == "<" else va <= vb
        if not ok:
            raise EmsInputError(f"strategy '{name}': {a} ({va:g}) must be {op} {b} ({vb:g})",
                                parameter=a if a in out else b)
    return out


def parse_cli_params(cls, items) -> dict:
    """``["name=value", ...]`` from ``--param`` -> validated values (each name once)."""
    params: dict = {}
    decl = {p.name: p for p in declared(cls)}
    for item in items or []:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise EmsInputError(f"expected NAME=VALUE, got {item!r}", parameter="--param")
        if key in params:
            raise EmsInputError(f"'{key}' is given twice; give each parameter once",
                                parameter="--param")
        if key in decl:
            params[key] = decl[key].parse(text)
        else:
            try:
                params[key] = float(text)
            except ValueError:
                params[key] = text.strip()
    return check_params(cls, params)


def describe(cls) -> list[dict]:
    """Rows for ``ems strategies show``: name, type, unit, range, default, description."""
    return [{"parameter": p.name, "type": p.kind, "unit": p.unit, "range": p.range_text(),
             "default": "from the vehicle" if p.default is None else p.default,
             "description": p.description} for p in declared(cls)]
