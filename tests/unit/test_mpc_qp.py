"""The OSQP MPC: closed loop on the real plant, the QP it builds, failures and inputs."""

import numpy as np
import pytest

from ems import cycles
from ems.dp import solve
from ems.dp.gap import fuel_kg
from ems.errors import EmsInputError
from ems.powertrains import build_plant
from ems.presets import load_vehicle
from ems.simulate import run, simulate
from ems.strategies import get_strategy
from ems.strategies.base import Observation
from ems.strategies.mpc_qp import MpcQp

PHEV = load_vehicle("series_phev")


@pytest.fixture(scope="module")
def nedc_plant():
    return build_plant(PHEV, cycles.load("NEDC"))


@pytest.mark.parametrize("predictor, tolerance", [("preview", 0.005), ("causal", 0.01)])
def test_closed_loop_is_feasible_charge_sustaining_and_not_below_the_dp(nedc_plant, predictor,
                                                                       tolerance):
    """Feasible; final SOC within 0.5 % (preview) / 1 % (causal) of the start; fuel not
    below the DP bound re-solved at the MPC's own final SOC (1 %: the DP's grid error
    on NEDC at 1001 x 101, docs/validation.md "DP bound")."""
    mpc = MpcQp(predictor=predictor)
    result = run(nedc_plant, mpc, 0.45, loop="python")
    assert result.feasible
    assert abs(result.kpis["final_soc"] - 0.45) < tolerance
    dp = solve(PHEV, nedc_plant.cycle, plant=nedc_plant, final_soc=result.kpis["final_soc"],
               final_tolerance=1e-4)
    assert fuel_kg(result) >= fuel_kg(dp.result) * (1 - 1e-2)
    assert mpc.solve_count == nedc_plant.demand.n_steps
    if predictor == "preview":
        # Knowing the next 20 s, it comes within a few per cent of the optimum.
        assert fuel_kg(result) < 1.05 * fuel_kg(dp.result)
        assert mpc.failures == 0


def test_qp_energy_map_reproduces_the_fitted_battery_at_the_linearisation_point(nedc_plant):
    """At the guess it is linearised around, the QP's predicted energies equal the stored
    energy of the fitted battery driven at those powers (the tangent touches the curve)."""
    mpc = MpcQp(horizon=10)
    mpc.reset(nedc_plant, 0.45)
    mpc.u_prev = np.full(10, 20.0)  # kW: the guess is the previous plan shifted
    k = 40
    obs = Observation(k, float(nedc_plant.demand.time_s[k]), 0.45,
                      float(nedc_plant.demand.bus_power_w[k]), nedc_plant.initial_state(0.45))
    mpc.step(obs)
    h = mpc.horizon
    e0 = float(mpc.battery.energy_j(0.45))
    guess = np.full(h, 20.0)
    p_b = nedc_plant.demand.bus_power_w[k:k + h] - mpc.eta * guess * 1e3
    expected = e0 - np.cumsum(mpc.battery.chemical_power_w(p_b) * nedc_plant.demand.dt_s[k:k + h])
    a = mpc.A.toarray()[h:]
    # Rows h.. of A u + offsets give E_j - E0 in kJ; the offset is read from the bounds.
    offset = (mpc.e_min_kj - e0 * 1e-3) - mpc.l[h:]
    predicted = e0 + 1e3 * (offset + a @ guess)
    assert np.allclose(predicted, expected, rtol=0, atol=1.0)


def test_solver_failures_fall_back_and_are_counted(nedc_plant):
    mpc = MpcQp(max_iter=1)
    result = run(nedc_plant, mpc, 0.45, loop="python")
    assert mpc.failures > 0
    assert result.feasible


def test_fuel_cell_vehicle_runs_feasibly():
    result = simulate("microcab_h2ev", "2xUDC", "mpc_qp", initial_soc=0.6)
    assert result.feasible
    assert abs(result.kpis["final_soc"] - 0.6) < 0.02


def test_registered_and_bad_parameters_are_user_errors():
    assert isinstance(get_strategy("mpc_qp", horizon=5), MpcQp)
    for bad in ({"horizon": 0}, {"predictor": "oracle"}, {"apply": "x"},
                {"penalty_width": 0.0}):
        with pytest.raises(EmsInputError):
            get_strategy("mpc_qp", **bad)
