"""Benchmark: start-up of ``ems --help``, ``ems --version`` and ``import ems``.

Each command runs as a fresh interpreter (what a user waits for), against the
baseline ``python -c pass`` measured in the same run, interleaved so that a
busy machine slows all of them alike. Targets (issue 16): ``ems --help`` and
``ems --version`` <= 0.3 s, ``import ems`` <= 0.5 s.

Bytecode: the interpreters run with a private ``PYTHONPYCACHEPREFIX`` filled
by one warm-up run, as an installed package has its ``.pyc`` files (a
session with ``PYTHONDONTWRITEBYTECODE=1`` compiles every module on every
start; ``--no-bytecode`` measures that too).

Run: ``python benchmarks/bench_startup.py [--repeats 15] [--no-bytecode] [--tree PATH]``
(``--tree``: also time another checkout, e.g. the commit before, in the same run).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASES = {
    "python -c pass (baseline)": ["-c", "pass"],
    "import ems": ["-c", "import ems"],
    "ems --version": ["-c", "import sys; from ems.cli import main; sys.exit(main(['--version']))"],
    "ems --help": ["-c", "import sys; from ems.cli import main; sys.exit(main(['--help']))"],
    "ems simulate --help": ["-c", "import sys; from ems.cli import main; "
                                  "sys.exit(main(['simulate', '--help']))"],
}
TARGETS_S = {"import ems": 0.5, "ems --version": 0.3, "ems --help": 0.3}


def _env(bytecode: bool, cache: str, root: Path = ROOT) -> dict:
    env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    if bytecode:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = cache
    else:
        env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def _run(args, env) -> float:
    # From a neutral folder: with -c, the working directory comes first on sys.path, and
    # PYTHONPATH alone must say which tree is timed.
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *args], env=env, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL, cwd=tempfile.gettempdir())
    return time.perf_counter() - t0


def measure(repeats: int, bytecode: bool, other: Path | None = None) -> dict[str, float]:
    """Median wall time [s] of each case, interleaved over ``repeats`` rounds.

    With ``other`` (a checkout), its cases are timed in the same rounds,
    named ``"... (other tree)"``.
    """
    with tempfile.TemporaryDirectory(prefix="ems-pycache-") as cache:
        runs = {name: (args, _env(bytecode, cache)) for name, args in CASES.items()}
        if other is not None:
            runs.update({f"{name} (other tree)": (args, _env(bytecode, cache, other))
                         for name, args in CASES.items() if "baseline" not in name})
        for args, env in runs.values():  # warm-up: fills the bytecode cache, the file cache
            _run(args, env)
        times: dict[str, list[float]] = {name: [] for name in runs}
        for _ in range(repeats):
            for name, (args, env) in runs.items():
                times[name].append(_run(args, env))
    return {name: statistics.median(t) for name, t in times.items()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--no-bytecode", action="store_true",
                        help="also measure without .pyc files (every module compiled)")
    parser.add_argument("--tree", type=Path, default=None,
                        help="another checkout to time in the same run (e.g. the commit before)")
    args = parser.parse_args(argv)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}; median of {args.repeats} fresh interpreters")
    modes = [True] + ([False] if args.no_bytecode else [])
    ok = True
    for bytecode in modes:
        result = measure(args.repeats, bytecode, args.tree)
        base = result["python -c pass (baseline)"]
        print(f"\n{'with' if bytecode else 'without'} bytecode cache:")
        for name, t in result.items():
            target = TARGETS_S.get(name)  # "(other tree)" rows: no verdict
            verdict = ""
            if target is not None:
                met = t <= target
                ok &= met or not bytecode
                verdict = f"  (target <= {target:.1f} s: {'met' if met else 'NOT met'})"
            print(f"  {name:28s} {t:6.3f} s  {t / base:5.1f} x baseline, "
                  f"{t - base:+.3f} s over it{verdict}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
