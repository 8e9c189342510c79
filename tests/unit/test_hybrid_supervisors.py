"""Issue 17's supervisors on the P2 and power-split kinds, and issue 21's ageing-aware ECMS there.

* A-ECMS: the SOC error against the kinetic-energy reference and the penalty as
  its proportional action keep the final SOC near the initial one (the plain
  Musardo law winds up on these small packs: the test shows both).
* The SOC-corrected fuel of the P2 and power-split rows of ``ems bench``.
* ``ageing_weight``: the battery's ageing per candidate, bit for bit at zero,
  the compiled choice equal to a brute-force argmin with the ageing priced by
  the non-compiled reference equations, and the bench objective.
"""

from __future__ import annotations

import numpy as np
import pytest

from ems import cycles
from ems.ageing import ageing_fuel_kg_per_life, ageing_kpis
from ems.components.ageing import battery_step_life_fraction
from ems.kpis import best_apu_efficiency, charge_energy_j
from ems.powertrains import parallel as p2
from ems.powertrains import power_split as ps
from ems.presets import load_vehicle, with_changes
from ems.simulate_parallel import simulate_parallel
from ems.simulate_power_split import simulate_power_split

P2 = load_vehicle("parallel_p2")
PS = load_vehicle("power_split")
# The constant s tuned to charge sustaining on NEDC (docs/validation.md): the A-ECMS's start.
S_P2_NEDC, S_PS_NEDC = 2.770, 2.595


@pytest.fixture(scope="module")
def p2_nedc():
    return p2.build_parallel_plant(P2, cycles.load("NEDC"))


@pytest.fixture(scope="module")
def ps_nedc():
    return ps.build_power_split_plant(PS, cycles.load("NEDC"))


# ---- A-ECMS ---------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["parallel", "power_split"])
def test_aecms_defaults_end_nedc_near_the_initial_soc_where_musardos_law_drifts(kind, p2_nedc,
                                                                               ps_nedc):
    """NEDC ends with a deceleration from 120 km/h that returns 0.1-0.2 SOC to these packs;
    the plain law (k_p = 2, no penalty, no kinetic reference) ended at 0.81 (P2) and 0.80 (PS).
    Tolerance 0.06 SOC: the measured defaults end within 0.02 (P2) and 0.05 (PS)."""
    run, plant, name, s = ((simulate_parallel, p2_nedc, "p2_aecms", S_P2_NEDC)
                           if kind == "parallel" else
                           (simulate_power_split, ps_nedc, "ps_aecms", S_PS_NEDC))
    soc0 = plant.vehicle.initial_soc
    new = run(None, None, name, plant=plant, equivalence_factor=s)
    old = run(None, None, name, plant=plant, equivalence_factor=s, adaptation_gain=2.0,
              penalty_gain=0.0, kinetic_recovery=0.0)
    assert new.feasible and old.feasible
    assert abs(new.kpis["final_soc"] - soc0) < 0.06
    assert old.kpis["final_soc"] - soc0 > 0.15
    # Not more fuel for the SOC it keeps: the drifting run charged the pack with fuel.
    assert new.kpis["fuel_kg"] < old.kpis["fuel_kg"]


def test_aecms_on_a_pack_of_twice_the_capacity_ends_near_its_initial_soc():
    """A case the defaults were not chosen on: the P2 pack doubled (20 A h), WLTC 3b, from
    an untuned s of 2.5."""
    v = with_changes(P2, **{"battery.capacity_ah": 20.0})
    r = simulate_parallel(v, "WLTC3b", "p2_aecms", equivalence_factor=2.5)
    assert r.feasible
    assert abs(r.kpis["final_soc"] - v.initial_soc) < 0.08


def test_an_adaptation_clamped_to_one_value_is_the_constant_s_ecms(p2_nedc):
    """s_min = s_max = s: the adapted s cannot move, so the A-ECMS is the ECMS bit for bit."""
    ecms = simulate_parallel(None, None, "p2_ecms", plant=p2_nedc, equivalence_factor=S_P2_NEDC)
    held = simulate_parallel(None, None, "p2_aecms", plant=p2_nedc, equivalence_factor=S_P2_NEDC,
                             penalty_gain=0.0, kinetic_recovery=0.0, s_min=S_P2_NEDC,
                             s_max=S_P2_NEDC)
    free = simulate_parallel(None, None, "p2_aecms", plant=p2_nedc, equivalence_factor=S_P2_NEDC,
                             penalty_gain=0.0, kinetic_recovery=0.0)
    np.testing.assert_array_equal(held.state, ecms.state)
    assert not np.array_equal(free.state, ecms.state)


def test_the_kinetic_reference_is_the_charge_braking_to_rest_returns():
    """c v^2 at 120 km/h with full recovery equals the kinetic energy over C U_oc: computed
    here from the body's mass, its rotating-mass share, the wheels' inertia and the
    battery's OCV table."""
    from ems.strategies.parallel_ecms import kinetic_soc_per_speed2
    v = 120 / 3.6
    b = PS.battery
    body = PS.body
    rotating = body.rotating_mass_fraction * body.mass_kg + 4 * body.wheel_inertia_kg_m2 / (
        body.wheel_radius_m ** 2)
    kinetic_j = 0.5 * (body.mass_kg + rotating) * v * v
    assert kinetic_soc_per_speed2(PS, 0.6, 1.0) * v * v == pytest.approx(
        kinetic_j / (b.capacity_ah * 3600 * float(b.ocv(0.6))), rel=1e-12)
    assert kinetic_soc_per_speed2(PS, 0.6, 0.0) == 0.0


def test_bad_adaptation_settings_are_refused():
    from ems.errors import EmsInputError
    from ems.strategies import get_strategy
    with pytest.raises(EmsInputError, match="kinetic_recovery"):
        get_strategy("p2_aecms", kinetic_recovery=1.5)
    with pytest.raises(EmsInputError, match="s_min"):
        get_strategy("ps_aecms", s_min=3.0, s_max=2.0)


# ---- SOC-corrected fuel in ems bench ---------------------------------------------------------

@pytest.mark.parametrize("vehicle, cycle, name", [(P2, "ECE15", "p2_ecms"),
                                                  (PS, "ECE15", "ps_rules")])
def test_bench_rows_carry_the_soc_corrected_fuel(vehicle, cycle, name):
    """The correction prices the chemical energy between the final and the initial SOC at the
    engine's best brake efficiency (ems.kpis's one definition), here written out by hand."""
    from ems.bench import run_pair
    rows = run_pair(vehicle.name, cycle, [name], nx=201)
    row = rows[0]
    e = vehicle.engine
    sim = (simulate_parallel if vehicle.kind == "parallel" else simulate_power_split)(
        vehicle, cycle, name, **({"equivalence_factor": row["equivalence_factor"],
                                  "levels": row["levels"]} if "levels" in row else {}))
    km = sim.kpis["distance_km"]
    assert sim.kpis["final_soc"] == row["final_soc"]
    expected = (charge_energy_j(vehicle.battery, row["final_soc"], vehicle.initial_soc)
                / best_apu_efficiency(vehicle) / e.fuel_lhv_j_per_kg / e.fuel_density_kg_per_l
                / (km / 100))
    assert row["final_soc"] != vehicle.initial_soc
    assert row["consumption_corrected"] == pytest.approx(row["consumption"] + expected,
                                                         rel=1e-9)
    dp = next(r for r in rows if r["strategy"] == "dp_bound")
    # The charge-sustaining DP ends within its final window (one grid spacing: 0.004 SOC
    # for the P2 at 201 points): a correction of that sign, positive below the initial SOC.
    assert abs(dp["final_soc"] - vehicle.initial_soc) < 5e-3
    assert (dp["consumption_corrected"] - dp["consumption"]) * (
        vehicle.initial_soc - dp["final_soc"]) >= 0.0


def test_the_power_splits_best_efficiency_is_its_engines_peak_not_the_idle_rule():
    """Toyota's 40 % peak of the 2016 Prius's 2ZR-FXE, which the preset's Willans line is
    built to (docs/validation.md, power split; 0.5 % tolerance: the map's grid). With the
    idle rule's flat fuel the map read 0.954 at idle speed."""
    assert best_apu_efficiency(PS) == pytest.approx(0.40, rel=5e-3)


# ---- ageing-aware ECMS -----------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["parallel", "power_split"])
def test_runs_report_the_battery_ageing_of_the_reference_equations(kind, p2_nedc, ps_nedc):
    """The compiled pass of every P2/PS run against ems.ageing.ageing_kpis (NumPy, unpacked)."""
    run, plant, name = ((simulate_parallel, p2_nedc, "p2_rules") if kind == "parallel" else
                        (simulate_power_split, ps_nedc, "ps_rules"))
    r = run(None, None, name, plant=plant)
    ref = ageing_kpis(r, plant.vehicle)
    assert r.kpis["battery_life_used_fraction"] == pytest.approx(
        ref["battery_life_used_fraction"], rel=1e-9)
    assert r.kpis["battery_throughput_ah"] == pytest.approx(ref["battery_throughput_ah"],
                                                            rel=1e-9)
    assert r.kpis["battery_life_used_fraction"] > 0


@pytest.mark.parametrize("name", ["p2_ecms", "p2_aecms"])
def test_zero_ageing_weight_is_the_fuel_ecms_bit_for_bit(name, p2_nedc):
    a = simulate_parallel(None, None, name, plant=p2_nedc, equivalence_factor=S_P2_NEDC)
    b = simulate_parallel(None, None, name, plant=p2_nedc, equivalence_factor=S_P2_NEDC,
                          ageing_weight=0.0)
    np.testing.assert_array_equal(a.state, b.state)
    assert a.kpis["fuel_kg"] == b.kpis["fuel_kg"]


def _ageing_w(vehicle, weight, x, xn, sig, dt):
    """w x the step's battery ageing as fuel power [W], from the reference equations."""
    from ems.strategies.ecms import fuel_lhv_j_per_kg
    life = battery_step_life_fraction(
        np.array([sig["battery_current_a"]]), np.array([0.5 * (x[0] + xn[0])]),
        np.array([0.5 * (x[2] + xn[2])]), np.array([dt]), vehicle.battery.capacity_ah)[0]
    return weight * ageing_fuel_kg_per_life(vehicle)["battery"] * fuel_lhv_j_per_kg(
        vehicle) * life / dt


@pytest.mark.parametrize("kind", ["parallel", "power_split"])
def test_ageing_ecms_decision_is_the_argmin_of_fuel_battery_and_ageing(kind, p2_nedc, ps_nedc):
    """The compiled choice at w = 20 against a brute-force search through the plant's own
    step, the ageing priced by ems.components.ageing.battery_step_life_fraction."""
    weight = 20.0
    if kind == "parallel":
        plant, s_eq = p2_nedc, S_P2_NEDC
        r = simulate_parallel(None, None, "p2_ecms", plant=plant, equivalence_factor=s_eq,
                              ageing_weight=weight)
        table = plant.candidates(21)
        controls = [(g, j) for g in range(plant.n_gears) for j in range(21)]

        def control(k, c):
            g, j = c
            return (g + 1, table.engine_torque_nm[k, g, j], table.mode[k, g, j])
    else:
        plant, s_eq = ps_nedc, S_PS_NEDC
        r = simulate_power_split(None, None, "ps_ecms", plant=plant, equivalence_factor=s_eq,
                                 ageing_weight=weight)
        table = plant.candidates(21)
        controls = range(21)

        def control(k, j):
            return table.controls(k, j)
    dt = plant.demand.dt_s
    changed = 0
    for k in (30, 60, 200, 400, 700, 900, 1000, 1100):
        best, best_sig, fuel_best = np.inf, None, np.inf
        for c in controls:
            xn, sig, code = plant.step(r.state[k], control(k, c), k)
            if code:
                continue
            fuel_cost = sig["fuel_power_w"] + s_eq * sig["battery_ocv_v"] * sig[
                "battery_current_a"]
            cost = fuel_cost + _ageing_w(plant.vehicle, weight, r.state[k], xn, sig, dt[k])
            fuel_best = min(fuel_best, fuel_cost)
            if cost < best:
                best, best_sig = cost, sig
        changed += fuel_best < best_sig["fuel_power_w"] + s_eq * best_sig[
            "battery_ocv_v"] * best_sig["battery_current_a"] - 1e-9
        assert r.signals["battery_current_a"][k] == pytest.approx(
            best_sig["battery_current_a"], rel=1e-9, abs=1e-9), k
        assert r.signals["fuel_power_w"][k] == pytest.approx(best_sig["fuel_power_w"],
                                                             rel=1e-9, abs=1e-9), k
    assert changed  # the weight changes some choices: the ageing term is really priced


@pytest.mark.parametrize("kind", ["parallel", "power_split"])
def test_an_ageing_weight_trades_fuel_for_battery_life(kind, p2_nedc, ps_nedc):
    run, plant, name, s = ((simulate_parallel, p2_nedc, "p2_ecms", S_P2_NEDC)
                           if kind == "parallel" else
                           (simulate_power_split, ps_nedc, "ps_ecms", S_PS_NEDC))
    runs = [run(None, None, name, plant=plant, equivalence_factor=s, ageing_weight=w)
            for w in (0.0, 20.0)]
    life = [r.kpis["battery_life_used_fraction"] for r in runs]
    assert life[1] < life[0]


def test_bench_passes_the_ageing_objective_to_the_p2_strategies():
    """Every row reports J = fuel + w x life x kg per life; the ECMS is run with the weight."""
    from ems.bench import run_pair
    w = 20.0
    rows = run_pair("parallel_p2", "ECE15", ["p2_ecms", "p2_rules"], nx=201,
                    objective=f"fuel+ageing:w={w:g}")
    fuel_rows = run_pair("parallel_p2", "ECE15", ["p2_ecms"], nx=201)
    kg = ageing_fuel_kg_per_life(P2)["battery"]
    ecms = rows[0]
    assert ecms["strategy"] == "p2_ecms" and ecms["status"].startswith("ok")
    sim = simulate_parallel(P2, "ECE15", "p2_ecms", equivalence_factor=ecms["equivalence_factor"],
                            ageing_weight=w)
    k = sim.kpis
    assert ecms["objective_kg"] == pytest.approx(
        k["fuel_kg"] + w * k["battery_life_used_fraction"] * kg, rel=1e-12)
    assert ecms["final_soc"] == k["final_soc"]
    assert ecms["battery_capacity_loss_percent"] < fuel_rows[0]["battery_capacity_loss_percent"]
    assert all(r.get("objective_kg") is not None for r in rows)
    # The kind's DP prices ageing over the same candidates (friction-only braking and every
    # gear's regeneration among them): every strategy row has a gap on J, none below the
    # DP by more than the grid-error band.
    from ems.dp.gap import SOC_GRID_ERROR_PERCENT
    gaps = [r["gap_percent"] for r in rows if r["strategy"] in ("p2_ecms", "p2_rules")]
    assert len(gaps) == 2 and all(g > -SOC_GRID_ERROR_PERCENT for g in gaps)


@pytest.mark.parametrize("kind", ["parallel", "power_split"])
def test_the_ageing_dp_is_below_the_ageing_ecms_at_its_final_soc(kind, p2_nedc, ps_nedc):
    """The hybrid DP under an ageing price (w = 10, NEDC) is a bound of J = fuel + w x ageing:
    below the ageing-aware ECMS, which friction-brakes to spare the battery, re-solved at the
    ECMS's final SOC; the DP friction-brakes too. Tolerance: the bench's grid-error band
    (ems.dp.gap.SOC_GRID_ERROR_PERCENT), on the J of the DP's re-simulated trajectory.
    Before the DP had a friction-only braking control its J on P2 was 4x the ECMS's."""
    from ems.dp.gap import SOC_GRID_ERROR_PERCENT
    if kind == "parallel":
        from ems.dp.parallel import solve_parallel as solve
        plant, run, name, vehicle, s = p2_nedc, simulate_parallel, "p2_ecms", P2, 3.173
    else:
        from ems.dp.power_split import solve_power_split as solve
        plant, run, name, vehicle, s = ps_nedc, simulate_power_split, "ps_ecms", PS, S_PS_NEDC
    w = 10.0
    kg = ageing_fuel_kg_per_life(vehicle)["battery"]
    j_of = (lambda k: k["fuel_kg"] + w * k["battery_life_used_fraction"] * kg)
    ecms = run(None, None, name, plant=plant, equivalence_factor=s, ageing_weight=w)
    assert ecms.feasible
    soc0 = float(vehicle.initial_soc)
    dp = solve(None, plant=plant, nx=401, initial_soc=soc0,
               final_soc=ecms.kpis["final_soc"], ageing_weight=w)
    assert dp.bound_kg == pytest.approx(j_of(dp.kpis), rel=0.01)
    assert j_of(dp.kpis) <= j_of(ecms.kpis) * (1 + SOC_GRID_ERROR_PERCENT / 100)
    friction = [r.to_dataframe()["friction_brake_w"].sum() for r in (ecms, dp.result)]
    fuel_dp = solve(None, plant=plant, nx=401, initial_soc=soc0,
                    final_soc=ecms.kpis["final_soc"])
    assert friction[1] > fuel_dp.result.to_dataframe()["friction_brake_w"].sum()


def test_the_hybrid_dp_friction_brakes_with_a_full_battery():
    """At the top of the SOC window regeneration is infeasible: the DP brakes by friction
    alone (before that mode was a control its plan never did, and had to arrive below the
    top at every braking step)."""
    from ems.dp.parallel import solve_parallel
    hi = P2.battery.soc_max
    dp = solve_parallel(P2, "ECE15", nx=201, initial_soc=hi, final_soc=(hi - 0.002, hi))
    modes = dp.controls[:, 2]
    assert (modes == p2.MODE_NO_REGEN).any()
    assert dp.result.feasible and dp.kpis["final_soc"] >= hi - 0.002


# ---- the convex bound (candidate envelope) ---------------------------------------------------

@pytest.mark.parametrize("kind", ["parallel", "power_split"])
def test_candidate_bound_is_below_the_dp_and_every_ecms_run(kind, p2_nedc, ps_nedc):
    """A lower bound: below the DP's re-simulated fuel in its window and below the ECMS at
    several s, each at its own final SOC (the bound re-solved at that SOC)."""
    from ems.convex.candidates import candidate_bound
    if kind == "parallel":
        from ems.dp.parallel import solve_parallel as solve
        plant, run, name = p2_nedc, simulate_parallel, "p2_ecms"
    else:
        from ems.dp.power_split import solve_power_split as solve
        plant, run, name = ps_nedc, simulate_power_split, "ps_ecms"
    dp = solve(None, plant=plant, nx=401)
    lo, _ = dp.final_window
    cb = candidate_bound(plant, final_soc=lo)
    assert 0.0 < cb.fuel_kg <= dp.kpis["fuel_kg"]
    assert 1.0 < cb.equivalence_factor < 6.0
    for s in (2.3, 2.7, 3.1):
        r = run(None, None, name, plant=plant, equivalence_factor=s)
        assert r.feasible
        assert candidate_bound(plant, final_soc=r.kpis["final_soc"]).fuel_kg <= r.kpis["fuel_kg"]


def test_least_current_is_below_the_battery_current_everywhere_in_the_window():
    """The relaxation's charge bound against the battery's own step at 41 SOCs of the window,
    discharging and charging."""
    from ems.components.battery import battery_step
    from ems.convex.candidates import least_current_a
    from ems.layout import BATTERY_OUT_CURRENT
    for vehicle in (P2, PS):
        b = vehicle.battery
        arrays = b.packed()
        out = np.empty(8)
        for p in (-20e3, -5e3, -100.0, 0.0, 100.0, 5e3, 12e3):
            bound = least_current_a(b, np.array([p]))[0]
            for soc in np.linspace(b.soc_min, b.soc_max, 41):
                code = battery_step(p, soc, 0.0, b.ambient_temp_k, 1.0, *arrays, out)
                if code == 0:
                    assert bound <= out[BATTERY_OUT_CURRENT] + 1e-9, (vehicle.name, p, soc)


def test_candidate_bound_refuses_a_thevenin_battery():
    from types import SimpleNamespace
    from ems.convex.candidates import candidate_bound
    from ems.errors import EmsInputError
    battery = SimpleNamespace(level="thevenin", resistance_temp_coefficient_per_k=0.0)
    plant = SimpleNamespace(vehicle=SimpleNamespace(name="rc", battery=battery))
    with pytest.raises(EmsInputError, match="internal-resistance") as err:
        candidate_bound(plant, 0.5)
    assert err.value.parameter == "battery.level"


# ---- minimum engine on and off times ---------------------------------------------------------

def _runs(on):
    """Lengths [steps] of the inner on/off runs (the first and last cut by the cycle)."""
    switches = np.flatnonzero(on[1:] != on[:-1]) + 1
    return np.diff(np.concatenate(([0], switches, [on.size])))[1:-1]


@pytest.mark.parametrize("name", ["p2_rules", "p2_ecms", "ps_rules", "ps_ecms"])
def test_minimum_on_off_times_cut_the_starts_and_zero_is_bit_for_bit(name):
    run, vehicle = ((simulate_parallel, "parallel_p2") if name.startswith("p2") else
                    (simulate_power_split, "power_split"))
    kw = {"equivalence_factor": 2.7} if name.endswith("ecms") else {}
    base = run(vehicle, "UDDS", name, **kw)
    zero = run(vehicle, "UDDS", name, min_on_s=0.0, min_off_s=0.0, **kw)
    np.testing.assert_array_equal(zero.state, base.state)
    starts = [base.kpis["engine_starts"]]
    for t in (5.0, 10.0):
        r = run(vehicle, "UDDS", name, min_on_s=t, min_off_s=t, **kw)
        assert r.feasible
        starts.append(r.kpis["engine_starts"])
    assert starts[0] > starts[1] > starts[2], starts


def test_power_split_ecms_keeps_every_inner_run_at_least_the_minimum():
    """UDDS at 1 s steps: a held state is left only where none of its candidates is feasible;
    on the power split there is always one (engine on: a line point; off: MG2 alone)."""
    r = simulate_power_split("power_split", "UDDS", "ps_ecms", equivalence_factor=2.6,
                             min_on_s=10.0, min_off_s=10.0)
    runs = _runs(r.signals["engine_on"] > 0.5)
    assert runs.size > 10 and runs.min() >= 10


def test_bad_minimum_times_are_refused():
    from ems.errors import EmsInputError
    from ems.strategies import get_strategy
    with pytest.raises(EmsInputError, match="min_on_s"):
        get_strategy("p2_rules", min_on_s=-1.0)
    with pytest.raises(EmsInputError, match="min_off_s"):
        get_strategy("ps_ecms", min_off_s=float("nan"))
