"""Resource limits: estimates before allocating or starting, refused past a documented limit.

Each limit has a default and a command-line flag that lifts it (README,
"Limits"). :func:`check` raises :class:`~ems.errors.EmsResourceError` with
the estimate, the limit and the flag.
"""

from __future__ import annotations

from ems.errors import EmsResourceError

GIB = 1024 ** 3
#: Memory of one DP solve (policy, cost-to-go, stage tables) [bytes]; ``--max-memory-gb``.
DP_MEMORY_BYTES = 2 * GIB
#: Runs of one sweep (grid points x cycles); ``--max-runs``.
SWEEP_RUNS = 200_000
#: Values of one swept parameter; ``--max-runs`` too (a grid axis is at most the runs).
#: Fine steps of one forward-dynamic run; ``--max-steps``.
FORWARD_STEPS = 2_000_000
#: Samples of a measured-data log for ``ems diagnose``, or written by ``ems synth``;
#: ``--max-samples``.
MEASURED_SAMPLES = 200_000


def check(estimate: float, limit: float, *, what: str, unit: str, flag: str,
          hint: str = "") -> None:
    """Refuse ``estimate`` above ``limit``.

    Parameters
    ----------
    estimate, limit : float
        In ``unit`` (bytes are shown in GiB).
    what : str
        What is estimated ("memory of the DP grid").
    unit : {"bytes", "runs", "steps", "samples"}
    flag : str
        The option that lifts the limit.
    hint : str
        How to make the request smaller.
    """
    if estimate <= limit:
        return
    if unit == "bytes":
        est, lim, shown = estimate / GIB, limit / GIB, "GiB"
        text = f"{est:.3g} {shown}, limit {lim:.3g} {shown}"
        lift = f"{flag} {max(est * 1.1, 0.001):.3g}"
    else:
        text = f"{estimate:,.0f} {unit}, limit {limit:,.0f}"
        lift = f"{flag} {int(estimate) + 1}"
    raise EmsResourceError(f"{what} is estimated at {text}; {hint + '; ' if hint else ''}"
                           f"or lift the limit with {lift}", parameter=flag)


def dp_memory_bytes(n_steps: int, nx: int, nu: int, *, keep_cost_to_go: bool = True) -> int:
    """Estimated peak memory of an SOC-only DP solve [bytes].

    Policy (N x Nx, 2 or 4 bytes), cost-to-go (N+1 x Nx doubles, kept for
    the re-minimising forward pass) and the stage tables (N x Nu: battery
    power, fuel, infeasibility flags).
    """
    from ems.dp.solver import policy_dtype
    import numpy as np
    width = np.dtype(policy_dtype(nu)).itemsize
    per_step = nx * (width + (8 if keep_cost_to_go else 0)) + nu * 17
    return int(n_steps * per_step + 8 * nx * 8)
