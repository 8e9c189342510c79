"""The cold-cache notice reads numba's index files: it speaks before a compilation, not after."""

import io
import os
import subprocess
import sys
import textwrap

import pytest

import ems.coldstart as coldstart

KERNEL = textwrap.dedent("""
    from numba import njit

    @njit(cache=True)
    def twice(x):
        return 2.0 * x
""")


def test_every_entry_point_is_a_caching_kernel():
    for command, (_, entries, seconds) in coldstart.KERNEL_SETS.items():
        assert seconds > 0
        for entry in entries:
            dispatcher = coldstart.entry_dispatcher(entry)
            assert getattr(dispatcher, "_cache", None) is not None, (command, entry)
            assert type(dispatcher._cache).__name__ == "FunctionCache", (command, entry)


def _in_fresh_process(tmp_path, code):
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
               NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, cwd=tmp_path)
    return out.stdout.strip()


def test_a_kernel_compiled_in_one_process_is_cached_for_the_next(tmp_path):
    """Cold before the first call, warm in a second process (the cache is reused)."""
    (tmp_path / "tiny_kernel.py").write_text(KERNEL)
    check = ("import tiny_kernel, ems.coldstart as c; "
             "print(c.is_cached(tiny_kernel.twice))")
    assert _in_fresh_process(tmp_path, check) == "False"
    assert _in_fresh_process(tmp_path, "import tiny_kernel; print(tiny_kernel.twice(2.0))") \
        == "4.0"
    assert _in_fresh_process(tmp_path, check) == "True"
    # An edit of the source makes the index stale: cold again, as numba would recompile.
    (tmp_path / "tiny_kernel.py").write_text(KERNEL + "\n# edited\n")
    os.utime(tmp_path / "tiny_kernel.py", ns=(0, 10**18))
    assert _in_fresh_process(tmp_path, check) == "False"


def test_announce_speaks_only_when_a_kernel_is_cold(tmp_path, monkeypatch):
    (tmp_path / "tiny_kernel2.py").write_text(KERNEL)
    monkeypatch.syspath_prepend(str(tmp_path))
    import tiny_kernel2
    # The dispatcher's cache folder is fixed when it is made: point it at tmp_path.
    monkeypatch.setitem(coldstart.KERNEL_SETS, "tiny", ("the tiny kernel",
                                                        ("tiny_kernel2:twice",), 2.0))
    stream = io.StringIO()
    if coldstart.is_cached(tiny_kernel2.twice):
        pytest.skip("an earlier run left this kernel in the cache")
    assert coldstart.announce("tiny", stream) is True
    assert "compiling the tiny kernel once, about 2 s" in stream.getvalue()
    tiny_kernel2.twice(1.0)  # compiles and saves to the cache
    stream = io.StringIO()
    assert coldstart.announce("tiny", stream) is False
    assert stream.getvalue() == ""


def test_a_command_without_kernels_says_nothing():
    stream = io.StringIO()
    assert coldstart.announce("vehicles", stream) is False
    assert coldstart.cold_kernels("cycles") == []


def test_the_cli_says_what_compiles_before_the_command_runs(tmp_path, monkeypatch, capsys):
    """ems.cli.main calls the notice for the command that runs (here a cheap one, given a
    cold kernel of its own), on stderr only."""
    from ems.cli import main
    (tmp_path / "tiny_kernel3.py").write_text(KERNEL)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(coldstart.KERNEL_SETS, "vehicles", ("the tiny kernel",
                                                            ("tiny_kernel3:twice",), 3.0))
    assert main(["vehicles"]) == 0
    out = capsys.readouterr()
    assert "ems vehicles: compiling the tiny kernel once, about 3 s" in out.err
    assert "compiling" not in out.out


_LOOP_STATS = textwrap.dedent("""
    from numba import types
    from ems.simulate import simulate
    from ems.strategies.dispatch import run_steps
    simulate("series_phev", "NEDC", "thermostatic")
    stats = run_steps.stats
    first = lambda counter: sorted(str(sig[0]) for sig in counter)
    print(first(stats.cache_hits), first(stats.cache_misses),
          all(isinstance(sig[0], types.IntegerLiteral) for sig in run_steps.signatures))
""")


def test_the_loop_compiles_the_used_decision_only_and_a_second_process_reuses_it():
    """issue 18, compile only what a command uses: run_steps is specialised on the literal
    code of the supervisor that runs (never a version with every decision), and a second
    process loads that specialisation from the cache (no miss)."""
    from ems.strategies.dispatch import LATCH
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_JIT"}
    runs = [subprocess.run([sys.executable, "-c", _LOOP_STATS], env=env, capture_output=True,
                           text=True, check=True).stdout.strip() for _ in range(2)]
    literal = f"Literal[int]({LATCH})"
    # The first process loads or compiles; either way only literal specialisations exist.
    assert runs[0].endswith("True"), runs[0]
    assert runs[1] == f"['{literal}'] [] True", runs[1]
