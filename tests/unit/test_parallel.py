"""The parallel (P2) hybrid: preset, plant step, energy balance, supervisors and the DP.

The DP is checked against an independent NumPy recursion written here (it
reads only the plant's candidate table and the battery's parameters, and
shares no code with ems.dp), and against every supervisor at equal final SOC
on NEDC and on generated trips.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ems import cycles
from ems.components.electric_machine import electrical_power_w, machine_point_w
from ems.components.engine import engine_from_qss_torque_csv
from ems.cycles import DriveCycle
from ems.cycles.construct import Operation, trace_from_operations
from ems.dp.parallel import solve_parallel
from ems.kpis import charge_energy_j
from ems.powertrains import parallel as p2
from ems.presets import bundled_data_path, load_vehicle
from ems.simulate import simulate
from ems.simulate_parallel import simulate_parallel
from ems.tuning import tune_parallel_ecms

P2 = load_vehicle("parallel_p2")


@pytest.fixture(scope="module")
def nedc():
    return p2.build_parallel_plant(P2, cycles.load("NEDC"))


def test_preset_reads_the_qss_seminar_maps():
    """The OM 622 map on its own torque axis, the seminar motor and battery.

    Figures from the shipped files' own header lines (ADVISOR FC_CI60: the
    full-load curve peaks at 187.1 N m; the seminar motor "Max power 44.57 Nm
    * 300 rad/s = 13.4 kW"), and the seminar battery's 13 cells: OCV 39 V
    empty, 54.6 V full.
    """
    e = P2.engine
    assert e.limit_torque_nm.max() == pytest.approx(187.0936993)
    assert e.torque_grid_nm[-1] == pytest.approx(183.026445)  # torque axis, not p_me
    assert 300.0 * P2.motor.max_torque_nm(300.0) == pytest.approx(13.4e3, rel=3e-3)
    assert P2.battery.ocv(0.0) == pytest.approx(39.0) and P2.battery.ocv(1.0) == pytest.approx(54.6)
    assert P2.kind == "parallel" and P2.fuel == "gasoline"  # litres of liquid fuel


def test_torque_map_loader_keeps_the_file_values():
    path = bundled_data_path("qss/ce_fuel_map_OM622_diesel_torque.csv")
    rows = [r for r in path.read_text().splitlines() if r and not r.startswith("#")]
    table = np.array([[float(x) for x in r.split(",")] for r in rows[1:]])
    engine = engine_from_qss_torque_csv(path, bundled_data_path("qss/ce_limits_OM622_diesel.csv"),
                                        idle_speed_rad_s=105.0, idle_power_w=0.0,
                                        cutoff_torque_nm=5.0, scaling_factor=2.0)
    np.testing.assert_array_equal(engine.speed_grid_rad_s, table[:, 0])
    np.testing.assert_array_equal(engine.fuel_rate_kg_s, 2.0 * table[:, 1:])


def test_machine_point_kernel_equals_the_vector_function():
    m = P2.motor
    rng = np.random.default_rng(3)
    w = rng.uniform(0, 900, 400)
    t = rng.uniform(-70, 70, 400)
    w[:5] = 0.0
    t[5:10] = 0.0
    power, ok = electrical_power_w(m, w, t)
    for i in range(w.size):
        p, f = machine_point_w(w[i], t[i], m.speed_grid_rad_s, m.torque_grid_nm, m.table, True,
                               m.limit_speed_rad_s, m.limit_torque_nm, m.max_speed_rad_s)
        assert p == pytest.approx(power[i], rel=1e-12, abs=1e-9) and f == ok[i]
    assert not ok.all() and ok.any()  # both sides of the limits are exercised


def test_every_limit_returns_a_code_naming_its_component(nedc):
    d = nedc.demand
    x = nedc.initial_state(0.5)
    k_stand = int(np.flatnonzero(d.speed_mps == 0)[0])
    k_fast = int(np.argmax(d.speed_mps))
    k_acc = int(np.argmax(d.shaft_torque_nm[0] * (d.speed_mps > 3)))
    k_run = int(np.flatnonzero(d.shaft_speed_rad_s[1] > 150.0)[0])
    cases = [((1, 50.0, p2.MODE_ON), k_stand, p2.ENGINE_SPEED_RANGE),  # no slip at rest
             ((2, 500.0, p2.MODE_ON), k_run, p2.ENGINE_TORQUE_LIMIT),
             ((1, 0.0, p2.MODE_OFF), k_fast, p2.MOTOR_SPEED_LIMIT),
             ((5, 0.0, p2.MODE_OFF), k_acc, p2.MOTOR_TORQUE_LIMIT),
             ((7, 0.0, p2.MODE_OFF), k_acc, p2.GEAR_RANGE)]
    for u, k, expected in cases:
        _, _, code = nedc.step(x, u, k)
        assert code == expected, (u, k)
    parts = {p2.ENGINE_SPEED_RANGE: "engine", p2.ENGINE_TORQUE_LIMIT: "engine",
             p2.MOTOR_SPEED_LIMIT: "motor", p2.MOTOR_TORQUE_LIMIT: "motor",
             p2.GEAR_RANGE: "gearbox", 2: "battery"}
    for code, part in parts.items():
        assert p2.CODE_TEXT[code].startswith(part + ":")
    # The battery's own code: electric drive at 0.16 SOC takes it below its 0.15 floor.
    table = nedc.candidates(21)
    ks, gs = np.nonzero((table.code[:, :, 0] == 0) & (table.battery_power_w[:, :, 0] > 8e3))
    _, sig, code = nedc.step(nedc.initial_state(0.152), (gs[0] + 1, 0.0, p2.MODE_OFF), ks[0])
    assert code == 3 and p2.CODE_TEXT[code].startswith("battery:")


@pytest.mark.parametrize("strategy, params", [("p2_rules", {}),
                                               ("p2_ecms", {"equivalence_factor": 2.7})])
def test_energy_balance_closes_every_step(nedc, strategy, params):
    """Fuel and battery against wheels and losses, each loss computed from the parameters.

    * wheel side: F = m (1 + f_rot) a + m g c_r + rho c_d A v^2 / 2 (QSS vehicle
      block), the gearbox input power by the QSS gear box equations with the
      preset's ratios, efficiency and P0;
    * shaft: engine plus motor mechanical power = gearbox input power + the
      rotors' J dw w + the friction brakes;
    * bus: battery terminal power = motor electrical power + auxiliaries;
    * battery: chemical power U_oc I = terminal power + R I^2, with R = c2 / I_0
      of the QSS coefficients (c4 = 0).
    """
    r = simulate_parallel(None, None, strategy, plant=nedc, **params)
    assert r.kpis["feasible"]
    s = r.signals
    d = nedc.demand
    b, t = P2.body, P2.transmission
    v, a = d.speed_mps, d.acceleration_mps2
    force = (b.mass_kg * 1.05 * a + np.where(v > 0, b.mass_kg * 9.81 * 0.013, 0.0)
             + 0.5 * 1.18 * 0.31 * 2.3 * v ** 2)
    w_wheel = v / 0.288
    t_wheel = force * 0.288
    gamma = np.array([3.27, 1.92, 1.26, 0.88, 0.7])[s["gear"].astype(int) - 1] * 3.29
    p0 = np.where(w_wheel > 1.0, 100.0 / np.maximum(w_wheel, 1e-9), 0.0)
    t_in = np.where(t_wheel >= 0, (t_wheel + p0) / (0.98 * gamma), (0.98 * t_wheel + p0) / gamma)
    input_power = t_in * gamma * w_wheel
    np.testing.assert_allclose(s["wheel_power_w"] + s["transmission_loss_w"], input_power,
                               rtol=1e-9, atol=1e-6)
    assert t.efficiency == 0.98 and t.idle_loss_w == 100.0
    mech = s["engine_speed_rad_s"] * s["engine_torque_nm"] + \
        s["motor_speed_rad_s"] * s["motor_torque_nm"]
    # The clutch slips below idle speed (launch): T_e (w_idle - w_in).
    slip = s["engine_torque_nm"] * np.where(s["engine_on"] > 0.5,
                                            np.maximum(105.0 - s["motor_speed_rad_s"], 0.0), 0.0)
    np.testing.assert_allclose(s["clutch_slip_w"], slip, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(mech, input_power + s["rotor_kinetic_w"] + s["friction_brake_w"]
                               + slip, rtol=1e-9, atol=1e-6)
    assert np.all(s["friction_brake_w"] >= -1e-9)
    np.testing.assert_allclose(s["battery_power_w"], s["motor_power_w"] + s["auxiliary_power_w"],
                               rtol=1e-12, atol=1e-9)
    current = s["battery_current_a"]
    resistance = 0.013 / 10.0
    np.testing.assert_allclose(s["battery_ocv_v"] * current,
                               s["battery_power_w"] + resistance * current ** 2,
                               rtol=1e-9, atol=1e-6)
    # The SOC follows the charge drawn: Q = 10 A h.
    np.testing.assert_allclose(np.diff(r.soc), -current * d.dt_s / 36000.0, rtol=1e-9,
                               atol=1e-15)


def test_ecms_decision_is_the_argmin_over_every_candidate(nedc):
    """The compiled decision against a brute-force search through the plant's own step."""
    s_eq = 2.7
    r = simulate_parallel(None, None, "p2_ecms", plant=nedc, equivalence_factor=s_eq)
    state = r.state
    table = nedc.candidates(21)
    for k in (30, 60, 200, 400, 700, 900, 1000):
        best, best_u = np.inf, None
        for g in range(nedc.n_gears):
            for j in range(21):
                u = (g + 1, table.engine_torque_nm[k, g, j], table.mode[k, g, j])
                _, sig, code = nedc.step(state[k], u, k)
                if code:
                    continue
                cost = sig["fuel_power_w"] + s_eq * sig["battery_ocv_v"] * sig["battery_current_a"]
                if cost < best:
                    best, best_u = cost, u
        assert r.signals["gear"][k] == best_u[0], k
        assert r.signals["engine_torque_nm"][k] == pytest.approx(
            best_u[1] if best_u[2] == p2.MODE_ON else 0.0), k


def test_simulate_dispatches_the_parallel_kind():
    r = simulate("parallel_p2", "ECE15")
    assert r.strategy == "p2_rules" and "engine_torque_nm" in r.signals
    assert r.kpis["fuel_l_per_100km"] > 0


# ------------------------------------------------------------------- DP
def _reference_free_final(plant, grid, levels):
    """Independent NumPy backward recursion, free final SOC: V_N = 0, plain grid interpolation.

    All (gear, level) candidates of the table; battery by the QSS equations
    written here (I = (U_oc - sqrt(U_oc^2 - 4 R P)) / (2 R), limits 300 A and
    the SOC window); V_{k+1} linear on the grid, a cell touching inf is inf.
    """
    b = plant.vehicle.battery
    table = plant.candidates(levels)
    ok = table.code == 0
    n = plant.demand.n_steps
    nx = grid.size
    g0, dx = grid[0], grid[1] - grid[0]
    ocv = 39.0 + 15.6 * grid
    r = 0.013 / 10.0
    v = np.zeros(nx)
    lhv = plant.vehicle.engine.fuel_lhv_j_per_kg
    for k in range(n - 1, -1, -1):
        p = table.battery_power_w[k][ok[k]]
        f = table.fuel_power_w[k][ok[k]] * plant.demand.dt_s[k] / lhv
        e = ocv[:, None]
        disc = e * e - 4 * r * p[None, :]
        with np.errstate(invalid="ignore"):
            i = (e - np.sqrt(np.maximum(disc, 0))) / (2 * r)
        xn = grid[:, None] - i * plant.demand.dt_s[k] / (3600.0 * b.capacity_ah)
        feasible = (disc >= 0) & (np.abs(i) <= 300.0) & (xn >= grid[0] - 1e-12) & \
            (xn <= grid[-1] + 1e-12)
        f_cell = (np.clip(xn, grid[0], grid[-1]) - g0) / dx
        c = np.clip(f_cell.astype(int), 0, nx - 2)
        w = f_cell - c
        left, right = v[c], v[c + 1]
        with np.errstate(invalid="ignore"):
            ctg = np.where(np.isfinite(left) & np.isfinite(right), left + w * (right - left),
                           np.inf)
        # A landing on a node (a standstill step) takes the node's value, whichever
        # side of it the rounding puts the cell.
        node = np.rint(f_cell).astype(int)
        on_node = np.abs(f_cell - node) < 1e-9
        ctg = np.where(on_node, v[np.clip(node, 0, nx - 1)], ctg)
        v = np.min(np.where(feasible, f[None, :] + ctg, np.inf), axis=1)
    return v


def test_dp_equals_an_independent_numpy_recursion():
    """Free final SOC on the first 250 s of NEDC (ECE-15 and a start), 81 SOC points, 7 levels.

    With the final SOC free both recursions are the same arithmetic where no
    trajectory reaches an infeasible node: equal to 1e-9 relative from SOC
    0.68 to 0.92 (the trajectories from there stay clear of the 0.15 floor
    and the 0.95 top). The kernel keeps only engine-off in its best gear and
    the engine-on candidates below its battery power; the reference keeps all,
    so the equality also checks that pruning. Towards the floor the plain
    grid loses a cell per step at every node whose landing cell touches an
    infeasible one (the SOC moves up to 0.8 cell per step on this 81-point
    grid), while the kernel's boundary lines keep the exact costs: there it
    may only be lower, never higher.
    """
    plant = p2.build_parallel_plant(P2, cycles.load("NEDC").slice(0, 250))
    sol_grid = np.linspace(P2.battery.soc_min, P2.battery.soc_max, 81)
    from ems.dp.parallel import build_parallel_problem
    from ems.dp.solver import backward
    problem = build_parallel_problem(plant, nx=81, levels=7).problem
    np.testing.assert_allclose(problem.soc_grid, sol_grid)
    window = (P2.battery.soc_min, P2.battery.soc_max)
    v_kernel = backward(problem, window)[0]
    v_ref = _reference_free_final(plant, sol_grid, 7)
    # The Pareto-pruned problem (solve_parallel's default) gives the same values.
    pruned = build_parallel_problem(plant, nx=81, levels=7, prune=True).problem
    assert pruned.shape[2] < problem.shape[2]
    np.testing.assert_allclose(backward(pruned, window)[0], v_kernel, rtol=1e-12, atol=1e-15)
    middle = (sol_grid > 0.68) & (sol_grid < 0.92)
    assert np.all(np.isfinite(v_ref[middle]))
    np.testing.assert_allclose(v_kernel[middle], v_ref[middle], rtol=1e-9, atol=1e-12)  # 1 ng
    finite = np.isfinite(v_ref)
    assert np.all(v_kernel[finite] <= v_ref[finite] * (1 + 1e-9) + 1e-12)
    # The reference can fail: one level less is another problem.
    assert not np.allclose(_reference_free_final(plant, sol_grid, 5)[middle], v_ref[middle],
                           rtol=1e-6)


def _dp_not_above(plant, result, nx=401):
    """DP at the strategy's final SOC: its re-simulated fuel is not above the strategy's.

    The DP's final SOC lies within one grid spacing of the strategy's; the
    charge difference is priced generously, at 25 % fuel-to-battery
    efficiency (the engine's best is 36 %, the motor's 92 %).
    """
    target = result.kpis["final_soc"]
    sol = solve_parallel(None, plant=plant, nx=nx, final_soc=target,
                         initial_soc=result.kpis["initial_soc"])
    assert sol.kpis["feasible"], sol.kpis["first_infeasible"]
    extra_j = charge_energy_j(P2.battery, target, sol.kpis["final_soc"])
    slack_kg = abs(extra_j) / (0.25 * P2.engine.fuel_lhv_j_per_kg)
    assert sol.kpis["fuel_kg"] <= result.kpis["fuel_kg"] + slack_kg + 1e-9, \
        (result.strategy, sol.kpis["fuel_kg"], result.kpis["fuel_kg"], slack_kg)
    return sol


STRATEGIES = [("p2_rules", {}), ("p2_ecms", {"equivalence_factor": 2.7}),
              ("p2_aecms", {}), ("p2_rules", {"lps_torque_nm": 0.0, "electric_speed_mps": 12.0})]


def test_dp_is_not_above_any_strategy_on_nedc(nedc):
    for name, params in STRATEGIES:
        r = simulate_parallel(None, None, name, plant=nedc, **params)
        assert r.kpis["feasible"], (name, r.kpis["first_infeasible"])
        _dp_not_above(nedc, r)


@st.composite
def trips(draw):
    """Generated trips of 3-5 legs at 10-80 km/h."""
    ops, speed = [], 0.0
    for _ in range(draw(st.integers(3, 5))):
        target = draw(st.floats(3.0, 22.0))
        ops.append(Operation("accelerate", abs(target - speed) / draw(st.floats(0.3, 0.9)) + 1,
                             target))
        ops.append(Operation("steady", draw(st.floats(10.0, 50.0)), target))
        speed = target
    ops.append(Operation("decelerate", speed / 0.9 + 1, 0.0))
    t, v, _ = trace_from_operations(ops)
    return DriveCycle("trip", t, v)


@settings(max_examples=5, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(cycle=trips(), soc0=st.floats(0.35, 0.7))
def test_dp_is_not_above_any_strategy_on_generated_trips(cycle, soc0):
    plant = p2.build_parallel_plant(P2, cycle)
    for name, params in STRATEGIES:
        r = simulate_parallel(None, None, name, plant=plant, initial_soc=soc0, **params)
        if r.kpis["feasible"]:
            _dp_not_above(plant, r, nx=201)


def test_pareto_pruning_keeps_the_charge_sustaining_bound(nedc):
    from ems.dp.parallel import build_parallel_problem
    from ems.dp.solver import backward
    window = (0.5 - 8e-4, 0.5 + 8e-4)
    full, pruned = (build_parallel_problem(nedc, nx=401, prune=p).problem for p in (False, True))
    assert pruned.shape[2] < 0.6 * full.shape[2]
    a, b = backward(full, window)[0], backward(pruned, window)[0]
    assert np.array_equal(np.isfinite(a), np.isfinite(b))
    finite = np.isfinite(a)
    np.testing.assert_allclose(b[finite], a[finite], rtol=1e-12)


def test_dp_trajectory_is_real_and_close_to_its_bound(nedc):
    """The forward pass replayed through the plant meets the window; bound and run within 0.5 %."""
    sol = solve_parallel(None, plant=nedc, nx=401)
    assert sol.kpis["feasible"]
    lo, hi = sol.final_window
    assert lo - 1e-9 <= sol.kpis["final_soc"] <= hi + 1e-9
    assert sol.kpis["fuel_kg"] == pytest.approx(sol.bound_kg, rel=5e-3)
    np.testing.assert_array_equal(sol.result.signals["gear"], sol.controls[:, 0])


def test_tuned_ecms_ends_charge_sustaining(nedc):
    out = tune_parallel_ecms(nedc)
    assert abs(out["final_soc"] - 0.5) < 2e-3
    assert 1.0 < out["equivalence_factor"] < 6.0


def test_start_cost_lowers_the_number_of_starts(nedc):
    free = solve_parallel(None, plant=nedc, nx=201)
    costly = solve_parallel(None, plant=nedc, nx=201, start_cost_kg=2e-3)
    assert costly.kpis["feasible"]
    assert costly.kpis["engine_starts"] < free.kpis["engine_starts"]


def test_bench_and_dp_front_ends_hand_the_kind_over():
    """ems bench's run_pair and ems dp's solve_bound take a P2 vehicle to its own DP."""
    from ems.bench import DEFAULT_STRATEGIES, run_pair
    from ems.dp.gap import solve_bound
    from ems.dp.parallel import ParallelDPSolution
    rows = run_pair("parallel_p2", "ECE15", DEFAULT_STRATEGIES, nx=201)
    names = [r["label"].split(" ")[0] for r in rows]
    assert names == ["p2_ecms", "p2_aecms", "p2_rules", "DP", "convex"]
    assert all(r["status"].startswith("ok") for r in rows), [r["status"] for r in rows]
    assert all(r["unit"] == "L/100km" for r in rows)
    for r in rows[:3]:
        # Not below the DP beyond its grid error at this coarse grid.
        assert r["gap_percent"] > -0.5, r
    assert rows[2]["gap_percent"] > rows[0]["gap_percent"]  # the rules are further away
    sol = solve_bound("parallel_p2", cycles.load("ECE15"), nx=201)
    assert isinstance(sol, ParallelDPSolution) and sol.grid[0] == 201


def test_soc_correction_prices_charge_at_the_engines_best_efficiency():
    from ems.kpis import best_apu_efficiency, soc_correction
    eff = best_apu_efficiency(P2)
    # The map's own best point, read from its table: w T / (fuel rate x LHV) within full load.
    e = P2.engine
    w, t = np.meshgrid(e.speed_grid_rad_s, e.torque_grid_nm, indexing="ij")
    inside = (t <= np.interp(w, e.limit_speed_rad_s, e.limit_torque_nm) + 1e-9) & (t > 5.0)
    best = np.max(np.where(inside, w * t / (e.fuel_rate_kg_s * e.fuel_lhv_j_per_kg), 0.0))
    assert eff == pytest.approx(best, rel=1e-9) and 0.3 < eff < 0.45
    r = simulate("parallel_p2", "ECE15", "p2_ecms", equivalence_factor=2.0)
    k = r.kpis
    assert k["final_soc"] < k["initial_soc"]
    expected = (charge_energy_j(P2.battery, k["final_soc"], k["initial_soc"]) / eff
                / P2.engine.fuel_lhv_j_per_kg / P2.engine.fuel_density_kg_per_l
                / (k["distance_km"] / 100))
    assert soc_correction(P2, k) == pytest.approx(expected, rel=1e-12) and expected > 0
