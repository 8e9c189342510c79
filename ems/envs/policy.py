"""A learned policy as a supervisor, and its gap to the optimum.

:class:`PolicySupervisor` gives a policy (any callable from the
environment's observation vector to an action) the
:class:`~ems.strategies.Supervisor` interface: it sees the same observation
as in :class:`~ems.envs.EmsEnv` and its action is projected onto the
feasible set in the same way, so ``simulate``, ``gap_to_optimum`` and
``ems bench`` run it exactly as the environment did. :func:`register_policy`
makes it a named strategy.

Series and fuel-cell vehicles run it step by step in the simulator's Python
loop. The P2 and power-split kinds have compiled loops that take a plan: at
``reset`` the policy is run closed loop through the environment's own kernel
(:mod:`ems.envs.engine_kernel`, the plant's step), and the loop replays the
controls it applied (their ``Imposed*`` decision, code 3), so the run is the
episode step for step.
"""

from __future__ import annotations

import numpy as np

from ems.envs.kernel import N_BASE_OBS, fill_observation, project_and_step
from ems.errors import EmsInputError
from ems.layout import N_CONTROL, N_WORK_COLUMNS, N_WORK_ROWS, ApuMode, apu_control
from ems.powertrains.plant import N_SIGNALS, N_STATE
from ems.simulate_parallel import IMPOSED as P2_IMPOSED
from ems.simulate_power_split import IMPOSED as PS_IMPOSED


class PolicySupervisor:
    """Wrap ``policy(observation) -> action`` as a supervisor.

    Parameters
    ----------
    policy : callable
        From the observation vector (layout of :class:`~ems.envs.EmsEnv`)
        to a power [W] (the APU's, or the engine's for the P2 and power
        split), or to a level index when ``levels_w`` is given.
    name : str
        Strategy name in tables.
    levels_w : array_like, optional
        The discrete actions' powers [W] (``EmsEnv.levels_w``).
    preview : int
        Preview length the policy was trained with.
    kinds : sequence of str, optional
        Vehicle kinds it drives (``applies_to``); default every kind with an
        environment. A policy's action means the APU's power for the series
        and fuel-cell kinds and the engine's for the others: name the kind it
        was trained on.
    """

    applies_to = ("series", "fuel_cell", "parallel", "power_split")
    PARAMETERS = ()
    compiled_code = None
    #: The P2 and power-split loops replay the plan made at reset (their imposed decision).
    p2_code = P2_IMPOSED
    ps_code = PS_IMPOSED

    def __init__(self, policy, name="learned", *, levels_w=None, preview=0, kinds=None):
        if not callable(policy):
            raise EmsInputError(f"policy must be callable (observation -> action), got "
                                f"{type(policy).__name__}", parameter="policy")
        self.policy = policy
        self.name = name
        self.levels_w = None if levels_w is None else np.asarray(levels_w, dtype=float)
        self.preview = int(preview)
        if kinds is not None:
            self.applies_to = _checked_kinds(kinds)
        self.params = np.zeros(1)  # what the P2 and power-split loops pass to a decision
        self.memory = np.zeros(1)

    def reset(self, plant, initial_soc):
        if plant.vehicle.kind in ("parallel", "power_split"):
            self.controls = self._plan(plant, initial_soc)
            return
        d = plant.demand
        self._plant = plant
        self._p_bus = np.asarray(d.bus_power_w, float)
        self._dt = np.asarray(d.dt_s, float)
        self._speed = np.asarray(d.speed_mps, float)
        self._accel = np.asarray(d.acceleration_mps2, float)
        self._p_max = float(plant.apu_max_power_w)
        self._obs = np.zeros(N_BASE_OBS + self.preview)
        self._sig = np.empty(N_SIGNALS)
        self._xn = np.empty(N_STATE)
        self._work = np.empty((N_WORK_ROWS, N_WORK_COLUMNS))
        self._u = np.zeros(N_CONTROL)

    def _action(self, obs, k):
        action = self.policy(obs)
        if self.levels_w is not None:
            a = float(self.levels_w[int(action)])
        else:
            a = float(np.asarray(action, dtype=float).reshape(-1)[0])
        if not np.isfinite(a):
            raise EmsInputError(f"policy '{self.name}' returned {action!r} at step {k}; "
                                "expected a finite power [W]", parameter="policy")
        return a

    def _plan(self, plant, initial_soc):
        """The controls the policy applies on ``plant``, closed loop through the env kernel."""
        from ems.envs.episodes import Batch, EpisodeSet
        episodes = EpisodeSet(plant.vehicle, [plant.cycle], plants=[plant])
        b = Batch(episodes, 1, self.preview)
        b.reset(0, 0, float(initial_soc))
        n = plant.demand.n_steps
        controls = np.empty((n, b.controls.shape[1]))
        for k in range(n):
            b.actions[0] = self._action(b.obs[0].copy(), k)
            b.step()
            controls[k] = b.controls[0]
        return controls

    def step(self, observation):
        k = observation.k
        x = np.asarray(observation.state, float)
        fill_observation(self._obs, x, k, self._p_bus.size, self._speed, self._accel,
                         self._p_bus, self.preview)
        a = self._action(self._obs.copy(), k)
        applied, _, _ = project_and_step(x, a, self._p_max, self._p_bus[k], self._dt[k],
                                         *self._plant.arrays, self._sig, self._xn, self._work,
                                         self._u)
        return apu_control(ApuMode.AT_POWER, applied, 1.0) if applied > 0.0 else apu_control()


def _checked_kinds(kinds):
    from ems.envs.episodes import KINDS
    kinds = (kinds,) if isinstance(kinds, str) else tuple(kinds)
    bad = [k for k in kinds if k not in KINDS]
    if bad or not kinds:
        raise EmsInputError(f"kinds must name vehicle kinds with an environment "
                            f"({', '.join(sorted(KINDS))}), got {kinds!r}", parameter="kinds")
    return kinds


def register_policy(name, policy, *, levels_w=None, preview=0, kinds=("series", "fuel_cell")):
    """Register ``policy`` as strategy ``name``, so ``simulate`` and ``ems bench`` find it.

    ``kinds``: the vehicle kinds it drives (default the APU kinds, as before
    the P2 and power-split environments; ``kinds="parallel"`` for a P2
    policy), so a benchmark over several vehicles runs it only where its
    action means what it was trained on.

    Registration lives in this process: a benchmark with ``jobs > 1`` starts
    workers that do not have it (run it with ``jobs=1``).
    """
    from ems.strategies.base import REGISTRY, register
    if name in REGISTRY and not getattr(REGISTRY[name], "_learned", False):
        raise EmsInputError(f"strategy name '{name}' is taken by a built-in strategy",
                            parameter="name")

    kinds = _checked_kinds(kinds)

    def __init__(self):
        PolicySupervisor.__init__(self, policy, name, levels_w=levels_w, preview=preview)

    cls = type(f"Learned_{name}", (PolicySupervisor,),
               {"name": name, "_learned": True, "__init__": __init__, "applies_to": kinds,
                "__doc__": f"Learned policy '{name}' (ems.envs.register_policy)."})
    return register(cls)


def policy_gap(policy, vehicle, cycle, *, initial_soc=None, name="learned", levels_w=None,
               preview=0, **dp_options):
    """A policy's fuel against the DP at its own final SOC (``ems.dp.gap.gap_to_optimum``;
    ``nx``, ``nu`` set the DP's grid, ``nu`` being the P2 and power-split DPs' ``levels``)."""
    from ems.dp.gap import gap_to_optimum
    sup = PolicySupervisor(policy, name, levels_w=levels_w, preview=preview)
    return gap_to_optimum(vehicle, cycle, sup, initial_soc=initial_soc, **dp_options)
