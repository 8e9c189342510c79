"""The learning environments (ems.envs): Gymnasium conformance, same physics as simulate,
projection of infeasible actions, vector = single, and the DP beside them."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from ems import cycles  # noqa: E402
from ems.envs import (EmsEnv, PolicySupervisor, VectorEmsEnv, fit_table_policy,  # noqa: E402
                      policy_gap, register_policy)
from ems.errors import EmsInputError  # noqa: E402
from ems.powertrains import build_plant  # noqa: E402
from ems.powertrains.plant import APU_POWER_RANGE  # noqa: E402
from ems.presets import load_vehicle  # noqa: E402
from ems.simulate import simulate  # noqa: E402
from ems.dp.gap import fuel_kg  # noqa: E402

PHEV = load_vehicle("series_phev")
SHORT = cycles.load("ECE15")


class Constant:
    """A Python supervisor at a constant APU power: the simulate side of the comparison."""

    name = "constant"

    def __init__(self, power_w):
        self.power_w = power_w

    def reset(self, plant, initial_soc):
        pass

    def step(self, observation):
        return np.array([1.0, self.power_w, 1.0]) if self.power_w > 0 else np.zeros(3)


def run_episode(env, action, **reset):
    obs, _ = env.reset(seed=0, **reset)
    total, infos, done = 0.0, [], False
    while not done:
        obs, r, done, truncated, info = env.step(action)
        assert not truncated
        total += r
        infos.append(info)
    return total, infos


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("kw", [{}, {"n_levels": 7, "preview": 4}])
def test_passes_gymnasiums_check_env(kw):
    check_env(EmsEnv("series_phev", ["ECE15", "EUDC"], **kw), skip_render_check=True)


@pytest.mark.parametrize("vehicle, power_w", [("series_phev", 12000.0), ("han_agv", 2500.0)])
def test_an_episode_is_the_simulators_run(vehicle, power_w):
    """Same plant step: SOC and fuel equal simulate's run of the same constant control."""
    cyc = "AGV" if vehicle == "han_agv" else "ECE15"
    env = EmsEnv(vehicle, cyc, charge_weight=0.0)
    total, infos = run_episode(env, np.array([power_w], dtype=np.float32))
    run = simulate(vehicle, cyc, Constant(power_w), initial_soc=env.initial_soc)
    assert all(i["code"] == 0 for i in infos)
    assert env.soc == pytest.approx(run.kpis["final_soc"], abs=1e-12)
    assert -total == pytest.approx(1e3 * fuel_kg(run), rel=1e-9)


def test_charge_term_makes_the_return_the_soc_corrected_fuel():
    env = EmsEnv("series_phev", "ECE15")
    total, infos = run_episode(env, np.array([0.0], dtype=np.float32))
    run = simulate(PHEV, SHORT, "battery_only")
    assert sum(i["fuel_g"] for i in infos) == 0.0
    # Battery only: the whole return is the charge term; it is the fuel worth
    # the SOC drawn at the APU's best efficiency, so it lies between that
    # energy at 100 % and at the engine's 40 % efficiency bounds.
    b = PHEV.battery
    drawn_j = (env.initial_soc - run.kpis["final_soc"]) * b.capacity_c * float(
        b.ocv(run.kpis["final_soc"]))
    lhv = PHEV.genset.engine.fuel_lhv_j_per_kg
    assert 1e3 * drawn_j / lhv < -total < 1e3 * drawn_j / 0.2 / lhv


def test_out_of_range_action_is_clipped_and_reported():
    env = EmsEnv("series_phev", "ECE15")
    env.reset(seed=0)
    p_max = env.episodes.p_max_w
    _, _, _, _, info = env.step(np.array([2 * p_max], dtype=np.float32))
    assert info["code"] == APU_POWER_RANGE
    assert info["applied_power_w"] == pytest.approx(p_max)
    assert info["projected"] is False or info["applied_power_w"] <= p_max


def test_infeasible_charge_is_projected_to_the_nearest_feasible_power():
    """Near the top of the SOC window full APU power overcharges: the nearest feasible applies."""
    env = EmsEnv("series_phev", "ECE15", initial_soc=PHEV.battery.soc_max - 1e-5)
    env.reset(seed=0)
    p_max = env.episodes.p_max_w
    _, _, _, _, info = env.step(np.array([p_max], dtype=np.float32))
    assert info["code"] != 0 and info["projected"]
    applied = info["applied_power_w"]
    assert 0.0 <= applied < p_max
    plant = build_plant(PHEV, SHORT)
    x0 = plant.initial_state(PHEV.battery.soc_max - 1e-5)
    _, _, ok = plant.step(x0, [1.0, applied, 1.0] if applied > 0 else [0.0, 0.0, 0.0], 0)
    _, _, over = plant.step(x0, [1.0, applied + 0.01 * p_max, 1.0], 0)
    assert ok == 0 and over != 0


def test_vector_env_equals_single_envs():
    acts = np.array([0, 3, 6, 9])
    venv = VectorEmsEnv("series_phev", "ECE15", num_envs=4, n_levels=10, charge_weight=0.5)
    obs_v, _ = venv.reset(seed=0)
    singles = [EmsEnv("series_phev", "ECE15", n_levels=10, charge_weight=0.5) for _ in acts]
    obs_s = np.array([e.reset(seed=0)[0] for e in singles])
    assert np.array_equal(obs_v, obs_s)
    returns_v = np.zeros(4)
    for _ in range(SHORT.time_s.size - 1):
        o, r, d, _, info = venv.step(acts)
        returns_v += r
    ref = [run_episode(e, a)[0] for e, a in zip(singles, acts)]
    assert d.all() and "final_obs" in info
    assert np.allclose(returns_v, ref, rtol=1e-12, atol=1e-12)


def test_optimum_is_not_below_any_episode_return_and_the_table_policy_has_a_gap():
    """The DP's return (charge sustaining) beats constant controls, up to its grid error."""
    env = EmsEnv("series_phev", "EUDC")
    env.reset(seed=0)
    opt = env.optimum()
    best_const = max(run_episode(env, np.array([p], dtype=np.float32))[0]
                     for p in (0.0, 8000.0, 15000.0, 25000.0))
    # 0.2 %: the default grid's error band (docs/validation.md).
    assert opt["return_g"] >= best_const - 0.002 * abs(best_const)
    policy, report = fit_table_policy(PHEV, ["ECE15", "EUDC"], nx=401, nu=41)
    assert report["gain_w"] in report["training_return_g"]
    gap = policy_gap(policy, PHEV, "UDDS", nx=401, nu=41)
    # The DP at the policy's own final SOC is a lower bound: within the grid
    # error at this coarse grid (0.17 % x 2.5, see ems.dp.gap.grid_error_percent).
    assert gap["gap"] > -0.005


def test_registered_policy_runs_in_simulate_and_bench():
    from ems.bench import run_benchmark
    name = "test_table_policy"
    register_policy(name, lambda obs: np.array([10000.0 if obs[0] < 0.5 else 0.0]))
    run = simulate(PHEV, SHORT, name)
    assert run.strategy == name and fuel_kg(run) > 0
    rows = run_benchmark({"series_phev": ["ECE15"]}, [name], progress=False, nx=201, nu=21)
    mine = [r for r in rows if r.get("strategy") == name]
    assert mine and mine[0]["status"] == "ok"
    with pytest.raises(EmsInputError, match="built-in"):
        register_policy("ecms", lambda obs: 0.0)


def test_supervisor_projects_like_the_environment():
    """The wrapped policy's run equals the environment's episode, projections included."""
    soc0 = 0.9  # full power reaches the top of the window in the last seconds
    env = EmsEnv("series_phev", "ECE15", initial_soc=soc0, charge_weight=0.0)
    action = np.array([env.episodes.p_max_w], dtype=np.float32)
    total, infos = run_episode(env, action)
    assert any(i["projected"] for i in infos)
    sup = PolicySupervisor(lambda obs: action)
    run = simulate(PHEV, SHORT, sup, initial_soc=soc0)
    assert run.feasible
    assert -total == pytest.approx(1e3 * fuel_kg(run), rel=1e-9)


@pytest.mark.parametrize("kwargs, match", [
    ({"vehicle": "bev"}, "no learning environment for .bev.: a battery-electric"),
    ({"n_levels": 1}, "n_levels"),
    ({"initial_soc": 1.5}, "initial_soc"),
    ({"initial_soc": (0.6, 0.4)}, "reversed"),
    ({"preview": -1}, "preview"),
    ({"charge_weight": float("nan")}, "charge_weight"),
])
def test_bad_parameters_are_named(kwargs, match):
    kw = {"vehicle": "series_phev", **kwargs}
    with pytest.raises(EmsInputError, match=match):
        EmsEnv(kw.pop("vehicle"), "ECE15", **kw)


def test_unknown_cycle_at_reset_lists_the_set():
    env = EmsEnv("series_phev", ["ECE15", "EUDC"])
    with pytest.raises(EmsInputError, match="ECE15, EUDC"):
        env.reset(options={"cycle": "WLTC"})


def _replay(env, power_w):
    """The environment's return for a sequence of APU powers [W] (float32 actions)."""
    env.reset(seed=0)
    total, done, k = 0.0, False, 0
    while not done:
        _, r, done, _, _ = env.step(np.array([power_w[k]], dtype=np.float32))
        total += r
        k += 1
    return total


def test_optimum_with_ageing_solves_the_env_s_own_objective():
    """With ageing_weight w = 30 (series_phev, EUDC): the optimum's return_g is what the
    environment pays for the DP's trajectory (replayed through env.step; 1e-4 relative:
    float32 actions), and that return beats the fuel optimum's trajectory priced by the
    same reward, up to the default grid's 0.2 % (docs/validation.md), with less ageing."""
    w = 30.0
    env = EmsEnv("series_phev", "EUDC", ageing_weight=w)
    env.reset(seed=0)
    opt = env.optimum()
    assert opt["objective"] == "fuel+ageing:w=30" and opt["solution"].ageing_weight == w
    power = opt["solution"].result.signals["apu_power_w"]
    assert _replay(env, power) == pytest.approx(opt["return_g"], rel=1e-4)
    fuel_opt = EmsEnv("series_phev", "EUDC").optimum()
    assert fuel_opt["ageing_g"] == 0.0 and fuel_opt["objective"] == "fuel"
    fuel_opt_return = _replay(env, fuel_opt["solution"].result.signals["apu_power_w"])
    assert opt["return_g"] >= fuel_opt_return - 0.002 * abs(fuel_opt_return)
    fuel_opt_ageing = -fuel_opt_return - fuel_opt["fuel_g"] - env.charge_weight * \
        env.episodes.charge_fuel_g(fuel_opt["final_soc"], env.initial_soc)
    assert opt["ageing_g"] < fuel_opt_ageing
