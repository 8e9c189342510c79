"""A first ``ems simulate`` on a cold cache: run interpreted now, compile in the background.

numba compiles a simulation's kernels in 30-60 s (:mod:`ems.coldstart`); the
same kernels run interpreted (``NUMBA_DISABLE_JIT=1``: the same Python
source, the same operations and numbers) in about 1-3 s on a standard cycle,
because one run is a thousand steps, not millions. So a command that runs
one simulation on a cold cache runs in a child process with numba's JIT
disabled, and a detached ``ems precompile`` fills the cache for the next
runs meanwhile (:func:`interpreted_first_run`; ``benchmarks/bench_coldstart.py``
measures both). A library call in a notebook compiles as before: the JIT
cannot be switched off in a process that has made its kernels.

The environment variable ``EMS_COLD_START`` chooses: ``auto`` (the default:
interpreted run plus background compilation), ``interpret`` (interpreted,
nothing compiled), ``compile`` (compile in the run, as before).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tempfile
import time

#: Environment variable choosing what a one-run command does on a cold cache (module docstring).
COLD_START_ENV = "EMS_COLD_START"
COLD_START_MODES = ("auto", "interpret", "compile")
#: Set in the interpreted child process (it must neither announce nor start anything).
INTERPRETED_ENV = "EMS_INTERPRETED_RUN"
#: Longest cycle run interpreted [steps]: interpreted steps cost 0.3-2.5 ms (the P2 ECMS
#: most; benchmarks/RESULTS.md, "the first `ems simulate` runs interpreted"), so 10,000
#: steps (2.8 h at 1 Hz) take at most about the 25-40 s a compilation in the run takes;
#: a longer cycle compiles in the run as before.
INTERPRETED_MAX_STEPS = 10_000
#: The ems.precompile group whose kernels a simulation of each vehicle kind runs.
SIMULATION_GROUP = {"parallel": "hybrid", "power_split": "hybrid"}
#: A background compilation older than this is taken as gone [s] (its pid may be reused).
_LOCK_AGE_S = 1800.0


def cold_start_mode() -> str:
    """``EMS_COLD_START`` (default ``auto``); an unknown value is an input error."""
    from ems.errors import EmsInputError
    mode = os.environ.get(COLD_START_ENV, "auto").strip().lower() or "auto"
    if mode not in COLD_START_MODES:
        raise EmsInputError(f"environment variable {COLD_START_ENV}={mode!r}: expected one of "
                            f"{', '.join(COLD_START_MODES)}", parameter=COLD_START_ENV)
    return mode


def interpreted() -> bool:
    """True in a process whose kernels run interpreted (numba's JIT disabled)."""
    return os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0")


def _lock_path(group: str) -> str:
    # One background compilation per group, per installation and cache folder.
    key = f"{os.path.dirname(os.path.abspath(__file__))}|{os.environ.get('NUMBA_CACHE_DIR', '')}"
    digest = hashlib.sha1(key.encode()).hexdigest()[:12]
    return os.path.join(tempfile.gettempdir(), f"ems-precompile-{group}-{digest}.pid")


def _running_compilation(path: str) -> int | None:
    """The pid of a live background compilation recorded at ``path``, else None."""
    try:
        with open(path) as f:
            pid = int(f.read().strip())
        if time.time() - os.path.getmtime(path) > _LOCK_AGE_S:
            return None
        if os.name != "nt":  # (on Windows signal 0 is CTRL_C_EVENT: the age alone decides)
            os.kill(pid, 0)  # raises when no such process
        return pid
    except (OSError, ValueError):
        return None


def background_compile(group: str) -> tuple[int | None, bool]:
    """Start ``ems precompile --groups group`` in a detached process, unless one runs.

    Returns
    -------
    (pid, started) : (int or None, bool)
        The compiling process (None when it could not start) and whether this
        call started it (False: one started earlier is still running).
    """
    path = _lock_path(group)
    pid = _running_compilation(path)
    if pid is not None:
        return pid, False
    try:
        proc = subprocess.Popen([sys.executable, "-m", "ems", "precompile", "--groups", group,
                                 "--jobs", "1"],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True,
                                env={k: v for k, v in os.environ.items()
                                     if k not in ("NUMBA_DISABLE_JIT", INTERPRETED_ENV)})
    except OSError:
        return None, False
    try:
        tmp = f"{path}.{os.getpid()}"
        with open(tmp, "w") as f:
            f.write(str(proc.pid))
        os.replace(tmp, path)
    except OSError:  # no lock: at worst a second run compiles the same group
        pass
    return proc.pid, True


def interpreted_first_run(command: str, argv, kind: str, cycle_steps, stream=None):
    """Run ``ems <argv>`` interpreted when its kernels are cold; None to run it compiled.

    Parameters
    ----------
    command : str
        The command (only ``simulate`` runs interpreted).
    argv : list of str
        The whole command line after ``ems``.
    kind : str
        The vehicle's kind (which kernels the run needs).
    cycle_steps : callable
        Returns the cycle's steps (a long cycle compiles: :data:`INTERPRETED_MAX_STEPS`);
        called only when the kernels are cold.
    stream : file, optional
        Where the notice goes (default ``sys.stderr``).

    Returns
    -------
    subprocess.CompletedProcess or None
        The interpreted run (its output captured), or None when the run should
        compile here: the kernels are cached, ``EMS_COLD_START=compile``, the
        cycle is long, or this is the interpreted process already.
    """
    if command != "simulate" or interpreted() or os.environ.get(INTERPRETED_ENV):
        return None
    mode = cold_start_mode()
    if mode == "compile":
        return None
    from ems.precompile import group_is_cached, groups_named
    group = groups_named([SIMULATION_GROUP.get(kind, "series")])[0]
    if group_is_cached(group) or cycle_steps() > INTERPRETED_MAX_STEPS:
        return None
    stream = sys.stderr if stream is None else stream
    later = ("later runs load them from the cache once it has finished "
             f"(or set {COLD_START_ENV}=compile to compile in the run)")
    if mode == "auto":
        pid, started = background_compile(group.name)
        where = ("in a background process" if pid is None else
                 f"in a background process (pid {pid}{'' if started else ', started earlier'})")
        compiling = f"the kernels ('{group.name}') compile {where}, about " \
                    f"{group.seconds:.0f} s; {later}"
    else:
        compiling = "nothing compiles (EMS_COLD_START=interpret)"
    print(f"ems {command}: the compiled kernels are not in the cache yet: this run is "
          f"interpreted (the same code and results, slower per step); {compiling}",
          file=stream, flush=True)
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", **{INTERPRETED_ENV: "1"})
    return subprocess.run([sys.executable, "-m", "ems", *argv], env=env, capture_output=True,
                          text=True)
