"""Grid dynamic programming: the cycle-optimal lower bound and gap analysis."""

from ems.dp.problem import DPProblem, build_problem
from ems.dp.general import solve_general
from ems.dp.solver import DPPolicy, DPSolution, backward, solve

__all__ = ["DPPolicy", "DPProblem", "DPSolution", "backward", "build_problem", "solve",
           "solve_general"]
