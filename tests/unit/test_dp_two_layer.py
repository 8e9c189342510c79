"""The DP kernel (ems.dp.solver.backward) against its NumPy references on the hybrids' problems.

The P2 and power-split packs move up to 0.008 SOC per step, 10-20 cells of a
1001-point grid (the kernel's scalar pass), and their rows lead with two
engine-off controls. Equality is to the last bit (the same arithmetic in the
same order), for the one-layer recursion and for the engine on/off state.
"""

import numpy as np
import pytest

from ems import cycles
from ems.dp import build_problem, solver
from ems.dp.parallel import build_parallel_problem
from ems.dp.power_split import build_power_split_problem
from ems.powertrains import build_plant
from ems.powertrains.parallel import build_parallel_plant
from ems.powertrains.power_split import build_power_split_plant
from ems.presets import load_vehicle


@pytest.fixture(scope="module")
def problems():
    p2 = load_vehicle("parallel_p2")
    ps = load_vehicle("power_split")
    phev = load_vehicle("series_phev")
    nedc = cycles.load("NEDC").slice(0, 250)
    return {
        # 1001 points: landings span ~10 cells (wide); 81 points: under one cell
        "p2_wide": (build_parallel_problem(build_parallel_plant(p2, nedc), nx=1001, levels=9,
                                           prune=True).problem, (0.5 - 1e-3, 0.5 + 1e-3)),
        "p2_coarse": (build_parallel_problem(build_parallel_plant(p2, nedc), nx=81,
                                             levels=7).problem, (p2.battery.soc_min,
                                                                 p2.battery.soc_max)),
        "ps_wide": (build_power_split_problem(build_power_split_plant(ps, nedc), nx=1001,
                                              levels=11, prune=True).problem,
                    (ps.initial_soc - 1e-3, ps.initial_soc + 1e-3)),
        # The series hybrid's APU state: one off control (APU off), 31 levels.
        "series": (build_problem(build_plant(phev, nedc), nx=401, nu=31, align_to=0.45),
                   (0.45 - 2e-3, 0.45 + 2e-3)),
        # Four controls: every pair tested on its own (kernels._each_best), not the range walk.
        "series_few": (build_problem(build_plant(phev, nedc), nx=401, nu=4, align_to=0.45),
                       (0.45 - 2e-3, 0.45 + 2e-3)),
    }


@pytest.mark.parametrize("name", ["p2_wide", "p2_coarse", "ps_wide", "series_few"])
def test_one_layer_equals_numpy_reference_bit_for_bit(problems, name):
    problem, window = problems[name]
    v, pol, lines, v_all = solver.backward(problem, window, keep_cost_to_go=True)
    v_np, pol_np, lines_np, v_all_np = solver.backward(problem, window, implementation="numpy",
                                                       keep_cost_to_go=True)
    assert np.isfinite(v).sum() > 10
    assert np.array_equal(v_all, v_all_np) and np.array_equal(pol, pol_np)
    for key in ("lo_v", "hi_v", "lo_x", "hi_x"):
        assert np.array_equal(lines[key], lines_np[key])


@pytest.mark.parametrize("name", ["p2_wide", "ps_wide", "series", "series_few"])
def test_two_layers_equal_numpy_reference_bit_for_bit(problems, name):
    """The engine (APU) state: each layer's stage over its own columns
    (ems.dp.solver.backward) against the vectorised recursion over every pair
    (ems.dp.kernels.backward_two_layer_numpy)."""
    problem, window = problems[name]
    start = 1e-3
    v_off, (p_off, p_on), lines, v_on = solver.backward(problem, window, start_cost_kg=start)
    r_off, (q_off, q_on), _, r_on = solver.backward(problem, window, start_cost_kg=start,
                                                    implementation="numpy")
    assert np.isfinite(v_off).sum() > 10
    assert np.array_equal(v_off, r_off) and np.array_equal(v_on, r_on)
    assert np.array_equal(p_off.astype(np.int64), q_off)
    assert np.array_equal(p_on.astype(np.int64), q_on)
    # Starts cost fuel: never below the one-layer values, and above them somewhere.
    v_free = solver.backward(problem, window)[0]
    both = np.isfinite(v_off) & np.isfinite(v_free)
    assert np.all(v_off[both] >= v_free[both] - 1e-15)
    assert np.any(v_off[both] > v_free[both] + 1e-6)


def test_landings_do_span_many_cells(problems):
    """The problem really is wide: next SOCs of one state cover more than three cells."""
    problem, window = problems["p2_wide"]
    dx = problem.soc_grid[1] - problem.soc_grid[0]
    q = problem.bounds[0]
    e = problem.ocv_v[500]
    p = problem.battery_power_w
    moved = np.abs(p).max(axis=1) / e * problem.dt_s / q   # about I dt / Q
    assert moved.max() / dx > 5
