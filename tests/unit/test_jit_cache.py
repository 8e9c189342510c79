"""The numba cache stamp covers what compiled code depends on, and nothing more."""

from pathlib import Path

import ems
from ems._jit_cache import compiled_dependencies

PKG = Path(ems.__file__).resolve().parent


def _names():
    return {str(p.relative_to(PKG)) for p in compiled_dependencies()}


def test_compiled_code_dependencies_include_kernels_and_what_they_import():
    names = _names()
    # modules with kernels, and modules they import for kernels or constants
    for name in ("powertrains/plant.py", "dp/kernels.py", "components/battery.py",
                 "components/interpolation.py", "strategies/thermostatic.py", "errors.py"):
        assert name in names, name


def test_front_end_and_diagnosis_edits_keep_the_cache():
    names = _names()
    for name in ("cli.py", "diagnosis/report.py", "plotting.py", "forward/cli.py"):
        assert name not in names, name
