"""Checks of the arguments of the object memory's writes, run before anything is written."""

from __future__ import annotations

import numpy as np

from ..tsdf.volume import TSDFVolume

__all__ = ["check_centers", "check_features", "check_model", "check_name"]


def _float_matrix(array: np.ndarray, what: str, expected: str) -> np.ndarray:
    a = np.asarray(array)
    if a.ndim != 2 or a.dtype.kind != "f" or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(
            f"{what} must be a non-empty 2-D float array of shape {expected}, "
            f"got shape {a.shape} and dtype {a.dtype}"
        )
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be finite, got NaN or infinite values")
    return np.ascontiguousarray(a, dtype=np.float32)


def check_features(features: np.ndarray, dim: int | None = None) -> np.ndarray:
    """Raw features as float32 ``(n, D)``; ``ValueError`` with the received shape if invalid.

    Parameters
    ----------
    features : (n, D) float array
        Per-point descriptors of one object.
    dim : int, optional
        Required descriptor dimension ``D`` (that of the memory's objects).
    """
    expected = "(n, D)" if dim is None else f"(n, {dim})"
    out = _float_matrix(features, "features", expected)
    if dim is not None and out.shape[1] != dim:
        raise ValueError(
            f"features must have shape {expected} like the stored objects, got {out.shape}"
        )
    return out


def check_centers(centers: np.ndarray, dim: int) -> np.ndarray:
    """Cluster centres as float32 ``(K, dim)``; ``ValueError`` with the received shape if invalid.

    Parameters
    ----------
    centers : (K, D) float array
        Cluster centres of the object's features.
    dim : int
        Descriptor dimension ``D`` of the features.
    """
    out = _float_matrix(centers, "centers", f"(K, {dim})")
    if out.shape[1] != dim:
        raise ValueError(
            f"centers must have shape (K, {dim}) to match the features' dimension {dim}, "
            f"got {out.shape}"
        )
    return out


def check_model(model: object) -> TSDFVolume:
    """``model`` itself if it is a :class:`TSDFVolume`, else ``ValueError``."""
    if not isinstance(model, TSDFVolume):
        raise ValueError(f"model must be a TSDFVolume, got {type(model).__name__}")
    return model


def check_name(name: object) -> str | None:
    """``name`` if it is ``None`` or a one-line string, else ``ValueError``."""
    if name is None:
        return None
    if not isinstance(name, str) or "\n" in name:
        raise ValueError(f"name must be a one-line string or None, got {name!r}")
    return name
