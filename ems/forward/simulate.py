"""Forward-dynamic simulation: ``simulate_forward(vehicle, cycle, strategy, dt_s=0.01)``.

The same vehicle, component models, plant step and supervisor objects as the
quasi-static :func:`ems.simulate.simulate`; what is added is the driver, the
vehicle speed as a state and the dynamics of :class:`ForwardDynamics`. The
result carries a quasi-static :class:`~ems.simulate.Result` on the cycle's
time base (every signal the time mean over each cycle step, so energies
and KPIs are exact integrals of the fine run) and, optionally, the fine
signals.

With ``driver=DriverParams(perfect=True)``, ``dynamics=ForwardDynamics.off()``
and ``dt_s`` equal to the cycle's step the computation reduces to the
quasi-static one (tested on every preset to round-off).
"""

from __future__ import annotations

import dataclasses
import time as _time
from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping

import numpy as np

from ems.components.auxiliaries import auxiliary_power_w
from ems.cycles import DriveCycle, load as load_cycle
from ems.errors import EmsInputError, checked_soc
from ems.forward.loop import (CONVENTIONAL, F_DIST, F_E2, F_EMAX, F_NSHUT, F_TC, F_TIME,
                              F_TOUT, F_V, MOTOR_LIMIT, N_FSTATE, N_RECORD, RECORD, forward_steps)
from ems.forward.params import DriverParams, ForwardDynamics, pack_driver, pack_dynamics
from ems.layout import DC_APU_KIND, N_CONTROL, N_TABLES, ApuKind, apu_control, dc_codes
from ems.powertrains.drivetrain import pack_drivetrain
from ems.powertrains.plant import CODE_TEXT, N_SIGNALS, N_STATE, SIGNALS, build_plant
from ems.kpis import compute_kpis
from ems.simulate import DEFAULT_STRATEGY, Result, resolve_vehicle
from ems.strategies.base import Observation, check_applies, decision_code, get_strategy
from ems.strategies.dispatch import check_compiled, literal_code

#: Fine steps above which the fine signals are not kept unless asked for.
MAX_STORED_STEPS = 2_000_000

FORWARD_CODE_TEXT = {**CODE_TEXT, MOTOR_LIMIT: "traction machine (motor or engine): torque or speed "
                                 "beyond its limit"}


@dataclass(frozen=True, eq=False)
class ForwardResult:
    """Outcome of a forward-dynamic run.

    Attributes
    ----------
    result : Result
        On the cycle's time base: the quasi-static result's fields, each
        step signal the time mean over the cycle step, plus the record
        signals (``reference_speed_mps``, ``accelerator``, ``brake``,
        ``genset_speed_state_rad_s``, ...). KPIs as ``compute_kpis`` plus
        the tracking figures.
    tracking : mapping
        ``speed_error_rms_kmh``, ``speed_error_max_kmh``,
        ``time_outside_band_s`` (|v - v_ref| > 2 km/h), ``driven_distance_km``.
    fine_time_s : ndarray or None
        Fine sample times [s] (n_fine + 1).
    fine : mapping of str -> ndarray or None
        Fine step signals (n_fine values each, the step ending at
        ``fine_time_s[1:]``): the record and the plant signals.
    fine_state : ndarray or None
        Plant state at every fine sample, shape (n_fine + 1, 4).
    dt_s : float
        Fine step [s].
    wall_time_s : float
        Time of the compiled loop [s].
    """

    result: Result
    tracking: Mapping[str, float]
    fine_time_s: np.ndarray | None
    fine: Mapping[str, np.ndarray] | None
    fine_state: np.ndarray | None
    dt_s: float
    wall_time_s: float

    @property
    def kpis(self):
        """The KPIs of :attr:`result` (tracking figures included)."""
        return self.result.kpis

    def signals_at(self, time_s, names=None) -> dict:
        """Fine signals sampled at ``time_s`` [s], as a data logger would record them.

        Each time takes the value of the fine step that contains it (the
        step (t[i], t[i+1]] for t[i] < time <= t[i+1]; the first step at
        the start), states (``soc``, ``v_rc_v``, ``battery_temp_k``) at the
        nearest fine sample before. Needs ``store_fine``.

        Parameters
        ----------
        time_s : array_like
            Sample times [s] within the cycle.
        names : sequence of str, optional
            Signals to return (default all).
        """
        if self.fine is None:
            raise EmsInputError("this run kept no fine signals; run with store_fine=True",
                                parameter="store_fine")
        t = np.asarray(time_s, float)
        t_f = self.fine_time_s
        if np.any(t < t_f[0]) or np.any(t > t_f[-1]):
            raise EmsInputError(f"sample times must lie in [{t_f[0]:g}, {t_f[-1]:g}] s",
                                parameter="time_s")
        step = np.clip(np.searchsorted(t_f, t, side="left") - 1, 0, t_f.size - 2)
        sample = np.clip(np.searchsorted(t_f, t, side="right") - 1, 0, t_f.size - 1)
        wanted = list(self.fine) if names is None else list(names)
        out = {}
        for name in wanted:
            if name in self.fine:
                out[name] = self.fine[name][step]
            elif name in ("soc", "v_rc_v", "battery_temp_k"):
                out[name] = self.fine_state[sample, ("soc", "v_rc_v", "battery_temp_k").index(
                    name)]
            else:
                raise EmsInputError(f"unknown signal {name!r}", parameter="names")
        if names is None:
            for j, name in enumerate(("soc", "v_rc_v", "battery_temp_k")):
                out[name] = self.fine_state[sample, j]
        return out


def _check_forward_supported(vehicle) -> None:
    """Refuse what the compiled drivetrain point does not model yet (never a silent difference)."""
    # The road load (physical or coast-down form, plus A' + C' v^2) is the one equation of
    # ems.components.road_load, which the drivetrain point and accel_at_force call.
    if vehicle.transmission.converter_slip_speed_rad_s > 0 or \
            vehicle.transmission.lockup_min_speed_mps > 0:
        raise EmsInputError(f"{vehicle.name}: the forward model has no torque converter yet; "
                            "use the quasi-static ems simulate",
                            parameter="transmission.converter_slip_speed_rad_s")
    e = vehicle.engine
    if e is not None and getattr(e, "on_vehicle", None) is not None and e.on_vehicle.active:
        raise EmsInputError(f"{vehicle.name}: the forward model does not yet model the engine's "
                            "on-vehicle behaviour (standstill idle, cut-off speed, accessory "
                            "load, warm-up); use the quasi-static ems simulate",
                            parameter="engine")


def fine_grid(cycle: DriveCycle, dt_s: float):
    """Fine sample times, with every cycle sample on the grid.

    Each cycle step of length T is split into round(T / dt_s) equal steps
    (at least one), so cycle samples are fine samples and each fine step
    belongs to exactly one cycle step.

    Returns
    -------
    t_f : ndarray
        Fine sample times [s].
    cyc_k : ndarray of int
        Cycle step (0-based) of each fine step.
    frac : ndarray
        Position of each fine sample inside its cycle step (0..1), for
        interpolation; ``frac[0] = 0``.
    """
    if not (np.isfinite(dt_s) and dt_s > 0):
        raise EmsInputError(f"dt_s must be a positive number of seconds, got {dt_s!r}",
                            parameter="dt_s")
    t = cycle.time_s
    steps = np.diff(t)
    n_sub = np.maximum(np.rint(steps / dt_s).astype(np.int64), 1)
    total = int(n_sub.sum())
    cyc_k = np.repeat(np.arange(steps.size), n_sub)
    start = np.concatenate(([0], np.cumsum(n_sub)[:-1]))
    j = np.arange(1, total + 1) - start[cyc_k]          # 1..n_sub within its step
    frac_end = j / n_sub[cyc_k]
    t_f = np.empty(total + 1)
    t_f[0] = t[0]
    t_f[1:] = t[cyc_k] + steps[cyc_k] * frac_end
    last = np.cumsum(n_sub)                             # fine index of each cycle sample
    t_f[last] = t[1:]                                   # exact cycle samples
    return t_f, cyc_k, last


def _interp_on_grid(values, cyc_k, t_f, cycle, last):
    """Linear interpolation of a per-sample cycle signal on the fine grid (exact at samples)."""
    t = cycle.time_s
    out = np.empty(t_f.size)
    out[0] = values[0]
    k = cyc_k
    w = (t_f[1:] - t[k]) / (t[k + 1] - t[k])
    out[1:] = values[k] + w * (values[k + 1] - values[k])
    out[last] = values[1:]
    return out


def _sample_flags(t_f, supervisor_dt_s):
    n = t_f.size - 1
    t0 = t_f[0]
    if supervisor_dt_s is None:
        return None
    if not (np.isfinite(supervisor_dt_s) and supervisor_dt_s > 0):
        raise EmsInputError(f"supervisor_dt_s must be positive, got {supervisor_dt_s!r}",
                            parameter="supervisor_dt_s")
    index = np.floor((t_f[:-1] - t0) / supervisor_dt_s + 1e-9).astype(np.int64)
    start = np.ones(n, dtype=np.bool_)
    start[1:] = index[1:] != index[:-1]
    end = t0 + (index + 1) * supervisor_dt_s
    return start, end, np.full(n, float(supervisor_dt_s))


def simulate_forward(vehicle, cycle, strategy=None, *, dt_s: float = 0.01,
                     driver: DriverParams | None = None,
                     dynamics: ForwardDynamics | None = None, initial_soc=None,
                     supervisor_dt_s: float | None = None, store_fine: bool | None = None,
                     loop: str = "auto", **strategy_params) -> ForwardResult:
    """Forward-dynamic simulation of a vehicle on a cycle under a supervisor.

    Parameters
    ----------
    vehicle : Vehicle, str or path
        As :func:`ems.simulate.simulate` (every powertrain; a conventional
        vehicle has no supervisor).
    cycle : DriveCycle, str or path
        The reference speed trace.
    strategy : str or Supervisor, optional
        Registered name or object; default as the quasi-static loop.
    dt_s : float
        Fine step [s] (default 0.01; 0.001 as in seed 001 works). Each
        cycle step is split into round(T / dt_s) equal steps, at least one:
        a ``dt_s`` longer than the cycle's step gives the cycle's step.
    driver : DriverParams, optional
        Default: the PI driver with feed-forward.
    dynamics : ForwardDynamics, optional
        Default: all dynamics on, causal supervisor (no preview).
        ``ForwardDynamics.off()`` gives the quasi-static plant.
    initial_soc : float, optional
        Initial SOC [-].
    supervisor_dt_s : float, optional
        Supervisor sample time [s]; default: once per cycle step, with
        the step's end time and length, exactly as the quasi-static loop.
    store_fine : bool, optional
        Keep the fine signals; default True up to 2 million steps.
    loop : {"auto", "compiled", "python"}
        ``auto`` runs built-in supervisors inside the compiled loop; any
        other supervisor (or ``python``) is called from Python once per
        sample, the fine steps between samples still compiled.
    **strategy_params
        Parameters of a named strategy.

    Returns
    -------
    ForwardResult
    """
    vehicle = resolve_vehicle(vehicle)
    cycle = cycle if isinstance(cycle, DriveCycle) else load_cycle(cycle)
    driver = DriverParams() if driver is None else driver
    dynamics = ForwardDynamics() if dynamics is None else dynamics
    if loop not in ("auto", "compiled", "python"):
        raise EmsInputError(f"loop must be auto, compiled or python, got {loop!r}",
                            parameter="loop")
    _check_forward_supported(vehicle)
    veh = pack_drivetrain(vehicle)
    plant = build_plant(vehicle, cycle)
    soc0 = checked_soc(vehicle.initial_soc if initial_soc is None else initial_soc)
    conventional = vehicle.kind == "conventional"
    if conventional:
        supervisor = _EngineOnly()
        # No plant step: empty tables, the engine's heating value for its fuel rate.
        dc = dc_codes(ApuKind.NONE, fuel_lhv_j_per_kg=vehicle.engine.fuel_lhv_j_per_kg)
        dc[DC_APU_KIND] = CONVENTIONAL
        plant_arrays = (np.zeros(1), np.zeros(N_TABLES + 1, dtype=np.int64),
                        np.ones((N_TABLES, 2), dtype=np.int64), dc)
    else:
        if strategy is None:
            strategy = DEFAULT_STRATEGY[vehicle.kind]
        supervisor = get_strategy(strategy, **strategy_params)
        check_applies(supervisor, vehicle)
        plant_arrays = plant.arrays

    d = plant.demand
    t_f, cyc_k, last = fine_grid(cycle, dt_s)
    n_fine = t_f.size - 1
    if store_fine is None:
        store_fine = n_fine <= MAX_STORED_STEPS
    vref = _interp_on_grid(cycle.speed_mps, cyc_k, t_f, cycle, last)
    if cycle.grade_rad is None:
        grade_f = np.zeros(n_fine)
    else:
        g = _interp_on_grid(cycle.grade_rad, cyc_k, t_f, cycle, last)
        grade_f = 0.5 * (g[1:] + g[:-1])
    aux_f = auxiliary_power_w(vehicle.auxiliary, t_f[1:])
    gear_f = np.ascontiguousarray(d.gear[cyc_k], dtype=np.int64)
    flags = _sample_flags(t_f, supervisor_dt_s)
    if flags is None:
        start = np.zeros(n_fine, dtype=np.bool_)
        start[np.concatenate(([0], last[:-1]))] = True
        end = d.time_s[cyc_k].astype(float)
        sdt = d.dt_s[cyc_k].astype(float)
    else:
        start, end, sdt = flags
    p_preview = d.bus_power_w[cyc_k].astype(float)

    drv = pack_driver(driver, vehicle.body.mass_kg)
    dyn = pack_dynamics(dynamics, vehicle)
    x = np.zeros(N_STATE) if conventional else plant.initial_state(soc0)
    fs = np.zeros(N_FSTATE)
    fs[F_V] = vref[0]
    fs[F_TC] = dynamics.compressor_ambient_k
    supervisor.reset(plant, soc0)
    n_cyc = d.n_steps
    acc = np.zeros((n_cyc, N_RECORD + N_SIGNALS))
    x_cyc = np.empty((n_cyc + 1, N_STATE))
    x_cyc[0] = x
    codes = np.zeros(n_cyc, dtype=np.int64)
    if store_fine:
        fine = np.empty((n_fine, N_RECORD))
        fine_sig = np.empty((n_fine, N_SIGNALS))
        fine_x = np.empty((n_fine + 1, N_STATE))
        fine_x[0] = x
    else:
        fine = np.empty((1, N_RECORD))
        fine_sig = np.empty((1, N_SIGNALS))
        fine_x = np.empty((1, N_STATE))
    arrays = (t_f, vref, grade_f, aux_f, gear_f, cyc_k, start, end, sdt, p_preview, drv, dyn,
              *veh, *plant_arrays, acc, x_cyc, codes, bool(store_fine), fine, fine_sig, fine_x)
    code = check_compiled(supervisor) if loop != "python" else None
    if loop == "compiled" and code is None:
        raise EmsInputError(f"strategy '{supervisor.name}' has no compiled form; use "
                            "loop='python'", parameter="loop")
    u = np.zeros(N_CONTROL)
    began = _time.perf_counter()
    if loop != "python" and code is not None:
        forward_steps(0, n_fine, literal_code(code), supervisor.params, supervisor.memory, x, fs,
                      u, *arrays)
    else:
        _python_loop(supervisor, plant, dynamics, x, fs, u, start, end, p_preview, arrays)
    wall = _time.perf_counter() - began
    return _assemble(plant, supervisor.name, cycle, t_f, acc, x_cyc, codes, fs, dt_s, wall,
                     store_fine, fine, fine_sig, fine_x)


class _EngineOnly:
    """A conventional vehicle has no supervisor: the compiled loop's no-decision code."""

    name = "engine"
    compiled_code = decision_code("apu_off")
    params = np.zeros(1)
    memory = np.zeros(1)

    def reset(self, plant, initial_soc):
        pass

    def step(self, obs):
        return apu_control()


def _python_loop(supervisor, plant, dynamics, x, fs, u, start, end, p_preview, arrays):
    from ems.forward.loop import F_PBUS_OBS, F_UBATT
    begins = np.flatnonzero(start)
    stops = np.append(begins[1:], start.size)
    dummy_p = np.zeros(1)
    dummy_m = np.zeros(1)
    for k, (i0, i1) in enumerate(zip(begins, stops)):
        p_obs = p_preview[i0] if dynamics.supervisor_preview else fs[F_PBUS_OBS]
        obs = Observation(k, float(end[i0]), float(x[0]), float(p_obs), x.copy(),
                          float(fs[F_UBATT]))
        got = np.asarray(supervisor.step(obs), dtype=float)
        if got.shape != (3,) or not np.all(np.isfinite(got)):
            raise EmsInputError(f"supervisor '{supervisor.name}' returned {got!r} at sample {k}; "
                                "expected a finite (mode, a, b) control", parameter="strategy")
        u[:] = got
        forward_steps(int(i0), int(i1), literal_code(-1), dummy_p, dummy_m, x, fs, u, *arrays)


def _freeze(arrays: dict) -> Mapping:
    for a in arrays.values():
        a.setflags(write=False)
    return MappingProxyType(arrays)


def _assemble(plant, strategy_name, cycle, t_f, acc, x_cyc, codes, fs, dt_s, wall, store_fine,
              fine, fine_sig, fine_x) -> ForwardResult:
    d = plant.demand
    means = acc / d.dt_s[:, None]
    signals = {name: means[:, j].copy() for j, name in enumerate(RECORD)}
    signals.update({name: means[:, N_RECORD + j].copy() for j, name in enumerate(SIGNALS)})
    signals["gear"] = d.gear.astype(float)
    # The forward run follows the trace as far as the actuators allow: the
    # quasi-static infeasibility of the trace is not an infeasibility here.
    driven = dataclasses.replace(d, infeasible=np.zeros(d.n_steps, dtype=bool),
                                 reason=[""] * d.n_steps)
    view = dataclasses.replace(plant, demand=driven)
    kpis = compute_kpis(view, signals, x_cyc, codes)
    if not kpis["feasible"]:
        k = int(np.flatnonzero(codes)[0])
        kpis["first_infeasible"] = (f"step {k + 1} (t = {d.time_s[k]:g} s): "
                                    f"{FORWARD_CODE_TEXT.get(int(codes[k]), '?')}; "
                                    f"{int(np.count_nonzero(codes))} infeasible steps")
        kpis["infeasible_causes"] = {}
        for c in codes[codes != 0]:
            text = FORWARD_CODE_TEXT.get(int(c), "?")
            kpis["infeasible_causes"][text] = kpis["infeasible_causes"].get(text, 0) + 1
    duration = float(fs[F_TIME])
    tracking = {"speed_error_rms_kmh": float(np.sqrt(fs[F_E2] / duration) * 3.6),
                "speed_error_max_kmh": float(fs[F_EMAX] * 3.6),
                "time_outside_band_s": float(fs[F_TOUT]),
                "driven_distance_km": float(fs[F_DIST] / 1000.0),
                "fuel_cell_shutdowns": int(fs[F_NSHUT]),
                "fine_step_s": float(np.max(np.diff(t_f))), "fine_steps": int(t_f.size - 1)}
    kpis.update(tracking)
    result = Result(plant.vehicle.name, cycle.name, strategy_name, cycle.time_s.copy(),
                    x_cyc[:, 0].copy(), x_cyc, _freeze(signals), codes, MappingProxyType(kpis))
    fine_map = None
    if store_fine:
        fine_map = {name: fine[:, j] for j, name in enumerate(RECORD)}
        fine_map.update({name: fine_sig[:, j] for j, name in enumerate(SIGNALS)})
        fine_map = _freeze(fine_map)
        fine_x.setflags(write=False)
        t_f.setflags(write=False)
    return ForwardResult(result, MappingProxyType(tracking), t_f if store_fine else None,
                         fine_map, fine_x if store_fine else None, float(dt_s), wall)
