"""A small on-disk cache for results that cost seconds to compute and are pure functions of
their inputs (LQR Riccati solutions): keyed by a digest of the inputs' bytes, so a hit is
exactly what the computation would return (no rclpy here).

Where: ``$QUAD_CACHE_DIR``, else ``$XDG_CACHE_HOME/quad``, else ``~/.cache/quad``;
``QUAD_CACHE=off`` turns it off (every call computes). Entries are written to a temporary
file and renamed, so concurrent processes never read half an entry; an unreadable entry is
recomputed and replaced.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = ["array_digest", "cache_dir", "cached_arrays"]


def cache_dir() -> Path | None:
    """The cache directory, or None when caching is off."""
    if os.environ.get("QUAD_CACHE", "on").lower() in ("off", "0", "no"):
        return None
    explicit = os.environ.get("QUAD_CACHE_DIR")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "quad"


def array_digest(label: str, arrays: Iterable[NDArray[np.generic]]) -> str:
    """SHA-256 of ``label`` and each array's dtype, shape and bytes."""
    h = hashlib.sha256(label.encode())
    for a in arrays:
        arr = np.ascontiguousarray(a)
        h.update(f"|{arr.dtype.str}{arr.shape}|".encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def cached_arrays(
    name: str, key: str, compute: Callable[[], tuple[NDArray[np.generic], ...]]
) -> tuple[NDArray[np.generic], ...]:
    """``compute()``'s arrays, from the cache entry ``name-key`` if there is one."""
    folder = cache_dir()
    if folder is None:
        return compute()
    path = folder / f"{name}-{key[:40]}.npz"
    try:
        with np.load(path, allow_pickle=False) as data:
            return tuple(data[f"arr_{i}"] for i in range(len(data.files)))
    except (OSError, ValueError, KeyError):
        pass  # absent or unreadable: compute it
    result = compute()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}-", suffix=".npz")
        with os.fdopen(fd, "wb") as handle:
            np.savez(handle, *result)
        os.replace(tmp, path)
    except OSError:
        pass  # a read-only home: the result stands, uncached
    return result
