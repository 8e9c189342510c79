"""Benchmark: the first run on a fresh, non-editable install (compilation), against the second.

Creates a virtual environment in /tmp, ``pip install``s this checkout into it
(not editable: the package is copied into site-packages, where numba then
keeps its cache, next to the installed files), and times, each as a fresh
``ems`` process from a neutral folder:

1. the first ``ems simulate`` on a cold cache, as a user runs it (interpreted,
   while a background process compiles the kernels: ``ems.coldstart``), the
   background compilation until it ends, and a second ``ems simulate`` (the
   cache reused across processes);
2. the first ``ems simulate`` on a cold cache with ``EMS_COLD_START=compile``
   (compiling in the run, as before the interpreted first run);
3. the first ``ems bench --jobs 2`` (the cache cleared again) and a second
   one: their difference is the compilation of the benchmark's kernels.

It also reports the cache-notice lines the commands print, the numba index
files found in site-packages after each step, and the load average with
every figure (the machine may be shared: then only the lead's quiet re-run
judges the absolute targets). Targets (issue 18): first ``ems simulate``
<= 10 s including compilation (the interpreted run compiles nothing; its
background compilation is reported beside it); first ``ems bench --jobs 2`` compilation <= 60 s.

Run: ``python benchmarks/bench_coldstart.py [--venv /tmp/ems-coldstart]
[--bench-args "--vehicles series_phev --cycles NEDC"] [--skip-bench] [--reuse-venv]``.
``--reuse-venv`` keeps an existing environment and only re-installs ems (the
dependencies are not downloaded again) and clears its numba cache.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.1f} (5 min {five:.1f})"


def _clean_env(**extra) -> dict:
    env = dict(os.environ)
    for name in ("PYTHONPATH", "NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT", "PYTHONDONTWRITEBYTECODE",
                 "EMS_COLD_START", "EMS_INTERPRETED_RUN"):
        env.pop(name, None)
    return dict(env, **extra)


def _site_packages(python: Path) -> Path:
    out = subprocess.run([str(python), "-c", "import ems, pathlib; "
                          "print(pathlib.Path(ems.__file__).resolve().parent)"],
                         env=_clean_env(), capture_output=True, text=True, check=True,
                         cwd=tempfile.gettempdir())
    return Path(out.stdout.strip())


def _timed(cmd, cwd, **env) -> tuple[float, str, int]:
    load = _load()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=_clean_env(**env), capture_output=True, text=True, cwd=cwd)
    seconds = time.perf_counter() - t0
    notices = [line for line in proc.stderr.splitlines() if "compil" in line]
    if proc.returncode != 0:
        print(proc.stderr[-2000:], file=sys.stderr)
    return seconds, f"{load}; " + ("notice: " + notices[0] if notices else "no notice"), \
        proc.returncode


def _wait_for_background(notice: str, timeout_s: float = 1800.0) -> float | None:
    """Seconds until the background compilation named in ``notice`` ("pid N") ends."""
    match = re.search(r"pid (\d+)", notice)
    if not match:
        return None
    pid, t0 = int(match.group(1)), time.perf_counter()
    while time.perf_counter() - t0 < timeout_s:
        try:
            os.kill(pid, 0)
        except OSError:
            return time.perf_counter() - t0
        time.sleep(0.5)
    return None


def _index_files(package: Path) -> int:
    return sum(1 for _ in package.rglob("*.nbi"))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--venv", type=Path, default=Path("/tmp/ems-coldstart"))
    parser.add_argument("--bench-args", default="",
                        help="extra arguments of the timed `ems bench --jobs 2` (default: none, "
                             "the default matrix)")
    parser.add_argument("--skip-bench", action="store_true")
    parser.add_argument("--reuse-venv", action="store_true")
    args = parser.parse_args(argv)
    venv = args.venv
    python = venv / "bin" / "python"
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}; {_load()}")
    t0 = time.perf_counter()
    if not (args.reuse_venv and python.exists()):
        shutil.rmtree(venv, ignore_errors=True)
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", "--upgrade", "pip"],
                       check=True, env=_clean_env())
    # Not editable: a wheel is built from the checkout and its files copied to site-packages.
    subprocess.run([str(python), "-m", "pip", "install", "-q", "--force-reinstall", "--no-deps",
                    str(ROOT)] if args.reuse_venv and python.exists() and _has_deps(python)
                   else [str(python), "-m", "pip", "install", "-q", str(ROOT)],
                   check=True, env=_clean_env())
    package = _site_packages(python)
    _clear(package)
    print(f"installed (non-editable) in {time.perf_counter() - t0:.0f} s: {package}")
    assert "site-packages" in str(package), package
    ems = str(venv / "bin" / "ems")
    work = Path(tempfile.mkdtemp(prefix="ems-coldstart-"))
    simulate = [ems, "simulate", "--vehicle", "series_phev", "--cycle", "NEDC"]
    ok = True
    t_start = time.perf_counter()
    first, note1, rc1 = _timed(simulate, work)
    background = _wait_for_background(note1)
    since_start = time.perf_counter() - t_start
    n1 = _index_files(package)
    second, note2, rc2 = _timed(simulate, work)
    _clear(package)
    compiled, note3, rc3 = _timed(simulate, work, EMS_COLD_START="compile")
    ok &= rc1 == 0 and rc2 == 0 and rc3 == 0 and background is not None
    print(f"first ems simulate  (cold cache) : {first:7.1f} s  ({note1})")
    print(f"  its background compilation ended {since_start:.1f} s after the command started "
          f"(waited {background if background is not None else float('nan'):.1f} s after it)")
    print(f"  numba index files in site-packages after it: {n1}")
    print(f"second ems simulate (cache)      : {second:7.1f} s  ({note2})")
    print(f"first ems simulate, EMS_COLD_START=compile (cold cache): {compiled:7.1f} s  ({note3})")
    print(f"  target first run <= 10 s: {'met' if first <= 10 else 'NOT met'} ({first:.1f} s, "
          f"interpreted); compiling in the run instead: {compiled:.1f} s")
    if not args.skip_bench:
        bench = [ems, "bench", "--jobs", "2", "--out", str(work / "bench"),
                 *shlex.split(args.bench_args)]
        _clear(package)  # the bench from a cold cache too, as on a fresh install
        b1, bn1, rb1 = _timed(bench, work)
        n2 = _index_files(package)
        b2, bn2, rb2 = _timed(bench, work)
        ok &= rb1 == 0 and rb2 == 0
        print(f"first ems bench --jobs 2 {args.bench_args or '(default matrix)'}: {b1:7.1f} s  "
              f"({bn1})")
        print(f"  numba index files in site-packages after it: {n2}")
        print(f"second ems bench --jobs 2        : {b2:7.1f} s  ({bn2})")
        print(f"  compilation of bench: about {b1 - b2:.1f} s (first - second, both from "
              f"the cold cache of a fresh install); target <= 60 s: "
              f"{'met' if b1 - b2 <= 60 else 'NOT met'}")
    shutil.rmtree(work, ignore_errors=True)
    return 0 if ok else 1


def _clear(package: Path) -> None:
    """Delete the numba cache files of the installed package (a cold cache)."""
    for stale in list(package.rglob("*.nbi")) + list(package.rglob("*.nbc")):
        stale.unlink()


def _has_deps(python: Path) -> bool:
    probe = "import numpy, numba, scipy, casadi, cvxpy, osqp, clarabel, matplotlib"
    return subprocess.run([str(python), "-c", probe], env=_clean_env(),
                          capture_output=True).returncode == 0


if __name__ == "__main__":
    raise SystemExit(main())
