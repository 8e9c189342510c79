"""The numba cache stamp covers what compiled code depends on, and nothing more."""

import os
import shutil
from pathlib import Path

import ems
from ems._jit_cache import compiled_dependencies, ensure_consistent_cache, kernel_dependencies

PKG = Path(ems.__file__).resolve().parent


def _names():
    return {str(p.relative_to(PKG)) for p in compiled_dependencies()}


def test_compiled_code_dependencies_include_kernels_and_what_they_import():
    names = _names()
    # modules with kernels, and modules they import for kernels or constants
    for name in ("powertrains/plant.py", "dp/kernels.py", "components/battery.py",
                 "components/interpolation.py", "strategies/thermostatic.py", "errors.py"):
        assert name in names, name


def test_front_end_and_diagnosis_edits_keep_the_cache():
    names = _names()
    for name in ("cli.py", "diagnosis/report.py", "plotting.py", "forward/cli.py"):
        assert name not in names, name


def _touch(path: Path) -> None:
    """An edit: new content and a later modification time."""
    path.write_text(path.read_text() + "\n# edited\n")
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))


def test_an_edit_clears_the_cache_of_the_kernels_that_depend_on_it_only(tmp_path):
    """Per kernel module: editing a module clears the numba cache files of the kernel modules
    whose top-level import closure holds it, and keeps every other kernel's (issue 14, item 7).
    Run on a copy of the package with stand-in cache files named as numba names them."""
    root = tmp_path / "ems"
    shutil.copytree(PKG, root, ignore=shutil.ignore_patterns("__pycache__"))
    kernels = {  # kernel module -> a cache file name of one of its functions
        "powertrains/plant.py": "plant.plant_step-700.py311",
        "strategies/dispatch.py": "dispatch.run_steps-246.py311",
        "strategies/thermostatic.py": "thermostatic.latch_decide-33.py311",
        "dp/kernels.py": "kernels.backward_stages-120.py311",
        "forward/loop.py": "loop.forward_steps-200.py311",
        "components/battery.py": "battery.terminal_current-50.py311",
    }

    def make_cache():
        for module, stem in kernels.items():
            folder = (root / module).parent / "__pycache__"
            folder.mkdir(exist_ok=True)
            for suffix in (".nbi", ".1.nbc"):
                (folder / f"{stem}{suffix}").write_bytes(b"x")

    def surviving():
        return {module for module, stem in kernels.items()
                if ((root / module).parent / "__pycache__" / f"{stem}.nbi").exists()
                and ((root / module).parent / "__pycache__" / f"{stem}.1.nbc").exists()}

    ensure_consistent_cache(root)  # the first stamp
    make_cache()
    assert ensure_consistent_cache(root) == []  # unchanged tree: nothing cleared
    # The MPC, the diagnosis report and the CLI are in no kernel's closure.
    for edited in ("strategies/mpc.py", "diagnosis/report.py", "cli.py"):
        _touch(root / edited)
        assert ensure_consistent_cache(root) == [], edited
        assert surviving() == set(kernels), edited
    # The latch decision: its own kernel and the loops that inline it.
    _touch(root / "strategies/thermostatic.py")
    cleared = {str(p.relative_to(root)) for p in ensure_consistent_cache(root)}
    assert cleared == {"strategies/thermostatic.py", "strategies/dispatch.py",
                       "forward/loop.py"}
    assert surviving() == {"powertrains/plant.py", "dp/kernels.py", "components/battery.py"}
    # The battery model: everything built on the plant step, not the decision alone.
    make_cache()
    _touch(root / "components/battery.py")
    ensure_consistent_cache(root)
    assert surviving() == {"strategies/thermostatic.py"}
    # Each cleared set is exactly the kernels whose closure holds the edited module.
    deps = kernel_dependencies(root)
    assert {str(k.relative_to(root)) for k, v in deps.items()
            if root / "strategies/thermostatic.py" in v} >= cleared
