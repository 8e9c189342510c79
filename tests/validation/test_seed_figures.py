"""The presets against the published figures of the seed papers.

Each test names the figure, its source and the tolerance with the reason.
Where the described system cannot reproduce a published figure, the test is
an ``xfail(strict=True)`` at the honest tolerance, with the cause; it fails
loudly if a change ever makes the figure match, so the explanation in
``docs/validation.md`` gets revisited. Numbers: docs/validation.md.
"""

import numpy as np
import pytest
from dataclasses import replace

from ems import cycles
from ems.components.auxiliaries import AuxiliaryLoad
from ems.presets import load_vehicle, with_qss_maps
from ems.simulate import simulate
from ems.dp.gap import grid_convergence


# ------------------------------------------------------------------ seed 003
@pytest.fixture(scope="module")
def phev_qss(qss_dir):
    return with_qss_maps("series_phev", qss_dir)


@pytest.fixture(scope="module")
def qss_nedc(qss_dir):
    """The NEDC file the seed 003 QSS model ran (40 s pre-idle, ETH gear signal)."""
    return cycles.read_csv(qss_dir / "cycles" / "Europe_NEDC.csv")


def ece_and_eudc_on_time(result, eudc_start_s):
    on = result.signals["apu_on"] > 0
    t = result.time_s[1:]
    return on[t <= eudc_start_s].sum(), on[t > eudc_start_s].sum()


def test_seed003_engine_stays_off_in_the_urban_part(phev_qss, qss_nedc):
    """Seed 003 sec. 6.3: off through all four ECE-15 segments, on again in the EUDC.

    The paper reads the restart "near t = 1020 s" off its Fig. 15; with the
    listed controller the restart is when the charge crosses 90 % of its
    initial value, which on the QSS NEDC (EUDC from 820 s) we find within
    100 s of that reading (the tolerance: a value read off a plot, and a
    crossing time that moves with the battery draw of the EUDC).
    """
    r = simulate(phev_qss, qss_nedc, "thermostatic")
    urban, extra_urban = ece_and_eudc_on_time(r, 820.0)
    assert urban == 0 and extra_urban > 0
    first_on = r.time_s[1:][r.signals["apu_on"] > 0][0]
    assert abs(first_on - 1020.0) <= 100.0
    assert r.kpis["apu_starts"] == 1


def test_seed003_published_final_soc_breaks_the_energy_balance(phev_qss):
    """Seed 003 Table 3: 45 % -> 78.86 % SOC with the engine on 10.8 % of 1180 s.

    Raising the charge by that much stores the OCV-weighted charge
    Q * integral(U_oc dq) in the battery; delivered in 127 s of engine-on
    time it needs a mean generator output far above the generator's
    limit (QSS map x 6). The published triple cannot all hold.
    """
    battery = phev_qss.battery
    q = np.linspace(0.45, 0.7886, 200)
    stored_j = battery.capacity_c * np.trapezoid(battery.ocv(q), q)
    on_time_s = 0.108 * 1180.0
    needed_w = stored_j / on_time_s
    generator_max_w = phev_qss.genset.generator.max_power_w
    assert needed_w > 2 * generator_max_w
    # ... and the listed operating point (480 rad/s, 25 N m) gives 12 kW: 14 times less.
    assert needed_w > 13 * 480.0 * 25.0


def test_seed003_listed_controller_cannot_charge_at_the_start(phev_qss):
    """Seed 003 sec. 6.2 says the engine charges from 45 % to 100 % at t = 0.

    The listed code charges only while Q < 0.9 Q_0, i.e. never at the start
    (0.45 > 0.405): our run has no engine at t < 780 s on the regulation NEDC.
    """
    r = simulate(phev_qss, "NEDC", "thermostatic")
    urban, _ = ece_and_eudc_on_time(r, 780.0)
    assert urban == 0
    assert r.kpis["final_soc"] < 0.45


@pytest.mark.xfail(strict=True, reason="seed 003 Table 3 (1.770 L/100 km) is not reproducible by "
                   "the listed controller: see docs/validation.md (we find 1.21 on the QSS maps "
                   "and 3.3 on the shipped, displacement-consistent maps)")
def test_seed003_thermostatic_fuel_matches_published(phev_qss, qss_nedc):
    """1.770 L/100 km within 10 % (the paper's other figures are inconsistent, see above)."""
    r = simulate(phev_qss, qss_nedc, "thermostatic")
    assert r.kpis["fuel_l_per_100km"] == pytest.approx(1.770, rel=0.10)


def test_seed003_ice_baseline(qss_dir, qss_nedc):
    """Seed 003 Table 4: ICE baseline 7.0 L/100 km on NEDC.

    Run on the QSS Otto map with its efficiency kept at 1.6 L and on the
    QSS NEDC with its gear signal. Tolerance 15 %: the paper gives no
    parameter of its baseline beyond "conventional" (engine inertia, gear
    strategy and idle handling are ours), and the QSS displacement rule read
    literally (fuel map not scaled) gives 2.6 L/100 km, an engine 2.3 times
    more efficient than its map, so the paper cannot have used it.
    """
    consistent = with_qss_maps("ice_baseline", qss_dir, fuel_scales_with_displacement=True)
    r = simulate(consistent, qss_nedc)
    assert r.kpis["fuel_l_per_100km"] == pytest.approx(7.0, rel=0.15)
    literal = simulate(with_qss_maps("ice_baseline", qss_dir), qss_nedc)
    assert literal.kpis["fuel_l_per_100km"] < 0.5 * 7.0


def test_shipped_maps_against_qss_maps(qss_dir, qss_nedc):
    """The shipped parametric fits stand in for the QSS maps (fit errors in the TOML).

    ICE baseline (engine map only): within 10 % of the displacement-
    consistent QSS map on the same cycle; the Willans fit's 1.9 % rms
    fuel-flow error and the 2 % full-load fit leave that much at low load.
    """
    consistent = with_qss_maps("ice_baseline", qss_dir, fuel_scales_with_displacement=True)
    ref = simulate(consistent, qss_nedc).kpis["fuel_l_per_100km"]
    ours = simulate("ice_baseline", qss_nedc).kpis["fuel_l_per_100km"]
    assert ours == pytest.approx(ref, rel=0.10)


# ------------------------------------------------------------------ seed 002
@pytest.mark.xfail(strict=True, reason="seed 002 Table 3 (102 Wh/km on UDC, EV mode): we find "
                   "78 Wh/km with full regeneration and no auxiliaries; the motor map is not "
                   "published, regeneration and the 400 W electronics are open (docs/validation.md)")
def test_seed002_microcab_udc_energy():
    """102 Wh/km at the battery on 8 x UDC in EV mode, within 10 %."""
    r = simulate("microcab_h2ev", "8xUDC", "battery_only")
    assert r.kpis["battery_wh_per_km"] == pytest.approx(102.0, rel=0.10)


def test_seed002_eight_udc_distance():
    """Seed 002 sec. 5.1.1: 8 UDC = 7.95 km (simulated 7.951, test 7.952).

    Tolerance 3 %: 7.951 km is 8 x 0.994 km, the UDC distance often quoted
    (and the QSS ECE_R15 file's 1.005 km is between); the regulation's
    operation table integrates to 1.0146 km (R83 prints 1.013), 8.12 km.
    """
    assert cycles.load("8xUDC").distance_m / 1000 == pytest.approx(7.95, rel=0.03)


# ------------------------------------------------------------------ seed 000
@pytest.fixture(scope="module")
def agv_no_ac():
    """The AGV as the paper simulated it: no A/C (sec. 2.3), no regeneration."""
    return replace(load_vehicle("han_agv"), auxiliary=AuxiliaryLoad())


def test_seed000_peak_wheel_power(agv_no_ac):
    """Fig. 3: peak wheel power about 7.5 kW, at the end of the 1.2 m/s2 run-up to 7.5 m/s.

    The AGV's mass is not published: it was estimated from this figure, so
    the comparison with 7.5 kW (15 %, read off a plot) is the calibration
    target, not a validation. What can fail independently is the physics of
    the peak: at the step of largest wheel power it must equal
    (m (1 + rotating fraction) a + m g c_r + rho c_d A v^2 / 2) v with the
    preset's numbers, to round-off.
    """
    r = simulate(agv_no_ac, "AGV", "battery_only")
    p = r.signals["wheel_power_w"]
    k = int(np.argmax(p))
    body = agv_no_ac.body
    v, a = r.signals["speed_mps"][k], r.signals["acceleration_mps2"][k]
    force = (body.mass_kg * (1 + body.rotating_mass_fraction) * a
             + body.mass_kg * 9.81 * body.rolling_resistance_coefficient
             + 0.5 * body.air_density_kg_m3 * body.drag_coefficient * body.frontal_area_m2 * v ** 2)
    assert p[k] == pytest.approx(force * v, rel=1e-9)
    assert 1.0 <= a <= 1.4 and 5.0 <= v <= 7.5  # the run-up of Fig. 3, not another peak
    assert p[k] == pytest.approx(7500.0, rel=0.15)


def test_seed000_peak_demand_with_air_conditioning():
    """Fig. 4: peak power demand about 12 kW (drive plus the 1.3 kW A/C high level).

    Tolerance 15 %: read off a plot; motor efficiency is an estimate.
    """
    r = simulate("han_agv", "AGV", "battery_only")
    assert r.signals["bus_power_w"].max() == pytest.approx(12000.0, rel=0.15)


def test_seed000_braking_power_is_set_by_the_deceleration(agv_no_ac):
    """Fig. 3 shows "almost 20 kW" available while decelerating.

    At the paper's 1.2 m/s2 mean deceleration from 7.5 m/s the wheels can
    only return m_eq a v minus the road load, about 6 kW: 20 kW needs about
    3.5 m/s2, so the paper's deceleration cannot be uniform. We check our
    braking peak against the hand formula; the 20 kW is not reproduced.
    """
    r = simulate(agv_no_ac, "AGV", "battery_only")
    body = agv_no_ac.body
    v = 0.5 * (7.5 + 6.3)
    road = body.rolling_resistance_coefficient * body.mass_kg * 9.81 + 0.5 * 1.18 * \
        body.drag_coefficient * body.frontal_area_m2 * v ** 2
    expected = (body.equivalent_mass_kg * 1.2 - road) * v
    assert -r.signals["wheel_power_w"].min() == pytest.approx(expected, rel=0.01)
    assert -r.signals["wheel_power_w"].min() < 0.5 * 20000.0


def part_cycle_voltage_swing(result, cycle):
    u = result.signals["battery_voltage_v"]
    phase = cycle.phase[1:]
    return np.array([np.ptp(u[phase == f"part_{i:02d}"]) for i in range(1, 13)])


@pytest.mark.xfail(strict=True, reason="seed 000 sec. 4: ~7 V swing per part cycle battery-only; "
                   "its own R2 = 29 mOhm, R1 = 16 mOhm, C = 25000 F give ~3 V at our ~8.4 kW "
                   "peak; 7 V needs ~155 A through R2 + R1 (docs/validation.md)")
def test_seed000_battery_voltage_swing(agv_no_ac):
    """About 7 V per part cycle without charging, within 25 % (read off Fig. 8-9)."""
    cycle = cycles.load("AGV")
    r = simulate(agv_no_ac, cycle, "battery_only")
    assert part_cycle_voltage_swing(r, cycle).mean() == pytest.approx(7.0, rel=0.25)


def test_seed000_charging_reduces_the_voltage_swing(agv_no_ac):
    """Sec. 4: with fixed-power charging the swing is smaller (7 V -> 5 V, ratio 0.71).

    The charging current shifts the operating point where the battery
    carries less of the peaks: smaller in every one of the 12 part cycles,
    not only on average. The published ratio is checked (and not met) below.
    """
    cycle = cycles.load("AGV")
    alone = part_cycle_voltage_swing(simulate(agv_no_ac, cycle, "battery_only"), cycle)
    charged = part_cycle_voltage_swing(simulate(agv_no_ac, cycle, "fixed_power"), cycle)
    assert alone.size == charged.size == 12
    assert np.all(charged < alone)


@pytest.mark.xfail(strict=True, reason="seed 000 sec. 4: 7 V -> 5 V (ratio 0.71); ours about "
                   "0.92: the paper's charger delivers most of the peak current in the bypassed "
                   "phases, ours too little (docs/validation.md)")
def test_seed000_charging_voltage_swing_ratio(agv_no_ac):
    """The published ratio 5/7 = 0.71 within 15 % (both swings read off Fig. 8-9)."""
    cycle = cycles.load("AGV")
    alone = part_cycle_voltage_swing(simulate(agv_no_ac, cycle, "battery_only"), cycle)
    charged = part_cycle_voltage_swing(simulate(agv_no_ac, cycle, "fixed_power"), cycle)
    assert charged.mean() / alone.mean() == pytest.approx(5.0 / 7.0, rel=0.15)


# ------------------------------------------------------------ seed 003 DP
def seed003_terminal_penalty_kg(soc, lam=10.0):
    """Seed 003 eq. (14): lambda (Q_N - Q_0)^2 / (V_OC H_f rho_f), Q in A s, read as litres."""
    q0 = 141.0 * 3600.0
    return lam * ((soc - 0.45) * q0) ** 2 / (130.0 * 43.2e6 * 0.74) * 0.74


def fuel_energy_floor_l_per_100km(vehicle, cycle, final_soc):
    """Least fuel any controller can use: net bus energy at the genset's best efficiency.

    A charge-sustaining run must make the cycle's net electrical energy
    (motor and auxiliaries, regeneration included) from fuel, less what the
    battery gives up by ending lower; battery losses only add to it.
    """
    from ems.components.engine import optimal_operating_line
    from ems.powertrains import build_plant
    plant = build_plant(vehicle, cycle)
    d = plant.demand
    bus_j = float(np.sum(d.bus_power_w * d.dt_s))
    b = vehicle.battery
    q = np.linspace(final_soc, 0.45, 50)
    released_j = b.capacity_c * np.trapezoid(b.ocv(q), q)
    line = optimal_operating_line(vehicle.genset)
    best_eff = float(np.max(line.power_w / line.fuel_power_w))
    fuel_kg = (bus_j - released_j) / best_eff / vehicle.genset.engine.fuel_lhv_j_per_kg
    return fuel_kg / vehicle.genset.engine.fuel_density_kg_per_l / (d.distance_m / 1e5), best_eff


def test_seed003_dp_bound_breaks_the_energy_balance(qss_dir, qss_nedc):
    """Seed 003 Table 3: DP 1.285 L/100 km ending at about 44.8 % SOC.

    No controller can use less than the energy floor: the cycle's net bus
    energy, less the charge given up by ending at 44.8 %, made at the
    genset's best efficiency. With the Otto map at its own efficiency
    (genset at best 29 %) the floor is about 2.8 times the published bound;
    even on the toolbox's literal maps (an engine 2.3 times more efficient
    than its map, genset 64 %) it is 1.65. The published bound is below
    both. Our DP on either reading stays above its floor.
    """
    consistent = with_qss_maps("series_phev", qss_dir, fuel_scales_with_displacement=True)
    floor, eff = fuel_energy_floor_l_per_100km(consistent, qss_nedc, 0.448)
    assert eff < 0.30
    assert floor > 2.5 * 1.285
    literal = with_qss_maps("series_phev", qss_dir)
    floor_literal, eff_literal = fuel_energy_floor_l_per_100km(literal, qss_nedc, 0.448)
    assert eff_literal > 0.6 and floor_literal > 1.285
    from ems.dp import solve
    for vehicle, f in ((consistent, floor), (literal, floor_literal)):
        sol = solve(vehicle, qss_nedc, nx=401, nu=41)
        assert sol.kpis["fuel_l_per_100km"] >= f


@pytest.mark.xfail(strict=True, reason="seed 003 Table 3 DP (1.285 L/100 km) is below the energy "
                   "floor of a map-consistent engine; on the toolbox's literal maps with the "
                   "paper's own formulation we find 2.02 (docs/validation.md)")
def test_seed003_dp_formulation_reproduces_published_bound(qss_dir, qss_nedc):
    """Their formulation: 101 SOC points, 21 controls, quadratic terminal penalty (lambda 10)."""
    from ems.dp import solve
    literal = with_qss_maps("series_phev", qss_dir)
    sol = solve(literal, qss_nedc, nx=101, nu=21, final_soc="free",
                terminal_cost=seed003_terminal_penalty_kg)
    assert sol.kpis["fuel_l_per_100km"] == pytest.approx(1.285, rel=0.10)


def test_default_dp_grid_is_within_0_2_percent_of_the_converged_bound():
    """Issue 4: the default grid (1001 SOC x 101 APU levels) within 0.2 % of the converged bound.

    series_phev on NEDC, charge-sustaining. Both spacings are halved per
    level; the converged value is the Richardson extrapolation of the three
    levels. Refining one spacing at a time (docs/validation.md) puts the
    default 0.15 % above the converged value, most of it from the APU levels.
    """
    conv = grid_convergence("series_phev", "NEDC", grids=((1001, 101), (2001, 201), (4001, 401)))
    default = conv["rows"][0]
    assert np.isfinite(conv["order"]) and conv["order"] > 0.5
    assert 0.0 <= default["error_vs_extrapolated"] < 2e-3
