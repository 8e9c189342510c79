"""A cold `ems simulate` runs interpreted now and compiles in the background (ems.first_run)."""

import os
import subprocess
import sys

import pytest

import ems.first_run as first_run


@pytest.mark.parametrize("vehicle, strategy", [("series_phev", "ecms"),
                                               ("parallel_p2", "p2_ecms")])
def test_a_cold_simulate_runs_interpreted_with_the_compiled_results(vehicle, strategy,
                                                                    monkeypatch, capsys):
    """On a cold cache `ems simulate` runs its kernels interpreted (NUMBA_DISABLE_JIT) in a
    child process and starts the compilation in the background; its KPIs equal the compiled
    run's. Tolerance 1e-9 relative: the same code and operations, but the interpreted math
    functions may be NumPy's rather than the C library's (last-bit differences)."""
    import json

    import ems.precompile
    from ems.cli import main
    from ems.simulate import simulate
    started = []
    monkeypatch.setenv(first_run.COLD_START_ENV, "auto")
    monkeypatch.setattr(ems.precompile, "group_is_cached", lambda group: False)
    monkeypatch.setattr(first_run, "background_compile",
                        lambda group: started.append(group) or (4242, True))
    assert main(["simulate", "--vehicle", vehicle, "--strategy", strategy, "--json"]) == 0
    out, err = capsys.readouterr()
    assert started == ["hybrid" if vehicle == "parallel_p2" else "series"]
    assert "this run is interpreted" in err and "pid 4242" in err
    row = json.loads(out)["results"]
    compiled = simulate(vehicle, "NEDC", strategy).kpis
    checked = 0
    for name, value in compiled.items():
        if isinstance(value, float) and name in row and row[name] is not None:
            assert row[name] == pytest.approx(value, rel=1e-9, abs=1e-12), name
            checked += 1
    assert checked >= 5


def test_a_failed_interpreted_run_compiles_instead(monkeypatch, capsys):
    """Nothing is lost: an interpreted process that crashes is not shown; the run compiles."""
    import subprocess as sp

    from ems.cli import main
    monkeypatch.setattr(first_run, "interpreted_first_run",
                        lambda *a, **k: sp.CompletedProcess([], 1, "garbage", "Traceback"))
    assert main(["simulate", "--vehicle", "bev", "--cycle", "ECE15"]) == 0
    out, err = capsys.readouterr()
    assert "garbage" not in out and "Traceback" not in err
    assert "bev" in out and "the interpreted run failed (status 1)" in err


def test_cold_start_modes(monkeypatch):
    """compile: no interpreted run; the interpreted child itself never starts another one;
    a long cycle compiles; an unknown mode names the variable."""
    import ems.precompile
    from ems.errors import EmsInputError
    monkeypatch.setenv(first_run.COLD_START_ENV, "compile")
    nedc = (lambda: 1180)
    assert first_run.interpreted_first_run("simulate", [], "series", nedc) is None
    monkeypatch.setenv(first_run.COLD_START_ENV, "auto")
    assert first_run.interpreted_first_run("bench", [], "series", nedc) is None
    monkeypatch.setattr(ems.precompile, "group_is_cached", lambda group: False)
    assert first_run.interpreted_first_run(
        "simulate", [], "series", lambda: first_run.INTERPRETED_MAX_STEPS + 1) is None
    monkeypatch.setenv(first_run.INTERPRETED_ENV, "1")
    assert first_run.interpreted_first_run("simulate", [], "series", nedc) is None
    monkeypatch.delenv(first_run.INTERPRETED_ENV)
    monkeypatch.setenv(first_run.COLD_START_ENV, "sometimes")
    with pytest.raises(EmsInputError, match="EMS_COLD_START='sometimes'.*auto, interpret, "
                                            "compile"):
        first_run.interpreted_first_run("simulate", [], "series", nedc)


def test_one_background_compilation_per_group(tmp_path, monkeypatch):
    """A second cold run while the first one's compilation is alive starts none."""
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    calls = []

    class Alive:  # this test's own process stands for the compiler: it is alive
        pid = os.getpid()

    monkeypatch.setattr(first_run.subprocess, "Popen", lambda cmd, **kw: calls.append(cmd)
                        or Alive())
    assert first_run.background_compile("series") == (os.getpid(), True)
    assert first_run.background_compile("series") == (os.getpid(), False)
    assert len(calls) == 1 and calls[0][1:] == ["-m", "ems", "precompile", "--groups", "series",
                                                "--jobs", "1"]
    assert first_run.background_compile("hybrid")[1] is True  # another group


def test_the_background_command_line_runs(tmp_path):
    """`python -m ems precompile` (what the background process runs) works; here on a group
    the suite's precompile has cached, so it only reads the index."""
    import json
    out = subprocess.run([sys.executable, "-m", "ems", "precompile", "--groups", "sweep",
                          "--jobs", "1", "--json"], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)
