"""ems.precompile: kernel groups compiled ahead of use (issue 18, cold start)."""

import pytest

from ems.coldstart import entry_dispatcher
from ems.errors import EmsInputError
from ems.precompile import GROUPS, group_is_cached, precompile


def test_every_group_names_entry_points_that_exist():
    for group in GROUPS:
        assert group.entry_points and group.seconds > 0
        for entry in group.entry_points:
            assert hasattr(entry_dispatcher(entry), "_cache"), entry  # a caching dispatcher


def test_a_compiled_group_is_cached_for_the_next_call():
    first = precompile(["sweep"], jobs=1)
    assert [r["group"] for r in first] == ["sweep"]
    assert first[0]["status"] in ("compiled", "cached"), first
    assert group_is_cached(GROUPS[[g.name for g in GROUPS].index("sweep")])
    again = precompile(["sweep"], jobs=1)
    assert again[0]["status"] == "cached" and again[0]["wall_time_s"] == 0.0


def test_unknown_groups_and_bad_jobs_are_refused():
    with pytest.raises(EmsInputError) as err:
        precompile(["sweep", "nope"])
    assert err.value.parameter == "groups" and "nope" in str(err.value)
    with pytest.raises(EmsInputError) as err:
        precompile(["sweep"], jobs=0)
    assert err.value.parameter == "jobs"
