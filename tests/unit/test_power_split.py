"""The power-split (THS) hybrid: planetary kinematics, plant step, energy balance, supervisors, DP.

Hand calculations use the preset's numbers written here (30/78 teeth, MG2
reduction 3.118, final drive 3.476 at 98 %, the machines' loss coefficients,
0.3 ohm and 6.5 A h), not the code's, so a value mis-read or mis-used shows.
The DP is checked against an independent NumPy recursion written here (it
reads only the plant's candidate table and the battery's parameters and shares
no code with ems.dp), and against every supervisor at equal final SOC on NEDC
and on generated trips.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ems import cycles
from ems.components.planetary import (PowerSplitGear, carrier_speed_rad_s, ring_torque_nm,
                                      sun_speed_rad_s, sun_torque_nm)
from ems.cycles import DriveCycle
from ems.cycles.construct import Operation, trace_from_operations
from ems.dp.power_split import build_power_split_problem, solve_power_split
from ems.errors import EmsInputError
from ems.kpis import charge_energy_j
from ems.powertrains import power_split as ps
from ems.presets import load_vehicle, preset_data, vehicle_from_dict
from ems.simulate import simulate
from ems.simulate_power_split import simulate_power_split
from ems.tuning import tune_power_split_ecms

PS = load_vehicle("power_split")
ZS, ZR, K2, FD, ETA_FD = 30.0, 78.0, 3.118, 3.476, 0.98
MG2_LOSS = (100.0, 0.3, 1.0e-4, 0.12)
MG1_LOSS = (50.0, 0.2, 5.0e-5, 0.6)


def loss_w(c, w, t):
    """Loss model c0 + c1 |w| + c2 w^2 + c3 T^2 of the preset (0 at rest with no torque)."""
    w = np.abs(w)
    return np.where((w == 0) & (t == 0), 0.0, c[0] + c[1] * w + c[2] * w ** 2 + c[3] * t ** 2)


@pytest.fixture(scope="module")
def nedc():
    return ps.build_power_split_plant(PS, cycles.load("NEDC"))


# ------------------------------------------------------------ planetary set
def test_willis_kinematics_and_torque_balance_by_hand():
    """Carrier 200 rad/s, ring 100 rad/s: sun (200 x 108 - 100 x 78) / 30 = 460 rad/s.

    100 N m on the carrier: the sun's machine holds -100 x 30 / 108 = -27.78 N m, the
    ring receives 100 x 78 / 108 = 72.22 N m, and the power balances:
    100 x 200 - 27.78 x 460 = 72.22 x 100.
    """
    assert sun_speed_rad_s(200.0, 100.0, ZS, ZR) == pytest.approx(460.0, rel=1e-12)
    assert carrier_speed_rad_s(460.0, 100.0, ZS, ZR) == pytest.approx(200.0, rel=1e-12)
    assert sun_torque_nm(100.0, ZS, ZR) == pytest.approx(-2777.7777777 / 100, rel=1e-9)
    assert ring_torque_nm(100.0, ZS, ZR) == pytest.approx(7222.2222222 / 100, rel=1e-9)
    assert 100 * 200 + sun_torque_nm(100.0, ZS, ZR) * 460 == pytest.approx(
        ring_torque_nm(100.0, ZS, ZR) * 100, rel=1e-12)
    # The ring held: the sun turns 3.6 times the carrier (the P610's "3.6:1").
    assert PowerSplitGear(30, 78).carrier_to_sun_ratio == pytest.approx(3.6)
    # Engine stopped, car moving: MG1 turns backward at 2.6 times the ring.
    assert sun_speed_rad_s(0.0, 100.0, ZS, ZR) == pytest.approx(-260.0)


def test_plant_step_by_hand(nedc):
    """One engine-on step of NEDC against the hand calculation of every shaft."""
    d = nedc.demand
    k = int(np.argmax(d.speed_mps > 25.0))  # on the extra-urban part, accelerating or steady
    w_e, t_e = 250.0, 90.0
    _, sig, code = nedc.step(nedc.initial_state(0.6), (ps.MODE_ON, w_e, t_e), k)
    assert code == 0
    w_r = d.speed_mps[k] / 0.317 * FD
    assert sig["ring_speed_rad_s"] == pytest.approx(w_r, rel=1e-12)
    assert sig["mg1_speed_rad_s"] == pytest.approx((w_e * 108 - w_r * 78) / 30, rel=1e-12)
    assert sig["mg1_torque_nm"] == pytest.approx(-t_e * 30 / 108, rel=1e-12)
    t_ring = d.ring_torque_nm[k] + 0.03 * K2 ** 2 * d.ring_accel_rad_s2[k]
    t_mg2 = (t_ring - t_e * 78 / 108) / K2
    assert sig["mg2_speed_rad_s"] == pytest.approx(K2 * w_r, rel=1e-12)
    assert sig["mg2_torque_nm"] == pytest.approx(t_mg2, rel=1e-12)
    # Electrical powers from the loss model (the map's bilinear interpolation of T^2
    # and w^2 between grid points is within 1 W on the preset's 61 x 81 grid).
    w1, t1 = sig["mg1_speed_rad_s"], sig["mg1_torque_nm"]
    assert sig["mg1_power_w"] == pytest.approx(w1 * t1 + loss_w(MG1_LOSS, w1, t1), abs=1.0)
    assert sig["mg2_power_w"] == pytest.approx(K2 * w_r * t_mg2 + loss_w(MG2_LOSS, K2 * w_r, t_mg2),
                                               abs=1.0)
    assert sig["battery_power_w"] == pytest.approx(sig["mg1_power_w"] + sig["mg2_power_w"] + 300.0,
                                                   rel=1e-12)


def test_engine_off_frees_the_carrier(nedc):
    """Engine off: carrier at rest, MG1 at -2.6 w_r with no torque, MG2 takes the ring."""
    k = int(np.argmax(nedc.demand.speed_mps > 10.0))
    _, sig, code = nedc.step(nedc.initial_state(0.6), (ps.MODE_OFF, 300.0, 50.0), k)
    assert code == 0 and sig["engine_speed_rad_s"] == 0.0 and sig["fuel_power_w"] == 0.0
    assert sig["mg1_torque_nm"] == 0.0
    assert sig["mg1_speed_rad_s"] == pytest.approx(-2.6 * sig["ring_speed_rad_s"], rel=1e-12)


def test_every_limit_returns_a_code_naming_its_component():
    """Each component's limit met on purpose; the code's text names that component."""
    cycle = DriveCycle("test", np.array([0.0, 1.0, 2.0, 3.0]), np.array([0.0, 0.0, 4.0, 4.0]))
    plant = ps.build_power_split_plant(PS, cycle)
    x = plant.initial_state(0.6)
    cases = [
        # ring at rest: MG1 at 3.6 x 544 rad/s, beyond 1780 rad/s
        ((ps.MODE_ON, 544.0, 50.0), 0, ps.MG1_SPEED_LIMIT, "MG1"),
        # ring at rest, 400 rad/s: MG1 at 1440 rad/s holds 27.8 N m, beyond 23 kW / 1440
        ((ps.MODE_ON, 400.0, 100.0), 0, ps.MG1_TORQUE_LIMIT, "MG1"),
        ((ps.MODE_ON, 50.0, 50.0), 0, ps.ENGINE_SPEED_RANGE, "engine"),
        ((ps.MODE_ON, 200.0, 250.0), 0, ps.ENGINE_TORQUE_LIMIT, "engine"),
        ((7, 0.0, 0.0), 0, ps.MODE_RANGE, "mode"),
    ]
    for u, k, expected, word in cases:
        _, _, code = plant.step(x, u, k)
        assert code == expected and word in ps.CODE_TEXT[code], (u, code)
    # 4 m/s reached in 1 s, electric: MG2 would need more than its 163 N m.
    _, sig, code = plant.step(x, (ps.MODE_OFF, 0.0, 0.0), 1)
    assert sig["mg2_torque_nm"] > 163.0
    assert code == ps.MG2_TORQUE_LIMIT and ps.CODE_TEXT[code].startswith("MG2")
    fast = DriveCycle("fast", np.array([0.0, 1.0]), np.array([60.0, 60.0]))
    _, _, code = ps.build_power_split_plant(PS, fast).step(x, (ps.MODE_OFF, 0.0, 0.0), 0)
    assert code == ps.MG2_SPEED_LIMIT  # 60 m/s: MG2 at 2046 rad/s
    # The battery at its floor cannot give the electric launch.
    _, _, code = plant.step(plant.initial_state(0.4), (ps.MODE_OFF, 0.0, 0.0), 2)
    assert code == 3 and ps.CODE_TEXT[code].startswith("battery:")


# ------------------------------------------------------------ energy balance
@pytest.mark.parametrize("strategy, params", [("ps_rules", {}),
                                               ("ps_ecms", {"equivalence_factor": 2.6})])
def test_energy_balance_closes_every_step(nedc, strategy, params):
    """Fuel and battery against wheels and losses, each loss computed from the parameters.

    * wheels: F = (m + 4 J / r^2) a + m g c_r + rho c_d A v^2 / 2; the ring side by
      the final drive's 3.476 at 98 % (T_r = T_w / (e i) driving, e T_w / i braking);
    * planetary set (Willis, ideal): w_s 30 + w_r 78 = w_e 108 and T_mg1 = -T_e 30 / 108
      at every step, and engine + MG1 + MG2 shaft power = ring power + MG2 rotor
      J w dw + friction brakes;
    * machines: electrical = shaft power + the loss model (c0 + c1 w + c2 w^2 + c3 T^2);
    * bus and battery: P_batt = P_mg1 + P_mg2 + 300 W; U_oc I = P_batt + 0.3 I^2 and
      dSOC = -I dt / (6.5 x 3600);
    * the whole chain: fuel - engine loss + battery chemical power = wheel power +
      final-drive, MG1, MG2 and battery losses + rotor + friction brakes + auxiliaries.
    """
    r = simulate_power_split(None, None, strategy, plant=nedc, **params)
    assert r.kpis["feasible"], r.kpis["first_infeasible"]
    s = r.signals
    d = nedc.demand
    v, a = d.speed_mps, d.acceleration_mps2
    m = 1531.0
    force = ((m + 4 * 0.815 / 0.317 ** 2) * a + np.where(v > 0, m * 9.81 * 0.0064, 0.0)
             + 0.5 * 1.2 * 0.24 * 2.22 * v ** 2)
    w_wheel = v / 0.317
    t_wheel = force * 0.317
    np.testing.assert_allclose(s["wheel_power_w"], force * v, rtol=1e-9, atol=1e-6)
    t_ring = np.where(t_wheel >= 0, t_wheel / (ETA_FD * FD), ETA_FD * t_wheel / FD)
    w_ring = w_wheel * FD
    ring_power = t_ring * w_ring
    np.testing.assert_allclose(s["wheel_power_w"] + s["transmission_loss_w"], ring_power,
                               rtol=1e-9, atol=1e-6)
    w_e, t_e = s["engine_speed_rad_s"], s["engine_torque_nm"]
    w_1, t_1 = s["mg1_speed_rad_s"], s["mg1_torque_nm"]
    w_2, t_2 = s["mg2_speed_rad_s"], s["mg2_torque_nm"]
    np.testing.assert_allclose(w_1 * 30 + w_ring * 78, w_e * 108, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(t_1, -t_e * 30 / 108, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(w_2, K2 * w_ring, rtol=1e-12)
    rotor = 0.03 * K2 ** 2 * d.ring_accel_rad_s2 * w_ring
    np.testing.assert_allclose(s["rotor_kinetic_w"], rotor, rtol=1e-9, atol=1e-9)
    mech = w_e * t_e + w_1 * t_1 + w_2 * t_2
    np.testing.assert_allclose(mech, ring_power + rotor + s["friction_brake_w"], rtol=1e-9,
                               atol=1e-6)
    assert np.all(s["friction_brake_w"] >= -1e-9)
    loss_1 = loss_w(MG1_LOSS, w_1, t_1)
    loss_2 = loss_w(MG2_LOSS, w_2, t_2)
    # The tabulated model draws nothing at rest with no torque, and blends linearly to
    # c0 + ... over the first speed cell (1780.2 / 60 rad/s) of an idle machine: there
    # the table, not the formula, is the model (MG1 crossing zero speed, engine off).
    blend_1 = (np.abs(w_1) > 0) & (np.abs(w_1) < 1780.2 / 60) & (t_1 == 0)
    blend_2 = (np.abs(w_2) > 0) & (np.abs(w_2) < 1780.2 / 60) & (t_2 == 0)
    assert blend_1.mean() < 0.05 and blend_2.mean() < 0.05
    np.testing.assert_allclose(s["mg1_power_w"][~blend_1], (w_1 * t_1 + loss_1)[~blend_1],
                               atol=1.0)
    np.testing.assert_allclose(s["mg2_power_w"][~blend_2], (w_2 * t_2 + loss_2)[~blend_2],
                               atol=1.0)
    loss_1 = np.where(blend_1, s["mg1_power_w"] - w_1 * t_1, loss_1)
    loss_2 = np.where(blend_2, s["mg2_power_w"] - w_2 * t_2, loss_2)
    assert np.all(loss_1 >= 0) and np.all(loss_2 >= 0)
    np.testing.assert_allclose(s["battery_power_w"], s["mg1_power_w"] + s["mg2_power_w"] + 300.0,
                               rtol=1e-12, atol=1e-9)
    current = s["battery_current_a"]
    chemical = s["battery_ocv_v"] * current
    np.testing.assert_allclose(chemical, s["battery_power_w"] + 0.3 * current ** 2, rtol=1e-9,
                               atol=1e-6)
    np.testing.assert_allclose(np.diff(r.soc), -current * d.dt_s / (6.5 * 3600.0), rtol=1e-9,
                               atol=1e-15)
    engine_loss = s["fuel_power_w"] - w_e * t_e
    assert np.all(engine_loss[s["engine_on"] > 0.5] > 0)
    supply = s["fuel_power_w"] - engine_loss + chemical
    demand = (s["wheel_power_w"] + s["transmission_loss_w"] + loss_1 + loss_2
              + 0.3 * current ** 2 + rotor + s["friction_brake_w"] + 300.0)
    np.testing.assert_allclose(supply, demand, atol=2.0)  # the maps' 1 W, twice


def test_engine_fuel_is_the_documented_willans_line(nedc):
    """Fuel power on the engine-on steps against P_f = (p_me + p_me0(w)) V_d w / (4 pi e(w)).

    Coefficients as written in the preset's sources: the QSS Otto fit's efficiency x
    1.175 and its friction pressure; V_d = 1.798 L. The map is the Willans line
    tabulated on a speed grid of ~16 rad/s, linear in torque (exact) and
    interpolated in speed: 0.5 % on the quadratic terms.
    """
    r = simulate_power_split(None, None, "ps_ecms", plant=nedc, equivalence_factor=2.6)
    s = r.signals
    on = s["engine_on"] > 0.5
    w, t = s["engine_speed_rad_s"][on], s["engine_torque_nm"][on]
    vd = 1.798e-3
    e = np.polyval(np.array([0.362076, 1.85492e-4, -1.56236e-7])[::-1] * 1.175, w)
    p0 = np.polyval([0.4151508, -14.39089, 150954.5], w)
    fuel = (4 * np.pi * t / vd + p0) / e * vd * w / (4 * np.pi)
    np.testing.assert_allclose(s["fuel_power_w"][on], fuel, rtol=5e-3)
    # The peak brake efficiency is Toyota's 40 %.
    w_grid = np.linspace(104.72, 544.54, 200)
    pme = np.polyval([-2.385573, 1713.887, 685372.5], w_grid)
    eta = np.polyval(np.array([0.362076, 1.85492e-4, -1.56236e-7])[::-1] * 1.175, w_grid) * pme \
        / (pme + np.polyval([0.4151508, -14.39089, 150954.5], w_grid))
    assert eta.max() == pytest.approx(0.40, abs=0.005)


def test_engine_line_is_the_least_fuel_at_each_power():
    """A brute-force search over speed (through the engine's own fuel function) at 5 powers."""
    from ems.components.engine import engine_fuel_power_array
    line = ps.engine_line(PS.engine)
    e = PS.engine
    speeds = np.linspace(e.idle_speed_rad_s, e.max_speed_rad_s, 2000)
    for p in (5e3, 15e3, 30e3, 50e3, 68e3):
        fuel, ok = engine_fuel_power_array(e, speeds, p / speeds)
        best = np.min(np.where(ok, fuel, np.inf))
        w_line = np.interp(p, line.power_w, line.speed_rad_s)
        f_line, ok_line = engine_fuel_power_array(e, w_line, p / w_line)
        assert ok_line and f_line <= best * 1.003, p


# ------------------------------------------------------------ supervisors
def test_ecms_decision_is_the_argmin_over_every_candidate(nedc):
    """The compiled decision against a brute-force search through the plant's own step."""
    s_eq = 2.6
    r = simulate_power_split(None, None, "ps_ecms", plant=nedc, equivalence_factor=s_eq)
    table = nedc.candidates(21)
    for k in (30, 60, 200, 400, 700, 900, 1000, 1100):
        best, best_u = np.inf, None
        for j in range(21):
            u = table.controls(k, j)
            _, sig, code = nedc.step(r.state[k], u, k)
            if code:
                continue
            cost = sig["fuel_power_w"] + s_eq * sig["battery_ocv_v"] * sig["battery_current_a"]
            if cost < best:
                best, best_u = cost, u
        assert r.signals["engine_on"][k] == (best_u[ps.U_MODE] == ps.MODE_ON), k
        assert r.signals["engine_speed_rad_s"][k] == pytest.approx(
            best_u[ps.U_ENGINE_SPEED] if best_u[ps.U_MODE] == ps.MODE_ON else 0.0), k


def test_rules_drive_electric_at_low_power_and_charge_below_the_reference(nedc):
    r = simulate_power_split(None, None, "ps_rules", plant=nedc, soc_ref=0.65)
    s = r.signals
    low = (nedc.demand.speed_mps < 12.0) & (s["ring_speed_rad_s"] * s["ring_torque_nm"] < 8e3)
    on_low = s["engine_on"][low & (r.soc[:-1] > 0.61)]
    assert on_low.size and not on_low.any()
    assert r.kpis["final_soc"] > 0.6  # the charge term lifts the SOC towards 0.65


def test_simulate_dispatches_the_power_split_kind():
    r = simulate("power_split", "ECE15")
    assert r.strategy == "ps_rules" and "mg1_speed_rad_s" in r.signals
    assert r.kpis["fuel_l_per_100km"] > 0
    with pytest.raises(EmsInputError, match="power-split"):
        simulate("power_split", "ECE15", "p2_ecms")


def test_tuned_ecms_is_within_one_percent_of_the_dp_on_nedc(nedc):
    """Serrao et al. 2011: a tuned constant s is the PMP solution while the SOC limits are
    inactive; at equal final SOC the gap is the DP's grid error (below 0.2 % here)."""
    out = tune_power_split_ecms(nedc)
    k = out["result"].kpis
    assert abs(k["final_soc"] - 0.6) < 2e-3
    dp = solve_power_split(None, plant=nedc, final_soc=k["final_soc"])
    gap = 100 * (k["fuel_kg"] / dp.kpis["fuel_kg"] - 1)
    assert abs(gap) < 1.0, gap


# ------------------------------------------------------------------- DP
def _reference_free_final(plant, grid, levels):
    """Independent NumPy backward recursion, free final SOC: V_N = 0, plain grid interpolation.

    All candidates of the table; battery by the equations written here (OCV table of the
    preset, R = 0.3 ohm, I = (U_oc - sqrt(U_oc^2 - 4 R P)) / (2 R), 130 A, window
    0.4..0.8); V_{k+1} linear on the grid, a cell touching inf is inf.
    """
    table = plant.candidates(levels)
    ok = (table.code == 0) & (table.mode != ps.MODE_NO_REGEN)
    n = plant.demand.n_steps
    nx = grid.size
    g0, dx = grid[0], grid[1] - grid[0]
    ocv = np.interp(grid, [0.0, 0.2, 0.4, 0.6, 0.8, 1.0], [186.0, 196.0, 200.0, 203.0, 207.0,
                                                            218.0])
    r = 0.3
    v = np.zeros(nx)
    lhv = 42.7e6
    for k in range(n - 1, -1, -1):
        p = table.battery_power_w[k][ok[k]]
        f = table.fuel_power_w[k][ok[k]] * plant.demand.dt_s[k] / lhv
        e = ocv[:, None]
        disc = e * e - 4 * r * p[None, :]
        with np.errstate(invalid="ignore"):
            i = (e - np.sqrt(np.maximum(disc, 0))) / (2 * r)
        xn = grid[:, None] - i * plant.demand.dt_s[k] / (3600.0 * 6.5)
        feasible = (disc >= 0) & (np.abs(i) <= 130.0) & (xn >= grid[0] - 1e-12) & \
            (xn <= grid[-1] + 1e-12)
        f_cell = (np.clip(xn, grid[0], grid[-1]) - g0) / dx
        c = np.clip(f_cell.astype(int), 0, nx - 2)
        w = f_cell - c
        left, right = v[c], v[c + 1]
        with np.errstate(invalid="ignore"):
            ctg = np.where(np.isfinite(left) & np.isfinite(right), left + w * (right - left),
                           np.inf)
        node = np.rint(f_cell).astype(int)
        on_node = np.abs(f_cell - node) < 1e-9
        ctg = np.where(on_node, v[np.clip(node, 0, nx - 1)], ctg)
        v = np.min(np.where(feasible, f[None, :] + ctg, np.inf), axis=1)
    return v


def test_dp_equals_an_independent_numpy_recursion():
    """Free final SOC on the first 250 s of NEDC, 81 SOC points, 9 levels.

    Where no trajectory reaches an infeasible node both recursions are the same
    arithmetic: equal to 1e-9 relative from SOC 0.42 to 0.6. (Above, the plain
    grid loses a cell per braking step: regeneration is the only braking control
    of either recursion, and from near the top it lands above the window.) The kernel keeps only the
    engine-on candidates below the engine-off battery power (and, pruned, their
    Pareto front); the reference keeps all, so the equality checks that pruning
    too. Towards the window's edges the kernel's boundary lines keep exact costs
    where the plain grid loses cells: there it may only be lower.
    """
    plant = ps.build_power_split_plant(PS, cycles.load("NEDC").slice(0, 250))
    grid = np.linspace(0.4, 0.8, 81)
    from ems.dp.solver import backward
    problem = build_power_split_problem(plant, nx=81, levels=9).problem
    np.testing.assert_allclose(problem.soc_grid, grid)
    window = (0.4, 0.8)
    v_kernel = backward(problem, window)[0]
    v_numpy = backward(problem, window, implementation="numpy")[0]
    v_ref = _reference_free_final(plant, grid, 9)
    pruned = build_power_split_problem(plant, nx=81, levels=9, prune=True).problem
    np.testing.assert_allclose(backward(pruned, window)[0], v_kernel, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(v_numpy, v_kernel, rtol=1e-9, atol=1e-12)
    middle = (grid > 0.42) & (grid < 0.6)
    assert np.all(np.isfinite(v_ref[middle]))
    np.testing.assert_allclose(v_kernel[middle], v_ref[middle], rtol=1e-9, atol=1e-12)
    finite = np.isfinite(v_ref)
    assert np.all(v_kernel[finite] <= v_ref[finite] * (1 + 1e-9) + 1e-12)
    # The reference can fail: other levels are another problem.
    assert not np.allclose(_reference_free_final(plant, grid, 11)[middle], v_ref[middle],
                           rtol=1e-6)


def _dp_not_above(plant, result, nx=401):
    """DP at the strategy's final SOC: its re-simulated fuel is not above the strategy's.

    The DP's final SOC lies within one grid spacing of the strategy's; the charge
    difference is priced generously, at 25 % fuel-to-battery efficiency.
    """
    target = result.kpis["final_soc"]
    sol = solve_power_split(None, plant=plant, nx=nx, final_soc=target,
                            initial_soc=result.kpis["initial_soc"])
    assert sol.kpis["feasible"], sol.kpis["first_infeasible"]
    extra_j = charge_energy_j(PS.battery, target, sol.kpis["final_soc"])
    slack_kg = abs(extra_j) / (0.25 * PS.engine.fuel_lhv_j_per_kg)
    assert sol.kpis["fuel_kg"] <= result.kpis["fuel_kg"] + slack_kg + 1e-9, \
        (result.strategy, sol.kpis["fuel_kg"], result.kpis["fuel_kg"], slack_kg)
    return sol


STRATEGIES = [("ps_rules", {}), ("ps_ecms", {"equivalence_factor": 2.6}),
              ("ps_aecms", {"equivalence_factor": 2.6}),
              ("ps_rules", {"charge_power_w": 4000.0, "electric_speed_mps": 6.0})]


def test_dp_is_not_above_any_strategy_on_nedc(nedc):
    for name, params in STRATEGIES:
        r = simulate_power_split(None, None, name, plant=nedc, **params)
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
@given(cycle=trips(), soc0=st.floats(0.45, 0.75))
def test_dp_is_not_above_any_strategy_on_generated_trips(cycle, soc0):
    plant = ps.build_power_split_plant(PS, cycle)
    checked = 0
    for name, params in STRATEGIES:
        r = simulate_power_split(None, None, name, plant=plant, initial_soc=soc0, **params)
        if r.kpis["feasible"]:
            _dp_not_above(plant, r, nx=201)
            checked += 1
    assert checked >= 2


def test_dp_trajectory_is_real_and_close_to_its_bound(nedc):
    """The forward pass replayed through the plant meets the window; bound and run within 0.5 %."""
    sol = solve_power_split(None, plant=nedc, nx=401)
    assert sol.kpis["feasible"]
    lo, hi = sol.final_window
    assert lo - 1e-9 <= sol.kpis["final_soc"] <= hi + 1e-9
    assert sol.kpis["fuel_kg"] == pytest.approx(sol.bound_kg, rel=5e-3)
    np.testing.assert_array_equal(sol.result.signals["engine_on"],
                                  sol.controls[:, ps.U_MODE] == ps.MODE_ON)


def test_start_cost_lowers_the_number_of_starts(nedc):
    free = solve_power_split(None, plant=nedc, nx=201)
    costly = solve_power_split(None, plant=nedc, nx=201, start_cost_kg=1e-3)
    assert costly.kpis["feasible"]
    assert costly.kpis["engine_starts"] < free.kpis["engine_starts"]


def test_bench_and_dp_front_ends_hand_the_kind_over():
    """ems bench's run_pair and ems dp's solve_bound take a power-split vehicle to its DP."""
    from ems.bench import DEFAULT_STRATEGIES, run_pair
    from ems.dp.gap import solve_bound
    from ems.dp.power_split import PowerSplitDPSolution
    rows = run_pair("power_split", "ECE15", DEFAULT_STRATEGIES, nx=201)
    names = [r["label"].split(" ")[0] for r in rows]
    assert names == ["ps_ecms", "ps_aecms", "ps_rules", "DP", "convex"]
    assert all(r["status"].startswith("ok") for r in rows), [r["status"] for r in rows]
    for r in rows[:3]:
        assert r["gap_percent"] > -0.5, r
    sol = solve_bound("power_split", cycles.load("ECE15"), nx=201)
    assert isinstance(sol, PowerSplitDPSolution) and sol.grid[0] == 201


# ------------------------------------------------------------ bad input
def _with(section, key, value):
    data = preset_data("power_split")
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    if value is None:
        data[section].pop(key)
    else:
        data[section][key] = value
    return data


@pytest.mark.parametrize("key, value, words", [
    ("sun_teeth", 0, "must be > 0"),
    ("ring_teeth", 78.5, "expected int"),
    ("mg2_ratio", -3.1, "must be > 0"),
    ("mg2_ratio", "3.1", "expected"),
    ("sun_teeth", None, "missing required key 'planetary.sun_teeth'"),
])
def test_bad_planetary_keys_are_named(key, value, words):
    with pytest.raises(EmsInputError, match=words) as err:
        vehicle_from_dict(_with("planetary", key, value), source="ps.toml")
    assert err.value.parameter == f"planetary.{key}"


def test_unknown_planetary_key_suggests_the_closest():
    data = _with("planetary", "sun_teeth", 30)
    data["planetary"]["ring_teth"] = 78
    with pytest.raises(EmsInputError, match="did you mean 'planetary.ring_teeth'"):
        vehicle_from_dict(data, source="ps.toml")


def test_missing_sections_and_misplaced_planetary_are_named():
    data = preset_data("power_split")
    no_gear = {k: v for k, v in data.items() if k != "planetary"}
    with pytest.raises(EmsInputError, match=r"needs a \[planetary\] section"):
        vehicle_from_dict(no_gear, source="ps.toml")
    no_mg1 = {k: v for k, v in data.items() if k != "generator"}
    with pytest.raises(EmsInputError, match=r"needs a \[generator\] section"):
        vehicle_from_dict(no_mg1, source="ps.toml")
    p2 = dict(preset_data("parallel_p2"))
    p2["planetary"] = {"sun_teeth": 30, "ring_teeth": 78}
    with pytest.raises(EmsInputError, match="belongs to a power-split hybrid") as err:
        vehicle_from_dict(p2, source="p2.toml")
    assert err.value.parameter == "planetary"


def test_a_gearbox_is_refused_for_the_power_split():
    v = vehicle_from_dict(_with("transmission", "gear_ratios", [2.0, 1.0]), source="ps.toml")
    with pytest.raises(EmsInputError, match="one fixed ratio") as err:
        ps.build_power_split_plant(v, cycles.load("ECE15"))
    assert err.value.parameter == "transmission.gear_ratios"


def test_an_unreachable_final_window_is_an_error_not_a_trajectory(nedc):
    """+-2e-4 SOC at 2001 points: no control sequence of the end's standstill steps lands in it."""
    with pytest.raises(EmsInputError, match="no sequence of the") as err:
        solve_power_split(None, plant=nedc, nx=2001, final_soc=0.6, final_tolerance=2e-4)
    assert err.value.parameter == "final_tolerance"
    sol = solve_power_split(None, plant=nedc, nx=2001, final_soc=0.6)  # the default window
    assert sol.kpis["feasible"] and abs(sol.kpis["final_soc"] - 0.6) <= 8e-4 + 1e-9
