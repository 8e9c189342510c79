"""ems: energy management of hybrid and fuel-cell vehicles.

One quasi-static (backward) plant model feeds interchangeable supervisors and
a dynamic-programming solver for the cycle-optimal bound. Heavy optional
dependencies (casadi, cvxpy) are imported inside the functions that need them
so that ``import ems`` stays fast.
"""

from ems._jit_cache import ensure_consistent_cache
from ems.errors import EmsInputError

ensure_consistent_cache()

__version__ = "0.1.0"

__all__ = ["EmsInputError", "__version__"]
