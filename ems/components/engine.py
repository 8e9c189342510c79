"""Combustion engine (fuel map or Willans line) and the engine-generator set.

The engine is a fuel-flow table on speed x torque with a full-load curve,
handled as the QSS-Toolbox "Combustion Engine" block does: T_sat =
max(T, T_cutoff), w_sat = max(w, w_idle); idle power when w_sat <= w_idle
and T_sat <= P_idle / w_idle; fuel cut-off (priority) when T_sat <
T_cutoff + 0.01; the auxiliary power is added to the fuel power.

The Willans line (Guzzella & Sciarretta, *Vehicle Propulsion Systems*, 3rd
ed., sec. 3.2) writes the same map in mean-effective-pressure form,
p_mf = (p_me + p_me0(w)) / e(w), which scales with displacement without
changing efficiency; the shipped presets use it.

The engine-generator set (APU of a series hybrid) is engine, a fixed-ratio
transmission and a generator; :func:`genset_point` evaluates one operating
point and :func:`optimal_operating_line` finds the least fuel for each
electrical power.

References
----------
QSS-Toolbox (``ems/data/qss/README.md``, engine and generator conventions);
seed 003 Table 1 and sec. 3.7-3.9 (1.6 L Otto engine, idle 105 rad/s /
2600 W, auxiliary 300 W, cut-off below 5 N m, CE-EG transmission 1 / 0.98 /
200 W, generator scaling factor 6).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from ems.components.electric_machine import (FACTOR, MachineMap, generator_output_power_w,
                                             read_qss_map_pair)
from ems.components.interpolation import interp1, interp2
from ems.components.transmission import Transmission, traction_input_torque_nm
from ems.errors import EmsInputError
from ems.layout import (ENGINE_AUXILIARY_POWER, ENGINE_CUTOFF_TORQUE, ENGINE_FUEL_LHV,
                        ENGINE_IDLE_POWER, ENGINE_IDLE_SPEED, ENGINE_MAX_SPEED, GENSET_EFFICIENCY,
                        GENSET_FACTOR_MAP, GENSET_GENERATOR_MAX_SPEED, GENSET_IDLE_LOSS,
                        GENSET_MIN_OUTPUT_SPEED, GENSET_OUT_ENGINE_SPEED, GENSET_OUT_ENGINE_TORQUE,
                        GENSET_OUT_FUEL_POWER, GENSET_OUT_MECHANICAL_POWER, GENSET_OUT_POWER,
                        GENSET_RATIO, N_ENGINE_SCALARS, N_GENSET_SCALARS)

GASOLINE_LHV_J_PER_KG = 42.7e6
GASOLINE_DENSITY_KG_PER_L = 0.745


@dataclass(frozen=True, eq=False)
class EngineMap:
    """Combustion engine as a fuel-flow table.

    Attributes
    ----------
    speed_grid_rad_s, torque_grid_nm : ndarray
        Table axes [rad/s], [N m].
    fuel_rate_kg_s : ndarray, shape (n_speed, n_torque)
        Fuel mass flow [kg/s].
    limit_speed_rad_s, limit_torque_nm : ndarray
        Full-load curve [rad/s], [N m].
    idle_speed_rad_s : float
        Idle speed [rad/s].
    idle_power_w : float
        Fuel power at idle [W].
    cutoff_torque_nm : float
        Fuel cut-off below this torque [N m].
    fuel_lhv_j_per_kg : float
        Lower heating value [J/kg].
    fuel_density_kg_per_l : float
        Fuel density [kg/L].
    auxiliary_power_w : float
        Auxiliary power added to the fuel power while the engine runs [W].
    inertia_kg_m2 : float
        Engine inertia [kg m^2].
    name : str
        Where the map comes from.
    on_vehicle : EngineOnVehicle or None
        How the engine behaves when it drives the wheels beyond its map
        (standstill idle, cut-off speed, accessories, warm-up); None: the
        QSS block logic alone. Only the conventional powertrain reads it.
    """

    speed_grid_rad_s: np.ndarray
    torque_grid_nm: np.ndarray
    fuel_rate_kg_s: np.ndarray
    limit_speed_rad_s: np.ndarray
    limit_torque_nm: np.ndarray
    idle_speed_rad_s: float
    idle_power_w: float
    cutoff_torque_nm: float
    fuel_lhv_j_per_kg: float = GASOLINE_LHV_J_PER_KG
    fuel_density_kg_per_l: float = GASOLINE_DENSITY_KG_PER_L
    auxiliary_power_w: float = 0.0
    inertia_kg_m2: float = 0.0
    name: str = ""
    on_vehicle: "EngineOnVehicle | None" = None

    @property
    def max_speed_rad_s(self) -> float:
        """Highest speed on the full-load curve [rad/s]."""
        return float(self.limit_speed_rad_s[-1])

    def packed(self):
        """(scalars, speed grid, torque grid, fuel table, limit speed, limit torque)."""
        s = np.empty(N_ENGINE_SCALARS)
        s[ENGINE_IDLE_SPEED] = self.idle_speed_rad_s
        s[ENGINE_IDLE_POWER] = self.idle_power_w
        s[ENGINE_CUTOFF_TORQUE] = self.cutoff_torque_nm
        s[ENGINE_FUEL_LHV] = self.fuel_lhv_j_per_kg
        s[ENGINE_AUXILIARY_POWER] = self.auxiliary_power_w
        s[ENGINE_MAX_SPEED] = self.max_speed_rad_s
        return (s, self.speed_grid_rad_s, self.torque_grid_nm,
                np.ascontiguousarray(self.fuel_rate_kg_s), self.limit_speed_rad_s,
                self.limit_torque_nm)


def willans_engine(*, displacement_l, efficiency_coefficients, friction_pme_coefficients_pa,
                   max_bmep_speed_rad_s, max_bmep_pa, idle_speed_rad_s, idle_power_w,
                   cutoff_torque_nm, n_torque=61, name="Willans line", **kwargs) -> EngineMap:
    """Engine from a Willans line in mean-effective-pressure form.

    p_mf = (p_me + p_me0(w)) / e(w), with e(w) = e0 + e1 w + e2 w^2 and
    p_me0(w) = p0 + p1 w + p2 w^2; fuel power P_f = p_mf V_d w / (4 pi).

    Parameters
    ----------
    displacement_l : float
        Displacement V_d [L].
    efficiency_coefficients : sequence of 3 float
        e0 [-], e1 [s/rad], e2 [s^2/rad^2].
    friction_pme_coefficients_pa : sequence of 3 float
        p0 [Pa], p1 [Pa s/rad], p2 [Pa s^2/rad^2].
    max_bmep_speed_rad_s, max_bmep_pa : sequence of float
        Full-load curve in bmep [rad/s], [Pa].
    idle_speed_rad_s, idle_power_w, cutoff_torque_nm : float
        As :class:`EngineMap`.
    """
    vd = displacement_l / 1000.0
    to_torque = vd / (4 * np.pi)
    w_lim = np.asarray(max_bmep_speed_rad_s, float)
    t_lim = np.asarray(max_bmep_pa, float) * to_torque
    w = np.unique(np.concatenate((np.linspace(0.0, w_lim[-1], 35), w_lim)))
    t = np.linspace(0.0, t_lim.max(), n_torque)
    W, T = np.meshgrid(w, t, indexing="ij")
    e = np.polyval(np.asarray(efficiency_coefficients, float)[::-1], W)
    p0 = np.polyval(np.asarray(friction_pme_coefficients_pa, float)[::-1], W)
    if np.any(e <= 0):
        raise EmsInputError("Willans efficiency e(w) must stay positive over the speed range",
                            parameter="engine.efficiency_coefficients")
    pme = T / to_torque
    lhv = kwargs.get("fuel_lhv_j_per_kg", GASOLINE_LHV_J_PER_KG)
    fuel = (pme + p0) / e * vd * W / (4 * np.pi) / lhv
    return EngineMap(w, t, fuel, w_lim, t_lim, idle_speed_rad_s, idle_power_w, cutoff_torque_nm,
                     name=name, **kwargs)


def engine_from_qss_csv(fuel_map_path, limits_path, *, displacement_l, scaling_factor=1.0,
                        fuel_scales_with_displacement=False, map_displacement_l=0.708,
                        **kwargs) -> EngineMap:
    """Read a QSS-Toolbox Otto map (fuel kg/s on speed x bmep) and its limits.

    Parameters
    ----------
    fuel_map_path, limits_path : path-like
        ``ce_fuel_map_*_pme.csv`` and ``ce_limits_*_pme.csv``.
    displacement_l : float
        Displacement V_d [L]; the torque axis is T = p_me V_d / (4 pi).
    scaling_factor : float
        QSS engine scaling factor, multiplies the fuel flow.
    fuel_scales_with_displacement : bool
        The toolbox keeps the map's fuel flow when V_d changes, so a larger
        V_d raises the efficiency (the map is self-consistent at about
        0.7 L). True multiplies the fuel flow by V_d / map_displacement_l,
        keeping the map's efficiency.
    """
    w, pme, fuel, lw, lp = read_qss_map_pair(fuel_map_path, limits_path)
    to_torque = displacement_l / 1000.0 / (4 * np.pi)
    scale = scaling_factor * (displacement_l / map_displacement_l
                              if fuel_scales_with_displacement else 1.0)
    return EngineMap(w, pme * to_torque, fuel * scale, lw, lp * to_torque,
                     name=f"QSS {Path(fuel_map_path).stem}", **kwargs)


@njit(cache=True, error_model="numpy")
def engine_fuel_power_w(speed, torque, s, w_grid, t_grid, fuel):
    """Fuel power [W] of the engine at a shaft speed and torque (QSS block logic).

    ``s`` = (idle speed, idle power, cut-off torque, LHV, auxiliary power,
    max speed), see :meth:`EngineMap.packed`. The auxiliary power is added
    to the fuel power, as the toolbox does.
    """
    regime, w_sat, t_sat = _qss_regime(speed, torque, s)
    if regime == _CUT_OFF:
        return s[ENGINE_AUXILIARY_POWER]
    if regime == _IDLE:
        return s[ENGINE_IDLE_POWER] + s[ENGINE_AUXILIARY_POWER]
    return _mapped_fuel_power_w(w_sat, t_sat, s, w_grid, t_grid, fuel)


#: :func:`_qss_regime`'s regimes of the QSS block: fuel cut off, idling, on the map.
_CUT_OFF, _IDLE, _MAP = 0, 1, 2


@njit(cache=True, error_model="numpy", inline="always")
def _qss_regime(speed, torque, s):
    """The QSS block's regime at (speed, torque), and the point it reads the map at."""
    idle_speed, cutoff = s[ENGINE_IDLE_SPEED], s[ENGINE_CUTOFF_TORQUE]
    t_sat = max(torque, cutoff)
    w_sat = max(speed, idle_speed)
    if t_sat < cutoff + 0.01:
        return _CUT_OFF, w_sat, t_sat
    if w_sat <= idle_speed and t_sat <= s[ENGINE_IDLE_POWER] / idle_speed:
        return _IDLE, w_sat, t_sat
    return _MAP, w_sat, t_sat


@njit(cache=True, error_model="numpy", inline="always")
def _mapped_fuel_power_w(w_sat, t_sat, s, w_grid, t_grid, fuel):
    """Fuel power [W] read from the map at (w_sat, t_sat), auxiliaries included."""
    return s[ENGINE_FUEL_LHV] * max(interp2(w_sat, t_sat, w_grid, t_grid, fuel), 0.0) \
        + s[ENGINE_AUXILIARY_POWER]


@njit(cache=True, error_model="numpy")
def engine_feasible(speed, torque, s, lim_w, lim_t):
    """Within the full-load curve and the speed limit."""
    return speed <= s[ENGINE_MAX_SPEED] * (1 + 1e-9) and \
        torque <= interp1(speed, lim_w, lim_t) * (1 + 1e-9) + 1e-9


def engine_fuel_power_array(engine: EngineMap, speed_rad_s, torque_nm):
    """:func:`engine_fuel_power_w` and feasibility over arrays."""
    packed = engine.packed()
    speed = np.broadcast_to(np.asarray(speed_rad_s, float), np.broadcast(
        np.asarray(speed_rad_s), np.asarray(torque_nm)).shape)
    torque = np.broadcast_to(np.asarray(torque_nm, float), speed.shape)
    power = np.empty(speed.size)
    feasible = np.empty(speed.size, dtype=np.bool_)
    _engine_many(np.ascontiguousarray(speed).ravel(), np.ascontiguousarray(torque).ravel(),
                 *packed, power, feasible)
    return power.reshape(speed.shape), feasible.reshape(speed.shape)


@njit(cache=True, error_model="numpy")
def _engine_many(speeds, torques, s, wg, tg, fuel, lw, lt, out, ok):
    for k in range(speeds.size):
        out[k] = engine_fuel_power_w(speeds[k], torques[k], s, wg, tg, fuel)
        ok[k] = engine_feasible(speeds[k], torques[k], s, lw, lt)


# ------------------------------------------------------- engine on a vehicle
#: Marginal efficiency of an idling engine for an accessory load [-]: the
#: Willans slope near idle of a port/direct-injection Otto engine (Guzzella &
#: Onder 2010, sec. 2.3: e ~ 0.3-0.4); an accessory load P at idle costs P / 0.35.
IDLE_MARGINAL_EFFICIENCY = 0.35


@dataclass(frozen=True)
class EngineOnVehicle:
    """An engine driving the wheels: what a dynamometer log shows beyond the map.

    Attributes
    ----------
    idle_at_standstill : bool
        At standstill, in neutral, or below idle speed without load the
        engine idles and burns the engine's ``idle_power_w`` (the QSS block
        instead puts it in fuel cut-off there).
    cutoff_min_speed_rad_s : float
        Fuel cut-off on deceleration only above this engine speed [rad/s];
        below it the engine idles (0: always cut off, the QSS logic).
    accessory_load_w : float
        Mechanical accessory load on the crankshaft while fuelled [W]
        (alternator, pumps, A/C compressor).
    friction_torque_nm : float
        Friction torque above the map's while fuelled [N m] (the Willans
        offset p_me0 V_d / (4 pi)).
    efficiency_scale : float
        Willans slope e times this: fuelled-point fuel power divided by it [-].
    min_speed_in_gear_rad_s : float
        Gear choice (no gear signal): gears that turn the engine slower than
        this while moving are not chosen unless no other is feasible [rad/s].
    warmup : WarmUp or None
        Cold-engine fuel penalty (:mod:`ems.components.warmup`).
    """

    idle_at_standstill: bool = True
    cutoff_min_speed_rad_s: float = 0.0
    accessory_load_w: float = 0.0
    friction_torque_nm: float = 0.0
    efficiency_scale: float = 1.0
    min_speed_in_gear_rad_s: float = 0.0
    warmup: object = None

    @property
    def active(self) -> bool:
        """True when anything differs from the QSS block logic."""
        return self != EngineOnVehicle(idle_at_standstill=False)


def vehicle_engine_fuel_power_w(engine: EngineMap, speed_rad_s, torque_nm, dt_s=1.0,
                                coolant_temp_c=None, no_cutoff=None):
    """Fuel power [W] and feasibility of an engine driving the wheels, per step.

    Without ``engine.on_vehicle`` this is :func:`engine_fuel_power_array` at
    max(torque, 0) (the QSS block). With it:

    * driving (torque > 0): ``(map fuel - map auxiliary) / efficiency_scale +
      map auxiliary`` at torque + friction + accessory torque;
    * idle (no drive torque at standstill, in neutral, or below
      ``cutoff_min_speed_rad_s``): ``idle_power_w + accessory_load_w /
      IDLE_MARGINAL_EFFICIENCY`` (and at least that while driving below idle speed);
    * deceleration above ``cutoff_min_speed_rad_s``: fuel cut-off (map auxiliary only);
    * everything times the warm-up factor
      (:func:`ems.components.warmup.warmup_fuel_factor`; the engine runs all the time).

    Parameters
    ----------
    engine : EngineMap
    speed_rad_s, torque_nm : array_like
        Crankshaft speed [rad/s] and the torque the drivetrain asks of it
        [N m] (negative when braking).
    dt_s : array_like
        Step lengths [s] (warm-up).
    coolant_temp_c : array_like, optional
        Measured coolant temperature [degC] (``coolant`` warm-up form).
    no_cutoff : array_like of bool, optional
        Steps where the drivetrain does not allow a fuel cut-off (converter
        lock-up open): the engine idles instead.
    """
    w = np.asarray(speed_rad_s, float)
    t = np.asarray(torque_nm, float)
    ov = engine.on_vehicle
    if ov is None:
        return engine_fuel_power_array(engine, w, np.maximum(t, 0.0))
    from ems.components.warmup import warmup_fuel_factor
    w_ref = np.maximum(w, engine.idle_speed_rad_s)
    drive = t > 0.0
    # An engine that drives the wheels is fuelled: a light load is never the QSS cut-off.
    loaded = np.where(drive, np.maximum(t + ov.friction_torque_nm + ov.accessory_load_w / w_ref,
                                        engine.cutoff_torque_nm + 0.02), 0.0)
    # One compiled call for both: the fuel at the loaded torque, and the feasibility
    # at the drivetrain's torque (friction and accessories are inside the engine,
    # the full-load curve is brake torque).
    w = np.broadcast_to(w, loaded.shape)
    both, ok = engine_fuel_power_array(engine, np.concatenate((w, w)),
                                       np.concatenate((loaded, np.maximum(t, 0.0))))
    fuel_map, feasible = both[:loaded.size], ok[loaded.size:]
    aux = engine.auxiliary_power_w
    fuel = np.where(drive, (fuel_map - aux) / ov.efficiency_scale + aux, aux)
    idle_fuel = engine.idle_power_w + ov.accessory_load_w / IDLE_MARGINAL_EFFICIENCY + aux
    if ov.idle_at_standstill:
        idling = ~drive & (w < max(ov.cutoff_min_speed_rad_s, engine.idle_speed_rad_s))
        if no_cutoff is not None:
            idling |= ~drive & np.asarray(no_cutoff, bool)
        fuel = np.where(idling, idle_fuel, fuel)
        # A loaded engine below idle speed (creeping in first gear) burns at least its idle.
        fuel = np.where(drive & (w < engine.idle_speed_rad_s), np.maximum(fuel, idle_fuel), fuel)
    return fuel * warmup_fuel_factor(ov.warmup, np.ones(w.size, bool), dt_s, coolant_temp_c), \
        feasible


# ----------------------------------------------------------------- genset
@dataclass(frozen=True, eq=False)
class Genset:
    """Engine-generator set: engine -> fixed transmission -> generator.

    Attributes
    ----------
    engine : EngineMap
    generator : MachineMap
        Generator map; torque is the torque it absorbs (positive).
    transmission : Transmission
        Engine-to-generator coupling (seed 003: ratio 1, e 0.98, 200 W).
    """

    engine: EngineMap
    generator: MachineMap
    transmission: Transmission

    def packed(self):
        """Tuple of arrays for :func:`genset_point`."""
        g = self.generator
        tr = self.transmission
        trans = np.empty(N_GENSET_SCALARS)
        trans[GENSET_RATIO] = tr.gear_ratios[0] * tr.final_drive_ratio
        trans[GENSET_EFFICIENCY] = tr.efficiency
        trans[GENSET_IDLE_LOSS] = tr.idle_loss_w
        trans[GENSET_MIN_OUTPUT_SPEED] = tr.min_output_speed_rad_s
        trans[GENSET_FACTOR_MAP] = 1.0 if g.kind == FACTOR else 0.0
        trans[GENSET_GENERATOR_MAX_SPEED] = g.max_speed_rad_s
        return (trans, g.speed_grid_rad_s, g.torque_grid_nm, np.ascontiguousarray(g.table),
                g.limit_speed_rad_s, g.limit_torque_nm) + self.engine.packed()


@njit(cache=True, error_model="numpy")
def genset_point(speed, gen_torque, trans, gw, gt, gtab, glw, glt, es, ew, et, efuel, elw, elt,
                 out):
    """Electrical output and fuel power of the genset at one operating point.

    Parameters
    ----------
    speed : float
        Generator speed [rad/s]; 0 means the set is off (no fuel).
    gen_torque : float
        Torque absorbed by the generator [N m], >= 0.
    trans, gw, ... elt : ndarray
        :meth:`Genset.packed`.
    out : ndarray, length >= 5
        Filled with electrical power [W], fuel power [W], engine speed
        [rad/s], engine torque [N m], generator-side mechanical power [W].

    Returns
    -------
    bool
        True when generator and engine are within their limits.
    """
    if speed <= 0.0:
        for i in range(5):
            out[i] = 0.0
        return True
    ratio, eff, p0 = trans[GENSET_RATIO], trans[GENSET_EFFICIENCY], trans[GENSET_IDLE_LOSS]
    wmin, factor_kind = trans[GENSET_MIN_OUTPUT_SPEED], trans[GENSET_FACTOR_MAP]
    gmax = trans[GENSET_GENERATOR_MAX_SPEED]
    p_el = generator_output_power_w(speed, gen_torque, gw, gt, gtab, factor_kind > 0.5)
    # The genset's drive (generator side driven by the engine): the transmission's own kernel.
    engine_torque = traction_input_torque_nm(gen_torque, speed, ratio, eff, p0, wmin)
    engine_speed = ratio * speed
    # The QSS block charges only the idle fuel for any torque up to
    # P_idle / w_idle at idle speed (2600 W for up to 25 N m here): fine for a
    # vehicle's engine idling, but it would let a genset deliver 2.4 kW for
    # 2.6 kW of fuel. A genset's engine delivers torque: it burns at least
    # what its map says, the one rule of a delivering engine (the P2's too).
    fuel = delivering_fuel_power_w(engine_speed, engine_torque, es, ew, et, efuel)
    # The QSS block puts the engine in fuel cut-off below T_cutoff, which is
    # right for a vehicle coasting, but an engine that drives a generator
    # must burn fuel: such points are not operating points of a genset.
    fuelled = engine_torque >= es[ENGINE_CUTOFF_TORQUE] + 0.01
    ok = (fuelled and gen_torque <= interp1(speed, glw, glt) * (1 + 1e-9) + 1e-9
          and speed <= gmax * (1 + 1e-9) and engine_feasible(engine_speed, engine_torque, es, elw,
                                                           elt))
    out[GENSET_OUT_POWER] = p_el
    out[GENSET_OUT_FUEL_POWER] = fuel
    out[GENSET_OUT_ENGINE_SPEED] = engine_speed
    out[GENSET_OUT_ENGINE_TORQUE] = engine_torque
    out[GENSET_OUT_MECHANICAL_POWER] = speed * gen_torque
    return ok


@njit(cache=True, error_model="numpy")
def _genset_grid(speeds, torques, packed_args, p_el, fuel, ok):
    tmp = np.empty(5)
    for i in range(speeds.size):
        for j in range(torques.size):
            ok[i, j] = genset_point(speeds[i], torques[j], *packed_args, tmp)
            p_el[i, j] = tmp[GENSET_OUT_POWER]
            fuel[i, j] = tmp[GENSET_OUT_FUEL_POWER]


@dataclass(frozen=True, eq=False)
class OperatingLine:
    """Genset fuel power against electrical power along an operating line.

    Attributes
    ----------
    power_w : ndarray
        Electrical output [W], increasing, from the smallest to the largest.
    fuel_power_w : ndarray
        Fuel power at that output [W].
    speed_rad_s, torque_nm : ndarray
        Generator operating point [rad/s], [N m].
    """

    power_w: np.ndarray
    fuel_power_w: np.ndarray
    speed_rad_s: np.ndarray
    torque_nm: np.ndarray

    @property
    def max_power_w(self) -> float:
        """Largest electrical output [W]."""
        return float(self.power_w[-1])


def optimal_operating_line(genset: Genset, n_speed=121, n_torque=121, n_power=101,
                           min_speed_rad_s=None) -> OperatingLine:
    """Least fuel power for each electrical power (grid search over speed x torque).

    The operating points are evaluated with :func:`genset_point` on a grid
    from the engine's idle speed to its top speed and from zero to the
    generator's torque limit; for each output level the cheapest feasible
    point delivering at least that power is kept, so the line is monotone.
    """
    packed = genset.packed()
    ratio = genset.transmission.gear_ratios[0] * genset.transmission.final_drive_ratio
    w_lo = (genset.engine.idle_speed_rad_s / ratio) if min_speed_rad_s is None else min_speed_rad_s
    w_hi = min(genset.engine.max_speed_rad_s / ratio, genset.generator.max_speed_rad_s)
    speeds = np.linspace(w_lo, w_hi, n_speed)
    torques = np.linspace(0.0, float(genset.generator.limit_torque_nm.max()), n_torque)
    p_el = np.empty((n_speed, n_torque))
    fuel = np.empty_like(p_el)
    ok = np.empty(p_el.shape, dtype=np.bool_)
    _genset_grid(speeds, torques, packed, p_el, fuel, ok)
    ok &= p_el > 0
    if not ok.any():
        raise EmsInputError("the engine-generator set has no feasible operating point",
                            parameter="apu")
    p_max = p_el[ok].max()
    levels = np.linspace(p_max / n_power, p_max, n_power)
    flat_p, flat_f = p_el[ok], fuel[ok]
    W, T = np.meshgrid(speeds, torques, indexing="ij")
    flat_w, flat_t = W[ok], T[ok]
    order = np.argsort(flat_p)
    flat_p, flat_f, flat_w, flat_t = flat_p[order], flat_f[order], flat_w[order], flat_t[order]
    # Cheapest point delivering at least each level: suffix minimum of fuel.
    suffix_arg = np.empty(flat_f.size, dtype=int)
    best = flat_f.size - 1
    for i in range(flat_f.size - 1, -1, -1):
        if flat_f[i] <= flat_f[best]:
            best = i
        suffix_arg[i] = best
    idx = np.searchsorted(flat_p, levels - 1e-9)
    idx = np.clip(idx, 0, flat_p.size - 1)
    pick = suffix_arg[idx]
    # Each level gets the fuel of the cheapest grid point delivering at least
    # that power: slightly conservative, by at most one grid cell of power.
    return OperatingLine(levels, flat_f[pick], flat_w[pick], flat_t[pick])


def engine_from_qss_torque_csv(fuel_map_path, limits_path, *, scaling_factor=1.0,
                               **kwargs) -> EngineMap:
    """Read a QSS-Toolbox engine map on speed x torque (the Seminar OM 622 diesel map).

    Unlike :func:`engine_from_qss_csv` (Otto map on speed x mean effective
    pressure), the axes are already shaft speed [rad/s] and torque [N m], so no
    displacement enters; the QSS engine scaling factor multiplies the fuel
    flow [kg/s], as the toolbox's block does.

    Parameters
    ----------
    fuel_map_path, limits_path : path-like
        ``ce_fuel_map_*_torque.csv`` and its full-load curve (speed [rad/s],
        torque [N m]).
    scaling_factor : float
        QSS engine scaling factor (fuel flow).
    **kwargs
        :class:`EngineMap` fields (idle speed and power, cut-off torque, fuel data).
    """
    w, t, fuel, lw, lt = read_qss_map_pair(fuel_map_path, limits_path)
    return EngineMap(w, t, fuel * scaling_factor, lw, lt, name=f"QSS {Path(fuel_map_path).stem}",
                     **kwargs)


@njit(cache=True, error_model="numpy")
def delivering_fuel_power_w(speed, torque, s, w_grid, t_grid, fuel):
    """Fuel power [W] of an engine delivering ``torque`` at ``speed``: never below its map.

    :func:`engine_fuel_power_w` charges only the idle fuel for any torque up
    to P_idle / w_idle at idle speed (the QSS block: right for an idling
    engine, 8 kW for up to 76 N m on the QSS Seminar diesel); an engine that
    drives (a genset's, :func:`genset_point` calls this; a P2 hybrid's,
    launching through a slipping clutch at idle speed) burns at least what its
    map says. Likewise the QSS fuel cut-off below ``cutoff_torque_nm`` is for an
    engine dragged by the wheels: one that delivers a positive torque, however
    small, is fuelled (its map at that torque). At zero torque the QSS logic
    stands (fuel cut-off).
    """
    if torque <= 0.0:
        return engine_fuel_power_w(speed, torque, s, w_grid, t_grid, fuel)
    regime, w_sat, t_sat = _qss_regime(speed, torque, s)
    mapped = _mapped_fuel_power_w(w_sat, torque, s, w_grid, t_grid, fuel)
    if regime == _MAP and t_sat == torque:
        return mapped  # the QSS block reads the map at this same point: one read, not two
    return max(engine_fuel_power_w(speed, torque, s, w_grid, t_grid, fuel), mapped)
