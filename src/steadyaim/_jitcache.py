"""Keep numba's on-disk cache honest across modules.

numba invalidates a cached kernel only when *its own* source file changes. Our
kernels call compiled functions from other modules (the stepper inlines
``_kernels.aim_one`` and the controller), so editing ``_kernels.py`` alone would
leave the stepper's cached machine code stale — silently wrong results. At
import we hash the sources of every module that holds compiled kernels; when the
hash differs from the one stored beside the cache, the package's numba cache
files are removed and the kernels recompile once.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_PKG = Path(__file__).resolve().parent
_STAMP = _PKG / "__pycache__" / "numba-sources.sha1"


def _kernel_sources() -> list[Path]:
    """Every package module that uses numba (the kernels and their callers)."""
    return sorted(p for p in _PKG.rglob("*.py") if b"numba" in p.read_bytes())


def sources_digest() -> str:
    """SHA-1 over the package's compiled-kernel source files (path and content)."""
    h = hashlib.sha1()
    for p in _kernel_sources():
        h.update(str(p.relative_to(_PKG)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def purge_stale_cache() -> bool:
    """Remove the package's numba cache files if any kernel source changed; True if purged."""
    try:
        digest = sources_digest()
        if _STAMP.exists() and _STAMP.read_text() == digest:
            return False
        for f in list(_PKG.rglob("__pycache__/*.nbi")) + list(_PKG.rglob("__pycache__/*.nbc")):
            f.unlink(missing_ok=True)
        _STAMP.parent.mkdir(exist_ok=True)
        tmp = _STAMP.with_suffix(f".{id(digest)}.tmp")
        tmp.write_text(digest)
        tmp.replace(_STAMP)
        return True
    except OSError:  # read-only install: numba then caches elsewhere, per user
        return False
