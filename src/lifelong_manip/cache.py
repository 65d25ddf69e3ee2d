"""On-disk cache for generated files (textures, OBJ/MTL, convex decompositions, URDFs).

Every cache entry is a directory named by a content hash. It is built in a private
temporary directory and published with a single ``os.replace``, so a reader either sees
a complete entry or none; two processes building the same entry at once both succeed and
one of the two copies is discarded.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from lifelong_manip.fileio import atomic_write_bytes, atomic_write_text

__all__ = [
    "CACHE_ENV_VAR",
    "atomic_write_bytes",
    "atomic_write_text",
    "cache_dir",
    "cached_entry",
    "content_hash",
    "file_hash",
]

logger = logging.getLogger(__name__)

CACHE_ENV_VAR = "LIFELONG_MANIP_CACHE"
"""Environment variable that overrides the cache directory."""

_COMPLETE_MARKER = ".complete"


def cache_dir() -> Path:
    """Root directory of the object cache.

    Returns
    -------
    pathlib.Path
        ``$LIFELONG_MANIP_CACHE`` if set, else ``~/.cache/lifelong_manip``.
        The directory is created if needed.
    """
    env = os.environ.get(CACHE_ENV_VAR)
    root = Path(env).expanduser() if env else Path.home() / ".cache" / "lifelong_manip"
    root.mkdir(parents=True, exist_ok=True)
    return root


def content_hash(*parts: bytes | str | np.ndarray | float | int, length: int = 16) -> str:
    """Hex digest identifying some content.

    Parameters
    ----------
    *parts
        Byte strings, strings, numbers or arrays (hashed with dtype and shape).
    length : int
        Number of hex characters returned.

    Returns
    -------
    str
        Truncated SHA-256 hex digest.
    """
    digest = hashlib.sha256()
    for part in parts:
        if isinstance(part, np.ndarray):
            array = np.ascontiguousarray(part)
            digest.update(f"{array.dtype.str}{array.shape}".encode())
            digest.update(array.tobytes())
        elif isinstance(part, bytes):
            digest.update(part)
        else:
            digest.update(repr(part).encode())
        digest.update(b"\x00")
    return digest.hexdigest()[:length]


def file_hash(paths: Iterable[Path], length: int = 16) -> str:
    """Hash of the contents of some files (order matters).

    Parameters
    ----------
    paths : iterable of pathlib.Path
        Files to hash.
    length : int
        Number of hex characters returned.

    Returns
    -------
    str
        Truncated SHA-256 hex digest.
    """
    digest = hashlib.sha256()
    for path in paths:
        digest.update(Path(path).name.encode())
        with open(path, "rb") as stream:
            for block in iter(lambda: stream.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()[:length]


def cached_entry(group: str, key: str, build: Callable[[Path], None]) -> Path:
    """Return the cache directory ``<cache>/<group>/<key>``, building it once if missing.

    Parameters
    ----------
    group : str
        Sub-directory of the cache root, e.g. ``"builtin"`` or ``"collision"``.
    key : str
        Entry name; should contain a content hash so that stale entries are never reused.
    build : callable
        ``build(directory)`` writes the entry's files into the given (empty, private)
        directory. Called only when the entry does not exist yet.

    Returns
    -------
    pathlib.Path
        The published entry directory.
    """
    parent = cache_dir() / group
    parent.mkdir(parents=True, exist_ok=True)
    final = parent / key
    if (final / _COMPLETE_MARKER).exists():
        return final
    staging = Path(tempfile.mkdtemp(prefix=f".{key}.", dir=parent))
    try:
        build(staging)
        (staging / _COMPLETE_MARKER).touch()
        try:
            os.replace(staging, final)
        except OSError:
            # Another process published the same entry first (a non-empty target
            # directory cannot be replaced); theirs is equivalent, keep it.
            if not (final / _COMPLETE_MARKER).exists():
                raise
            logger.debug("cache entry %s was published concurrently", final)
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    return final
