"""Keep numba's on-disk cache consistent with the source, one kernel module at a time.

numba (``cache=True``) invalidates a cached function only when *its own*
file changes; a kernel that inlines a function from another module keeps
its stale machine code when only that module changes, which can give wrong
numbers or crash. ems therefore stamps its cache: per kernel module (a
module that imports numba), the sizes and modification times of the
modules its compiled code can depend on, and it clears that module's numba
cache files (``__pycache__/<module>.<function>-<line>.py311*.nbi/.nbc``)
when they changed (on an upgrade, or while developing). The other kernel
modules keep their cache.

A kernel module's dependencies are itself and every ems module it imports
at its top level, transitively: compiled code can only call compiled
functions and read module globals, and both arrive through a top-level
import (a function-level import runs in Python, not in compiled code).
Editing the CLI, the diagnosis report or the docs therefore keeps every
cache; editing the MPC keeps the kernels that do not import it; editing the
plant step clears the kernels built on it.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

_ROOT = Path(__file__).resolve().parent
_STAMP_NAME = "ems-jit-stamp"
_IMPORT = re.compile(r"^(?:from\s+(ems(?:\.\w+)*)\s+import\s+(\([^)]*\)|[^\n]*)"
                     r"|import\s+(ems(?:\.\w+)*))", re.M)
_USES_NUMBA = re.compile(r"^\s*(?:from\s+numba[\s.]|import\s+numba\b)", re.M)


def _module_file(root: Path, dotted: str) -> Path | None:
    path = root.parent.joinpath(*dotted.split("."))
    for candidate in (path / "__init__.py", path.with_suffix(".py")):
        if candidate.is_file():
            return candidate
    return None


def _top_level_imports(root: Path, text: str) -> set[Path]:
    """The ems module files a module's top-level ``import`` lines name."""
    found = set()
    for match in _IMPORT.finditer(text):
        dotted = match.group(1) or match.group(3)
        names = [dotted]
        if match.group(2):  # "from ems.x import y" may import the module ems.x.y
            names += [f"{dotted}.{n.strip()}" for n in
                      re.split(r"[,\s()\\]+", match.group(2)) if n.strip()]
        found.update(f for f in (_module_file(root, n) for n in names) if f is not None)
    return found


def kernel_dependencies(root: Path = _ROOT) -> dict[Path, list[Path]]:
    """Kernel module -> the ems modules whose edits can change its compiled code (sorted,
    itself included)."""
    sources = {p: p.read_text(encoding="utf-8") for p in root.rglob("*.py")}
    imports = {p: _top_level_imports(root, text) for p, text in sources.items()}
    kernels = [p for p, text in sources.items()
               if _USES_NUMBA.search(text) and p.name != "_jit_cache.py"]
    closures = {}
    for kernel in kernels:
        seen: set[Path] = set()
        todo = [kernel]
        while todo:
            path = todo.pop()
            if path not in seen:
                seen.add(path)
                todo += [f for f in imports.get(path, ()) if f not in seen]
        closures[kernel] = sorted(seen)
    return closures


def compiled_dependencies(root: Path = _ROOT) -> list[Path]:
    """The ems modules whose edits can change some compiled code, sorted."""
    return sorted(set().union(*kernel_dependencies(root).values()))


def _fingerprint(root: Path, paths) -> str:
    h = hashlib.sha256()
    for path in paths:
        st = path.stat()
        h.update(f"{path.relative_to(root)}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def cache_files(kernel: Path) -> list[Path]:
    """numba's cache files of the functions of the module ``kernel`` (index and data)."""
    folder = kernel.parent / "__pycache__"
    return [f for pattern in (f"{kernel.stem}.*.nbi", f"{kernel.stem}.*.nbc")
            for f in folder.glob(pattern)]


def ensure_consistent_cache(root: Path = _ROOT) -> list[Path]:
    """Delete the numba cache files of each kernel module whose dependencies changed.

    The stamp (``__pycache__/ems-jit-stamp``) holds a fingerprint of every
    module (cheap to check, so an unchanged tree costs a few stat calls) and
    one per kernel module of its dependencies (read only when some module
    changed). The command that then compiles says so on stderr
    (:func:`ems.coldstart.announce`).

    Returns
    -------
    list of Path
        The kernel modules whose cache files were deleted.
    """
    stamp = root / "__pycache__" / _STAMP_NAME
    try:
        every = _fingerprint(root, sorted(root.rglob("*.py")))
        try:
            old = json.loads(stamp.read_text()) if stamp.is_file() else {}
        except ValueError:  # an older stamp format: every kernel counts as changed
            old = {}
        if not isinstance(old, dict):
            old = {}
        if old.get("every") == every:
            return []
        previous = old.get("kernels", {})
        kernels = {}
        cleared = []
        for kernel, deps in kernel_dependencies(root).items():
            name = str(kernel.relative_to(root))
            kernels[name] = _fingerprint(root, deps)
            if previous.get(name) != kernels[name]:
                stale = cache_files(kernel)
                for cached in stale:
                    cached.unlink(missing_ok=True)
                if stale:
                    cleared.append(kernel)
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(json.dumps({"every": every, "kernels": kernels}, indent=0,
                                    sort_keys=True))
        # What compiles, and for how long, is said by the command that compiles it
        # (ems.coldstart, from numba's index files), not here on every import.
        return cleared
    except OSError:
        # A read-only install: numba then falls back to its own cache rules.
        return []
