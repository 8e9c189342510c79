"""Gymnasium environments on the shared compiled plant.

:class:`EmsEnv` is one episode at a time through the plain Gymnasium API;
:class:`VectorEmsEnv` steps many episodes in one compiled call. Both step
the vehicle kind's compiled plant step (:mod:`ems.envs.episodes`: the
series and fuel-cell kinds through :func:`ems.envs.kernel.step_batch`, the
P2 and power-split kinds through :mod:`ems.envs.engine_kernel`), so their
physics is the step of the simulator and the DP, and a policy's return is
comparable with the DP bound of the same cycle (:meth:`EmsEnv.optimum`).

Action: one power [W], continuous or one of ``n_levels`` levels: the APU's
electrical power (series, fuel cell) or the engine's power (P2, with the
gear chosen inside the environment as the fuel-best feasible gear at that
power; power split, with the engine on its e-CVT line). Battery-electric and
conventional vehicles have no decision and are refused.

Reward, per step: minus the fuel of the step [g] (hydrogen for fuel-cell
vehicles). At the end of a cycle, a charge-sustaining term: minus
``charge_weight`` times the fuel [g] that makes up the SOC difference to the
initial SOC at the APU's best efficiency (the engine's best brake efficiency
for the P2 and power split; a credit when the SOC ends above it). With
``charge_weight = 1`` the return is minus the SOC-corrected fuel.
With ``ageing_weight`` w > 0, each step also costs w times its ageing as
equivalent fuel [g] (battery life and fuel-cell voltage decay priced as in
:func:`ems.ageing.ageing_cost_kg`; :mod:`ems.envs.ageing_reward`), and
:meth:`EmsEnv.optimum` solves the DP with the same weight, models and prices
(docs/learning.md states where the two objectives still differ).
"""

from __future__ import annotations

import numpy as np

try:
    import gymnasium as gym
    from gymnasium import spaces
    from gymnasium.vector import AutoresetMode, VectorEnv
except ImportError as exc:  # pragma: no cover - depends on the installed extras
    raise ImportError("ems.envs needs Gymnasium: pip install 'ems[rl]'") from exc

from ems.envs.episodes import Batch, EpisodeSet, solver_takes_ageing
from ems.envs.kernel import N_BASE_OBS
from ems.errors import EmsInputError
from ems.powertrains.plant import SOC


def _ageing_reward(vehicle, weight, params):
    from ems.envs.ageing_reward import AgeingReward
    if params is None:
        return AgeingReward(vehicle, weight)
    try:
        models, prices = params
    except (TypeError, ValueError):
        raise EmsInputError("ageing_params must be a pair (AgeingParams, AgeingCostParams)",
                            parameter="ageing_params") from None
    return AgeingReward(vehicle, weight, models, prices)


def _spaces(p_max_w, preview, levels):
    n = N_BASE_OBS + preview
    low = np.full(n, -np.inf)
    high = np.full(n, np.inf)
    low[0], high[0] = 0.0, 1.0  # SOC
    low[4], high[4] = 0.0, 1.0  # APU on
    obs = spaces.Box(low, high, dtype=np.float64)
    if levels is None:
        act = spaces.Box(0.0, np.float32(p_max_w), shape=(1,), dtype=np.float32)
    else:
        act = spaces.Discrete(len(levels))
    return obs, act


def _levels(p_max_w, n_levels):
    if n_levels is None:
        return None
    if int(n_levels) != n_levels or n_levels < 2:
        raise EmsInputError(f"n_levels must be an integer >= 2 (off and full power at least), "
                            f"got {n_levels!r}", parameter="n_levels")
    return np.linspace(0.0, p_max_w, int(n_levels))


class EmsEnv(gym.Env):
    """One vehicle, one episode per cycle, through the Gymnasium API.

    Parameters
    ----------
    vehicle : str or Vehicle
        A vehicle with a decision: series, fuel cell, parallel (P2) or power
        split (module docstring).
    cycles : str, DriveCycle or sequence
        The cycle set; ``reset`` draws one uniformly (or takes
        ``options={"cycle": name_or_index}``).
    n_levels : int, optional
        Discrete actions: ``n_levels`` powers from 0 (off) to the APU's or
        the engine's largest [W]. Default: a continuous power [W].
    preview : int
        Number of future steps of the demand [W] in the observation.
    charge_weight : float
        Weight of the terminal charge-sustaining term (1: the return is minus
        the SOC-corrected fuel [g]).
    initial_soc : float or (float, float), optional
        Initial SOC, or a range drawn uniformly at each reset. Default: the
        vehicle's.
    ageing_weight : float
        Weight of the per-step ageing cost in equivalent fuel [g] (0: fuel
        only, the reward bit for bit as without it).
    ageing_params : (AgeingParams, AgeingCostParams), optional
        Models and prices of the ageing cost (default: :mod:`ems.ageing`'s).

    Notes
    -----
    Observation (``observation_names``): SOC [-], speed [m/s], acceleration
    [m/s^2], the demand of the coming step [W] (bus power; wheel power for the
    P2 and power split), APU or engine on at the previous step (0/1), then the
    preview. ``info`` of a step: ``fuel_g``, ``applied_power_w`` (after
    projection onto the feasible set), ``code`` (the plant's code for the
    requested action, 0 = feasible), ``code_text`` and ``projected``; for
    the P2 also ``gear`` (the one chosen), for the power split
    ``engine_speed_rad_s``.
    """

    metadata = {"render_modes": []}

    def __init__(self, vehicle, cycles="NEDC", *, n_levels=None, preview=0, charge_weight=1.0,
                 initial_soc=None, ageing_weight=0.0, ageing_params=None):
        if int(preview) != preview or preview < 0:
            raise EmsInputError(f"preview must be an integer >= 0, got {preview!r}",
                                parameter="preview")
        if not np.isfinite(charge_weight) or charge_weight < 0:
            raise EmsInputError(f"charge_weight must be finite and >= 0, got {charge_weight!r}",
                                parameter="charge_weight")
        self.episodes = EpisodeSet(vehicle, cycles)
        self.preview = int(preview)
        self.charge_weight = float(charge_weight)
        self.ageing = _ageing_reward(self.episodes.vehicle, ageing_weight, ageing_params)
        self.ageing_weight = self.ageing.weight
        self.levels_w = _levels(self.episodes.p_max_w, n_levels)
        self.observation_space, self.action_space = _spaces(self.episodes.p_max_w, self.preview,
                                                            self.levels_w)
        kind = self.episodes.kind
        self.kind = self.episodes.vehicle.kind
        self.observation_names = kind.observation_names + tuple(
            f"{kind.demand_name}_plus_{h + 1}" for h in range(self.preview))
        self._code_text = kind.code_text
        self._soc_range = _soc_range(initial_soc, self.episodes.vehicle)
        self._one = Batch(self.episodes, 1, self.preview)
        self.cycle_index = 0
        self.initial_soc = float(self._soc_range[0])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = options or {}
        if "cycle" in options:
            self.cycle_index = self.episodes.index(options["cycle"])
        else:
            self.cycle_index = int(self.np_random.integers(len(self.episodes.cycles)))
        soc = options.get("initial_soc")
        if soc is None:
            lo, hi = self._soc_range
            soc = lo if lo == hi else float(self.np_random.uniform(lo, hi))
        self.initial_soc = float(soc)
        self._one.reset(0, self.cycle_index, self.initial_soc)
        return self._one.obs[0].copy(), {"cycle": self.episodes.cycles[self.cycle_index].name}

    def step(self, action):
        a = self._one.actions
        a[0] = self.levels_w[int(action)] if self.levels_w is not None \
            else float(np.asarray(action).reshape(-1)[0])
        b = self._one
        ageing_g = b.step(self.ageing)
        reward = -1e3 * b.fuel_kg[0]
        if ageing_g is not None:
            reward -= float(ageing_g[0])
        terminated = bool(b.done[0])
        if terminated:
            reward -= self.charge_weight * self.episodes.charge_fuel_g(float(b.x[0, SOC]),
                                                                       self.initial_soc)
        code = int(b.codes[0])
        info = {"fuel_g": 1e3 * b.fuel_kg[0], "applied_power_w": float(b.applied_w[0]),
                "code": code, "code_text": self._code_text.get(code, str(code)),
                "projected": code != 0 and int(b.final_codes[0]) == 0}
        if self.kind == "parallel":
            from ems.powertrains.parallel import U_GEAR
            info["gear"] = int(b.controls[0, U_GEAR])
        elif self.kind == "power_split":
            from ems.powertrains.power_split import U_ENGINE_SPEED
            info["engine_speed_rad_s"] = float(b.controls[0, U_ENGINE_SPEED])
        if ageing_g is not None:
            info["ageing_g"] = float(ageing_g[0])
        return b.obs[0].copy(), float(reward), terminated, False, info

    @property
    def soc(self) -> float:
        """SOC of the running episode [-]."""
        return float(self._one.x[0, SOC])

    @property
    def state(self):
        """Plant state of the running episode (a copy; the kind's state layout)."""
        return self._one.x[0].copy()

    def optimum(self, cycle=None, initial_soc=None, **dp_options):
        """The DP bound and trajectory of an episode's cycle, charge sustaining.

        Parameters
        ----------
        cycle : str or int, optional
            Default: the cycle of the running episode.
        initial_soc : float, optional
            Default: the running episode's initial SOC.
        **dp_options
            Passed to the kind's DP: :func:`ems.dp.gap.solve_bound` (``nx``,
            ``nu``, ...) for the series and fuel cell,
            :func:`ems.dp.parallel.solve_parallel` and
            :func:`ems.dp.power_split.solve_power_split` (``nx``, ``levels``;
            ``nu`` is taken as ``levels``) on the episode's own plant.

        The DP minimises the environment's own objective: fuel, plus with
        ``ageing_weight`` w > 0 w x the ageing of the same models and prices
        as the reward (``ageing_params``): the battery's life per step (both
        DPs), and for a fuel cell its load changes, starts, idle and
        high-power time (the two-state DP with the previous APU level as a
        state). The P2 and power-split DPs are given ``ageing_weight`` (and
        the models and prices where they take them) only at w > 0, so at
        w = 0 they are called as before it existed; a DP without the argument
        is refused at w > 0 (:class:`~ems.errors.EmsInputError`). What differs: the SOC-only DP (genset with an
        internal-resistance battery) holds the battery at the ambient
        temperature, as that battery level does; the two-state DP prices the
        stack's events at its commanded levels, as the reward does, but
        ``ageing_g`` counts them on the run's stack power, which a
        bypassed step-up converter ties to the battery voltage (``han_agv``).

        Returns
        -------
        dict
            ``bound_g`` (backward value: fuel + w x ageing [g]), ``fuel_g`` and
            ``ageing_g`` (w x the ageing as equivalent fuel, reward's models and
            prices) of the re-simulated trajectory, ``final_soc``, ``return_g``
            (minus fuel and ageing with the same charge-sustaining term as the
            reward), ``objective`` (``"fuel"`` or ``"fuel+ageing:w=..."``) and
            ``solution``.
        """
        from ems.ageing import ageing_fuel_kg_per_life, ageing_kpis
        from ems.dp.gap import fuel_kg
        from ems.objective import Objective
        i = self.cycle_index if cycle is None else self.episodes.index(cycle)
        soc0 = self.initial_soc if initial_soc is None else float(initial_soc)
        vehicle = self.episodes.vehicle
        kind = self.episodes.kind
        w = self.ageing_weight
        if w > 0.0:
            dp_options = {**self._ageing_options(kind), **dp_options}
        sol = kind.solve(vehicle, self.episodes.cycles[i], self.episodes.plants[i], soc0,
                         dp_options)
        fuel_g = 1e3 * fuel_kg(sol.result)
        ageing_g = 0.0
        if w > 0.0:
            life = ageing_kpis(sol.result, vehicle, self.ageing.params)
            kg = ageing_fuel_kg_per_life(vehicle, self.ageing.prices)
            ageing_g = 1e3 * w * (life.get("battery_life_used_fraction", 0.0) * kg["battery"]
                                  + life.get("fc_life_used_fraction", 0.0) * kg["fuel_cell"])
        final = float(sol.kpis["final_soc"])
        return {"bound_g": 1e3 * sol.bound_kg, "fuel_g": fuel_g, "ageing_g": ageing_g,
                "final_soc": final,
                "return_g": -fuel_g - ageing_g
                - self.charge_weight * self.episodes.charge_fuel_g(final, soc0),
                "objective": Objective(w).name, "solution": sol}

    def _ageing_options(self, kind):
        """The DP's ageing arguments at w > 0: all three where the DP takes them."""
        opts = {"ageing_weight": self.ageing_weight, "ageing_params": self.ageing.params,
                "ageing_prices": self.ageing.prices}
        if not hasattr(kind, "solver"):  # solve_bound: the series DPs take all three
            return opts
        import inspect
        taken = inspect.signature(kind.solver()).parameters
        if not solver_takes_ageing(kind):
            raise EmsInputError(f"the {self.kind} DP ({kind.solver_name}) has no ageing "
                                f"objective in this version: optimum() needs ageing_weight=0",
                                parameter="ageing_weight")
        return {k: v for k, v in opts.items() if k in taken}


def _soc_range(initial_soc, vehicle):
    if initial_soc is None:
        v = float(vehicle.initial_soc)
        return (v, v)
    lo, hi = (initial_soc, initial_soc) if np.ndim(initial_soc) == 0 else tuple(initial_soc)
    b = vehicle.battery
    for v in (lo, hi):
        if not (np.isfinite(v) and b.soc_min <= v <= b.soc_max):
            raise EmsInputError(f"initial_soc {v!r} outside the battery's window "
                                f"[{b.soc_min}, {b.soc_max}]", parameter="initial_soc")
    if lo > hi:
        raise EmsInputError(f"initial_soc range ({lo}, {hi}) is reversed",
                            parameter="initial_soc")
    return (float(lo), float(hi))


class VectorEmsEnv(VectorEnv):
    """``num_envs`` episodes stepped in one compiled call (Gymnasium vector API).

    Same parameters as :class:`EmsEnv`. A finished episode is reset in the
    same step (``autoreset_mode`` SAME_STEP): its returned observation is the
    new episode's first, and ``info["final_obs"]`` / ``info["_final_obs"]``
    hold the last one. ``info`` arrays: ``fuel_g``, ``applied_power_w``,
    ``code``.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, vehicle, cycles="NEDC", num_envs=16, *, n_levels=None, preview=0,
                 charge_weight=1.0, initial_soc=None, ageing_weight=0.0, ageing_params=None):
        if int(num_envs) != num_envs or num_envs < 1:
            raise EmsInputError(f"num_envs must be an integer >= 1, got {num_envs!r}",
                                parameter="num_envs")
        single = EmsEnv(vehicle, cycles, n_levels=n_levels, preview=preview,
                        charge_weight=charge_weight, initial_soc=initial_soc,
                        ageing_weight=ageing_weight, ageing_params=ageing_params)
        self.single = single
        self.episodes = single.episodes
        self.num_envs = int(num_envs)
        self.single_observation_space = single.observation_space
        self.single_action_space = single.action_space
        self.observation_space = gym.vector.utils.batch_space(single.observation_space,
                                                              self.num_envs)
        self.action_space = gym.vector.utils.batch_space(single.action_space, self.num_envs)
        self.levels_w = single.levels_w
        self.charge_weight = single.charge_weight
        self.ageing = single.ageing
        self._batch = Batch(self.episodes, self.num_envs, single.preview)

    def _draw(self, j):
        lo, hi = self.single._soc_range
        soc = lo if lo == hi else float(self.np_random.uniform(lo, hi))
        self._batch.reset(j, int(self.np_random.integers(len(self.episodes.cycles))), soc)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        for j in range(self.num_envs):
            self._draw(j)
        return self._batch.obs.copy(), {}

    def step(self, actions):
        b = self._batch
        if self.levels_w is not None:
            b.actions[:] = self.levels_w[np.asarray(actions, dtype=np.int64).reshape(-1)]
        else:
            b.actions[:] = np.asarray(actions, dtype=float).reshape(-1)
        ageing_g = b.step(self.ageing)
        rewards = -1e3 * b.fuel_kg
        done = b.done.copy()
        info = {"fuel_g": 1e3 * b.fuel_kg, "applied_power_w": b.applied_w.copy(),
                "code": b.codes.copy()}
        if ageing_g is not None:
            rewards = rewards - ageing_g
            info["ageing_g"] = ageing_g
        if done.any():
            final_obs = np.zeros_like(b.obs)
            for j in np.flatnonzero(done):
                rewards[j] -= self.charge_weight * self.episodes.charge_fuel_g(
                    float(b.x[j, SOC]), float(b.initial_soc[j]))
                final_obs[j] = b.obs[j]
                self._draw(j)
            info["final_obs"] = final_obs
            info["_final_obs"] = done
        return (b.obs.copy(), rewards, done, np.zeros(self.num_envs, dtype=np.bool_), info)
