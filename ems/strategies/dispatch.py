"""The compiled supervisors' one dispatch: ``decide(code, ...)``.

Each built-in supervisor writes its decision once, as a numba function in
its own module. The decisions are registered by name, in a fixed order, in
:data:`ems.strategies.base.COMPILED_DECISIONS`: a decision's code is its
place there, and a class declares ``compiled_code = decision_code(name)``
(no hand-kept numbers). :data:`DECISIONS` maps each code to the decision
called with the one signature of :func:`decide`; it is the only place where
a code meets a function. The three compiled loops, the quasi-static
:func:`run_steps`, the batched :func:`ems.batch.summary_runs` and the
forward :func:`ems.forward.loop.forward_steps`, all call :func:`decide`.

Each loop compiles once per code, with only that decision in it: the loops
take the code as a numba literal (``numba.literally``), and :func:`decide`'s
compiled form (an ``overload`` inlined into the loop's IR, so the call costs
nothing) picks the one decision from the literal. A first ``ems simulate``
thus compiles the loop with the default supervisor's decision only, and a
new decision does not recompile the others. Python callers pass
:func:`literal_code` (an object numba types as that literal, which its
cache finds directly; a plain int also works but pays a failed lookup on
every call). Code 0 (and any unknown code) keeps the APU off. A supervisor
without a compiled form runs in the Python loops.

``tests/unit/test_kpis.py`` checks that every registered strategy with a
``compiled_code`` is dispatched here, and ``tests/unit/test_supervisors.py``
that the compiled runs equal the Python loop, where each class's ``step``
calls its decision.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, types
from numba.core.errors import TypingError
from numba.extending import overload

from ems.errors import EmsInputError
from ems.layout import (APU_MODE_OFF, CONTROL_KEEP_ON_OR_TORQUE, CONTROL_MODE,
                        CONTROL_POWER_OR_SPEED, N_CONTROL, N_WORK_COLUMNS, N_WORK_ROWS)
from ems.powertrains.plant import S_UBATT, SOC, plant_step

from ems.strategies.base import COMPILED_DECISIONS, decision_code
from ems.strategies.ecms import ecms_decide
from ems.strategies.fixed_power import fixed_power_decide
from ems.strategies.imposed import imposed_decide
from ems.strategies.rules import follower_decide, microcab_decide, soc_band_decide
from ems.strategies.thermostatic import latch_decide

# The codes, from the registration (ems.strategies.base.COMPILED_DECISIONS).
APU_OFF = decision_code("apu_off")
LATCH = decision_code("latch_decide")
FIXED_POWER = decision_code("fixed_power_decide")
SOC_BAND = decision_code("soc_band_decide")
FOLLOWER = decision_code("follower_decide")
ECMS_CODE = decision_code("ecms_decide")
MICROCAB = decision_code("microcab_decide")
IMPOSED = decision_code("imposed_decide")


# Each registered decision with decide's one signature (inlined where it is called).
@njit(cache=True, inline="always")
def _apu_off(t_end, x, p_bus, dt, u_batt, pack, offs, shp, dc, params, memory, u):
    u[CONTROL_MODE] = APU_MODE_OFF
    u[CONTROL_POWER_OR_SPEED] = 0.0
    u[CONTROL_KEEP_ON_OR_TORQUE] = 0.0


@njit(cache=True, inline="always")
def _latch(t_end, x, p_bus, dt, u_batt, pack, offs, shp, dc, params, memory, u):
    latch_decide(t_end, x[SOC], params, memory, u)


@njit(cache=True, inline="always")
def _fixed_power(t_end, x, p_bus, dt, u_batt, pack, offs, shp, dc, params, memory, u):
    fixed_power_decide(t_end, x[SOC], params, memory, u)


@njit(cache=True, inline="always")
def _soc_band(t_end, x, p_bus, dt, u_batt, pack, offs, shp, dc, params, memory, u):
    soc_band_decide(t_end, x, p_bus, u_batt, params, memory, u)


@njit(cache=True, inline="always")
def _follower(t_end, x, p_bus, dt, u_batt, pack, offs, shp, dc, params, memory, u):
    follower_decide(t_end, x, p_bus, u_batt, params, memory, u)


@njit(cache=True, inline="always")
def _ecms(t_end, x, p_bus, dt, u_batt, pack, offs, shp, dc, params, memory, u):
    ecms_decide(t_end, x, p_bus, dt, pack, offs, shp, dc, params, memory, u)


@njit(cache=True, inline="always")
def _microcab(t_end, x, p_bus, dt, u_batt, pack, offs, shp, dc, params, memory, u):
    microcab_decide(t_end, x, p_bus, u_batt, params, memory, u)


@njit(cache=True, inline="always")
def _imposed(t_end, x, p_bus, dt, u_batt, pack, offs, shp, dc, params, memory, u):
    imposed_decide(params, memory, u)


#: Code -> the compiled decision :func:`decide` runs for it (the one dispatch table).
DECISIONS = {APU_OFF: _apu_off, LATCH: _latch, FIXED_POWER: _fixed_power, SOC_BAND: _soc_band,
             FOLLOWER: _follower, ECMS_CODE: _ecms, MICROCAB: _microcab, IMPOSED: _imposed}
#: Code -> the compiled decision's registered name (``ems.strategies.base.COMPILED_DECISIONS``).
DISPATCHED = dict(enumerate(COMPILED_DECISIONS))
if sorted(DECISIONS) != sorted(DISPATCHED):
    raise RuntimeError("registered compiled decisions without an entry in DECISIONS: "
                       f"{[DISPATCHED[c] for c in sorted(set(DISPATCHED) - set(DECISIONS))]}")


class LiteralCode:
    """A decision code that numba types as a literal (``numba.types.IntegerLiteral``).

    Passed to a compiled loop, it selects the loop's specialisation for that
    code from the dispatcher (and numba's cache) as any argument type does;
    a plain int would first miss the cache and raise numba's literal retry.
    """

    __slots__ = ("value", "_numba_type_")

    def __init__(self, value: int):
        self.value = int(value)
        self._numba_type_ = types.literal(self.value)

    def __int__(self) -> int:
        return self.value

    __index__ = __int__

    def __repr__(self) -> str:
        return f"LiteralCode({self.value})"


_LITERALS: dict[int, LiteralCode] = {}


def literal_code(code) -> LiteralCode:
    """The argument a compiled loop takes for the decision ``code`` (one object per code)."""
    code = int(code)
    literal = _LITERALS.get(code)
    if literal is None:
        literal = _LITERALS[code] = LiteralCode(code)
    return literal


def check_compiled(supervisor):
    """The supervisor's ``compiled_code``, checked (a
    :class:`~ems.strategies.base.CompiledSupervisor`).

    Returns
    -------
    int or None
        None for a supervisor without a compiled form (it runs in the Python loop).

    Raises
    ------
    EmsInputError
        A code no decision has, or ``params`` / ``memory`` that are not 1-D
        float arrays (numba would stop with a typing error deep in the loop).
    """
    code = getattr(supervisor, "compiled_code", None)
    if code is None:
        return None
    name = getattr(supervisor, "name", type(supervisor).__name__)
    if isinstance(code, bool) or not isinstance(code, (int, np.integer)) \
            or int(code) not in DISPATCHED:
        raise EmsInputError(f"strategy '{name}' has compiled_code {code!r}; the compiled "
                            f"decisions are {sorted(DISPATCHED)} (ems.strategies.dispatch), or "
                            "set compiled_code = None to run in the Python loop",
                            parameter="strategy")
    for attribute in ("params", "memory"):
        value = getattr(supervisor, attribute, None)
        if not (isinstance(value, np.ndarray) and value.ndim == 1
                and value.dtype == np.float64 and value.flags.c_contiguous):
            raise EmsInputError(f"strategy '{name}': {attribute} must be a 1-D float64 array "
                                f"for the compiled loop, got {type(value).__name__}",
                                parameter="strategy")
    return int(code)


def decide(code, t_end, x, p_bus, dt, u_batt, pack, offs, shp, dc, params, memory, u):
    """Fill the control ``u`` = (mode, a, b) of the compiled supervisor ``code``.

    Parameters
    ----------
    code : int
        The supervisor's ``compiled_code``.
    t_end : float
        Time at the end of the step [s].
    x : ndarray (4,)
        Plant state at the start of the step (:mod:`ems.powertrains.plant`).
    p_bus : float
        DC-bus demand the supervisor sees [W].
    dt : float
        Step length [s].
    u_batt : float
        Battery terminal voltage of the previous step [V].
    pack, offs, shp, dc : ndarray
        The plant arrays (:mod:`ems.layout`).
    params, memory : ndarray
        The supervisor's parameters and its memory (changed in place).
    u : ndarray (N_CONTROL,)
        Receives the control (slots ``ems.layout.CONTROL_*``).
    """
    DECISIONS.get(int(code), _apu_off)(t_end, x, p_bus, dt, u_batt, pack, offs, shp, dc, params,
                                       memory, u)


@overload(decide, inline="always")
def _decide_compiled(code, t_end, x, p_bus, dt, u_batt, pack, offs, shp, dc, params, memory, u):
    # Compiled code: the decision of a literal code, inlined; no chain of branches.
    if not isinstance(code, types.IntegerLiteral):
        raise TypingError("decide needs a literal code: mark it numba.literally(code) in the "
                          "calling loop (ems.strategies.dispatch.run_steps does)")
    decision = DECISIONS.get(code.literal_value, _apu_off)

    def impl(code, t_end, x, p_bus, dt, u_batt, pack, offs, shp, dc, params, memory, u):
        decision(t_end, x, p_bus, dt, u_batt, pack, offs, shp, dc, params, memory, u)
    return impl


@njit(cache=True, error_model="numpy")
def run_steps(code, params, memory, x0, p_bus, dt, t_end, pack, offs, shp, dc, sig_out, x_out,
              codes):
    """The quasi-static compiled loop: decide, then the plant step, for every step.

    Fills ``sig_out`` (n, N_SIGNALS), ``x_out`` (n + 1, 4) and ``codes`` (n,).
    ``code`` is compiled as a literal: one specialisation per decision
    (pass :func:`literal_code`).
    """
    numba.literally(code)
    n = p_bus.size
    x = x0.copy()
    u = np.zeros(N_CONTROL)
    sig = np.empty(sig_out.shape[1])
    xn = np.empty(x0.size)
    x_out[0] = x
    u_batt = 0.0
    work = np.empty((N_WORK_ROWS, N_WORK_COLUMNS))
    for k in range(n):
        decide(code, t_end[k], x, p_bus[k], dt[k], u_batt, pack, offs, shp, dc, params, memory, u)
        codes[k] = plant_step(x, u, p_bus[k], dt[k], pack, offs, shp, dc, sig, xn, work)
        u_batt = sig[S_UBATT]
        sig_out[k] = sig
        x[:] = xn
        x_out[k + 1] = x
