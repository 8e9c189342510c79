"""Say on stderr what is about to compile, and about how long it takes, when the cache is cold.

Numba compiles a kernel on its first call and keeps the machine code in its
cache (``cache=True``): an index file (``.nbi``) per function, next to the
module in ``__pycache__`` (or under ``NUMBA_CACHE_DIR``; for a read-only
install, Numba's user-wide cache folder). A first run on a fresh install, or
after :mod:`ems._jit_cache` cleared the cache, compiles for tens of seconds
and would otherwise print nothing.

:data:`KERNEL_SETS` names, per command, the public kernels it calls from
Python (the entry points; their callees are compiled into them) and about
how long compiling them takes on a quiet 2-core machine
(``benchmarks/bench_coldstart.py`` measures it). :func:`cold_kernels` reads
Numba's own index of each entry point, as Numba would when it loads it (the
index must exist and belong to the current source), so the notice appears
only when compilation will really happen. Nothing here compiles anything
(the module does not import Numba, so :mod:`ems._jit_cache` does not count
it as a kernel module).
A command that runs one simulation need not wait for the compiler at all:
:mod:`ems.first_run`.
"""

from __future__ import annotations

import importlib
import sys

#: Command -> (what compiles, the entry points as "module:function", seconds for the whole
#: set from a cold cache on an idle 2-core machine). The seconds are the CPU time of the
#: compilation measured on 2026-12-22 (benchmarks/RESULTS.md, "Cold start"): simulate
#: 43 s, dp 71 s after simulate's kernels; compilation runs on one core. Since the loops
#: compile per decision (ems.strategies.dispatch), a simulate compiles about 10 s less
#: (RESULTS.md, "Issue 14/18, one dispatch"); a loop counts as cached once any of its
#: decisions is, so a second supervisor's few seconds go unannounced. bench: 115 s of
#: wall time for its default matrix with the P2 and power-split presets (RESULTS.md,
#: "the bench's warm-up in two workers").
KERNEL_SETS: dict[str, tuple[str, tuple[str, ...], float]] = {
    "simulate": ("the simulation kernels (plant step, supervisors, drivetrain)",
                 ("ems.powertrains.drivetrain:drivetrain_points",
                  "ems.strategies.dispatch:run_steps"), 32.0),
    "sweep": ("the simulation and batched-sweep kernels",
              ("ems.powertrains.drivetrain:drivetrain_points", "ems.batch:summary_runs"), 32.0),
    "dp": ("the simulation and DP kernels",
           ("ems.powertrains.drivetrain:drivetrain_points", "ems.strategies.dispatch:run_steps",
            "ems.dp.kernels:backward_stages", "ems.dp.kernels:boundary_lines"), 80.0),
    "bench": ("the simulation and DP kernels of the benchmark",
              ("ems.powertrains.drivetrain:drivetrain_points",
               "ems.strategies.dispatch:run_steps", "ems.dp.kernels:backward_stages",
               "ems.dp.kernels:boundary_lines"), 115.0),
}


def entry_dispatcher(entry: str):
    module, _, name = entry.partition(":")
    return getattr(importlib.import_module(module), name)


def is_cached(dispatcher) -> bool:
    """True when Numba's cache holds machine code of ``dispatcher`` for its current source.

    Reads the function's index file the way Numba does before loading
    (:meth:`Numba.core.caching.IndexDataCacheFile._load_index`: a missing
    index, another Numba version or a changed source file gives nothing).
    """
    cache = getattr(dispatcher, "_cache", None)
    cache_file = getattr(cache, "_cache_file", None)
    if cache_file is None:  # not a caching dispatcher: it always compiles
        return False
    try:
        return bool(cache_file._load_index())
    except Exception:  # an unreadable index is a cold one (Numba would recompile)
        return False


def cold_kernels(command: str) -> list[str]:
    """The entry points of ``command`` (:data:`KERNEL_SETS`) that Numba would compile now."""
    if command not in KERNEL_SETS:
        return []
    return [entry for entry in KERNEL_SETS[command][1] if not is_cached(entry_dispatcher(entry))]


def announce(command: str, stream=None) -> bool:
    """Print what ``command`` is about to compile, and about how long, if its cache is cold.

    Returns
    -------
    bool
        True when a notice was printed.
    """
    cold = cold_kernels(command)
    if not cold:
        return False
    what, entries, seconds = KERNEL_SETS[command]
    share = seconds * len(cold) / len(entries) if len(cold) < len(entries) else seconds
    print(f"ems {command}: compiling {what} once, about {share:.0f} s on an idle 2-core "
          "machine (longer when it is busy); later runs load them from the cache",
          file=sys.stderr if stream is None else stream, flush=True)
    return True
