"""The supervisor protocols: a user's compiled supervisor, the checks, the imposed-control one."""

from __future__ import annotations

import numpy as np
import pytest

from ems.cycles import load as load_cycle
from ems.errors import EmsInputError
from ems.powertrains.plant import build_plant
from ems.presets import load_vehicle
from ems.simulate import run, simulate
from ems.strategies.base import CompiledSupervisor, Supervisor, decision_code
from ems.strategies.dispatch import SOC_BAND, check_compiled
from ems.strategies.imposed import Imposed
from ems.strategies.rules import SB_POWER, SB_RAMP, SB_SOC_OFF, SB_SOC_ON, soc_band_decide


class CentredBand:
    """A user's compiled supervisor: the built-in SOC-band decision on its own parameters.

    An SOC band centred on the initial SOC, at half the APU's power: ``params`` and
    ``memory`` are what the decision reads and changes, ``compiled_code`` is the code
    registered for the decision (by its name), and ``step`` calls the same numba
    function for the Python loop.
    """

    name = "centred_band"
    compiled_code = decision_code("soc_band_decide")

    def __init__(self, half_width=0.02):
        self.half_width = half_width
        self.params = np.zeros(4)
        self.memory = np.zeros(2)

    def reset(self, plant, initial_soc):
        self.params = np.zeros(4)
        self.params[SB_SOC_ON] = initial_soc - self.half_width
        self.params[SB_SOC_OFF] = initial_soc + self.half_width
        self.params[SB_POWER] = 0.5 * plant.apu_max_power_w
        self.params[SB_RAMP] = 2000.0
        self.memory = np.zeros(2)

    def step(self, obs):
        u = np.zeros(3)
        soc_band_decide(obs.time_s, obs.state, obs.bus_power_w, obs.battery_voltage_v,
                        self.params, self.memory, u)
        return u


def test_a_users_compiled_supervisor_runs_compiled_and_equals_the_python_loop():
    supervisor = CentredBand()
    assert isinstance(supervisor, CompiledSupervisor) and isinstance(supervisor, Supervisor)
    fast = simulate("series_phev", "NEDC", supervisor, loop="compiled")
    slow = simulate("series_phev", "NEDC", CentredBand(), loop="python")
    np.testing.assert_array_equal(fast.soc, slow.soc)
    np.testing.assert_array_equal(fast.signals["fuel_rate_kg_s"], slow.signals["fuel_rate_kg_s"])
    assert fast.kpis["apu_starts"] > 0  # the band did switch the genset


def test_a_broken_compiled_supervisor_is_refused_by_name():
    bad = CentredBand()
    bad.compiled_code = 99
    with pytest.raises(EmsInputError, match="centred_band.*compiled_code 99"):
        check_compiled(bad)
    bad = CentredBand()
    bad.params = [0.4, 0.5, 1000.0, 10.0]
    with pytest.raises(EmsInputError, match="params must be a 1-D float64 array"):
        check_compiled(bad)
    # Refused before the compiled loop, not as a numba typing error inside it.
    with pytest.raises(EmsInputError, match="memory must be"):
        bad = CentredBand()
        bad.reset = lambda plant, soc: setattr(bad, "memory", np.zeros(2, dtype=int))
        simulate("series_phev", "NEDC", bad)


def test_codes_are_the_places_of_the_registered_decisions():
    from ems.strategies.base import COMPILED_DECISIONS
    from ems.strategies.rules import SocBand
    assert CentredBand.compiled_code == SocBand.compiled_code == SOC_BAND
    assert COMPILED_DECISIONS[SOC_BAND] == "soc_band_decide" == soc_band_decide.__name__
    assert len(set(COMPILED_DECISIONS)) == len(COMPILED_DECISIONS)
    with pytest.raises(EmsInputError, match="unknown compiled decision 'my_decide'"):
        decision_code("my_decide")


class _Recorder:
    """Runs a strategy in the Python loop and keeps the controls it returned."""

    def __init__(self, inner):
        self.inner, self.name, self.controls = inner, inner.name, []

    def reset(self, plant, initial_soc):
        self.inner.reset(plant, initial_soc)

    def step(self, obs):
        u = self.inner.step(obs)
        self.controls.append(np.array(u, dtype=float))
        return u


@pytest.mark.parametrize("vehicle, cycle, strategy", [("microcab_h2ev", "ECE15", "microcab"),
                                                      ("series_phev", "NEDC", "thermostatic")])
def test_imposed_replays_a_run_bit_for_bit(vehicle, cycle, strategy):
    """Replaying a strategy's own controls reproduces it, compiled and in Python."""
    from ems.strategies import get_strategy
    vehicle = load_vehicle(vehicle)
    plant = build_plant(vehicle, load_cycle(cycle))
    soc0 = vehicle.initial_soc
    recorder = _Recorder(get_strategy(strategy))
    reference = run(plant, recorder, soc0, loop="python")
    for loop in ("compiled", "python"):
        replay = run(plant, Imposed(np.array(recorder.controls)), soc0, loop=loop)
        np.testing.assert_array_equal(replay.soc, reference.soc)
        np.testing.assert_array_equal(replay.signals["fuel_rate_kg_s"],
                                      reference.signals["fuel_rate_kg_s"])


def test_imposed_checks_its_rows_and_stops_after_them():
    with pytest.raises(EmsInputError, match="controls must be finite"):
        Imposed(np.zeros((4, 2)))
    plan = Imposed.from_power([0.0, 500.0, 2.0, -1.0], min_power_w=1.0)
    np.testing.assert_array_equal(plan.controls[:, 0], [0.0, 1.0, 1.0, 0.0])
    # Past the last row the APU is off.
    plant = build_plant(load_vehicle("microcab_h2ev"), load_cycle("ECE15"))
    out = run(plant, Imposed(np.array([[1.0, 2000.0, 1.0]])), 0.9)
    assert out.signals["apu_on"][0] == 1.0 and not out.signals["apu_on"][1:].any()
