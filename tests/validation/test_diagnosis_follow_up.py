"""Follow-up runs settle look-alikes one run cannot (issue 13, fourth step).

Two cases of the honest suite (seed 2026, forward-model truth) that one run
leaves ``indistinguishable``: an RC branch on 900 s of UDDS (against an OCV
hysteresis: no rests long enough) and a 3 % current-sensor gain on the AGV at
a fixed fuel-cell power (against an offset: the current hardly changes sign).
The verdict names the ``rest`` run; driven on the same truth and diagnosed
together with the first run, the hidden effect is named and its parameters
come back within the suite's 10 %. Measured: docs/diagnosis.md ("Follow-up
runs"), all three seeds' full tables in benchmarks/RESULTS.md.
"""

import pytest

from ems.diagnosis.suite import honest_cases, run_honest_case

pytestmark = pytest.mark.validation


def _case(label, setting):
    return next(c for c in honest_cases(seed=2026)
                if c.label == label and c.setting == setting)


@pytest.mark.parametrize("label, setting", [("single: battery_rc", "bev_city"),
                                            ("single: current_gain (3 %)", "fc")])
def test_the_rest_run_settles_what_one_run_cannot(tmp_path, label, setting):
    row = run_honest_case(_case(label, setting), tmp_path, follow_up=True)
    assert row["single_run_outcome"] == "indistinguishable"
    assert row["follow_up_runs"] == ["rest"]
    assert row["score"] == "correct", row["verdict"]
    errors = row["parameter_errors"]
    assert errors and max(errors.values()) <= 0.10, errors
