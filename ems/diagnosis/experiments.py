"""Follow-up runs that separate look-alikes: the test a calibration engineer drives next.

When one run cannot tell two explanations apart (outcome ``indistinguishable``,
:mod:`ems.diagnosis.outcome`), the verdict says which run would
(:data:`ems.diagnosis.outcome.SEPARATING_RUN`); the runs are defined here, as
a speed trace and an APU schedule, so that a test bench, ``ems synth`` or the
hidden-effect suite can drive them and ``ems diagnose --measured a b``
(:class:`ems.diagnosis.calibrate.MultiRunModel`) can fit the vehicle to both
runs at once, the physical parameters shared.

``rest``
    The run's cycle, a rest, the cycle again, a rest (:data:`REST_S` each, at
    standstill). At rest an RC branch relaxes with its time constant while an
    OCV hysteresis holds (it moves only with the charge moved) and a capacity
    fade shows as rest voltages at two SOCs; a current offset is a current at
    zero current, a gain is not. The APU keeps the run's command: a fuel cell
    at a fixed power charges the battery at a constant current at standstill,
    over which an RC branch settles with its time constant, a hysteresis holds
    at its bound and a fade bends the voltage with the charge. (Switching it
    off would put its start-up and shut-down transients, which the replay does
    not model, into the run.)
``steady_speeds``
    Steady cruising at a low and a high speed, twice each (:data:`HOLD_S`
    each), with the accelerations between them: rolling resistance is a force
    at every speed, drag grows with v^2, a load switched in time does not
    follow the speed, mass shows only in the accelerations.
"""

from __future__ import annotations

import numpy as np

from ems.cycles.drive_cycle import DriveCycle

#: Length of each rest of the ``rest`` run [s] (longer than the slowest RC branch the
#: library looks for at its realistic bound, 1000 s, so that it visibly relaxes).
REST_S = 1200.0
#: Length of each steady stretch of the ``steady_speeds`` run [s].
HOLD_S = 240.0
#: Acceleration of the ramps the follow-up runs add [m/s^2] (a gentle driver).
RAMP_MPS2 = 0.8
#: The runs and what each shows (``ems diagnose`` prints these).
EXPERIMENTS = {
    "rest": f"the same cycle twice, each followed by a {REST_S:.0f} s rest at standstill "
            "(an APU keeps its command)",
    "steady_speeds": f"steady cruising at a low and a high speed, twice each ({HOLD_S:.0f} s "
                     "each), with the accelerations between them",
}


def _ramp(v_from: float, v_to: float) -> np.ndarray:
    """Speeds [m/s] at 1 s steps from ``v_from`` to ``v_to`` at :data:`RAMP_MPS2`.

    The ends are excluded (the caller holds them).
    """
    n = int(np.ceil(abs(v_to - v_from) / RAMP_MPS2))
    return np.linspace(v_from, v_to, n + 1)[1:-1] if n > 1 else np.zeros(0)


def _from_rest(cycle: DriveCycle) -> np.ndarray:
    """The cycle's speeds on a 1 s grid, starting and ending at standstill (ramps added)."""
    r = cycle.resample(1.0) if np.any(np.abs(np.diff(cycle.time_s) - 1.0) > 1e-9) else cycle
    v = np.asarray(r.speed_mps, float)
    return np.concatenate(([0.0], _ramp(0.0, v[0]), v, _ramp(v[-1], 0.0), [0.0]))


def follow_up_cycle(name: str, cycle: DriveCycle) -> tuple[DriveCycle, np.ndarray]:
    """The speed trace of follow-up run ``name`` after a run on ``cycle``.

    Returns
    -------
    cycle : DriveCycle
        On a 1 s grid from t = 0.
    driving : ndarray of bool
        Per sample: part of the driven cycle (True) or of a rest (False).
    """
    if name == "rest":
        drive = _from_rest(cycle)
        rest = np.zeros(int(REST_S))
        v = np.concatenate((drive, rest, drive, rest))
        driving = np.concatenate((np.ones(drive.size, bool), np.zeros(rest.size, bool),
                                  np.ones(drive.size, bool), np.zeros(rest.size, bool)))
    elif name == "steady_speeds":
        v_high = 0.9 * float(np.max(cycle.speed_mps))
        v_low = 0.3 * v_high
        hold = int(HOLD_S)
        parts = [np.zeros(10), _ramp(0.0, v_low), np.full(hold, v_low), _ramp(v_low, v_high),
                 np.full(hold, v_high), _ramp(v_high, v_low), np.full(hold, v_low),
                 _ramp(v_low, v_high), np.full(hold, v_high), _ramp(v_high, 0.0), np.zeros(30)]
        v = np.concatenate(parts)
        driving = np.ones(v.size, bool)
    else:
        raise ValueError(f"unknown follow-up run {name!r} (one of {', '.join(EXPERIMENTS)})")
    t = np.arange(v.size, dtype=float)
    return DriveCycle(f"{cycle.name}+{name}", t, np.maximum(v, 0.0)), driving


