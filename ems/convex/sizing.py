"""Battery sizing and energy management in one convex program.

The battery is scaled by sigma cells in parallel (Murgovski et al. 2012):
stored energy and current limits scale with sigma, the resistance with
1 / sigma, so the loss a P_ch^2 becomes a P_ch^2 / sigma, a perspective
function, jointly convex in (P_ch, sigma):

    minimise    fuel [kg] + cost_per_kwh * sigma * capacity_kwh
    subject to  the program of :mod:`ems.convex.program` with
                sigma E_min <= E_k <= sigma E_max,  E_0 = sigma E(SOC_0),
                0 <= P_dis <= sigma P_dis,max, 0 <= P_chg <= sigma P_chg,max,
                a_d P_dis^2 + a_c P_chg^2 <= (P_ch - P_b) sigma   (rotated cone),
                sigma_min <= sigma <= sigma_max.

The demand is held (the vehicle's mass does not change with the battery:
stated, not modelled). ``cost_per_kwh`` is in kg of fuel per kWh of
capacity per cycle (an amortised price ratio), so the objective stays in kg.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ems.convex.model import KW_PER_W as _KW, MJ_PER_J as _MJ, ConvexModel
from ems.errors import EmsInputError


@dataclass(frozen=True)
class SizingResult:
    """Optimal (or fixed) battery scale and its fuel.

    Attributes
    ----------
    scale : float
        sigma, cells in parallel relative to the preset [-].
    capacity_kwh : float
        Stored energy at full charge [kWh].
    fuel_kg : float
        Fuel (or hydrogen) of the optimal control at that size [kg].
    objective_kg : float
        Fuel plus the battery's cost [kg].
    final_soc : float
        SOC at the end [-].
    status : str
    """

    scale: float
    capacity_kwh: float
    fuel_kg: float
    objective_kg: float
    final_soc: float
    status: str


class BatterySizing:
    """The joint sizing-and-control program, compiled once (cost and scale are parameters).

    Parameters
    ----------
    model : ConvexModel
    initial_soc : float, optional
    final : {"initial", "free"}
        Charge sustaining, or free final energy (a plug-in's charge-depleting cycle).
    scale_range : (float, float)
        sigma_min, sigma_max.
    """

    def __init__(self, model: ConvexModel, *, initial_soc=None, final="initial",
                 scale_range=(0.25, 4.0)):
        import cvxpy as cp

        if final not in ("initial", "free"):
            raise EmsInputError(f"final must be 'initial' or 'free', got {final!r}",
                                parameter="final")
        lo, hi = (float(x) for x in scale_range)
        if not 0 < lo <= hi:
            raise EmsInputError(f"scale_range must satisfy 0 < min <= max, got {scale_range}",
                                parameter="scale_range")
        self.model = model
        plant, f, b = model.plant, model.fuel, model.battery
        soc0 = plant.vehicle.initial_soc if initial_soc is None else float(initial_soc)
        if not b.soc_min <= soc0 <= b.soc_max:
            raise EmsInputError(f"initial SOC {soc0} is outside [{b.soc_min}, {b.soc_max}]",
                                parameter="initial_soc")
        self.soc0 = soc0
        dt = np.asarray(plant.demand.dt_s, float)
        n = dt.size
        self.capacity_kwh = float(b.energy_j(1.0)) / 3.6e6
        self.cost = cp.Parameter(nonneg=True, name="cost_kg_per_kwh")
        self.fixed = cp.Parameter(name="fixed_scale")
        self.scale = cp.Variable(name="scale")
        p_apu = cp.Variable(n)
        p_dis = cp.Variable(n, nonneg=True)
        p_chg = cp.Variable(n, nonneg=True)
        fuel_kw = cp.Variable(n)
        e = cp.Variable(n + 1)
        p_ch = p_dis - p_chg
        p_b = plant.demand.bus_power_w * _KW - f.bus_efficiency * p_apu
        a_d = b.loss_discharge_per_w / _KW
        a_c = b.loss_charge_per_w / _KW
        w = p_ch - p_b
        sig = self.scale
        cons = [p_apu >= f.min_power_w * _KW, p_apu <= f.max_power_w * _KW,
                p_dis <= sig * b.max_discharge_power_w * _KW,
                p_chg <= sig * b.max_charge_power_w * _KW,
                e >= sig * b.energy_min_j * _MJ, e <= sig * b.energy_max_j * _MJ,
                e[0] == sig * float(b.energy_j(soc0)) * _MJ,
                e[1:] == e[:-1] - cp.multiply(dt * _KW, p_ch),
                sig >= lo, sig <= hi,
                cp.SOC(w + sig, cp.vstack([2 * np.sqrt(a_d) * p_dis, 2 * np.sqrt(a_c) * p_chg,
                                           w - sig]), axis=0)]
        if final == "initial":
            cons.append(e[n] == e[0])
        for s, icpt in zip(f.slopes, f.intercepts_w * _KW):
            cons.append(fuel_kw >= s * p_apu + icpt)
        fuel_kg = dt @ fuel_kw * 1e3 / f.fuel_lhv_j_per_kg
        self.fuel_expr, self.energy = fuel_kg, e
        objective = cp.Minimize(fuel_kg + self.cost * self.capacity_kwh * sig)
        self.free_problem = cp.Problem(objective, cons)
        self.fixed_problem = cp.Problem(cp.Minimize(fuel_kg), cons + [sig == self.fixed])

    def _result(self, problem) -> SizingResult:
        if problem.status not in ("optimal", "optimal_inaccurate"):
            raise EmsInputError(f"the sizing program is {problem.status}: no battery in the "
                                "scale range drives the cycle", parameter="scale_range")
        scale = float(self.scale.value)
        b = self.model.battery
        e_end = float(self.energy.value[-1]) / _MJ / scale
        return SizingResult(scale, scale * self.capacity_kwh, float(self.fuel_expr.value),
                            float(problem.value) if problem is self.free_problem else
                            float(self.fuel_expr.value) + float(self.cost.value or 0.0)
                            * scale * self.capacity_kwh, float(b.soc(e_end)), problem.status)

    def optimise(self, cost_kg_per_kwh: float) -> SizingResult:
        """The optimal scale and control for a battery cost [kg of fuel per kWh per cycle]."""
        import cvxpy as cp
        if cost_kg_per_kwh < 0:
            raise EmsInputError(f"cost_kg_per_kwh must be >= 0, got {cost_kg_per_kwh}",
                                parameter="cost_kg_per_kwh")
        self.cost.value = float(cost_kg_per_kwh)
        self.free_problem.solve(solver=cp.CLARABEL)
        return self._result(self.free_problem)

    def fuel_at(self, scale: float) -> SizingResult:
        """The optimal control's fuel with the scale fixed at ``scale``."""
        import cvxpy as cp
        self.fixed.value = float(scale)
        self.cost.value = 0.0
        self.fixed_problem.solve(solver=cp.CLARABEL)
        return self._result(self.fixed_problem)


__all__ = ["BatterySizing", "SizingResult"]
