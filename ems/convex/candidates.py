"""A convex lower bound for the P2 and power-split kinds from their candidate tables.

The series program of :mod:`ems.convex.program` is built on the DC bus's
balance with the APU power as a continuous control; the P2 and the power
split have no such bus, and their controls (gear x engine-torque level, or
engine off / power on the e-CVT line) are the plant's candidate table
(:meth:`~ems.powertrains.parallel.ParallelPlant.candidates`,
:meth:`~ems.powertrains.power_split.PowerSplitPlant.candidates`), the set
the ECMS and the DP choose from. The relaxation here:

* **Per-step convex envelope.** At step k each candidate j is a point
  (q_kj, m_kj): the battery charge it draws [A s] and its fuel [kg]. The
  relaxed step may take any point of the lower convex envelope of these
  points (a time-share of two candidates within the step; engine on and off
  mixed), which lies below every candidate.
* **Charge drawn, bounded below over the window.** A candidate's terminal
  power P is fixed by the cycle and the control; its current depends on the
  state through U_oc I - R I^2 = P (internal-resistance battery). I rises
  with R for every P, falls with U_oc for P > 0 and rises with U_oc for
  P < 0, so q_kj = I(P; U_oc,max or U_oc,min, R_min) dt over the SOC window is
  the least charge the candidate can draw anywhere in the window.
* **Only the final SOC constrains the sum.** Sum_k q_k <= C (SOC_0 - SOC_f,min);
  the SOC window along the way is dropped (a further relaxation).

This separable convex program with one coupling constraint has no duality
gap, and its dual is one-dimensional: for a multiplier lambda >= 0 [kg per A s],

    g(lambda) = sum_k min_j (m_kj + lambda q_kj) - lambda C (SOC_0 - SOC_f,min)

(the minimum of a linear function over the envelope is attained at a
candidate). Any lambda gives a lower bound of the fuel of every run over
these candidates that ends at SOC >= SOC_f,min, the DP's included; the bound
is max g, found by bisection on its subgradient. lambda x U_oc x LHV is an
equivalence factor: the constant-s ECMS is the same minimisation step by step,
with the real charge at the present state in place of the window's bound.

Not covered: a control outside the candidate set (the rules' continuous
torque), and a battery other than the internal-resistance one with no
temperature effect (refused).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ems.errors import EmsInputError


@dataclass(frozen=True)
class CandidateBound:
    """The candidate-envelope lower bound of one cycle (:func:`candidate_bound`).

    Attributes
    ----------
    fuel_kg : float
        The bound [kg].
    multiplier_kg_per_as : float
        The maximising lambda [kg per A s].
    equivalence_factor : float
        lambda x U_oc(SOC_0) x LHV [-]: the bound's constant s.
    charge_budget_as : float
        C (SOC_0 - SOC_f,min) [A s].
    charge_drawn_as : float
        Sum of the charge bounds of the bound's choices at lambda [A s].
    """

    fuel_kg: float
    multiplier_kg_per_as: float
    equivalence_factor: float
    charge_budget_as: float
    charge_drawn_as: float


def least_current_a(battery, power_w):
    """The least current [A] a terminal power ``power_w`` [W] draws over the SOC window.

    U_oc I - R I^2 = P, with U_oc,max (P >= 0) or U_oc,min (P < 0) and the window's
    least resistance of that direction (module docstring). NaN where no SOC of the
    window can deliver P (P > U_oc,max^2 / (4 R_min)).
    """
    b = battery
    lo, hi = float(b.soc_min), float(b.soc_max)
    inside = (b.soc_grid > lo) & (b.soc_grid < hi)
    socs = np.concatenate(([lo, hi], b.soc_grid[inside]))
    ocv = np.interp(socs, b.soc_grid, b.ocv_v)
    r_dis = float(np.min(np.interp(socs, b.soc_grid, b.r_discharge_ohm)))
    r_chg = float(np.min(np.interp(socs, b.soc_grid, b.r_charge_ohm)))
    p = np.asarray(power_w, dtype=float)
    u = np.where(p >= 0.0, float(ocv.max()), float(ocv.min()))
    r = np.where(p >= 0.0, r_dis, r_chg)
    disc = u * u - 4.0 * r * p
    with np.errstate(invalid="ignore", divide="ignore"):
        # (U - sqrt(U^2 - 4 R P)) / (2 R), written as 2P / (U + sqrt(...)) (R may be ~0).
        current = 2.0 * p / (u + np.sqrt(np.where(disc >= 0.0, disc, np.nan)))
    return current


def candidate_bound(plant, initial_soc=None, *, final_soc=None, final_tolerance=0.0,
                    levels=21) -> CandidateBound:
    """The convex lower bound of a P2 or power-split plant's fuel on its cycle (module doc).

    Parameters
    ----------
    plant : ParallelPlant or PowerSplitPlant
    initial_soc : float, optional
        Default the vehicle's.
    final_soc : float, optional
        Least final SOC is ``final_soc - final_tolerance``; default the initial SOC.
    final_tolerance : float
        [-]; use the DP's final window to compare with it.
    levels : int
        Candidates per gear (P2) or engine-power levels (power split).
    """
    vehicle = plant.vehicle
    b = vehicle.battery
    if b.level != "rint" or b.resistance_temp_coefficient_per_k != 0.0:
        raise EmsInputError("the candidate bound needs an internal-resistance battery without "
                            f"temperature effect; '{vehicle.name}' has '{b.level}'",
                            parameter="battery.level")
    soc0 = float(vehicle.initial_soc if initial_soc is None else initial_soc)
    soc_f = soc0 if final_soc is None else float(final_soc)
    budget = b.capacity_ah * 3600.0 * (soc0 - (soc_f - float(final_tolerance)))
    t = plant.candidates(levels)
    n = plant.demand.n_steps
    dt = plant.demand.dt_s[:, None]
    ok = (t.code == 0).reshape(n, -1)
    fuel = (t.fuel_power_w.reshape(n, -1) / vehicle.engine.fuel_lhv_j_per_kg) * dt
    charge = least_current_a(b, t.battery_power_w.reshape(n, -1)) * dt
    ok &= np.isfinite(charge)
    if not ok.any(axis=1).all():
        k = int(np.flatnonzero(~ok.any(axis=1))[0])
        raise EmsInputError(f"no candidate is feasible at step {k + 1}: the cycle cannot be "
                            "driven, and there is no bound", parameter="cycle")
    fuel = np.where(ok, fuel, np.inf)
    charge = np.where(ok, charge, 0.0)

    def choice(lam):
        j = np.argmin(fuel + lam * charge, axis=1)
        rows = np.arange(n)
        return fuel[rows, j], charge[rows, j]

    def value(lam):
        m, q = choice(lam)
        return float(m.sum() + lam * (q.sum() - budget)), float(q.sum())

    # g is concave with subgradient sum q(lambda) - budget, falling with lambda: bracket
    # its zero, then bisect.
    lo, hi = 0.0, 1e-6
    while value(hi)[1] > budget and hi < 1.0:
        hi *= 2.0
    best = max((value(x) + (x,) for x in (lo, hi)), key=lambda v: v[0])
    if value(lo)[1] > budget:
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            g, q = value(mid)
            if g > best[0]:
                best = (g, q, mid)
            if q > budget:
                lo = mid
            else:
                hi = mid
        for x in (lo, hi):
            g, q = value(x)
            if g > best[0]:
                best = (g, q, x)
    g, q, lam = best
    u0 = float(b.ocv(soc0))
    return CandidateBound(fuel_kg=g, multiplier_kg_per_as=lam,
                          equivalence_factor=lam / u0 * vehicle.engine.fuel_lhv_j_per_kg,
                          charge_budget_as=budget, charge_drawn_as=q)


__all__ = ["CandidateBound", "candidate_bound", "least_current_a"]
