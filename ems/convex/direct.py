"""The full-cycle conic program assembled directly for Clarabel (no cvxpy compilation).

The same program as :class:`ems.convex.program.ConvexProgram` with
``fuel_model="hull"``, ``battery_model="cone"`` (same variables, units and
constraints), written straight into Clarabel's standard form

    minimise q'z  subject to  A z + s = b,  s in K,

K = zero cone (initial energy, dynamics, final energy) x non-negative cone
(bounds, hull pieces) x N second-order cones of dimension 4 (the loss). The
sparse matrix A depends on the plant and the fits only; the demand and the
initial and final energies enter b alone, so a re-solve rebuilds b
(microseconds) and no matrix. cvxpy spends most of the first solve compiling
this structure (benchmarks/RESULTS.md); a test checks both give the same
optimum.
"""

from __future__ import annotations

import time

import numpy as np

from ems.convex.model import (CLARABEL_OPTIONS, KW_PER_W as _KW, MJ_PER_J as _MJ, ConvexModel,
                              ConvexSolution, solve_inputs)
from ems.errors import EmsInputError


class DirectProgram:
    """The hull-and-cone program of ``model`` in Clarabel's form, assembled once.

    Parameters
    ----------
    model : ConvexModel
    final : {"fixed", "free"}
    """

    def __init__(self, model: ConvexModel, *, final: str = "fixed"):
        from scipy import sparse

        if final not in ("fixed", "free"):
            raise EmsInputError(f"final must be 'fixed' or 'free', got {final!r}",
                                parameter="final")
        t0 = time.perf_counter()
        self.model, self.final = model, final
        plant, f, b = model.plant, model.fuel, model.battery
        dt = np.asarray(plant.demand.dt_s, float)
        n = dt.size
        self.n, self.dt_s = n, dt
        iu, idis, ichg, ifu, ie = (np.arange(n), n + np.arange(n), 2 * n + np.arange(n),
                                   3 * n + np.arange(n), 4 * n + np.arange(n + 1))
        self.index = (iu, idis, ichg, ifu, ie)
        nz = 5 * n + 1
        rows, cols, vals = [], [], []
        row = 0

        def add(r, c, v):
            rows.append(np.asarray(r, int).ravel())
            cols.append(np.asarray(c, int).ravel())
            vals.append(np.broadcast_to(np.asarray(v, float), np.shape(r)).ravel())

        # Zero cone: E_0 = E0; E_{k+1} - E_k + dt (P_dis - P_chg) = 0; E_N = Ef.
        add([row], [ie[0]], 1.0)
        self._row_e0 = row
        row += 1
        r = row + np.arange(n)
        add(r, ie[1:], 1.0)
        add(r, ie[:-1], -1.0)
        add(r, idis, dt * _KW)
        add(r, ichg, -dt * _KW)
        self._rows_dyn = r
        row += n
        if final == "fixed":
            add([row], [ie[n]], 1.0)
            self._row_ef = row
            row += 1
        n_zero = row
        # Non-negative cone (A z <= b): variable bounds, then the hull pieces.
        bounds = []

        def upper(idx, value):
            nonlocal row
            r = row + np.arange(idx.size)
            add(r, idx, 1.0)
            bounds.append(np.full(idx.size, value))
            row += idx.size

        def lower(idx, value):
            nonlocal row
            r = row + np.arange(idx.size)
            add(r, idx, -1.0)
            bounds.append(np.full(idx.size, -value))
            row += idx.size

        upper(iu, f.max_power_w * _KW)
        lower(iu, f.min_power_w * _KW)
        upper(idis, b.max_discharge_power_w * _KW)
        lower(idis, 0.0)
        upper(ichg, b.max_charge_power_w * _KW)
        lower(ichg, 0.0)
        upper(ie, b.energy_max_j * _MJ)
        lower(ie, b.energy_min_j * _MJ)
        for s, icpt in zip(f.slopes, f.intercepts_w * _KW):
            # s u - F <= -intercept
            r = row + np.arange(n)
            add(r, iu, s)
            add(r, ifu, -1.0)
            bounds.append(np.full(n, -icpt))
            row += n
        n_nonneg = row - n_zero
        # Second-order cones, 4 rows per step: s = b - A z =
        # (w + 1, 2 sqrt(a_d) P_dis, 2 sqrt(a_c) P_chg, w - 1), w = P_dis - P_chg + eta u - bus.
        eta = f.bus_efficiency
        a_d = b.loss_discharge_per_w / _KW
        a_c = b.loss_charge_per_w / _KW
        base = row + 4 * np.arange(n)
        for offset in (0, 3):
            add(base + offset, idis, -1.0)
            add(base + offset, ichg, 1.0)
            add(base + offset, iu, -eta)
        add(base + 1, idis, -2.0 * np.sqrt(a_d))
        add(base + 2, ichg, -2.0 * np.sqrt(a_c))
        self._soc_base = base
        row += 4 * n
        self.A = sparse.csc_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                           np.concatenate(cols))),
                                   shape=(row, nz))
        self.P = sparse.csc_matrix((nz, nz))
        self.q = np.zeros(nz)
        self.q[ifu] = dt * 1e-3  # fuel energy [MJ]
        self._b_nonneg = np.concatenate(bounds)
        self._dims = (n_zero, n_nonneg)
        self.build_time_s = time.perf_counter() - t0

    def _b(self, bus_kw, e0, ef):
        b = np.zeros(self.A.shape[0])
        b[self._row_e0] = e0
        if self.final == "fixed":
            b[self._row_ef] = ef
        n_zero, n_nonneg = self._dims
        b[n_zero:n_zero + n_nonneg] = self._b_nonneg
        b[self._soc_base] = 1.0 - bus_kw
        b[self._soc_base + 3] = -bus_kw - 1.0
        return b

    def solve(self, *, bus_power_w=None, initial_soc=None, final_soc=None) -> ConvexSolution:
        """Solve with new demand / initial / final SOC (only b is rebuilt)."""
        import clarabel

        plant, f, bat = self.model.plant, self.model.fuel, self.model.battery
        bus, soc0, socf = solve_inputs(plant, bat, self.dt_s, bus_power_w, initial_soc,
                                       final_soc)
        t0 = time.perf_counter()
        b = self._b(bus * _KW, float(bat.energy_j(soc0)) * _MJ, float(bat.energy_j(socf)) * _MJ)
        n_zero, n_nonneg = self._dims
        cones = [clarabel.ZeroConeT(n_zero), clarabel.NonnegativeConeT(n_nonneg)] + \
            [clarabel.SecondOrderConeT(4)] * self.n
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        for key, value in CLARABEL_OPTIONS.items():
            setattr(settings, key, value)
        solver = clarabel.DefaultSolver(self.P, self.q, self.A, b, cones, settings)
        sol = solver.solve()
        elapsed = time.perf_counter() - t0
        status = str(sol.status)
        if status not in ("Solved", "AlmostSolved"):
            raise EmsInputError(f"the convex program is {status} (Clarabel): the cycle cannot be "
                                "driven within the battery and APU limits from SOC "
                                f"{soc0} to {socf}", parameter="final_soc")
        z = np.asarray(sol.x)
        iu, idis, ichg, ifu, ie = self.index
        primal, dual = float(sol.obj_val), float(sol.obj_val_dual)
        cert = {"solver": "CLARABEL (direct)", "status": "optimal" if status == "Solved"
                else "optimal_inaccurate", "iterations": int(sol.iterations),
                "solver_time_s": float(sol.solve_time), "primal_objective_mj": primal,
                "dual_objective_mj": dual,
                "duality_gap": abs(primal - dual) / max(1.0, abs(primal)),
                "primal_residual": float(sol.r_prim), "dual_residual": float(sol.r_dual)}
        p_apu = z[iu] / _KW
        p_ch = (z[idis] - z[ichg]) / _KW
        energy = z[ie] / _MJ
        fuel_j = float(np.dot(self.dt_s, z[ifu])) / _KW
        costate = np.abs(np.asarray(sol.z)[self._rows_dyn])
        build = self.build_time_s
        self.build_time_s = 0.0
        return ConvexSolution(fuel_j / f.fuel_lhv_j_per_kg, fuel_j, p_apu, p_ch,
                              bus - f.bus_efficiency * p_apu, energy, bat.soc(energy), costate,
                              cert, build, elapsed, self.model)


__all__ = ["DirectProgram"]
