"""Shared fixtures; markers are set from the folder a test lives in."""

import os
from pathlib import Path

import pytest

# A cold `ems simulate` in a test's subprocess compiles in the run (as a library call does)
# rather than running interpreted and leaving a background compiler behind (ems.first_run);
# the tests of the interpreted first run set EMS_COLD_START themselves.
os.environ.setdefault("EMS_COLD_START", "compile")

#: The QSS-Toolbox export of the workplace (origin of the shipped maps);
#: EMS_QSS_DIR points elsewhere. Only the test that the shipped copies equal
#: it needs it.
WORKPLACE_QSS_DIR = Path(os.environ.get("EMS_QSS_DIR",
                                        Path(__file__).resolve().parents[2] / "shared" / "qss"))
#: QSS-Toolbox cycles the validation tests compare against (MPL-2.0 data files).
QSS_TEST_CYCLES = Path(__file__).resolve().parent / "data" / "qss_cycles"


def pytest_configure(config):
    """The whole suite (no paths on the line): compile numba's kernels first, each once, in
    parallel processes (ems.precompile), before the xdist workers start; otherwise each
    worker compiles what its files need on one core, the shared kernels in both.
    EMS_TEST_PRECOMPILE=0 turns it off, =1 on for any selection of tests."""
    wanted = os.environ.get("EMS_TEST_PRECOMPILE", "")
    whole = config.args_source == pytest.Config.ArgsSource.TESTPATHS
    if hasattr(config, "workerinput") or wanted == "0" or not (whole or wanted == "1"):
        return
    from ems.precompile import precompile
    try:
        precompile(jobs=max(1, min(2, os.cpu_count() or 1)))
    except Exception as exc:  # only a head start: the tests compile what is missing
        print(f"ems precompile skipped: {type(exc).__name__}: {exc}")


def pytest_collection_modifyitems(config, items):
    for item in items:
        parts = Path(str(item.fspath)).parts
        for folder in ("unit", "validation"):
            if folder in parts:
                item.add_marker(getattr(pytest.mark, folder))


@pytest.fixture(scope="session")
def qss_dir(tmp_path_factory):
    """A folder laid out as the QSS export: the maps shipped in ``ems/data/qss``, ``cycles/``."""
    from ems.presets import bundled_data_path

    folder = tmp_path_factory.mktemp("qss")
    for path in bundled_data_path("qss/README.md").parent.glob("*.csv"):
        (folder / path.name).symlink_to(path)
    (folder / "cycles").symlink_to(QSS_TEST_CYCLES, target_is_directory=True)
    return folder


@pytest.fixture(scope="session")
def workplace_qss_dir():
    """The workplace's QSS export, where it exists (it is not part of ems)."""
    if not WORKPLACE_QSS_DIR.is_dir():
        pytest.skip(f"the QSS-Toolbox export the shipped maps came from is not at "
                    f"{WORKPLACE_QSS_DIR} (set EMS_QSS_DIR)")
    return WORKPLACE_QSS_DIR
