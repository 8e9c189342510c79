"""Learning environments on the shared plant, with the exact optimum beside them.

Optional: needs Gymnasium (``pip install 'ems[rl]'``); ``import ems`` does
not import it.

Every vehicle kind with a decision: series and fuel cell (action: the APU's
power), parallel P2 (the engine's power, the gear chosen inside as the
fuel-best feasible one) and power split (the engine's power on its e-CVT
line); battery-electric and conventional vehicles are refused
(:mod:`ems.envs.episodes`).

* :class:`EmsEnv`: one episode at a time, the plain Gymnasium API;
  :meth:`EmsEnv.optimum` gives the DP bound of the episode's cycle.
* :class:`VectorEmsEnv`: many episodes stepped in one compiled call.
* :class:`PolicySupervisor`, :func:`register_policy`, :func:`policy_gap`:
  a learned policy run by ``simulate`` and ``ems bench``, reported as a gap
  to the DP at equal final SOC.
* :func:`fit_table_policy`: the reference learner (a table fitted to DP
  trajectories of training cycles).
"""

from ems.envs.env import EmsEnv, VectorEmsEnv
from ems.envs.episodes import EpisodeSet
from ems.envs.policy import PolicySupervisor, policy_gap, register_policy
from ems.envs.reference import TablePolicy, fit_table_policy

__all__ = ["EmsEnv", "EpisodeSet", "VectorEmsEnv", "PolicySupervisor", "policy_gap",
           "register_policy", "TablePolicy", "fit_table_policy"]
