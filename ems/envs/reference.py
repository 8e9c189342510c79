"""The reference learner: a table policy fitted to DP trajectories of training cycles.

A small approximate-DP method that needs no learning framework: the DP's
action (APU power; engine power for the P2 and power split) on the training
cycles is averaged per bin of the observation's demand (bus power; wheel
power for the P2 and power split), and a
proportional SOC feedback (its gain chosen on the training cycles) keeps
the charge. It is a baseline for learned supervisors, evaluated like them on
cycles it was not fitted on (notebook 09).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ems.errors import EmsInputError


@dataclass(frozen=True)
class TablePolicy:
    """Action [W] = table(demand) + gain x (SOC target - SOC), clipped to [0, max].

    The action and the demand are the environment's (APU power and bus power,
    or engine power and wheel power for the P2 and power split).

    Attributes
    ----------
    demand_edges_w : ndarray
        Inner bin edges of the demand [W].
    power_w : ndarray
        Action per demand bin [W] (one more entry than edges).
    soc_target : float
        SOC the feedback holds [-].
    gain_w : float
        Feedback gain [W per unit SOC].
    max_power_w : float
        Largest action [W].
    """

    demand_edges_w: np.ndarray
    power_w: np.ndarray
    soc_target: float
    gain_w: float
    max_power_w: float

    def __call__(self, observation):
        """Action [W] from an observation vector of :class:`~ems.envs.EmsEnv`."""
        soc, demand = float(observation[0]), float(observation[3])
        base = self.power_w[int(np.searchsorted(self.demand_edges_w, demand))]
        return np.array([min(max(base + self.gain_w * (self.soc_target - soc), 0.0),
                             self.max_power_w)])


def fit_table_policy(vehicle, cycles, *, n_bins=16, gains_w=(0.0, 2e4, 5e4, 1e5, 2e5, 5e5, 1e6),
                     initial_soc=None, **dp_options):
    """Fit a :class:`TablePolicy` to the charge-sustaining DP on ``cycles``.

    Parameters
    ----------
    vehicle : str or Vehicle
        A vehicle with an environment (series, fuel cell, P2, power split).
    cycles : sequence of str or DriveCycle
        Training cycles.
    n_bins : int
        Demand bins (quantiles of the training demand).
    gains_w : sequence of float
        Feedback gains tried [W per unit SOC]; the one with the least
        SOC-corrected fuel over the training cycles is kept.
    initial_soc : float, optional
        Initial (and target) SOC; default the vehicle's.
    **dp_options
        Passed to the DP (``nx``, ``nu``).

    Returns
    -------
    policy : TablePolicy
    report : dict
        ``gain_w``, ``training_return_g`` per gain (summed over the cycles).
    """
    from ems.dp.gap import solve_bound
    from ems.envs.episodes import EpisodeSet
    from ems.envs.policy import PolicySupervisor
    from ems.simulate import simulate
    if int(n_bins) != n_bins or n_bins < 1:
        raise EmsInputError(f"n_bins must be an integer >= 1, got {n_bins!r}",
                            parameter="n_bins")
    if len(gains_w) == 0:
        raise EmsInputError("give at least one feedback gain", parameter="gains_w")
    episodes = EpisodeSet(vehicle, cycles)
    v = episodes.vehicle
    soc0 = float(v.initial_soc if initial_soc is None else initial_soc)
    demand, power = [], []
    kind = episodes.kind
    for c in episodes.cycles:
        sol = solve_bound(v, c, initial_soc=soc0, final_soc="initial", **dp_options)
        demand.append(np.asarray(sol.result.signals[kind.demand_name], float))
        power.append(kind.applied_power_w(sol.result))
    demand, power = np.concatenate(demand), np.concatenate(power)
    edges = np.unique(np.quantile(demand, np.linspace(0, 1, int(n_bins) + 1)[1:-1]))
    which = np.searchsorted(edges, demand)
    table = np.array([power[which == i].mean() if np.any(which == i) else 0.0
                      for i in range(edges.size + 1)])
    returns = {}
    for g in gains_w:
        policy = TablePolicy(edges, table, soc0, float(g), episodes.p_max_w)
        total = 0.0
        for c in episodes.cycles:
            r = simulate(v, c, PolicySupervisor(policy, "table"), initial_soc=soc0)
            total -= episode_fuel_g(r) + episodes.charge_fuel_g(r.kpis["final_soc"], soc0)
        returns[float(g)] = total
    best = max(returns, key=returns.get)
    return TablePolicy(edges, table, soc0, best, episodes.p_max_w), \
        {"gain_w": best, "training_return_g": returns}


def episode_fuel_g(result) -> float:
    """Fuel of a run [g] (hydrogen for fuel-cell vehicles), from its KPIs."""
    from ems.dp.gap import fuel_kg
    return 1e3 * fuel_kg(result)
