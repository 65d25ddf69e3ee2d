"""Object files: names, array serialisation, checksums and file locks.

Arrays are stored as ``.npy`` files (float32). Every file is written with
:func:`lifelong_manip.fileio.atomic_write_bytes` under a new versioned name,
so a file the index points to is never overwritten.
"""

from __future__ import annotations

import fcntl
import hashlib
import io
import logging
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

__all__ = [
    "ROLES",
    "array_bytes",
    "file_lock",
    "file_name",
    "parse_array",
    "remove_quietly",
    "sha256_bytes",
]

logger = logging.getLogger(__name__)

ROLES = ("model", "features", "centers")
_SUFFIX = {"model": "tsdf", "features": "npy", "centers": "npy"}


def file_name(role: str, version: int) -> str:
    """Name of the file of ``role`` written at revision ``version``, e.g. ``model-v3.tsdf``."""
    return f"{role}-v{version}.{_SUFFIX[role]}"


def sha256_bytes(data: bytes) -> str:
    """Hex SHA-256 digest of ``data``."""
    return hashlib.sha256(data).hexdigest()


def array_bytes(array: np.ndarray) -> bytes:
    """Contents of a ``.npy`` file holding ``array`` (no pickles)."""
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def parse_array(data: bytes) -> np.ndarray:
    """Array of a ``.npy`` file's contents; ``ValueError`` if they are not one."""
    try:
        return np.load(io.BytesIO(data), allow_pickle=False)
    except (OSError, EOFError, ValueError) as err:
        raise ValueError(f"not a valid .npy array: {err}") from None


@contextmanager
def file_lock(path: Path, shared: bool = False) -> Iterator[None]:
    """Hold an ``fcntl.flock`` lock on ``path`` (created if needed) for the block.

    Parameters
    ----------
    path : pathlib.Path
        Lock file; its folder must exist.
    shared : bool
        Take a shared lock instead of an exclusive one.
    """
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH if shared else fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing the descriptor releases the lock


def remove_quietly(path: Path) -> bool:
    """Delete a file or folder, logging instead of raising on failure; True if removed."""
    try:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()
        return True
    except FileNotFoundError:
        return False
    except OSError as err:
        logger.warning("could not delete %s: %s", path, err)
        return False
