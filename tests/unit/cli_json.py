"""Reading ``ems ... --json`` output in tests: the one envelope, checked, and its results."""

import json

ENVELOPE_KEYS = {"ems_version", "schema", "command", "inputs", "results"}


def cli_json(text: str) -> dict:
    """The parsed envelope, after checking its top-level shape (docs/cli.md)."""
    data = json.loads(text)
    assert isinstance(data, dict) and set(data) == ENVELOPE_KEYS, data if not isinstance(
        data, dict) else sorted(data)
    assert data["schema"] == "ems-cli/1" and isinstance(data["inputs"], dict)
    return data


def cli_results(text: str):
    """The ``results`` of an ``ems ... --json`` output."""
    return cli_json(text)["results"]
