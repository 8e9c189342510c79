"""Shared fixtures; markers are set from the folder a test lives in."""

import os
from pathlib import Path

import pytest

#: The QSS-Toolbox reference data of the workplace (not part of ems);
#: EMS_QSS_DIR points elsewhere.
QSS_DIR = Path(os.environ.get("EMS_QSS_DIR",
                              Path(__file__).resolve().parents[2] / "shared" / "qss"))


def pytest_collection_modifyitems(config, items):
    for item in items:
        parts = Path(str(item.fspath)).parts
        for folder in ("unit", "validation"):
            if folder in parts:
                item.add_marker(getattr(pytest.mark, folder))


@pytest.fixture(scope="session")
def qss_dir():
    """Folder of QSS-Toolbox CSVs; tests using it skip where it is absent."""
    if not QSS_DIR.is_dir():
        pytest.skip(f"QSS-Toolbox reference data not found at {QSS_DIR}")
    return QSS_DIR
