"""The notebooks as the tutorial: numbered without gaps, each saying what it teaches and
asserting it, inline plots (no backend forced), and executed outputs stored for readers.

The notebooks themselves are executed afresh by nbmake (``pytest notebooks/``); these
checks read the stored files only.
"""

import json
import re
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).parents[2] / "notebooks").glob("*.ipynb"))


def _load(path):
    return json.loads(path.read_text(encoding="utf-8"))


def _code(nb):
    return ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code"]


def test_numbered_without_gaps():
    numbers = [int(re.match(r"(\d\d)_", p.name).group(1)) for p in NOTEBOOKS]
    assert numbers == list(range(1, len(NOTEBOOKS) + 1)), [p.name for p in NOTEBOOKS]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_opens_with_what_it_teaches(path):
    first = _load(path)["cells"][0]
    text = "".join(first["source"])
    assert first["cell_type"] == "markdown"
    assert text.startswith(f"# {path.name[:2]} ") and "**What this notebook teaches:**" in text


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_asserts_what_it_teaches_and_leaves_the_backend_alone(path):
    code = "\n".join(_code(_load(path)))
    assert re.search(r"^\s*assert ", code, re.M), "a notebook must check what it shows"
    assert "matplotlib.use(" not in code and "%matplotlib" not in code


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_executed_outputs_are_stored_and_small(path):
    nb = _load(path)
    cells = [c for c in nb["cells"] if c["cell_type"] == "code"]
    outputs = [o for c in cells for o in c.get("outputs", [])]
    assert all(c.get("execution_count") for c in cells), "run every cell before committing"
    assert not [o for o in outputs if o["output_type"] == "error"]
    assert any("image/png" in o.get("data", {}) for o in outputs), "no plot stored"
    assert path.stat().st_size < 600_000, "keep stored outputs small (figure.dpi 72)"
