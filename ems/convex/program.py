"""The full-cycle energy management as one convex program (cvxpy; Clarabel or OSQP).

Decision variables over the whole cycle (N steps): APU power P_apu,k,
battery chemical power P_ch,k, the fuel-power epigraph F_k and the stored
chemical energy E_0..E_N. With the fits of :mod:`ems.powertrains.fits`:

    minimise    sum_k F_k dt_k
    subject to  F_k >= s_i P_apu,k + b_i                (hull pieces i)
                P_b,k = P_bus,k - eta P_apu,k           (DC-bus balance)
                P_ch,k >= P_b,k + a_d P_ch+^2 + a_c P_ch-^2   (battery loss, cone)
                E_{k+1} = E_k - P_ch,k dt_k,  E_0 = E(SOC_0)
                E_min <= E_k <= E_max,  P_min <= P_apu,k <= P_max,
                -P_chg,max <= P_ch,k <= P_dis,max
                E_N = E_final  (charge sustaining or a target; absent when free)

The demand, E_0 and E_final are cvxpy Parameters: the program is compiled
once per (cycle length, options) and re-solved with new values without
recompiling (:class:`ConvexProgram`). Units inside the program are kW and
MJ (well scaled for the solvers); the interface is SI.

``fuel_model="quadratic"`` with ``battery_model="cuts"`` is the QP form
(quadratic fuel fit, battery loss as tangent cuts of the chemical-power
curve), which OSQP solves; both stay below the fits, so it is a (looser)
lower bound too.

The optimum is a lower bound of the plant's on/off problem with continuous
APU power where the fits are under-estimators (see :mod:`ems.powertrains.fits`);
:mod:`ems.convex.resimulate` turns it into a real plant trajectory.
"""

from __future__ import annotations

import time

import numpy as np

from ems.errors import EmsInputError

FUEL_MODELS = ("hull", "quadratic")
BATTERY_MODELS = ("cone", "cuts")
SOLVERS = ("CLARABEL", "OSQP")

#: OSQP settings for the full-cycle QP (ADMM needs many iterations on this nearly linear,
#: long-horizon problem; benchmarks/RESULTS.md). On the shipped QSS maps the genset's
#: quadratic fuel fit is 11 times flatter than on the old parametric fits (c2 1.2e-7
#: against 1.3e-6 1/W), closer to an LP: ECE-15 takes 41 000 iterations (11 000 on the fits).
_OSQP_OPTIONS = {"eps_abs": 1e-4, "eps_rel": 1e-4, "polishing": True, "adaptive_rho_interval": 25,
                 "max_iter": 80000}

# The model, its solution and the checks of a re-solve are shared with the direct
# Clarabel form (ems.convex.direct), which this module offers as a backend: they live
# below both, in ems.convex.model, and stay importable from here.
from ems.convex.model import (CLARABEL_OPTIONS, KW_PER_W as _KW, MJ_PER_J as _MJ,  # noqa: F401
                              ConvexModel, ConvexSolution, convexify, solve_inputs)


def _chemical_from_terminal(p_w, a):
    return (1.0 - np.sqrt(np.maximum(1.0 - 4.0 * a * p_w, 0.0))) / (2.0 * a)


class ConvexProgram:
    """The full-cycle program of a :class:`ConvexModel`, compiled once.

    Parameters
    ----------
    model : ConvexModel
    final : {"fixed", "free"}
        ``fixed``: E_N equals a parameter (charge sustaining by default);
        ``free``: any final energy in the window.
    fuel_model : {"hull", "quadratic"}
    battery_model : {"cone", "cuts"}
    n_cuts : int
        Tangent cuts of the battery curve for ``battery_model="cuts"``.
    ageing_weight : float
        w > 0 adds w x the battery ageing's equivalent fuel, under-estimated
        so that the optimum stays a lower bound: an epigraph variable A_k >=
        a_i (P_dis + P_chg) / U_oc,max + b_i over the pieces of
        :func:`ems.ageing.battery_life_rate_hull` (|I| >= |P_ch| / U_oc,max);
        linear constraints, so the QP form keeps them.
    """

    def __init__(self, model: ConvexModel, *, final: str = "fixed", fuel_model: str = "hull",
                 battery_model: str = "cone", n_cuts: int = 12, ageing_weight: float = 0.0):
        import cvxpy as cp

        if final not in ("fixed", "free"):
            raise EmsInputError(f"final must be 'fixed' or 'free', got {final!r}",
                                parameter="final")
        if fuel_model not in FUEL_MODELS:
            raise EmsInputError(f"fuel_model must be one of {', '.join(FUEL_MODELS)}, got "
                                f"{fuel_model!r}", parameter="fuel_model")
        if battery_model not in BATTERY_MODELS:
            raise EmsInputError(f"battery_model must be one of {', '.join(BATTERY_MODELS)}, "
                                f"got {battery_model!r}", parameter="battery_model")
        t0 = time.perf_counter()
        self.model, self.final = model, final
        self.fuel_model, self.battery_model = fuel_model, battery_model
        plant, f, b = model.plant, model.fuel, model.battery
        dt = np.asarray(plant.demand.dt_s, float)
        n = dt.size
        self.dt_s = dt
        self.bus = cp.Parameter(n, name="bus_power_kw")
        self.e0 = cp.Parameter(name="initial_energy_mj")
        self.ef = cp.Parameter(name="final_energy_mj")
        self.p_apu = cp.Variable(n, name="apu_power_kw")
        # Chemical power as discharge minus charge, both >= 0 (one of them is
        # zero at the optimum: the split only ever adds loss).
        self.p_dis = cp.Variable(n, nonneg=True, name="discharge_power_kw")
        self.p_chg = cp.Variable(n, nonneg=True, name="charge_power_kw")
        self.p_ch = self.p_dis - self.p_chg
        self.e = cp.Variable(n + 1, name="energy_mj")
        p_b = self.bus - f.bus_efficiency * self.p_apu
        cons = [self.p_apu >= f.min_power_w * _KW, self.p_apu <= f.max_power_w * _KW,
                self.p_dis <= b.max_discharge_power_w * _KW,
                self.p_chg <= b.max_charge_power_w * _KW,
                self.e >= b.energy_min_j * _MJ, self.e <= b.energy_max_j * _MJ,
                self.e[0] == self.e0]
        self.dynamics = self.e[1:] == self.e[:-1] - cp.multiply(dt * _KW, self.p_ch)
        cons.append(self.dynamics)
        if final == "fixed":
            cons.append(self.e[n] == self.ef)
        a_d = b.loss_discharge_per_w / _KW
        a_c = b.loss_charge_per_w / _KW
        if battery_model == "cone":
            # w = P_ch - P_b >= a_d d^2 + a_c q^2 (d, q: discharge and charge
            # power) as one rotated cone per step:
            # ||(2 sqrt(a_d) d, 2 sqrt(a_c) q, w - 1)|| <= w + 1.
            w = self.p_ch - p_b
            cons.append(cp.SOC(w + 1, cp.vstack([2 * np.sqrt(a_d) * self.p_dis,
                                                 2 * np.sqrt(a_c) * self.p_chg, w - 1]), axis=0))
        else:
            # Tangents of P_ch = h(P_b), the fitted battery's chemical power
            # (convex and increasing): a polyhedral outer approximation.
            p_top = 0.999 / (4 * a_d)
            grid = np.linspace(-b.max_charge_power_w * _KW * 1.2, min(
                b.max_discharge_power_w * _KW, p_top), n_cuts)
            for p in grid:
                a = a_d if p >= 0 else a_c
                h = _chemical_from_terminal(p, a)
                slope = 1.0 / np.sqrt(max(1.0 - 4.0 * a * p, 1e-9))
                cons.append(self.p_ch >= h + slope * (p_b - p))
        if fuel_model == "hull":
            self.fuel_kw = cp.Variable(n, name="fuel_power_kw")
            for s, icpt in zip(f.slopes, f.intercepts_w * _KW):
                cons.append(self.fuel_kw >= s * self.p_apu + icpt)
            objective = cp.Minimize(dt @ self.fuel_kw * 1e-3)
        else:
            c0, c1, c2 = f.quadratic
            quad = c0 * _KW + c1 * self.p_apu + (c2 / _KW) * cp.square(self.p_apu)
            self.fuel_kw = quad
            objective = cp.Minimize(dt @ quad * 1e-3)
        self.ageing_mj_per_life = 0.0
        if ageing_weight > 0.0:
            from ems.ageing import ageing_fuel_kg_per_life, battery_life_rate_hull
            v = plant.vehicle
            slopes, intercepts = battery_life_rate_hull(v.battery)
            u_max = float(np.max(v.battery.ocv_v))  # |I| >= |P_ch| / U_max at every SOC
            # life rate [1/s] and the objective's MJ of fuel energy per unit of life
            self.life_rate = cp.Variable(n, nonneg=True, name="life_rate_per_s")
            for a, b0 in zip(slopes, intercepts):
                cons.append(self.life_rate >= a * (self.p_dis + self.p_chg) / (_KW * u_max) + b0)
            self.ageing_mj_per_life = (ageing_weight * ageing_fuel_kg_per_life(v)["battery"]
                                       * f.fuel_lhv_j_per_kg * _MJ)
            objective = cp.Minimize(objective.args[0] + self.ageing_mj_per_life
                                    * (dt @ self.life_rate))
        self.problem = cp.Problem(objective, cons)
        self._compiled = {}
        self.build_time_s = time.perf_counter() - t0
        self._first = True

    def _compile(self, solver):
        import cvxpy as cp
        t0 = time.perf_counter()
        data, chain, inverse = self.problem.get_problem_data(getattr(cp, solver), solver_opts={})
        self._compiled[solver] = (chain, inverse)
        return data, time.perf_counter() - t0

    def solve(self, *, bus_power_w=None, initial_soc=None, final_soc=None,
              solver: str = "CLARABEL", warm_start: bool = True) -> ConvexSolution:
        """Solve with new parameter values (the compiled problem is reused).

        Parameters
        ----------
        bus_power_w : ndarray (N,), optional
            DC-bus demand [W]; default the plant's.
        initial_soc : float, optional
            Default: the vehicle's.
        final_soc : float, optional
            Target for ``final="fixed"``; default the initial SOC.
        solver : {"CLARABEL", "OSQP"}
            OSQP needs the QP form (``fuel_model="quadratic"``,
            ``battery_model="cuts"``).
        """
        import cvxpy as cp

        if solver not in SOLVERS:
            raise EmsInputError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}",
                                parameter="solver")
        if solver == "OSQP" and (self.fuel_model, self.battery_model) != ("quadratic", "cuts"):
            raise EmsInputError("OSQP solves quadratic programs only: use "
                                "fuel_model='quadratic' and battery_model='cuts'",
                                parameter="solver")
        plant, b = self.model.plant, self.model.battery
        bus, soc0, socf = solve_inputs(plant, b, self.dt_s, bus_power_w, initial_soc, final_soc)
        t0 = time.perf_counter()
        self.bus.value = bus * _KW
        self.e0.value = float(b.energy_j(soc0)) * _MJ
        self.ef.value = float(b.energy_j(socf)) * _MJ
        build = 0.0
        if solver not in self._compiled:
            data, build = self._compile(solver)
            if self._first:
                build += self.build_time_s
                self._first = False
        else:
            data, chain, inverse = self.problem.get_problem_data(getattr(cp, solver),
                                                                 solver_opts={})
            self._compiled[solver] = (chain, inverse)
        chain, inverse = self._compiled[solver]
        raw = chain.solve_via_data(self.problem, data, warm_start, False,
                                   dict(_OSQP_OPTIONS) if solver == "OSQP" else
                                   dict(CLARABEL_OPTIONS))
        self.problem.unpack_results(raw, chain, inverse)
        elapsed = time.perf_counter() - t0
        cert = self._certificate(raw, solver)
        if self.problem.status not in ("optimal", "optimal_inaccurate"):
            raise EmsInputError(f"the convex program is {self.problem.status} ({solver}): the "
                                "cycle cannot be driven within the battery and APU limits "
                                f"from SOC {soc0} to {socf}", parameter="final_soc")
        return self._solution(cert, build, elapsed - build)

    def _certificate(self, raw, solver):
        status = self.problem.status
        out = {"solver": solver, "status": status,
               "iterations": int(self.problem.solver_stats.num_iters or 0),
               "solver_time_s": float(self.problem.solver_stats.solve_time or 0.0)}
        if solver == "CLARABEL":
            primal, dual = float(raw.obj_val), float(raw.obj_val_dual)
            out.update(primal_objective_mj=primal, dual_objective_mj=dual,
                       duality_gap=abs(primal - dual) / max(1.0, abs(primal)),
                       primal_residual=float(raw.r_prim), dual_residual=float(raw.r_dual))
        else:
            info = raw.info
            out.update(primal_objective_mj=float(info.obj_val),
                       primal_residual=float(info.prim_res), dual_residual=float(info.dual_res),
                       duality_gap=float(getattr(info, "rel_duality_gap", np.nan)))
        return out

    def _solution(self, cert, build, solve) -> ConvexSolution:
        f, b = self.model.fuel, self.model.battery
        p_apu = np.asarray(self.p_apu.value, float) / _KW
        p_ch = np.asarray(self.p_ch.value, float) / _KW
        energy = np.asarray(self.e.value, float) / _MJ
        bus = self.bus.value / _KW
        fuel_w = np.asarray(self.fuel_kw.value, float) / _KW
        fuel_j = float(np.dot(self.dt_s, fuel_w))
        dual = self.dynamics.dual_value
        # d(objective in MJ)/d(E_k in MJ): the constraint is written
        # E_{k+1} - E_k + dt P_ch = 0, its multiplier per MJ of energy.
        costate = np.abs(np.asarray(dual, float)) if dual is not None else np.full(p_apu.size,
                                                                                  np.nan)
        ageing_kg = 0.0
        if self.ageing_mj_per_life > 0.0:
            life = float(np.dot(self.dt_s, np.asarray(self.life_rate.value, float)))
            ageing_kg = self.ageing_mj_per_life * life / (f.fuel_lhv_j_per_kg * _MJ)
        return ConvexSolution(fuel_j / f.fuel_lhv_j_per_kg, fuel_j, p_apu, p_ch,
                              bus - f.bus_efficiency * p_apu, energy, b.soc(energy), costate,
                              cert, build, solve, self.model, ageing_kg)


def solve_convex(vehicle, cycle, *, initial_soc=None, final_soc="initial",
                 relaxation="origin_hull", battery_mode="bound", fuel_model="hull",
                 battery_model="cone", solver="CLARABEL", backend="auto",
                 plant=None, ageing_weight=0.0) -> ConvexSolution:
    """Build and solve the full-cycle convex program once.

    ``backend="auto"`` assembles the hull-and-cone program directly for
    Clarabel (:mod:`ems.convex.direct`, no cvxpy compilation: the same
    optimum, a test checks it) and uses cvxpy for the other forms;
    ``"cvxpy"`` always goes through cvxpy.

    Parameters
    ----------
    vehicle : Vehicle, str or path
    cycle : DriveCycle, str or path
    final_soc : "initial", "free" or float
        Charge sustaining, free final energy, or a target SOC.
    relaxation, battery_mode : str
        See :func:`ems.powertrains.fits.fit_fuel` and :func:`~ems.powertrains.fits.fit_battery`.
    fuel_model, battery_model, solver : str
        See :class:`ConvexProgram`.
    ageing_weight : float
        w of fuel + w x battery ageing (:class:`ConvexProgram`); > 0 goes
        through cvxpy. 0: the fuel program as it is.
    """
    from ems.ageing import check_ageing_weight
    ageing_weight = check_ageing_weight(ageing_weight)
    from ems.cycles import DriveCycle, load as load_cycle
    from ems.powertrains.plant import build_plant
    from ems.simulate import resolve_vehicle

    if plant is None:
        vehicle = resolve_vehicle(vehicle)
        cycle = cycle if isinstance(cycle, DriveCycle) else load_cycle(cycle)
        plant = build_plant(vehicle, cycle)
    model = convexify(plant, relaxation=relaxation, battery_mode=battery_mode)
    free = isinstance(final_soc, str) and final_soc == "free"
    if isinstance(final_soc, str) and final_soc not in ("initial", "free"):
        raise EmsInputError(f"final_soc must be 'initial', 'free' or a number, got "
                            f"{final_soc!r}", parameter="final_soc")
    if backend not in ("auto", "cvxpy"):
        raise EmsInputError(f"backend must be 'auto' or 'cvxpy', got {backend!r}",
                            parameter="backend")
    target = None if isinstance(final_soc, str) else float(final_soc)
    if backend == "auto" and ageing_weight == 0.0 and (fuel_model, battery_model, solver) == (
            "hull", "cone", "CLARABEL"):
        from ems.convex.direct import DirectProgram
        program = DirectProgram(model, final="free" if free else "fixed")
        return program.solve(initial_soc=initial_soc, final_soc=target)
    program = ConvexProgram(model, final="free" if free else "fixed", fuel_model=fuel_model,
                            battery_model=battery_model, ageing_weight=ageing_weight)
    return program.solve(initial_soc=initial_soc, final_soc=target, solver=solver)


__all__ = ["BATTERY_MODELS", "ConvexModel", "ConvexProgram", "ConvexSolution", "FUEL_MODELS",
           "SOLVERS", "convexify", "solve_convex"]
