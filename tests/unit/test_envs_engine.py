"""The learning environments of the P2 and power-split kinds (action: engine power):
Gymnasium conformance, the plant's own step, the gear and e-CVT choices, projection,
vector = single, the DP beside them, the policy in simulate and ems bench, and the
refusal of the kinds without a decision."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from ems import cycles  # noqa: E402
from ems.dp.gap import fuel_kg  # noqa: E402
from ems.envs import EmsEnv, PolicySupervisor, VectorEmsEnv, register_policy  # noqa: E402
from ems.envs.engine_kernel import ENGINE_POWER_RANGE  # noqa: E402
from ems.errors import EmsInputError  # noqa: E402
from ems.powertrains import parallel as p2  # noqa: E402
from ems.presets import load_vehicle  # noqa: E402
from ems.simulate import simulate  # noqa: E402

P2 = load_vehicle("parallel_p2")
PS = load_vehicle("power_split")
SHORT = cycles.load("ECE15")
KINDS = ["parallel_p2", "power_split"]
#: A coarse DP grid: these tests check relations, not the bound's last digits.
GRID = {"nx": 201, "nu": 11}


def rule(fraction):
    """Engine at ``fraction`` of the wheel power plus a little charge while moving, else off."""
    def policy(obs):
        moving = obs[1] > 1.0
        return np.array([max(fraction * obs[3], 0.0) + 3000.0 if moving else 0.0],
                        dtype=np.float32)
    return policy


def run_episode(env, policy, **reset):
    obs, _ = env.reset(seed=0, **reset)
    total, infos, done = 0.0, [], False
    while not done:
        obs, r, done, truncated, info = env.step(policy(obs))
        assert not truncated
        total += r
        infos.append(info)
    return total, infos


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("vehicle", KINDS)
@pytest.mark.parametrize("kw", [{}, {"n_levels": 7, "preview": 3}])
def test_passes_gymnasiums_check_env(vehicle, kw):
    check_env(EmsEnv(vehicle, ["ECE15", "EUDC"], **kw), skip_render_check=True)


@pytest.mark.parametrize("vehicle", KINDS)
def test_an_episode_is_the_plants_own_loop(vehicle):
    """The wrapped policy's run (the kind's compiled loop replaying the applied controls)
    has the episode's fuel and final SOC: the environment steps the plant's own step."""
    env = EmsEnv(vehicle, "ECE15", charge_weight=0.0)
    total, infos = run_episode(env, rule(0.8))
    run = simulate(vehicle, SHORT, PolicySupervisor(rule(0.8)), initial_soc=env.initial_soc)
    assert run.feasible
    assert sum(i["fuel_g"] for i in infos) > 0.0
    assert env.soc == pytest.approx(run.kpis["final_soc"], abs=1e-12)
    assert -total == pytest.approx(1e3 * fuel_kg(run), rel=1e-12)


def test_p2_gear_is_the_fuel_best_feasible_one_at_that_engine_power():
    """Checked against ParallelPlant.step in every gear at every step of an episode."""
    env = EmsEnv("parallel_p2", "ECE15", charge_weight=0.0)
    plant = env.episodes.plants[0]
    obs, _ = env.reset(seed=0)
    x, checked, done, k = env.state, 0, False, 0
    idle = P2.engine.idle_speed_rad_s
    while not done:
        action = rule(0.8)(obs)
        obs, _, done, _, info = env.step(action)
        p = info["applied_power_w"]
        if p > 0.0 and info["code"] == 0:
            fuel = {}
            for g in range(1, plant.n_gears + 1):
                w = max(plant.demand.shaft_speed_rad_s[g - 1, k], idle)
                _, sig, code = plant.step(x, [g, p / w, p2.MODE_ON], k)
                if code == 0:
                    fuel[g] = sig["fuel_rate_kg_s"]
            assert info["gear"] == min(fuel, key=fuel.get)
            checked += 1
        x = env.state
        k += 1
    assert checked > 20


def test_power_split_engine_runs_on_its_line_at_the_requested_power():
    """The engine speed is the e-CVT line's at the applied power, or, where MG1's top
    speed does not allow that at the ring speed, the nearest speed it allows."""
    env = EmsEnv("power_split", "ECE15", charge_weight=0.0)
    plant = env.episodes.plants[0]
    line = plant.line
    g = PS.planetary
    w1 = PS.generator.max_speed_rad_s
    obs, _ = env.reset(seed=0)
    on_line, done, k = 0, False, 0
    while not done:
        obs, _, done, _, info = env.step(rule(0.8)(obs))
        p = info["applied_power_w"]
        if p > 0.0 and info["code"] == 0:
            w = info["engine_speed_rad_s"]
            w_r = plant.demand.ring_speed_rad_s[k]
            lo = max(PS.engine.idle_speed_rad_s,
                     (w_r * g.ring_teeth - w1 * g.sun_teeth) / (g.sun_teeth + g.ring_teeth))
            hi = min(PS.engine.max_speed_rad_s,
                     (w1 * g.sun_teeth + w_r * g.ring_teeth) / (g.sun_teeth + g.ring_teeth))
            line_w = np.interp(p, line.power_w, line.speed_rad_s)
            assert w == pytest.approx(min(max(line_w, lo), hi), rel=1e-12)
            on_line += lo <= line_w <= hi
        k += 1
    assert on_line > 20


@pytest.mark.parametrize("vehicle", KINDS)
def test_out_of_range_and_infeasible_requests_are_projected_and_reported(vehicle):
    env = EmsEnv(vehicle, "ECE15")
    env.reset(seed=0)
    p_max = env.episodes.p_max_w
    # Far above the engine's largest power: clipped, the code says so.
    _, _, _, _, info = env.step(np.array([3 * p_max], dtype=np.float32))
    assert info["code"] == ENGINE_POWER_RANGE
    assert 0.0 <= info["applied_power_w"] <= p_max
    assert "outside" in info["code_text"]


def test_p2_engine_power_at_standstill_is_projected_to_engine_off():
    """At standstill the clutch cannot pass engine power (no traction to launch with):
    any request is infeasible, the nearest feasible power is 0 and the code stands."""
    env = EmsEnv("parallel_p2", "ECE15")
    env.reset(seed=0)
    assert env.episodes.speed[0] == 0.0
    _, _, _, _, info = env.step(np.array([20000.0], dtype=np.float32))
    assert info["code"] == p2.ENGINE_SPEED_RANGE and info["projected"]
    assert info["applied_power_w"] == 0.0 and info["fuel_g"] == 0.0


def test_p2_overcharge_is_projected_to_the_nearest_feasible_power():
    """Near the top of the SOC window a large engine power overcharges the battery; the
    applied power is feasible and 1 % of P_max more is not, in any gear (the plant's step)."""
    soc0 = P2.battery.soc_max - 2e-5
    env = EmsEnv("parallel_p2", "ECE15", initial_soc=soc0)
    plant = env.episodes.plants[0]
    env.reset(seed=0)
    k = 0
    while env.episodes.speed[k] < 4.0:  # roll to a step where the engine can charge
        env.step(np.array([0.0], dtype=np.float32))
        k += 1
    x = env.state
    p_max = env.episodes.p_max_w
    _, _, _, _, info = env.step(np.array([0.5 * p_max], dtype=np.float32))
    assert info["code"] != 0 and info["projected"]
    p = info["applied_power_w"]
    assert 0.0 <= p < 0.5 * p_max
    idle = P2.engine.idle_speed_rad_s

    def code(g, power):
        if power == 0.0:
            return plant.step(x, [g, 0.0, p2.MODE_OFF], k)[2]
        w = max(plant.demand.shaft_speed_rad_s[g - 1, k], idle)
        return plant.step(x, [g, power / w, p2.MODE_ON], k)[2]
    assert code(info["gear"], p) == 0
    assert all(code(g, p + 0.01 * p_max) != 0 for g in range(1, plant.n_gears + 1))


@pytest.mark.parametrize("vehicle", KINDS)
def test_the_batch_loops_own_step_is_the_projections(vehicle):
    """The batch loop steps an in-range request itself (the gear p2_try takes first, the
    plant step inlined; the e-CVT line's point) and hands the rest to the projection. Each
    step of an episode of random requests, a third of them out of range and many
    infeasible, equals the projection called alone on the same state."""
    from ems.envs import engine_kernel as ek
    from ems.powertrains import power_split as ps
    env = EmsEnv(vehicle, "ECE15", charge_weight=0.0)
    arrays = env.episodes.arrays
    p_max = env.episodes.p_max_w
    mod = p2 if vehicle == "parallel_p2" else ps
    n_gears = len(P2.transmission.gear_ratios)
    rng = np.random.default_rng(7)
    env.reset(seed=0)
    stepped_here = projected = 0
    for k in range(SHORT.time_s.size - 1):
        x = env.state
        a = float(rng.uniform(-0.2, 1.3) * p_max) if rng.random() < 0.8 else 0.0
        _, _, _, _, info = env.step(np.array([a], dtype=np.float32))
        a = float(np.float32(a))
        u, sig, xn = np.zeros(mod.N_CONTROL), np.empty(mod.N_SIGNALS), np.empty(mod.N_STATE)
        work = np.empty((2, ek.P2_WORK if mod is p2 else ek.PS_WORK))
        if mod is p2:
            off_rank, *plant = arrays
            fuel, batt = np.empty(n_gears), np.empty(n_gears)
            gear_code = np.empty(n_gears, dtype=np.int64)
            applied, code, _ = ek.p2_project_and_step(x, a, p_max, k, u, sig, xn, work, fuel,
                                                      batt, gear_code, off_rank, tuple(plant))
            assert info["gear"] == u[p2.U_GEAR]
        else:
            applied, code, _ = ek.ps_project_and_step(x, a, p_max, k, u, sig, xn, work, *arrays)
            assert info["engine_speed_rad_s"] == u[ps.U_ENGINE_SPEED]
        assert (info["applied_power_w"], info["code"]) == (applied, code)
        assert np.array_equal(env.state, xn)
        stepped_here += code == 0 and 0.0 <= a <= p_max
        projected += info["projected"]
    assert stepped_here > 20 and projected > 20


@pytest.mark.parametrize("vehicle", KINDS)
def test_vector_env_equals_single_envs(vehicle):
    acts = np.array([0, 2, 4, 6])
    venv = VectorEmsEnv(vehicle, "ECE15", num_envs=4, n_levels=7, charge_weight=0.5,
                        ageing_weight=1.0)
    obs_v, _ = venv.reset(seed=0)
    singles = [EmsEnv(vehicle, "ECE15", n_levels=7, charge_weight=0.5, ageing_weight=1.0)
               for _ in acts]
    obs_s = np.array([e.reset(seed=0)[0] for e in singles])
    assert np.array_equal(obs_v, obs_s)
    returns_v, ageing_v = np.zeros(4), np.zeros(4)
    for _ in range(SHORT.time_s.size - 1):
        _, r, d, _, info = venv.step(acts)
        returns_v += r
        ageing_v += info["ageing_g"]
    ref = [run_episode(e, lambda obs, a=a: a)[0] for e, a in zip(singles, acts)]
    assert d.all() and "final_obs" in info
    assert np.array_equal(returns_v, ref)
    # The battery works in every episode: the ageing reward is not zero.
    assert (ageing_v > 0).all()


@pytest.mark.parametrize("vehicle", KINDS)
def test_optimum_at_zero_weight_beats_the_rules_and_has_the_series_fields(vehicle):
    """The charge-sustaining DP's return (solve_parallel / solve_power_split on the
    episode's plant) is not below rule policies' returns: 1 % margin for this coarse grid
    (201 SOC points, 11 levels: the final window is one SOC spacing wide)."""
    env = EmsEnv(vehicle, "ECE15")
    env.reset(seed=0)
    opt = env.optimum(**GRID)
    assert set(opt) == {"bound_g", "fuel_g", "ageing_g", "final_soc", "return_g", "objective",
                        "solution"}
    assert opt["objective"] == "fuel" and opt["ageing_g"] == 0.0
    assert abs(opt["final_soc"] - env.initial_soc) <= 2 * 1 / 200
    assert opt["fuel_g"] == pytest.approx(1e3 * fuel_kg(opt["solution"].result), rel=1e-12)
    best_rule = max(run_episode(env, rule(f))[0] for f in (0.6, 1.0, 1.4))
    assert opt["return_g"] >= best_rule - 0.01 * abs(best_rule)


def _solver(vehicle):
    from ems.dp.parallel import solve_parallel
    from ems.dp.power_split import solve_power_split
    return solve_parallel if vehicle == "parallel_p2" else solve_power_split


@pytest.mark.parametrize("vehicle", KINDS)
def test_optimum_with_ageing_needs_a_dp_that_takes_it(vehicle):
    """Before the DPs of these kinds take ageing_weight, a non-zero weight is refused
    by optimum() (the reward is fine); after, test_optimum_with_ageing runs instead."""
    if "ageing_weight" in inspect.signature(_solver(vehicle)).parameters:
        pytest.skip("the DP takes ageing_weight: test_optimum_with_ageing covers it")
    env = EmsEnv(vehicle, "ECE15", ageing_weight=10.0)
    env.reset(seed=0)
    with pytest.raises(EmsInputError, match="no ageing objective"):
        env.optimum(**GRID)


@pytest.mark.parametrize("vehicle", KINDS)
def test_optimum_with_ageing(vehicle):
    """With w = 30: the DP minimises fuel + w x ageing, so its bound is not below the
    fuel-only bound, its ageing not above the ageing of the fuel optimum's run (priced by
    the same models), and the objective is named. Grid error: 1 % as above."""
    if "ageing_weight" not in inspect.signature(_solver(vehicle)).parameters:
        pytest.skip(f"{_solver(vehicle).__name__} has no ageing_weight yet")
    from ems.ageing import ageing_fuel_kg_per_life, ageing_kpis
    w = 30.0
    env = EmsEnv(vehicle, "ECE15", ageing_weight=w)
    env.reset(seed=0)
    opt = env.optimum(**GRID)
    fuel_opt = EmsEnv(vehicle, "ECE15").optimum(**GRID)
    assert opt["objective"] == "fuel+ageing:w=30"
    assert opt["ageing_g"] > 0.0
    assert opt["bound_g"] >= fuel_opt["bound_g"] * (1 - 0.01)
    v = env.episodes.vehicle
    life = ageing_kpis(fuel_opt["solution"].result, v, env.ageing.params)
    fuel_opt_ageing_g = 1e3 * w * life["battery_life_used_fraction"] * \
        ageing_fuel_kg_per_life(v, env.ageing.prices)["battery"]
    assert opt["ageing_g"] <= fuel_opt_ageing_g * (1 + 0.01)


def test_registered_p2_policy_runs_in_simulate_and_bench():
    from ems.bench import run_benchmark
    name = "test_p2_rule_policy"
    register_policy(name, rule(1.0), kinds="parallel")
    run = simulate(P2, SHORT, name)
    assert run.strategy == name and run.feasible and fuel_kg(run) > 0
    rows = run_benchmark({"parallel_p2": ["ECE15"]}, [name], progress=False)  # its default grid
    mine = [r for r in rows if r.get("strategy") == name]
    assert mine and mine[0]["status"].startswith("ok")
    assert mine[0]["gap_percent"] > -1.0  # not below the DP beyond this grid's error
    # A P2 policy is not offered to a series vehicle (its action is the engine's power).
    with pytest.raises(EmsInputError, match="drives a parallel"):
        simulate("series_phev", SHORT, name)
    with pytest.raises(EmsInputError, match="kinds"):
        register_policy("test_bad_kind", rule(1.0), kinds="bev")


@pytest.mark.parametrize("vehicle, kind", [("bev", "bev"), ("ice_baseline", "conventional"),
                                           ("camry_2018", "conventional")])
def test_kinds_without_a_decision_are_refused(vehicle, kind):
    with pytest.raises(EmsInputError, match=f"no learning environment.*no split to decide.*"
                                            f"kind '{kind}'"):
        EmsEnv(vehicle, "ECE15")
