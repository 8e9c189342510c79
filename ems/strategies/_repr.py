"""Short reprs for registered supervisors: the class and the arguments it was built with.

``repr(get_strategy("ecms", equivalence_factor=3.2))`` reads
``ECMS(equivalence_factor=3.2)`` instead of ``<ems.strategies.ecms.ECMS object at 0x...>``.
:func:`ems.strategies.base.register` installs both pieces on every class
that does not define its own ``__repr__``.
"""

from __future__ import annotations

import functools
import inspect
import reprlib

_short = reprlib.Repr()
_short.maxstring = 40
_short.maxother = 40
_short.maxlist = 4
_short.maxdict = 4


def remember_arguments(cls) -> None:
    """Wrap ``cls.__init__`` to keep the arguments it was given (``_ems_arguments``)."""
    init = cls.__dict__.get("__init__")
    if init is None or getattr(init, "_ems_remembers", False):
        return
    signature = inspect.signature(init)

    @functools.wraps(init)
    def __init__(self, *args, **kwargs):
        # The outermost constructor records; a subclass calling super().__init__ does not
        # overwrite. The arguments are bound to the signature only when a repr asks (a sweep
        # builds thousands of supervisors and prints none).
        if "_ems_arguments" not in self.__dict__:
            self.__dict__["_ems_arguments"] = (signature, args, kwargs)
        init(self, *args, **kwargs)

    __init__._ems_remembers = True
    cls.__init__ = __init__


def _given(self) -> dict:
    """The arguments the outermost constructor was given, by name."""
    call = self.__dict__.get("_ems_arguments")
    if call is None:
        return {}
    signature, args, kwargs = call
    try:
        bound = signature.bind(self, *args, **kwargs)
    except TypeError:
        return {}
    given = {k: v for k, v in bound.arguments.items() if k != "self"}
    for name, param in signature.parameters.items():
        if param.kind is inspect.Parameter.VAR_KEYWORD and name in given:
            given.update(given.pop(name))
    return given


def strategy_repr(self) -> str:
    """``ClassName(arg=value, ...)`` with the arguments given (defaults left out)."""
    args = _given(self)
    text = ", ".join(f"{k}={_short.repr(v)}" for k, v in args.items())
    return f"{type(self).__name__}({text})"
