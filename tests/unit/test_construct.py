import numpy as np
import pytest

from ems import cycles
from ems.cycles import construct


@pytest.mark.parametrize("name", sorted(construct.BUILDERS))
def test_shipped_file_equals_construction(name):
    """The bundled CSV is what `python -m ems.cycles.construct` writes."""
    built = construct.BUILDERS[name]()
    shipped = cycles.load(name)
    np.testing.assert_allclose(shipped.time_s, built.time_s)
    np.testing.assert_allclose(shipped.speed_mps, built.speed_mps, atol=1e-6)
    if built.gear is not None:
        np.testing.assert_array_equal(shipped.gear, built.gear)
    assert shipped.phases() == built.phases()


@pytest.mark.parametrize("table", [construct.ECE15_OPERATIONS, construct.EUDC_OPERATIONS])
def test_operation_tables_match_their_printed_accelerations(table):
    """Each ramp's acceleration agrees with the regulation's printed value.

    The regulation prints accelerations rounded to 0.01 m/s^2 while its
    durations are whole seconds, so the implied value may differ by up to
    about 0.025 m/s^2 (32 -> 10 km/h in 7 s is 0.873, printed 0.86).
    """
    speed = 0.0
    for op in table:
        implied = (op.end_speed_mps - speed) / op.duration_s
        if op.nominal_acceleration_mps2:
            assert implied == pytest.approx(op.nominal_acceleration_mps2, abs=0.025)
        else:
            assert implied == 0.0
        speed = op.end_speed_mps


def test_agv_part_cycle_shape():
    agv = cycles.load("AGV")
    assert agv.max_speed_mps == pytest.approx(construct.AGV_TOP_SPEED_MPS)
    a = agv.acceleration_mps2()
    assert a.max() == pytest.approx(1.2) and a.min() == pytest.approx(-1.2)
    assert len(agv.phases()) == 13
    assert agv.phases()[-1] == ("standstill", 2028.0, 2268.0)
