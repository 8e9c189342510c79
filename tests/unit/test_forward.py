"""Forward-dynamic model: consistency with the quasi-static plant, convergence, dynamics."""

import dataclasses

import numpy as np
import pytest

from cli_json import cli_results
from ems.cycles import load as load_cycle
from ems.errors import EmsInputError
from ems.forward import DriverParams, ForwardDynamics, simulate_forward
from ems.forward.loop import TRACE_BAND_MPS
from ems.powertrains.demand import cycle_demand
from ems.presets import load_vehicle
from ems.simulate import simulate

PERFECT = DriverParams(perfect=True)
OFF = ForwardDynamics.off()


@pytest.fixture(scope="module", autouse=True)
def warm_jit():
    """Compile (or load) the forward loop once, outside the individual tests."""
    simulate_forward("series_phev", "ECE15", "thermostatic", dt_s=1.0, store_fine=False)


# Every preset the forward model drives, with a supervisor of each compiled kind.
QSS_CASES = [
    ("series_phev", "NEDC", "thermostatic", {}),
    ("series_phev", "UDDS", "soc_band", {}),
    ("series_phev", "ECE15", "ecms", {}),
    ("series_phev", "ECE15", "power_follower", {"initial_soc": 0.3}),
    ("microcab_h2ev", "NEDC", "fixed_power", {}),
    ("microcab_h2ev", "ECE15", "microcab", {}),
    ("han_agv", "AGV", "fixed_power", {}),
    ("bev", "US06", "battery_only", {}),
    ("ice_baseline", "NEDC", None, {}),
]


@pytest.mark.parametrize("vehicle, cycle, strategy, kw", QSS_CASES)
def test_dynamics_off_and_perfect_driver_reproduce_the_qss_plant(vehicle, cycle, strategy, kw):
    # The strongest check that both models share one physics: with the speed
    # imposed, every dynamic off and the fine step equal to the cycle step,
    # the forward loop must give the quasi-static numbers bit for bit (both
    # call the one compiled chain, ems.powertrains.drivetrain.drivetrain_point).
    q = simulate(vehicle, cycle, strategy, **kw)
    f = simulate_forward(vehicle, cycle, strategy, dt_s=1.0, driver=PERFECT, dynamics=OFF,
                         **kw).result
    for name, values in q.signals.items():
        np.testing.assert_array_equal(f.signals[name], values, err_msg=name)
    np.testing.assert_array_equal(f.state, q.state)
    demand = cycle_demand(load_vehicle(vehicle), load_cycle(cycle))
    np.testing.assert_array_equal(f.codes != 0, (q.codes != 0) | demand.infeasible)
    for key in ("fuel_energy_j", "battery_energy_j", "final_soc", "apu_on_time_s",
                "regenerated_energy_j", "friction_brake_energy_j"):
        if key in q.kpis:
            assert f.kpis[key] == pytest.approx(q.kpis[key], rel=1e-12, abs=1e-9), key


def test_conventional_vehicle_with_the_pi_driver():
    # The engine on the wheels: braking goes to the friction brakes, the
    # driver tracks NEDC; fuel within 2 % of the quasi-static baseline
    # (observed +0.3 %: the neutral steps, see docs/validation.md).
    q = simulate("ice_baseline", "NEDC")
    f = simulate_forward("ice_baseline", "NEDC", dt_s=0.01)
    assert f.kpis["time_outside_band_s"] == 0.0
    assert f.kpis["fuel_l_per_100km"] == pytest.approx(q.kpis["fuel_l_per_100km"], rel=0.02)
    assert f.kpis["regenerated_energy_j"] == 0.0


@pytest.mark.parametrize("bad", [dict(dt_s=0.0), dict(dt_s=-0.01), dict(dt_s=float("nan")),
                                 dict(supervisor_dt_s=0.0),
                                 dict(driver=DriverParams(kp_per_s=-1.0)),
                                 dict(dynamics=ForwardDynamics(apu_start_s=-1.0))])
def test_bad_settings_are_input_errors(bad):
    with pytest.raises(EmsInputError):
        simulate_forward("series_phev", "ECE15", **bad)


def test_unknown_dynamic_is_an_input_error():
    with pytest.raises(EmsInputError, match="unknown dynamic"):
        ForwardDynamics().without("tyre_slip")


def test_step_convergence_1_10_100_ms():
    # Latch firing early in the cycle (threshold at 99.5 % of the initial
    # charge), all dynamics and the PI driver on. Observed differences:
    # 1e-5 relative (10 ms vs 1 ms) and 1e-4 (100 ms vs 1 ms); tolerances
    # 10x those, so a first-order error in a new dynamic would show.
    runs = {dt: simulate_forward("series_phev", "ECE15", "thermostatic", dt_s=dt,
                                 threshold_fraction=0.995, store_fine=False).kpis
            for dt in (0.001, 0.01, 0.1)}
    assert runs[0.001]["apu_on_time_s"] > 50  # the genset runs: its dynamics are exercised
    ref = runs[0.001]
    assert runs[0.01]["fuel_kg"] == pytest.approx(ref["fuel_kg"], rel=1e-4)
    assert runs[0.1]["fuel_kg"] == pytest.approx(ref["fuel_kg"], rel=1e-3)
    for dt in (0.01, 0.1):
        assert abs(runs[dt]["final_soc"] - ref["final_soc"]) < 1e-5
        assert runs[dt]["speed_error_rms_kmh"] == pytest.approx(ref["speed_error_rms_kmh"],
                                                               rel=0.05)


def test_python_supervisor_loop_equals_compiled_loop():
    kw = dict(dt_s=0.1, store_fine=False)
    a = simulate_forward("microcab_h2ev", "ECE15", "power_follower", loop="compiled", **kw)
    b = simulate_forward("microcab_h2ev", "ECE15", "power_follower", loop="python", **kw)
    for name, values in a.result.signals.items():
        np.testing.assert_array_equal(b.result.signals[name], values, err_msg=name)


class ConstantFuelCell:
    """A user's supervisor (not compiled): fuel cell at a constant 1.5 kW."""

    name = "constant_fc"

    def reset(self, plant, initial_soc):
        pass

    def step(self, obs):
        return np.array([1.0, 1500.0, 0.0])


def test_arbitrary_python_supervisor_matches_the_builtin_equivalent():
    mine = simulate_forward("microcab_h2ev", "ECE15", ConstantFuelCell(), dt_s=0.1)
    builtin = simulate_forward("microcab_h2ev", "ECE15", "fixed_power", power_w=1500.0,
                               dt_s=0.1)
    assert mine.kpis["h2_g"] == pytest.approx(builtin.kpis["h2_g"], rel=1e-12)
    assert mine.kpis["h2_g"] > 0


def test_pi_driver_tracks_nedc_within_the_trace_tolerance():
    f = simulate_forward("series_phev", "NEDC", "thermostatic", dt_s=0.01)
    assert f.kpis["speed_error_rms_kmh"] < 0.2
    assert f.kpis["speed_error_max_kmh"] < 2.0
    assert f.kpis["time_outside_band_s"] == 0.0
    assert f.kpis["driven_distance_km"] == pytest.approx(f.kpis["distance_km"], rel=2e-3)
    # Speed is a state: the fine record is the integral of the acceleration.
    fine = f.fine
    v_end = fine["speed_mps"] + 0.5 * fine["acceleration_mps2"] * np.diff(f.fine_time_s)
    np.testing.assert_allclose(v_end[:-1], fine["speed_mps"][1:]
                               - 0.5 * fine["acceleration_mps2"][1:] * np.diff(f.fine_time_s)[1:],
                               atol=1e-9)


def test_weak_motor_saturates_and_anti_windup_limits_the_overshoot():
    v = load_vehicle("bev")
    weak = dataclasses.replace(v, motor=dataclasses.replace(
        v.motor, limit_torque_nm=v.motor.limit_torque_nm * 0.25))
    f = simulate_forward(weak, "US06", "battery_only", dt_s=0.01)
    fine = f.fine
    assert f.kpis["time_outside_band_s"] > 10.0          # it cannot follow US06
    assert fine["accelerator"].max() == pytest.approx(1.0, abs=1e-6)
    assert fine["accelerator"].max() <= 1.0 + 1e-9        # never beyond the torque limit
    assert f.kpis["feasible"]                             # the driver, not the plant, gives in
    overshoot = np.max(fine["speed_mps"] - fine["reference_speed_mps"])
    assert overshoot < TRACE_BAND_MPS                     # integral stopped while saturated


def test_perfect_driver_drives_the_cycle_distance():
    f = simulate_forward("bev", "WLTC", "battery_only", dt_s=0.1, driver=PERFECT)
    assert f.kpis["driven_distance_km"] == pytest.approx(f.kpis["distance_km"], rel=1e-12)
    assert f.kpis["speed_error_max_kmh"] < 1e-9


def test_genset_speed_is_a_rate_limited_state():
    dyn = ForwardDynamics(genset_max_accel_rad_s2=40.0)
    f = simulate_forward("series_phev", "ECE15", "power_follower", dt_s=0.01, dynamics=dyn,
                         initial_soc=0.3)
    w = np.concatenate(([0.0], f.fine["genset_speed_state_rad_s"]))
    rate = np.abs(np.diff(w)) / np.diff(f.fine_time_s)
    assert rate.max() <= 40.0 * (1 + 1e-9)
    assert rate.max() > 39.0                              # the limit is reached: it acts
    # While ramping the set delivers less than the supervisor asked for.
    off = simulate_forward("series_phev", "ECE15", "power_follower", dt_s=0.01,
                           dynamics=ForwardDynamics.off(supervisor_preview=False),
                           initial_soc=0.3)
    assert f.kpis["final_soc"] < off.kpis["final_soc"]


def test_apu_start_burns_idle_fuel_for_the_start_time():
    # Ramp off, so that cranking is the start-up alone (with the ramp, the
    # spin-up below genset_min_speed_rad_s also burns idle fuel).
    dyn = ForwardDynamics(apu_start_s=2.0, genset_ramp=False)
    f = simulate_forward("series_phev", "ECE15", "thermostatic", dt_s=0.01, dynamics=dyn,
                         threshold_fraction=0.995)
    cranking = f.fine["apu_start_fuel_w"] > 0
    dt = np.diff(f.fine_time_s)
    engine = load_vehicle("series_phev").genset.engine
    assert f.kpis["apu_starts"] >= 1
    assert np.sum(dt[cranking]) == pytest.approx(2.0 * f.kpis["apu_starts"], abs=0.02)
    np.testing.assert_allclose(f.fine["apu_start_fuel_w"][cranking],
                               engine.idle_power_w + engine.auxiliary_power_w)
    assert np.all(f.fine["apu_power_w"][cranking] == 0.0)


def test_fuel_cell_power_is_a_first_order_lag():
    tau = 3.0
    dyn = ForwardDynamics(fuel_cell_time_constant_s=tau, apu_start=False)
    f = simulate_forward("microcab_h2ev", "ECE15", "fixed_power", power_w=2000.0, dt_s=0.01,
                         dynamics=dyn)
    p = f.fine["fuel_cell_power_state_w"]
    t = f.fine_time_s[1:]
    first = np.flatnonzero(p > 0)[0]
    at_tau = np.searchsorted(t, t[first] - 0.01 + tau)
    assert p[at_tau] == pytest.approx(2000.0 * (1 - np.exp(-1)), rel=0.01)


def test_compressor_over_temperature_shuts_the_fuel_cell_down():
    dyn = ForwardDynamics(compressor_time_constant_s=60.0)
    hot = simulate_forward("han_agv", "AGV", "fixed_power", power_w=6500.0, dt_s=0.1,
                           dynamics=dyn)
    cool = simulate_forward("han_agv", "AGV", "fixed_power", power_w=6500.0, dt_s=0.1,
                            dynamics=dataclasses.replace(dyn, compressor_limit=False))
    assert hot.kpis["fuel_cell_shutdowns"] >= 1
    assert cool.kpis["fuel_cell_shutdowns"] == 0
    assert hot.kpis["h2_g"] < cool.kpis["h2_g"]
    temp = hot.fine["compressor_temp_k"]
    assert temp.max() < dyn.compressor_max_temp_k + 1.0   # trips as soon as it crosses
    tripped = np.flatnonzero(temp > dyn.compressor_max_temp_k)[0]
    assert hot.fine["apu_power_w"][tripped + 1] == 0.0


def test_cycle_base_signals_are_exact_means_of_the_fine_run():
    f = simulate_forward("han_agv", "AGV", "fixed_power", dt_s=0.05)
    dt = np.diff(f.fine_time_s)
    fine_j = float(np.sum(f.fine["fuel_power_w"] * dt))
    assert f.kpis["fuel_energy_j"] == pytest.approx(fine_j, rel=1e-12)
    np.testing.assert_allclose(f.result.soc[-1], f.fine_state[-1, 0], rtol=0, atol=0)


def test_cli_compare_forward_json(capsys):
    from ems.cli import main
    code = main(["compare-forward", "--vehicle", "microcab_h2ev", "--cycle", "ECE15",
                 "--dt", "0.5", "--json"])
    assert code == 0
    out = cli_results(capsys.readouterr().out)
    assert [r["run"] for r in out["runs"]] == ["qss", "forward"]
    assert "consumption_h2_g_per_km" in out["runs"][0]
    shares = {s["cause"]: s for s in out["shares"]}
    # The interaction is the remainder of the one-at-a-time shares: flagged, not checked.
    assert shares["interaction"]["is_remainder"]
    assert not any(s["is_remainder"] for c, s in shares.items() if c != "interaction")
    assert {"time resolution", "driver", "apu start", "fuel cell lag"} <= set(shares)


def test_decomposition_shares_are_separate_runs_with_one_dynamic_alone():
    """Each dynamic's share equals a forward run with only it on, minus the base run.

    The base run: perfect driver, every dynamic off; its difference to the
    quasi-static run is the time-resolution share. The runs here are made
    independently of compare_forward; same inputs, so equal to round-off.
    """
    from ems.forward.compare import compare_forward
    from ems.kpis import consumption
    vehicle = load_vehicle("microcab_h2ev")
    cycle = load_cycle("ECE15")
    out = compare_forward(vehicle, cycle, dt_s=0.5)
    shares = {s["cause"]: s["delta"] for s in out["shares"]}

    def run(driver, dynamics):
        return consumption(vehicle, simulate_forward(vehicle, cycle, dt_s=0.5, driver=driver,
                                                     dynamics=dynamics,
                                                     store_fine=False).kpis)[0]

    off = ForwardDynamics.off()
    base = run(DriverParams(perfect=True), off)
    qss = consumption(vehicle, simulate(vehicle, cycle).kpis)[0]
    assert shares["time resolution"] == pytest.approx(base - qss, rel=1e-9, abs=1e-12)
    assert shares["driver"] == pytest.approx(run(DriverParams(), off) - base, rel=1e-9,
                                             abs=1e-12)
    for switch in ("apu_start", "fuel_cell_lag", "compressor_limit"):
        alone = run(DriverParams(perfect=True), dataclasses.replace(off, **{switch: True}))
        assert shares[switch.replace("_", " ")] == pytest.approx(alone - base, rel=1e-9,
                                                                 abs=1e-12), switch
    # The one switch whose quasi-static value is "on": the share of switching it off alone.
    causal = run(DriverParams(perfect=True), dataclasses.replace(off, supervisor_preview=False))
    assert shares["no look-ahead"] == pytest.approx(causal - base, rel=1e-9, abs=1e-12)


def test_cli_bad_input_exits_2(capsys):
    from ems.cli import main
    assert main(["compare-forward", "--cycle", "ECE15", "--dt", "-1"]) == 2
    assert main(["compare-forward", "--vehicle", "no_such_vehicle"]) == 2
    assert "error" in capsys.readouterr().err


@pytest.mark.parametrize("vehicle, strategy, kw", [
    ("series_phev", "thermostatic", dict(threshold_fraction=0.995)),   # driver, rint battery
    ("microcab_h2ev", "power_follower", {}),                           # Thevenin RC state
])
def test_fixed_step_agrees_with_adaptive_solve_ivp(vehicle, strategy, kw):
    # solve_ivp (RK45, rtol 1e-8) between supervisor samples against the
    # fixed 1 ms step, APU dynamics off. Observed: fuel within 2e-8,
    # SOC within 1e-8, distance within 1e-6; tolerances 50x those.
    from ems.forward.ivp import simulate_forward_ivp
    dyn = ForwardDynamics.off(supervisor_preview=False)
    ref = simulate_forward_ivp(vehicle, "ECE15", strategy, dynamics=dyn, **kw)
    f = simulate_forward(vehicle, "ECE15", strategy, dt_s=0.001, dynamics=dyn,
                         store_fine=False, **kw).kpis
    fuel = f["fuel_kg"] if "fuel_kg" in f else f["h2_g"] / 1000.0
    assert ref["fuel_kg"] > 0
    assert fuel == pytest.approx(ref["fuel_kg"], rel=1e-6)
    assert f["final_soc"] == pytest.approx(ref["final_soc"], abs=5e-7)
    assert f["driven_distance_km"] == pytest.approx(ref["driven_distance_km"], rel=5e-5)


def test_solve_ivp_check_rejects_apu_dynamics_and_batteryless_vehicles():
    from ems.forward.ivp import simulate_forward_ivp
    with pytest.raises(EmsInputError, match="switch off"):
        simulate_forward_ivp("series_phev", "ECE15", dynamics=ForwardDynamics())
    with pytest.raises(EmsInputError, match="battery"):
        simulate_forward_ivp("ice_baseline", "ECE15")


def test_step_up_bypass_follows_the_battery_voltage_at_the_fine_step():
    # han_agv (seed 000): at the fixed 3 kW the NiCd pack sits below the
    # stack voltage, so the step-up converter is bypassed on every QSS step;
    # the forward run, which evaluates the bypass at each 100 ms step from
    # the actual battery voltage, must find the same except during the 1 s
    # start-up (no stack current yet).
    q = simulate("han_agv", "AGV")
    f = simulate_forward("han_agv", "AGV", dt_s=0.1)
    assert np.all(q.signals["dcdc_bypass"] == 1.0)
    bypassed_s = float(np.sum((f.fine["dcdc_bypass"] > 0.5) * np.diff(f.fine_time_s)))
    assert bypassed_s == pytest.approx(q.kpis["duration_s"] - 1.0, abs=0.11)


def test_supervisor_holds_its_control_over_its_own_sample_time():
    dyn = ForwardDynamics.off(supervisor_preview=False)
    f = simulate_forward("microcab_h2ev", "ECE15", "power_follower", dt_s=0.1,
                         supervisor_dt_s=5.0, dynamics=dyn)
    t = f.fine_time_s[:-1]
    p = f.fine["apu_power_w"]
    window = np.floor(t / 5.0 + 1e-9)
    for w in np.unique(window):
        assert np.ptp(p[window == w]) == 0.0      # held between samples
    assert np.unique(p).size > 5                   # and it does change at samples


def test_signals_at_samples_the_fine_run_like_a_logger():
    f = simulate_forward("microcab_h2ev", "ECE15", "power_follower", dt_s=0.01)
    times = np.arange(0.0, 195.0, 0.1)
    got = f.signals_at(times, ["battery_current_a", "soc"])
    i = 1234                                   # time 12.34 s ends fine step 1233
    np.testing.assert_array_equal(f.signals_at([12.34], ["battery_current_a"])[
        "battery_current_a"], f.fine["battery_current_a"][i - 1])
    assert got["soc"][0] == f.fine_state[0, 0]
    assert got["battery_current_a"].shape == times.shape
    with pytest.raises(EmsInputError):
        f.signals_at([500.0])
    lean = simulate_forward("microcab_h2ev", "ECE15", "power_follower", dt_s=0.1,
                            store_fine=False)
    with pytest.raises(EmsInputError, match="store_fine"):
        lean.signals_at([1.0])


def test_graded_cycle_matches_the_qss_plant():
    from ems.cycles.drive_cycle import DriveCycle
    base = load_cycle("ECE15")
    grade = 0.04 * np.sin(base.time_s / 30.0)           # +-4 % hills [rad]
    hilly = DriveCycle("hilly ECE15", base.time_s, base.speed_mps, grade_rad=grade)
    q = simulate("bev", hilly)
    f = simulate_forward("bev", hilly, dt_s=1.0, driver=PERFECT, dynamics=OFF).result
    for name in ("wheel_power_w", "motor_power_w", "battery_power_w"):
        np.testing.assert_array_equal(f.signals[name], q.signals[name], err_msg=name)
    flat = simulate("bev", base)
    # the grade acts (otherwise the comparison above would prove nothing)
    assert q.kpis["battery_energy_j"] != pytest.approx(flat.kpis["battery_energy_j"], rel=1e-3)
