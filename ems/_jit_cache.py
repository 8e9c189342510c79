"""Keep numba's on-disk cache consistent with the source.

numba (``cache=True``) invalidates a cached function only when *its own*
file changes; a kernel that inlines a function from another module keeps
its stale machine code when only that module changes, which can give wrong
numbers or crash. ems therefore stamps its cache with the sizes and
modification times of all its modules and clears its numba cache files when
the stamp differs (on an upgrade, or while developing).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_ROOT = Path(__file__).resolve().parent
_STAMP = _ROOT / "__pycache__" / "ems-jit-stamp"


def _fingerprint() -> str:
    h = hashlib.sha256()
    for path in sorted(_ROOT.rglob("*.py")):
        st = path.stat()
        h.update(f"{path.relative_to(_ROOT)}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def ensure_consistent_cache() -> None:
    """Delete ems's numba cache files if any ems module changed since they were written."""
    try:
        stamp = _fingerprint()
        if _STAMP.is_file() and _STAMP.read_text() == stamp:
            return
        for pattern in ("*.nbi", "*.nbc"):
            for cached in _ROOT.rglob(pattern):
                cached.unlink(missing_ok=True)
        _STAMP.parent.mkdir(exist_ok=True)
        _STAMP.write_text(stamp)
    except OSError:
        # A read-only install: numba then falls back to its own cache rules.
        pass
