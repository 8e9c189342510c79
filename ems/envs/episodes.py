"""Episodes of a vehicle on a cycle set, per powertrain kind (no Gymnasium needed).

Every kind with an energy-management decision has a learning environment:

========================  =========================================================
kind                      action (one power [W]) and compiled step
========================  =========================================================
``series``, ``fuel_cell``  APU electrical power; :func:`ems.envs.kernel.step_batch`
``parallel`` (P2)          engine power, gear chosen inside (fuel-best feasible);
                           :func:`ems.envs.engine_kernel.p2_step_batch`
``power_split``            engine power on the e-CVT line;
                           :func:`ems.envs.engine_kernel.ps_step_batch`
========================  =========================================================

``bev`` and ``conventional`` have none (a battery alone, or an engine alone
with its gearshift rule) and are refused. A :class:`Kind` holds what differs
between kinds: the plant builder, the largest action, the demand the
observation shows, the compiled batch step and the DP of the optimum.
"""

from __future__ import annotations

import inspect

import numpy as np

from ems.cycles import DriveCycle, load as load_cycle
from ems.envs.kernel import N_BASE_OBS, OBSERVATION_NAMES, fill_observation
from ems.errors import EmsInputError
from ems.kpis import best_apu_efficiency, soc_correction_fuel_kg
from ems.powertrains.plant import SOC

#: Kinds without a decision, and why (the refusal names it).
NO_DECISION = {
    "bev": "a battery-electric vehicle has one energy source: no split to decide",
    "conventional": "a conventional vehicle has only its engine (its gear is the shift "
                    "rule's): no split to decide",
}


def _concat(plants, n_per_step):
    """The plants' first ``n_per_step`` arrays concatenated along the step axis (the last)."""
    out = []
    for i in range(n_per_step):
        out.append(np.ascontiguousarray(np.concatenate([p.arrays[i] for p in plants], axis=-1),
                                        dtype=float))
    # the constant tables contiguous: the kernels index them fastest so
    return tuple(out) + tuple(np.ascontiguousarray(a) for a in plants[0].arrays[n_per_step:])


class Kind:
    """What a learning environment needs of a powertrain kind (base: series and fuel cell)."""

    #: The action, for docstrings and errors.
    action_text = "APU electrical power [W]"
    #: Observation names (the demand at slot 3, the on-state of the previous step at slot 4).
    observation_names = OBSERVATION_NAMES
    demand_name = "bus_power_w"

    @staticmethod
    def build(vehicle, cycle):
        from ems.powertrains.plant import build_plant
        return build_plant(vehicle, cycle)

    @staticmethod
    def p_max_w(plant) -> float:
        return float(plant.apu_max_power_w)

    @staticmethod
    def demand_w(plant):
        return plant.demand.bus_power_w

    @property
    def code_text(self):
        from ems.powertrains.plant import CODE_TEXT
        return CODE_TEXT

    @staticmethod
    def step_arrays(plants):
        return tuple(plants[0].arrays)

    n_state = 4
    n_control = 3

    def step(self, b, e):
        from ems.envs.kernel import step_batch
        step_batch(b.x, b.actions, b.k, b.start, b.stop, e.demand_w, e.dt, e.speed, e.accel,
                   *e.arrays, e.p_max_w, b.preview, b.obs, b.fuel_kg, b.applied_w, b.current_a,
                   b.codes, b.final_codes, b.done)

    def solve(self, vehicle, cycle, plant, soc0, dp_options):
        from ems.dp.gap import solve_bound
        return solve_bound(vehicle, cycle, initial_soc=soc0, final_soc="initial", **dp_options)

    @staticmethod
    def applied_power_w(result):
        """The action [W] a run applied per step (to fit or replay a policy)."""
        return np.asarray(result.signals["apu_power_w"], float)


class ParallelKind(Kind):
    """P2: the engine's power, the gear chosen inside (:mod:`ems.envs.engine_kernel`)."""

    action_text = "engine power [W] (gear: the fuel-best feasible one)"
    observation_names = ("soc", "speed_mps", "acceleration_mps2", "wheel_power_w",
                         "engine_on_previous")
    demand_name = "wheel_power_w"
    solver_name = "solve_parallel"

    @staticmethod
    def build(vehicle, cycle):
        from ems.powertrains.parallel import build_parallel_plant
        return build_parallel_plant(vehicle, cycle)

    @staticmethod
    def p_max_w(plant) -> float:
        e = plant.vehicle.engine
        w = np.linspace(e.idle_speed_rad_s, e.max_speed_rad_s, 481)
        return float(np.max(w * np.interp(w, e.limit_speed_rad_s, e.limit_torque_nm)))

    @staticmethod
    def demand_w(plant):
        return plant.demand.wheel_power_w

    @property
    def code_text(self):
        from ems.envs.engine_kernel import ENGINE_POWER_RANGE
        from ems.powertrains.parallel import CODE_TEXT
        return {**CODE_TEXT, ENGINE_POWER_RANGE: "action: engine power outside [0, P_max]"}

    @staticmethod
    def step_arrays(plants):
        from ems.envs.engine_kernel import p2_off_ranking
        arrays = _concat(plants, 6)  # dt, speed, shaft speed/accel/torque, auxiliaries
        n = sum(p.demand.n_steps for p in plants)
        n_gears = len(plants[0].vehicle.transmission.gear_ratios)
        # The engine-off gear ranking depends on the cycle alone: once, not per step.
        off_rank = np.empty((2, 2, n, n_gears), dtype=np.int64)
        p2_off_ranking(*arrays, off_rank)
        return (off_rank,) + arrays

    def step(self, b, e):
        from ems.envs.engine_kernel import p2_step_batch
        p2_step_batch(b.x, b.actions, b.k, b.start, b.stop, e.demand_w, e.speed, e.accel,
                      e.p_max_w, b.preview, b.obs, b.fuel_kg, b.applied_w, b.current_a, b.codes,
                      b.final_codes, b.done, b.controls, *e.arrays)

    @staticmethod
    def solver():
        from ems.dp.parallel import solve_parallel
        return solve_parallel

    def solve(self, vehicle, cycle, plant, soc0, dp_options):
        opts = dict(dp_options)
        if "nu" in opts:  # solve_bound's name for the levels
            opts["levels"] = opts.pop("nu")
        return self.solver()(vehicle, cycle, plant=plant, initial_soc=soc0, final_soc="initial",
                             **opts)

    @staticmethod
    def applied_power_w(result):
        s = result.signals
        return np.asarray(s["engine_speed_rad_s"], float) * np.asarray(s["engine_torque_nm"],
                                                                      float)


class PowerSplitKind(ParallelKind):
    """Power split: the engine's power on its e-CVT line (:mod:`ems.envs.engine_kernel`)."""

    action_text = "engine power [W] (on the e-CVT line)"
    solver_name = "solve_power_split"

    @staticmethod
    def build(vehicle, cycle):
        from ems.powertrains.power_split import build_power_split_plant
        return build_power_split_plant(vehicle, cycle)

    @staticmethod
    def p_max_w(plant) -> float:
        return float(plant.line.max_power_w)

    @property
    def code_text(self):
        from ems.envs.engine_kernel import ENGINE_POWER_RANGE
        from ems.powertrains.power_split import CODE_TEXT
        return {**CODE_TEXT, ENGINE_POWER_RANGE: "action: engine power outside [0, P_max]"}

    @staticmethod
    def step_arrays(plants):
        return tuple(plants[0].line_arrays) + _concat(plants, 6)  # + dt, speed, ring, aux

    def step(self, b, e):
        from ems.envs.engine_kernel import ps_step_batch
        ps_step_batch(b.x, b.actions, b.k, b.start, b.stop, e.demand_w, e.speed, e.accel,
                      e.p_max_w, b.preview, b.obs, b.fuel_kg, b.applied_w, b.current_a, b.codes,
                      b.final_codes, b.done, b.controls, *e.arrays)

    @staticmethod
    def solver():
        from ems.dp.power_split import solve_power_split
        return solve_power_split


KINDS = {"series": Kind(), "fuel_cell": Kind(), "parallel": ParallelKind(),
         "power_split": PowerSplitKind()}


def kind_of(vehicle) -> Kind:
    """The :class:`Kind` of a vehicle, or a clear refusal for a kind without a decision."""
    if vehicle.kind in NO_DECISION:
        raise EmsInputError(f"no learning environment for '{vehicle.name}': "
                            f"{NO_DECISION[vehicle.kind]} (kind '{vehicle.kind}'; environments "
                            f"exist for {', '.join(sorted(KINDS))})", parameter="vehicle")
    if vehicle.kind not in KINDS:
        raise EmsInputError(f"no learning environment for kind '{vehicle.kind}' (known: "
                            f"{', '.join(sorted(KINDS))})", parameter="vehicle")
    return KINDS[vehicle.kind]


def solver_takes_ageing(kind: Kind) -> bool:
    """Whether the kind's DP accepts ``ageing_weight`` (the P2 and power-split DPs gain it)."""
    if not hasattr(kind, "solver"):
        return True
    return "ageing_weight" in inspect.signature(kind.solver()).parameters


class EpisodeSet:
    """A vehicle on a set of cycles: the concatenated per-step arrays the kernels read.

    Parameters
    ----------
    vehicle : str or Vehicle
        Preset name (``NAME@VARIANT`` allowed) or vehicle object of a kind with
        a decision (series, fuel_cell, parallel, power_split).
    cycles : str, DriveCycle or sequence of them
        The episodes' cycles.
    plants : sequence of built plants, optional
        The plants of ``vehicle`` on ``cycles`` if already built (not rebuilt).

    Attributes
    ----------
    kind : Kind
    demand_w : ndarray
        Demand the observation shows [W]: bus power (series, fuel cell) or
        wheel power (P2, power split); ``p_bus`` is its series name.
    dt, speed, accel : ndarray
        Step [s], speed [m/s], acceleration [m/s^2], concatenated.
    arrays : tuple
        The kind's compiled step arrays (per-step ones concatenated).
    p_max_w : float
        Largest action [W].
    """

    def __init__(self, vehicle, cycles, plants=None):
        from ems.result import resolve_vehicle
        self.vehicle = resolve_vehicle(vehicle)
        self.kind = kind_of(self.vehicle)
        if isinstance(cycles, (str, DriveCycle)):
            cycles = [cycles]
        cycles = [load_cycle(c) if isinstance(c, str) else c for c in cycles]
        if not cycles:
            raise EmsInputError("give at least one cycle", parameter="cycles")
        self.plants = list(plants) if plants is not None else \
            [self.kind.build(self.vehicle, c) for c in cycles]
        self.cycles = cycles
        self.arrays = self.kind.step_arrays(self.plants)
        self.p_max_w = self.kind.p_max_w(self.plants[0])
        self._best_efficiency = None  # charge_fuel_g's, on first use
        lengths = np.array([p.demand.n_steps for p in self.plants], dtype=np.int64)
        self.start = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        self.stop = self.start + lengths
        d = [p.demand for p in self.plants]
        self.demand_w = np.ascontiguousarray(
            np.concatenate([self.kind.demand_w(p) for p in self.plants]), dtype=float)
        self.dt = np.concatenate([x.dt_s for x in d]).astype(float)
        self.speed = np.concatenate([x.speed_mps for x in d]).astype(float)
        self.accel = np.concatenate([x.acceleration_mps2 for x in d]).astype(float)

    @property
    def p_bus(self):
        """The series name of :attr:`demand_w` (bus power [W])."""
        return self.demand_w

    def index(self, cycle) -> int:
        """Index of a cycle by position or name."""
        if isinstance(cycle, (int, np.integer)):
            if not 0 <= cycle < len(self.cycles):
                raise EmsInputError(f"cycle index {cycle} outside 0..{len(self.cycles) - 1}",
                                    parameter="cycle")
            return int(cycle)
        names = [c.name for c in self.cycles]
        if cycle not in names:
            raise EmsInputError(f"unknown cycle {cycle!r}; this environment has "
                                f"{', '.join(names)}", parameter="cycle")
        return names.index(cycle)

    def charge_fuel_g(self, soc_from, soc_to) -> float:
        """Fuel [g] worth the charge from ``soc_from`` to ``soc_to`` at the best efficiency.

        The benchmark's SOC correction (:func:`ems.kpis.soc_correction_fuel_kg`:
        the APU's best efficiency, or the engine's best brake efficiency for the
        P2 and power split); negative when ``soc_to`` < ``soc_from``.
        """
        if self._best_efficiency is None:  # once: it reads the whole map or APU table
            self._best_efficiency = best_apu_efficiency(self.vehicle, self.plants[0])
        return 1e3 * soc_correction_fuel_kg(self.vehicle, soc_from, soc_to,
                                            efficiency=self._best_efficiency)


class Batch:
    """The arrays of ``n`` episodes that a kind's kernel advances together."""

    def __init__(self, episodes: EpisodeSet, n: int, preview: int):
        self.e = episodes
        self.preview = preview
        kind = episodes.kind
        self.x = np.zeros((n, kind.n_state))
        self.k = np.zeros(n, dtype=np.int64)
        self.start = np.zeros(n, dtype=np.int64)
        self.stop = np.ones(n, dtype=np.int64)
        self.obs = np.zeros((n, N_BASE_OBS + preview))
        self.actions = np.zeros(n)
        self.fuel_kg = np.zeros(n)
        self.applied_w = np.zeros(n)
        self.current_a = np.zeros(n)
        self.codes = np.zeros(n, dtype=np.int64)
        self.final_codes = np.zeros(n, dtype=np.int64)
        self.done = np.zeros(n, dtype=np.bool_)
        self.controls = np.zeros((n, kind.n_control))
        self.cycle = np.zeros(n, dtype=np.int64)
        self.initial_soc = np.zeros(n)
        self.previous_apu_w = np.zeros(n)

    def reset(self, j, cycle_index, soc):
        e = self.e
        self.x[j] = e.plants[cycle_index].initial_state(soc)
        self.k[j] = 0
        self.start[j] = e.start[cycle_index]
        self.stop[j] = e.stop[cycle_index]
        self.cycle[j] = cycle_index
        self.initial_soc[j] = soc
        self.done[j] = False
        self.previous_apu_w[j] = 0.0
        fill_observation(self.obs[j], self.x[j], self.start[j], self.stop[j], e.speed, e.accel,
                         e.demand_w, self.preview)

    def step(self, ageing=None):
        """Advance every episode; with an active ``ageing`` reward, its cost [g] per episode."""
        e = self.e
        active = ageing is not None and ageing.weight > 0.0
        if active:
            x_before = self.x.copy()
            dt = e.dt[self.start + self.k]
        e.kind.step(self, e)
        if not active:
            return None
        cost = ageing.step_g(x_before, self.x, self.current_a, dt, self.applied_w,
                             self.previous_apu_w)
        self.previous_apu_w[:] = self.applied_w
        return cost

    @property
    def soc(self):
        """SOC of each episode [-]."""
        return self.x[:, SOC]
