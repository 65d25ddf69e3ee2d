"""Saving and loading TSDF volumes.

A volume file is a zip archive (numpy's ``.npz`` layout, deflate-compressed)
holding ``tsdf.npy``, ``weight.npy``, ``color.npy``, ``carved.npy`` and
``meta.json``. The
metadata records the format name, the schema version, the grid (shape, origin,
voxel size, truncation, weight cap), the pose ``T_world_obj``, a SHA-256
checksum of the arrays' bytes as they are in memory, and how each array is
stored: losslessly re-laid for compression (the distances as byte planes,
whole-count weights as uint8). Files are written atomically (temporary
file, fsync, rename): a crash leaves the old file or the new one.

Loading verifies everything and raises :class:`TSDFFileError` (a
``ValueError``) naming the file when it is missing, damaged, foreign or newer
than this library.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path

import numpy as np

from ..fileio import atomic_write_bytes
from .volume import TSDFConfig, TSDFVolume

__all__ = ["FORMAT_NAME", "SCHEMA_VERSION", "TSDFFileError", "load_volume", "save_volume"]

FORMAT_NAME = "lifelong-manip-tsdf"
SCHEMA_VERSION = 1
_ARRAYS = ("tsdf", "weight", "color", "carved")


class TSDFFileError(ValueError):
    """A TSDF file is missing, damaged, foreign or of an unsupported version."""


def _checksum(arrays: dict[str, np.ndarray]) -> str:
    digest = hashlib.sha256()
    for name in _ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
        digest.update(a.tobytes())
    return digest.hexdigest()


def _encode(name: str, array: np.ndarray) -> tuple[np.ndarray, str]:
    """A lossless, better-compressing layout of an array, and its name."""
    if name == "weight" and array.size and array.max() <= 255 and np.all(array == np.round(array)):
        return array.astype(np.uint8), "uint8"  # weights are whole counts up to max_weight
    if name == "tsdf":
        # Byte planes: the high bytes of nearby float32 values agree and compress well.
        return np.ascontiguousarray(array.view(np.uint8).reshape(-1, 4).T), "byteplanes"
    return array, "raw"


def _decode(name: str, stored: np.ndarray, encoding: str, shape: tuple[int, ...]) -> np.ndarray:
    if encoding == "raw":
        return stored
    if encoding == "uint8" and name == "weight":
        return stored.astype(np.float32).reshape(shape)
    if encoding == "byteplanes" and name == "tsdf":
        return np.ascontiguousarray(stored.T).view(np.float32).reshape(shape)
    raise ValueError(f"unknown encoding {encoding!r} of {name}")


def save_volume(volume: TSDFVolume, path: str | Path) -> Path:
    """Write a volume to ``path`` atomically; returns the path.

    The parent folder must exist. A 20 cm object at 1 mm takes a few MB: unseen
    and carved voxels hold constant values that compress well.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"cannot save {path}: folder {path.parent} does not exist")
    arrays = {name: getattr(volume, name) for name in _ARRAYS}
    cfg = volume.config
    meta = {
        "format": FORMAT_NAME,
        "schema_version": SCHEMA_VERSION,
        "shape": list(volume.shape),
        "origin": volume.origin.tolist(),
        "voxel_size": cfg.voxel_size,
        "truncation_voxels": cfg.truncation_voxels,
        "max_weight": cfg.max_weight,
        "margin": cfg.margin,
        "T_world_obj": volume.T_world_obj.tolist(),
        "checksum_sha256": _checksum(arrays),
        "encoding": {},
    }
    stored = {}
    for name, array in arrays.items():
        stored[name], meta["encoding"][name] = _encode(name, array)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=6) as zf:
        zf.writestr("meta.json", json.dumps(meta, indent=1))
        for name, array in stored.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.ascontiguousarray(array), allow_pickle=False)
    atomic_write_bytes(path, buffer.getvalue())
    return path


def load_volume(path: str | Path, memory_limit_bytes: int | None = None) -> TSDFVolume:
    """Read a volume written by :func:`save_volume`, bit for bit.

    Raises
    ------
    TSDFFileError
        Naming the file, if it is missing, not a TSDF file, damaged (checksum or
        archive CRC), inconsistent, or of a newer schema version.
    """
    path = Path(path)
    if not path.is_file():
        raise TSDFFileError(f"TSDF file {path} does not exist")
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            if "meta.json" not in names:
                raise TSDFFileError(f"{path} is not a lifelong-manip TSDF file (no meta.json)")
            meta = json.loads(zf.read("meta.json"))
            _check_meta(meta, path)
            arrays = {}
            for name in _ARRAYS:
                if f"{name}.npy" not in names:
                    raise TSDFFileError(f"TSDF file {path} lacks {name}.npy")
                with zf.open(f"{name}.npy") as f:
                    arrays[name] = np.lib.format.read_array(f, allow_pickle=False)
            shape = tuple(meta["shape"])
            full = {"tsdf": shape, "weight": shape, "color": (*shape, 3), "carved": shape}
            for name, encoding in meta.get("encoding", {}).items():
                arrays[name] = _decode(name, arrays[name], encoding, full[name])
    except TSDFFileError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError) as err:
        raise TSDFFileError(f"TSDF file {path} is damaged or not a TSDF file: {err}") from None
    shape = tuple(meta["shape"])
    expected = {
        "tsdf": (shape, np.float32),
        "weight": (shape, np.float32),
        "color": ((*shape, 3), np.uint8),
        "carved": (shape, np.uint8),
    }
    for name, (shp, dtype) in expected.items():
        a = arrays[name]
        if a.shape != shp or a.dtype != dtype:
            raise TSDFFileError(
                f"TSDF file {path}: {name} has shape {a.shape} and dtype {a.dtype}, "
                f"expected {shp} and {np.dtype(dtype)}"
            )
    if _checksum(arrays) != meta["checksum_sha256"]:
        raise TSDFFileError(f"TSDF file {path} is damaged: checksum mismatch")
    config = TSDFConfig(
        voxel_size=float(meta["voxel_size"]),
        truncation_voxels=float(meta["truncation_voxels"]),
        max_weight=float(meta["max_weight"]),
        margin=float(meta["margin"]),
        **({} if memory_limit_bytes is None else {"memory_limit_bytes": memory_limit_bytes}),
    )
    volume = TSDFVolume.__new__(TSDFVolume)
    volume.config = config
    volume.origin = np.asarray(meta["origin"], dtype=np.float64)
    volume.T_world_obj = np.asarray(meta["T_world_obj"], dtype=np.float64)
    for name in _ARRAYS:
        setattr(volume, name, arrays[name])
    return volume


def _check_meta(meta: dict, path: Path) -> None:
    fmt = meta.get("format") if isinstance(meta, dict) else None
    if fmt != FORMAT_NAME:
        raise TSDFFileError(f"{path} is not a lifelong-manip TSDF file (format {fmt!r})")
    version = meta.get("schema_version")
    if not isinstance(version, int) or version < 1:
        raise TSDFFileError(f"TSDF file {path} has an invalid schema version {version!r}")
    if version > SCHEMA_VERSION:
        raise TSDFFileError(
            f"TSDF file {path} has schema version {version}, newer than this library "
            f"supports ({SCHEMA_VERSION}); upgrade lifelong-manip"
        )
    missing = [
        k
        for k in (
            "shape",
            "origin",
            "voxel_size",
            "truncation_voxels",
            "max_weight",
            "margin",
            "T_world_obj",
            "checksum_sha256",
        )
        if k not in meta
    ]
    if missing:
        raise TSDFFileError(f"TSDF file {path} lacks metadata {missing}")
