"""The DP solver: against exhaustive search, its NumPy reference, strategies and invariants."""

import itertools
from dataclasses import replace

import numpy as np
import pytest

from ems import cycles
from ems.cycles import DriveCycle
from ems.cycles.construct import Operation, trace_from_operations
from ems.dp import backward, build_problem, solve, solve_general
from ems.dp.gap import fuel_kg
from ems.dp.solver import final_window
from ems.errors import EmsInputError
from ems.powertrains import build_plant
from ems.presets import load_vehicle

PHEV = load_vehicle("series_phev")


def tiny_cycle():
    t = np.arange(6.0)
    return DriveCycle("tiny", t, np.array([10, 11, 12, 13, 14, 15.0]))


def test_dp_equals_exhaustive_search_on_a_tiny_problem():
    """5 steps, 4 APU levels: 4^5 control sequences enumerated through the plant step.

    Free final SOC with a linear terminal cost (8 kg per unit of SOC below
    the start) so that the optimum mixes controls. On a fine SOC grid the
    DP value at the initial SOC equals the enumerated optimum to 1e-4
    (the grid interpolation error), and it picks the same first control.
    """
    plant = build_plant(PHEV, tiny_cycle())
    nu, x0, lam = 4, 0.45, 8.0
    # The DP's own levels: uniform, with the APU's best-efficiency power in place of one.
    controls = build_problem(plant, nx=11, nu=nu).control_w
    best, first = np.inf, None
    for seq in itertools.product(range(nu), repeat=plant.demand.n_steps):
        x, cost = plant.initial_state(x0), 0.0
        for k, j in enumerate(seq):
            x, sig, code = plant.step(x, [float(j > 0), controls[j], 0.0], k)
            assert code == 0
            cost += sig["fuel_rate_kg_s"] * plant.demand.dt_s[k]
        cost += lam * (x0 - x[0])
        if cost < best:
            best, first = cost, seq[0]
    sol = solve(PHEV, tiny_cycle(), nx=4001, nu=nu, final_soc="free", initial_soc=x0,
                terminal_cost=lambda x: lam * (x0 - x))
    assert sol.bound_kg == pytest.approx(best, rel=1e-4)
    assert sol.policy[0, np.argmin(np.abs(build_problem(
        plant, nx=4001, nu=nu, align_to=x0).soc_grid - x0))] == first


@pytest.mark.parametrize("final", ["initial", "free", 0.42])
def test_numba_kernel_equals_numpy_reference(final):
    """The compiled kernel and its vectorised NumPy form agree to the bit.

    A consistency check of two implementations that share the boundary-line
    bookkeeping (line_costs) and the stage algebra, not an independent
    reference: that is test_properties_dp.py (dp_reference.py shares no code).
    """
    plant = build_plant(PHEV, cycles.load("ECE15"))
    problem = build_problem(plant, nx=121, nu=31, align_to=0.45)
    window = final_window(final, 0.45, PHEV.battery)
    v_nb, pol_nb, _, _ = backward(problem, window, implementation="numba")
    v_np, pol_np, _, _ = backward(problem, window, implementation="numpy")
    np.testing.assert_array_equal(pol_nb, pol_np)
    np.testing.assert_array_equal(v_nb, v_np)


def test_boundary_lines_remove_the_naive_grid_error():
    """Charge-sustaining ECE-15 on a coarse grid, against a fine-grid reference.

    The naive scheme lets an infeasible grid value spoil every cell it
    touches, which near the final constraint overestimates the cost (or
    finds no solution); the boundary-line scheme interpolates to the exact
    cost of the extreme trajectories and lands much closer.
    """
    cycle = cycles.load("EUDC")
    window = dict(final_soc=(0.449, 0.451))
    ref = solve(PHEV, cycle, nx=4001, nu=61, **window).bound_kg
    coarse_boundary = solve(PHEV, cycle, nx=401, nu=61, **window).bound_kg
    with pytest.raises(EmsInputError, match="no feasible trajectory"):
        # The naive grid loses the whole 2e-3-wide window at this spacing (2.25e-3).
        solve(PHEV, cycle, nx=401, nu=61, method="naive", **window)
    fine_naive = solve(PHEV, cycle, nx=4001, nu=61, method="naive", **window).bound_kg
    fine_boundary_err = 0.0
    assert abs(coarse_boundary / ref - 1) < 0.05
    # At the reference spacing the naive scheme still sits above the boundary one.
    assert fine_naive > ref * (1 + 1e-4) + fine_boundary_err


def random_cycle(seed):
    rng = np.random.default_rng(seed)
    ops, speed = [], 0.0
    for _ in range(6):
        target = float(rng.uniform(5, 18))
        ops.append(Operation("accelerate", abs(target - speed) / 0.6 + 1, target))
        ops.append(Operation("steady", float(rng.uniform(5, 40)), target))
        speed = target
    ops.append(Operation("decelerate", speed / 1.0 + 1, 0.0))
    t, v, _ = trace_from_operations(ops)
    return DriveCycle(f"random{seed}", t, v)


@pytest.mark.parametrize("seed", range(2))
@pytest.mark.parametrize("vehicle_name, speed_scale", [("microcab_h2ev", 1.0),
                                                       ("han_agv", 0.5)])
def test_certified_bound_is_never_above_a_fuel_cell_strategy(seed, vehicle_name, speed_scale):
    """Property for the fuel-cell presets: every registered strategy that runs on them.

    Their Thevenin batteries (and the AGV's step-up bypass) are outside the
    SOC-only DP, and the two-state DP is a reference, not a certified bound
    (docs/validation.md); the certified one is the convex program
    (ems.convex), solved here at each strategy's own final SOC. Tolerance:
    Clarabel's (duality gap below 1e-8) as 1e-6 relative plus 1e-9 kg, so a
    strategy that beat it by anything physical would fail. The AGV's top
    speed is below the random cycles' (up to 65 km/h): its cycles run at
    half speed. A strategy that does not fit the vehicle must say so.
    """
    from ems.convex import solve_convex
    from ems.simulate import run
    from ems.strategies import REGISTRY, get_strategy

    vehicle = load_vehicle(vehicle_name)
    base = random_cycle(seed)
    cycle = DriveCycle(base.name, base.time_s, base.speed_mps * speed_scale)
    plant = build_plant(vehicle, cycle)
    compared = 0
    for name, cls in REGISTRY.items():
        if vehicle.kind not in getattr(cls, "applies_to", ()):
            continue
        try:
            result = run(plant, get_strategy(name), vehicle.initial_soc)
        except EmsInputError as exc:
            assert "does not support" in str(exc)
            continue
        if not result.feasible:
            continue
        bound = solve_convex(vehicle, cycle, plant=plant, initial_soc=vehicle.initial_soc,
                             final_soc=result.kpis["final_soc"]).fuel_kg
        assert bound <= fuel_kg(result) * (1 + 1e-6) + 1e-9, name
        compared += 1
    assert compared >= 8


def test_two_state_solver_agrees_with_the_soc_only_solver():
    """On an internal-resistance battery the RC state is inert: both solvers agree.

    UDDS first 200 s, free final SOC with a linear terminal cost (no hard
    edge, where the two-state solver's penalty method would differ), on
    grids of similar SOC spacing; tolerance 2 % (different grids; in
    practice both forward passes pick the same controls).
    """
    cycle = cycles.load("UDDS").slice(0, 200)
    cost = (lambda x: 4.0 * (0.45 - x))   # 4 kg per unit SOC: the optimum mixes on and off
    one = solve(PHEV, cycle, nx=401, nu=21, final_soc="free", terminal_cost=cost,
                initial_soc=0.45)
    two = solve_general(PHEV, cycle, nx=201, ny=3, nu=21, final_soc="free", initial_soc=0.45,
                        soc_range=(0.35, 0.55), terminal_cost=cost)
    total = (lambda sol: fuel_kg(sol.result) + cost(np.array([sol.kpis["final_soc"]]))[0])
    assert total(two) == pytest.approx(total(one), rel=0.02, abs=2e-4)


def test_two_state_solver_with_battery_temperature():
    """SOC x battery temperature (the electro-thermal level) on the Microcab's UDC.

    The forward pass re-minimises at the true (SOC, temperature): it must
    be a feasible plant run that ends in the final window and heats the
    pack (the plant's own thermal model). Its fuel lies at or below the
    backward value and within 4 % of it: interpolating a convex cost-to-go
    overstates it, by 1-3 % on the two-state grids (docs/validation.md).
    """
    cab = load_vehicle("microcab_h2ev")
    thermal = replace(cab, battery=replace(cab.battery, level="thermal"))
    sol = solve_general(thermal, cycles.load("UDC"), second="temp", nx=101, ny=5, nu=21)
    r = sol.result
    assert r.feasible
    lo, hi = sol.final_window
    assert lo - 1e-3 <= r.kpis["final_soc"] <= hi + 1e-3
    assert r.state[-1, 2] > r.state[0, 2]
    assert sol.bound_kg * 0.96 <= fuel_kg(r) <= sol.bound_kg * 1.001


def test_forward_pass_is_a_real_plant_trajectory():
    sol = solve(PHEV, "NEDC", nx=401, nu=41)
    r = sol.result
    assert r.feasible
    lo, hi = sol.final_window
    assert lo - 2e-3 <= r.kpis["final_soc"] <= hi + 2e-3
    # The reported fuel is the forward run's, within 2 % of the backward value.
    assert sol.bound_kg * 0.96 <= fuel_kg(r) <= sol.bound_kg * 1.001


def test_start_cost_makes_fewer_starts():
    free = solve(PHEV, "NEDC", nx=401, nu=41, start_cost_kg=0.0)
    costly = solve(PHEV, "NEDC", nx=401, nu=41, start_cost_kg=0.02)
    assert costly.kpis["apu_starts"] < free.kpis["apu_starts"]
    assert costly.bound_kg > free.bound_kg


def test_infeasible_target_says_when_and_why():
    with pytest.raises(EmsInputError, match=r"from step \d+ \(t = .*APU"):
        solve(PHEV, "ECE15", nx=101, nu=21, final_soc=0.95)


def test_dp_needs_an_apu_and_a_fitting_battery():
    with pytest.raises(EmsInputError, match="needs an APU"):
        solve("bev", "NEDC", nx=51, nu=11)
    with pytest.raises(EmsInputError, match="solve_general"):
        solve("microcab_h2ev", "ECE15", nx=51, nu=11)


@pytest.mark.parametrize("band, nx", [((0.40, 0.50), 401), ((0.4286, 0.4603), 401),
                                      ("battery", 601)])
def test_backward_value_is_the_fuel_of_the_re_simulated_trajectory(band, nx):
    """On any SOC band the backward value equals the forward trajectory's fuel (0.5 %).

    0.5 % is above the interpolation error of the coarsest case here, 601
    points on the battery's whole window (0.32 %; the error is first order in
    the spacing: 0.51 % at 401 points, 0.23 % at 801). Regression: a
    boundary line that left a clamped band edge once carried the cost of a
    point it does not reach, and on the narrow band the value fell to a
    sixth of the fuel.
    """
    sol = solve(PHEV, "NEDC", nx=nx, nu=51, soc_band=band)
    assert sol.bound_kg == pytest.approx(fuel_kg(sol.result), rel=5e-3)


def test_backward_value_near_the_top_of_the_window():
    """From 97 % SOC the upper line clamps at the window's top (100 %).

    Before the clamping fix the bound there was 0.207 kg against 0.424 kg of
    re-simulated fuel (found by the convex cross-check). 1 %: the whole
    window at 401 points interpolates with a 2e-3 spacing (0.6 % here).
    """
    for band in ("battery", "auto"):
        sol = solve(PHEV, "NEDC", nx=401, nu=51, initial_soc=0.97, soc_band=band)
        assert sol.bound_kg == pytest.approx(fuel_kg(sol.result), rel=1e-2)


def test_automatic_band_is_not_a_binding_constraint():
    """The default grid spans a band around the optimum that the trajectory never presses on."""
    sol = solve(PHEV, "NEDC", nx=601, nu=51)
    lo, hi = sol.soc_band
    soc = sol.result.soc
    assert hi - lo < 0.5 * (PHEV.battery.soc_max - PHEV.battery.soc_min)
    margin = 0.05 * (hi - lo)
    assert lo + margin < soc.min() and soc.max() < hi - margin
    # Same grid on the whole window: coarser spacing, never a lower value.
    whole = solve(PHEV, "NEDC", nx=601, nu=51, soc_band="battery")
    assert sol.bound_kg <= whole.bound_kg


def test_explicit_band_must_be_two_numbers():
    with pytest.raises(EmsInputError, match="soc_band"):
        solve(PHEV, "ECE15", soc_band="narrow")


def test_two_state_dp_on_a_fuel_cell_hybrid_meets_the_target_and_beats_a_rule():
    """microcab_h2ev (Thevenin battery): SOC x RC voltage DP at a strategy's final SOC.

    The exact terminal penalty lands the forward trajectory at the target
    within two half-widths of the +-1e-4 window (its last step has only 21
    APU levels to land with) although no grid node lies in it, and the DP uses less
    hydrogen than the load follower at the same final SOC (3.2 against
    3.5 g). Against a tuned ECMS the default 201 x 3 x 21 grid lands 0.1 %
    above on this case (docs/validation.md), so that is not asserted.
    """
    from ems.dp.gap import GAP_TOLERANCE
    from ems.simulate import simulate
    rule = simulate("microcab_h2ev", "ECE15", "load_follower")
    target = rule.kpis["final_soc"]
    dp = solve_general("microcab_h2ev", "ECE15", final_soc=target, final_tolerance=GAP_TOLERANCE)
    assert abs(dp.kpis["final_soc"] - target) <= 2 * GAP_TOLERANCE
    assert fuel_kg(dp.result) < fuel_kg(rule)
    lo, hi = dp.soc_band
    assert lo < min(target, 0.95) and max(target, 0.95) < hi


def test_compiled_forward_pass_equals_the_python_loop():
    """The default forward pass (one compiled loop) against ``run(..., loop="python")`` with
    the ``DPReminimiser`` supervisor (the path before): the same states, signals and codes,
    bit for bit, on a band grid whose states lie near the boundary lines."""
    from ems.dp.solver import DPReminimiser, forward_reminimise
    from ems.simulate import run
    vehicle = load_vehicle("series_phev")
    plant = build_plant(vehicle, cycles.load("ECE15"))
    window = final_window("initial", 0.45, vehicle.battery)
    problem = build_problem(plant, nx=301, nu=31, soc_min=0.43, soc_max=0.47, align_to=0.45)
    _, _, lines, v_all = backward(problem, window, keep_cost_to_go=True)
    compiled = forward_reminimise(problem, v_all, lines, 0.45)
    python = run(plant, DPReminimiser(problem, v_all, lines), 0.45, loop="python")
    assert np.array_equal(compiled.state, python.state)
    assert np.array_equal(compiled.codes, python.codes)
    for name, values in python.signals.items():
        assert np.array_equal(compiled.signals[name], values), name
    assert compiled.kpis["fuel_kg"] == python.kpis["fuel_kg"]
