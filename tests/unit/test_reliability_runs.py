"""Issue 15: no lost work. Ctrl-C keeps finished rows, --resume finishes, writes are atomic."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cli_json import cli_results
from ems import io_safety
from ems.cli import main

BENCH = ["bench", "--vehicles", "series_phev", "--cycles", "ECE15,EUDC",
         "--strategies", "thermostatic", "--nx", "101", "--nu", "11"]


def test_ctrl_c_during_bench_keeps_finished_rows_and_resume_finishes(tmp_path, capsys):
    out = tmp_path / "bench"
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "ems.cli", *BENCH, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    log = out / "rows.jsonl"
    deadline = time.time() + 900  # a cold numba cache compiles first
    while time.time() < deadline and proc.poll() is None:
        if log.exists() and len(log.read_text().splitlines()) >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted" in stderr
    assert f"in {log}" in stderr and "--resume" in stderr
    lines = log.read_text().splitlines()
    kept = [json.loads(line) for line in lines[1:]]
    assert kept and kept[0]["key"] == "series_phev|ECE15"
    assert any(r["strategy"] == "thermostatic" and r["status"].startswith("ok")
               for r in kept[0]["rows"])
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "interrupted" and manifest["files"] == ["rows.jsonl"]
    assert not (out / "results.csv").exists()
    # --resume keeps what is there and runs only the rest.
    assert main([*BENCH, "--out", str(out), "--resume", "--json"]) == 0
    err = capsys.readouterr().err
    assert f"resuming: {len(kept)} of 2 pairs kept" in err
    rows = json.loads((out / "results.json").read_text())
    assert {r["cycle"] for r in rows} == {"ECE15", "EUDC"}
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "complete" and "results.csv" in manifest["files"]
    assert manifest["inputs"]["pairs"][0] == ["series_phev", "ECE15"]
    # A resume with other inputs is refused, and nothing is lost by the refusal.
    before = (out / "rows.jsonl").read_text()
    assert main([*BENCH[:-4], "--nx", "151", "--nu", "11", "--out", str(out), "--resume"]) == 2
    assert "other inputs" in capsys.readouterr().err
    assert (out / "rows.jsonl").read_text() == before



def test_ctrl_c_with_worker_processes_keeps_rows_and_exits_130(tmp_path):
    """--jobs 2: the pool is stopped cleanly (this once ended in an AttributeError, exit 1)."""
    out = tmp_path / "bench"
    argv = [*BENCH[:4], "ECE15,EUDC,NEDC,UDDS", *BENCH[5:], "--jobs", "2", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "ems.cli", *argv],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log = out / "rows.jsonl"
    deadline = time.time() + 900  # a cold numba cache compiles first
    while time.time() < deadline and proc.poll() is None:
        if log.exists() and len(log.read_text().splitlines()) >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "unexpected error" not in stderr
    assert "interrupted" in stderr and "--resume" in stderr
    kept = [json.loads(line) for line in log.read_text().splitlines()[1:]]
    assert kept and all(r["key"].startswith("series_phev|") for r in kept)
    assert json.loads((out / "manifest.json").read_text())["status"] == "interrupted"

def test_sweep_streams_rows_and_resumes(tmp_path, capsys, monkeypatch):
    import ems.sweep
    out = tmp_path / "sweep"
    argv = ["sweep", "--strategy", "soc_band", "--param", "soc_on=0.40,0.42", "--cycles",
            "ECE15,EUDC", "--out", str(out), "--json"]
    real = ems.sweep.run_batch
    calls = []

    def second_fails(*args):
        calls.append(args[1])
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args)
    monkeypatch.setattr(ems.sweep, "run_batch", second_fails)
    assert main(argv) == 130
    err = capsys.readouterr().err
    assert "kept the 1 finished of 2 batches" in err and "Traceback" not in err
    assert json.loads((out / "manifest.json").read_text())["status"] == "interrupted"
    monkeypatch.setattr(ems.sweep, "run_batch", real)
    assert main([*argv, "--resume"]) == 0
    data = cli_results(capsys.readouterr().out)
    assert [r["cycle"] for r in data["rows"]] == ["ECE15", "ECE15", "EUDC", "EUDC"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "complete" and "sweep.csv" in manifest["files"]


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path):
    path = tmp_path / "results.csv"
    path.write_text("old run\n")
    with pytest.raises(RuntimeError):
        with io_safety.atomic_path(path) as tmp:
            tmp.write_text("half a ne")
            raise RuntimeError("crash while writing")
    assert path.read_text() == "old run\n"
    assert [p.name for p in tmp_path.iterdir()] == ["results.csv"]
    io_safety.atomic_write_text(path, "new run\n")
    assert path.read_text() == "new run\n"


def test_output_checks_run_before_any_computation(tmp_path, capsys, monkeypatch):
    """A bad --plot fails in the checks: the simulation is never started."""
    import ems.simulate
    monkeypatch.setattr(ems.simulate, "timed_simulate",
                        lambda *a, **k: pytest.fail("simulated before checking --plot"))
    assert main(["simulate", "--cycle", "ECE15", "--plot", str(tmp_path / "x.xyz")]) == 2
    assert "unsupported format" in capsys.readouterr().err


def test_gap_inside_the_grid_error_is_not_a_plain_number():
    from ems.bench import table_rows
    from ems.dp.gap import gap_text, grid_error_percent
    band = grid_error_percent(True)
    assert gap_text(-0.06, band) == f"within grid error (±{band:.2f} %)"
    assert gap_text(+2.5, band).startswith("+2.50 (±")
    assert "beyond its grid error" in gap_text(-3.0, band)
    rows = table_rows([{"strategy": "fixed_power", "gap_percent": -0.12,
                        "grid_error_percent": band}])
    assert rows[0]["gap_text"].startswith("within grid error")
    assert grid_error_percent(False, 251, 26) > grid_error_percent(False)


def test_dask_scheduler_address_checks(capsys):
    from ems.errors import EmsInputError
    from ems.sweep import check_scheduler_address
    assert check_scheduler_address("tcp://127.0.0.1:8786") == ("127.0.0.1", 8786)
    assert capsys.readouterr().err == ""
    check_scheduler_address("tcp://10.1.2.3:8786")
    assert "pickled data" in capsys.readouterr().err
    for bad in ("", "tcp://", "tcp://host:", "tcp://host:0", "udp://h:1", "tcp://h:port"):
        with pytest.raises(EmsInputError, match="scheduler"):
            check_scheduler_address(bad)


def test_unreachable_scheduler_is_one_line_naming_address_and_timeout(tmp_path, capsys,
                                                                      monkeypatch):
    pytest.importorskip("distributed")
    import ems.sweep
    monkeypatch.setattr(ems.sweep, "DASK_CONNECT_TIMEOUT_S", 1)
    code = main(["sweep", "--strategy", "soc_band", "--param", "soc_on=0.4", "--cycles",
                 "ECE15", "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err  # the network, not the input
    assert "tcp://127.0.0.1:9" in err and "within 1 s" in err


def test_bundled_cycles_load_from_a_checkout_root(tmp_path):
    """Python started in the checkout's root imports its ems without ems._cycle_data."""
    root = Path(__file__).resolve().parents[2]
    code = ("import importlib.util, sys\n"
            "import ems.cycles.library as lib\n"
            "real = lib.resources.files\n"
            "def files(name):\n"
            "    if name == 'ems._cycle_data':\n"
            "        raise ModuleNotFoundError(name)\n"
            "    return real(name)\n"
            "lib.resources.files = files\n"
            "lib._load_bundled.cache_clear()\n"
            "print(round(lib.load('NEDC').distance_m))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "11013"
