"""scripts/mutation_check.py stays runnable: every planted bug still matches today's code.

The mutation check runs on demand (docs/testing.md), so a refactor that moves
the code under a mutation would otherwise go unnoticed until the next run,
which would then refuse that mutation. This test fails at once instead.
"""

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _mutations():
    spec = importlib.util.spec_from_file_location("mutation_check",
                                                  ROOT / "scripts" / "mutation_check.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("mutation_check", module)  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module.MUTATIONS


def test_every_mutation_matches_exactly_once_and_names_existing_tests():
    mutations = _mutations()
    assert len(mutations) >= 25                       # issue 20: at least 25
    assert len({m.key for m in mutations}) == len(mutations)
    for m in mutations:
        text = (ROOT / m.path).read_text()
        assert text.count(m.old) == 1, (m.key, m.path, "re-target this mutation")
        assert m.old != m.new, m.key
        for test in m.tests:
            assert (ROOT / test.split("::")[0]).is_file(), (m.key, test)
