"""The supervisor interface and the registry.

A supervisor decides the APU control at every step from what it observes.
It is a :class:`Supervisor` (a checked ``typing.Protocol``): ``reset`` once
per run, ``step`` once per step. Built-in supervisors write their decision
as a numba function used by both ``step`` and the compiled simulation loop
(``compiled_code``), so the logic exists once; a user's supervisor needs only
``reset`` and ``step`` and runs in the Python loop.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ems.errors import EmsInputError


@dataclass
class Observation:
    """What a supervisor sees at step k (before the step is taken).

    Attributes
    ----------
    k : int
        Step index (0-based; step k covers (t[k], t[k+1]] of the cycle).
    time_s : float
        Time at the end of the step [s].
    soc : float
        State of charge at the start of the step [-].
    bus_power_w : float
        DC-bus demand of motor and auxiliaries during the step [W].
    state : ndarray
        Full plant state (SOC, RC voltage [V], temperature [K], APU on).
    battery_voltage_v : float
        Battery terminal voltage of the previous step [V] (0 at the first).
    """

    k: int
    time_s: float
    soc: float
    bus_power_w: float
    state: np.ndarray
    battery_voltage_v: float = 0.0


@runtime_checkable
class Supervisor(Protocol):
    """Energy-management supervisor."""

    name: str

    def reset(self, plant, initial_soc: float) -> None:
        """Prepare for a run of ``plant`` (a :class:`~ems.powertrains.Plant`)."""

    def step(self, observation: Observation) -> np.ndarray:
        """Control (mode, a, b) for this step (see :mod:`ems.powertrains.plant`; slots
        ``ems.layout.CONTROL_*``, built by ``ems.layout.apu_control``)."""


@runtime_checkable
class CompiledSupervisor(Supervisor, Protocol):
    """A supervisor the compiled loops run without calling back into Python.

    Besides :class:`Supervisor`'s ``name``, ``reset`` and ``step``:

    * ``compiled_code`` (int): the code of its decision,
      ``decision_code(name)`` for one of :data:`COMPILED_DECISIONS` (a
      registered decision: the compiled loops cannot call a function they
      were not compiled with);
    * ``params`` (1-D float array): what the decision reads, set at the
      latest by ``reset``;
    * ``memory`` (1-D float array): its state, set by ``reset`` and changed
      in place by the decision.

    ``step`` must call the same numba decision on the same arrays, so that
    the Python loop (``loop="python"``) gives the same run bit for bit.
    :func:`ems.strategies.dispatch.check_compiled` checks all of this before
    a compiled run; ``tests/unit/test_supervisors.py`` has a user's example
    (the SOC-band decision with its own parameters).
    """

    compiled_code: int
    params: np.ndarray
    memory: np.ndarray


#: The compiled decisions, in registration order: a decision's code (a
#: supervisor's ``compiled_code``) is its place in this tuple, the names are
#: the numba functions :func:`ems.strategies.dispatch.decide` calls
#: ("apu_off": none, the APU stays off). The compiled loops freeze the codes
#: as constants, so the order is fixed here, not by the order in which modules
#: happen to be imported. A new compiled decision is added at the end, with
#: its entry in :data:`ems.strategies.dispatch.DECISIONS`.
COMPILED_DECISIONS = ("apu_off", "latch_decide", "fixed_power_decide", "soc_band_decide",
                      "follower_decide", "ecms_decide", "microcab_decide", "imposed_decide")


def decision_code(decision: str) -> int:
    """The code of the registered compiled decision ``decision`` (a supervisor's
    ``compiled_code = decision_code("latch_decide")``)."""
    if decision not in COMPILED_DECISIONS:
        raise EmsInputError(f"unknown compiled decision {decision!r}; registered: "
                            f"{', '.join(COMPILED_DECISIONS)}", parameter="compiled_code")
    return COMPILED_DECISIONS.index(decision)


REGISTRY: dict[str, type] = {}


def register(cls):
    """Class decorator: make a supervisor available by its ``name``."""
    REGISTRY[cls.name] = cls
    from ems.strategies._repr import remember_arguments, strategy_repr
    remember_arguments(cls)
    if "__repr__" not in cls.__dict__:
        cls.__repr__ = strategy_repr
    return cls


def get_strategy(name_or_object, **params):
    """A supervisor instance from a registered name (with parameters) or an object.

    Raises
    ------
    EmsInputError
        For an unknown name (with the closest suggested), unknown parameters
        or values outside their declaration (:mod:`ems.strategies.parameters`),
        or an object that does not implement :class:`Supervisor`.
    """
    if not isinstance(name_or_object, str):
        if not isinstance(name_or_object, Supervisor):
            raise EmsInputError(f"{name_or_object!r} is not a supervisor: it needs a name, "
                                "reset(plant, initial_soc) and step(observation)",
                                parameter="strategy")
        return name_or_object
    name = name_or_object
    if name not in REGISTRY:
        hint = difflib.get_close_matches(name, list(REGISTRY), n=1)
        tip = f" Did you mean '{hint[0]}'?" if hint else ""
        raise EmsInputError(f"unknown strategy '{name}'.{tip} Available: "
                            f"{', '.join(sorted(REGISTRY))}", parameter="strategy")
    cls = REGISTRY[name]
    from ems.strategies.parameters import check_params
    params = check_params(cls, params)
    try:
        return cls(**params)
    except TypeError as exc:
        raise EmsInputError(f"strategy '{name}': {exc}", parameter="strategy") from None


def check_applies(supervisor, vehicle) -> None:
    """Raise a clear error when a supervisor does not fit the vehicle's powertrain."""
    kinds = getattr(supervisor, "applies_to", None)
    if kinds is not None and vehicle.kind not in kinds:
        raise EmsInputError(f"strategy '{supervisor.name}' drives a {' or '.join(kinds)} "
                            f"powertrain; vehicle '{vehicle.name}' is {vehicle.kind}",
                            parameter="strategy")
