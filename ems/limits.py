"""Resource limits: estimates before allocating or starting, refused past a documented limit.

Each limit has a default and a command-line flag that lifts it (README,
"Limits"). :func:`check` raises :class:`~ems.errors.EmsResourceError` with
the estimate, the limit and the flag.
"""

from __future__ import annotations

import numpy as np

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
#: Pixels of one raster plot (width x height at ``--dpi``). Drawing takes about
#: 15 bytes per pixel (measured: ``ems cycles show ECE15 --plot p.png --dpi 2400``,
#: 166 Mpx, peaked at 2.5 GB in 61 s), so the limit keeps a plot near 0.6 GB; a
#: vector format (.pdf, .svg) has no such cost. Lifted by a lower ``--dpi``.
PLOT_PIXELS = 40_000_000
#: The largest fixed figure the CLI draws (``plot_result``), width and height [in].
LARGEST_CLI_FIGURE_IN = (9.0, 8.5)
#: Formats drawn as pixels (the rest are vector formats).
RASTER_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".webp", ".gif", ".raw",
                   ".rgba", ".avif")


def check_plot_pixels(width_in: float, height_in: float, dpi: float, suffix: str,
                      *, limit: float = PLOT_PIXELS) -> None:
    """Refuse a raster plot of more than ``limit`` pixels (EmsResourceError naming --dpi)."""
    suffix = suffix.lower() if suffix.startswith(".") else "." + suffix.lower()
    pixels = width_in * height_in * dpi ** 2
    if suffix not in RASTER_SUFFIXES or pixels <= limit:
        return
    most = int((limit / (width_in * height_in)) ** 0.5)
    raise EmsResourceError(f"a {suffix} plot of {width_in:g} x {height_in:g} in at {dpi:g} dpi "
                           f"is {pixels / 1e6:,.0f} million pixels (about "
                           f"{pixels * 15 / GIB:.1f} GiB to draw), limit {limit / 1e6:,.0f} "
                           f"million; use --dpi {most} or less, or a vector format (.pdf, .svg)",
                           parameter="--dpi")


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


#: Largest control count a uint16 policy can index.
UINT16_CONTROLS = np.iinfo(np.uint16).max + 1


def policy_dtype(n_controls: int):
    """Integer type of the stored DP policy: uint16 up to 65536 controls, else uint32.

    A uint16 policy indexing more controls would wrap around silently and
    make the "optimal run" follow wrong controls. (Here, beside the memory
    estimate that reads it; :mod:`ems.dp.solver` re-exports it.)
    """
    return np.uint16 if int(n_controls) <= UINT16_CONTROLS else np.uint32


def dp_memory_bytes(n_steps: int, nx: int, nu: int, *, keep_cost_to_go: bool = True) -> int:
    """Estimated peak memory of an SOC-only DP solve [bytes].

    Policy (N x Nx, 2 or 4 bytes), cost-to-go (N+1 x Nx doubles, kept for
    the re-minimising forward pass) and the stage tables (N x Nu: battery
    power, fuel, infeasibility flags).
    """
    width = np.dtype(policy_dtype(nu)).itemsize
    per_step = nx * (width + (8 if keep_cost_to_go else 0)) + nu * 17
    return int(n_steps * per_step + 8 * nx * 8)
