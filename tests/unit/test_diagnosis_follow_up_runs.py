"""Follow-up runs that separate look-alikes (issue 13, fourth step): which run, its trace,
and the objective over several runs (blocks within each run, a noise floor from driving)."""

from types import SimpleNamespace

import numpy as np
import pytest

from ems.cycles import load as load_cycle
from ems.diagnosis.calibrate import MultiRunModel
from ems.diagnosis.experiments import EXPERIMENTS, HOLD_S, REST_S, follow_up_cycle
from ems.diagnosis.fitting import Objective, long_rests
from ems.diagnosis.measured import read_measured
from ems.diagnosis.outcome import SEPARATING, SEPARATING_RUN, separating_runs
from ems.diagnosis.replay import ReplayModel
from ems.diagnosis.synth import synthesize
from ems.presets import load_vehicle


def test_the_battery_drifts_ask_for_rests_and_the_road_loads_for_steady_speeds():
    assert separating_runs(("battery_rc",), [("ocv_hysteresis",)]) == ["rest"]
    assert separating_runs(("capacity_fade",), [("battery_rc",), ("ocv_hysteresis",)]) == [
        "rest"]
    assert separating_runs(("aero_drag",), [("rolling_resistance",)]) == ["steady_speeds"]
    # Whether a coast-down correction has a C' v^2 part: steady high speed shows it.
    assert separating_runs(("road_load_abc", "vehicle_mass"),
                           [("vehicle_mass", "rolling_resistance")]) == ["steady_speeds"]
    # A shared member needs no separating: (load + offset) against (load + hysteresis).
    assert separating_runs(("aux_constant", "current_offset"),
                           [SimpleNamespace(names=("aux_constant", "ocv_hysteresis"))]) == [
        "rest"]
    # Look-alikes that need another signal, not another run: no run is proposed.
    assert separating_runs(("vehicle_mass",), [("motor_efficiency",)]) == []
    assert separating_runs(("battery_resistance",), [("battery_thermal",)]) == []


def test_every_proposed_run_exists_and_answers_a_documented_look_alike():
    assert set(SEPARATING_RUN.values()) <= set(EXPERIMENTS)
    # Each pair with a run is a look-alike somewhere in the rules, or a member of the
    # coast-down form's family (road_load_abc holds rolling and drag).
    for pair in SEPARATING_RUN:
        assert len(pair) == 2
        assert pair in SEPARATING or "road_load_abc" in pair or "aux_constant" in pair or \
            "aux_duty" in pair or "ocv_offset" in pair or "current_offset" in pair


@pytest.mark.parametrize("setting", [("UDDS", 0, 900), ("WLTC3b", 300, 1200), ("AGV", 0, 900)])
def test_the_rest_run_drives_the_cycle_twice_from_and_to_standstill(setting):
    name, a, b = setting
    cycle = load_cycle(name).slice(a, b)
    run, driving = follow_up_cycle("rest", cycle)
    assert np.allclose(np.diff(run.time_s), 1.0)
    v = run.speed_mps
    assert v[0] == 0.0 and v[-1] == 0.0
    assert np.max(np.abs(np.diff(v))) <= max(0.8 + 1e-9, np.max(np.abs(np.diff(
        cycle.speed_mps))) + 1e-9)                       # no jump beyond the cycle's own
    assert np.count_nonzero(~driving) == 2 * int(REST_S)
    assert np.all(v[~driving] == 0.0)                    # the rests are standstill
    assert np.count_nonzero(driving) >= 2 * (b - a)      # the cycle twice (with ramps)


def test_the_steady_speed_run_holds_a_low_and_a_high_speed_twice():
    cycle = load_cycle("AGV")
    run, _ = follow_up_cycle("steady_speeds", cycle)
    v = run.speed_mps
    high = 0.9 * float(np.max(cycle.speed_mps))
    assert np.count_nonzero(np.isclose(v, high)) == 2 * int(HOLD_S)
    assert np.count_nonzero(np.isclose(v, 0.3 * high)) == 2 * int(HOLD_S)
    assert np.max(np.abs(np.diff(v))) <= 0.8 + 1e-9


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    bev = load_vehicle("bev")
    tmp = tmp_path_factory.mktemp("fu")
    cycle = load_cycle("UDDS").slice(0, 600)
    models = []
    for i, cyc in enumerate((cycle, follow_up_cycle("rest", cycle)[0])):
        run = synthesize(bev, cyc, {}, seed=11 + i, initial_soc=0.8)
        path = tmp / f"r{i}.csv"
        run.write(path)
        models.append(ReplayModel(bev, read_measured(path)))
    return models


def test_blocks_of_several_runs_lie_within_each_run(two_runs):
    multi = MultiRunModel(two_runs)
    obj = Objective(multi)
    for sl in multi.run_slices:
        train = obj.train[sl]
        # Each run starts in a fitting block and has fitting and held-out samples.
        assert train[0] and train.any() and (~train).any()
        # Ten blocks per run: about half of each run is held out.
        assert 0.4 < np.mean(~train) < 0.6


@pytest.mark.parametrize("setting", [("UDDS", 0, 900), ("WLTC3b", 300, 1200), ("AGV", 0, None),
                                     ("NEDC", 0, 1180)])
def test_the_standard_cycles_have_no_long_rest(setting):
    # So the noise floor of a run on them is estimated on every sample, as before the
    # follow-up runs existed; only a rest of minutes is left out.
    name, a, b = setting
    cycle = load_cycle(name)
    cycle = cycle.slice(a, b if b is not None else cycle.duration_s)
    assert not long_rests(cycle.time_s, cycle.speed_mps).any()
    run, driving = follow_up_cycle("rest", cycle)
    rests = long_rests(run.time_s, run.speed_mps)
    # Both rests are found (with the cycle's own stop they join); nothing driven is a rest.
    assert rests.sum() >= 2 * (REST_S - 2)
    v = run.speed_mps
    assert np.all(0.5 * (v[1:] + v[:-1])[rests] < 0.1)


def test_the_noise_floor_of_a_run_with_rests_is_the_driving_floor(two_runs):
    """Rests are quiet (sensor noise alone); the floor is the replay's error while driving,
    so a run with 2400 s of rest keeps about the floor of the run without them."""
    plain, with_rests = (Objective(m).scale for m in two_runs)
    for name in ("battery_current_a", "battery_voltage_v"):
        assert 0.6 < with_rests[name] / plain[name] < 1.6, name
