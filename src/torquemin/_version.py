"""The package version (one place; pyproject.toml reads it), and a fingerprint of the
code that is running."""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

__version__ = "0.1.0"


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """12 hex digits of a SHA-256 over this package's Python sources (each file's path
    relative to the package and its bytes, in sorted order).

    The version stays 0.1.0 from commit to commit, so it cannot tell a sweep row
    computed by older code from a fresh one; this can. Any edit to a ``.py`` file of
    ``torquemin`` changes it; data files, compiled caches and other packages do not."""
    root = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:12]
