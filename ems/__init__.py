"""ems: energy management of hybrid and fuel-cell vehicles.

One quasi-static (backward) plant model feeds interchangeable supervisors and
a dynamic-programming solver for the cycle-optimal bound. Heavy optional
dependencies (casadi, cvxpy) are imported inside the functions that need them
so that ``import ems`` stays fast.
"""

from ems.errors import EmsInputError

__version__ = "0.1.0"

__all__ = ["EmsInputError", "__version__"]
