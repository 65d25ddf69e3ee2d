"""The object memory: remembered TSDF models, features and cluster centres.

Layout of a memory folder::

    index.sqlite                    SQLite index, see :mod:`.index`
    .lock                           held shared by writers, exclusively by verify
    objects/obj-000001/.lock        per-object lock (update, merge, remove)
    objects/obj-000001/model-v3.tsdf     TSDF model (:mod:`lifelong_manip.tsdf.storage`)
    objects/obj-000001/features-v3.npy   raw features, (n, D) float32
    objects/obj-000001/centers-v1.npy    cluster centres, (K, D) float32

Every write puts its files first, each under a new versioned name (temporary
file, fsync, rename), then switches the index in one ``BEGIN IMMEDIATE``
transaction, then deletes the files it replaced. A process killed at any
moment leaves the memory as it was before the write or after it, plus at
worst unindexed files that :meth:`ObjectMemory.verify` reports and
``verify(repair=True)`` deletes.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from ..fileio import atomic_write_bytes
from ..tsdf.storage import TSDFFileError
from ..tsdf.volume import TSDFVolume
from . import index
from ._crash import crash_point
from .errors import MemoryFileError, ObjectMemoryError, UnknownObjectError
from .files import array_bytes, file_lock, file_name, parse_array, remove_quietly, sha256_bytes
from .validate import check_centers, check_features, check_model, check_name
from .verify import Problem, verify_memory

__all__ = ["INDEX_NAME", "ObjectMemory", "observed_voxels"]

logger = logging.getLogger(__name__)

INDEX_NAME = "index.sqlite"
_LOCK_NAME = ".lock"
_LOAD_ATTEMPTS = 3


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def observed_voxels(model: TSDFVolume) -> int:
    """Number of voxels of ``model`` observed at least once (``weight > 0``)."""
    return int(np.count_nonzero(model.weight > 0))


class ObjectMemory:
    """A folder of remembered objects, safe against crashes and concurrent writers.

    Parameters
    ----------
    root : pathlib.Path
        The memory folder.
    create : bool
        Create the memory if ``root`` does not exist or is an empty folder.
    descriptor : str, optional
        Name of the feature extractor whose features the caller reads and
        writes (``extractor.name``). A memory records the descriptor of its
        first user that names one; a memory written with another descriptor,
        or holding objects but no descriptor record, is refused
        (:class:`ObjectMemoryError`) rather than misread. None skips the check
        (tools that only look at models and files).
    feature_dim : int, optional
        The descriptor's feature dimension D; a memory whose stored features
        have another D is refused.

    Raises
    ------
    FileNotFoundError
        If ``root`` does not exist and ``create`` is False.
    ObjectMemoryError
        A ``ValueError``: if ``root`` is a file, a non-empty folder without an
        index, an empty folder while ``create`` is False, or holds an index of
        a newer schema version, or was written with another ``descriptor``
        or ``feature_dim`` (nothing is written then).

    Notes
    -----
    Several processes may use one memory at once (two robots sharing it):
    writes are serialised by SQLite and per-object file locks. One instance
    must not be shared between threads; open one per thread.
    """

    def __init__(
        self,
        root: Path | str,
        create: bool = True,
        descriptor: str | None = None,
        feature_dim: int | None = None,
    ) -> None:
        self.root = Path(root)
        self.objects_dir = self.root / "objects"
        index_path = self.root / INDEX_NAME
        if self.root.exists() and not self.root.is_dir():
            raise ObjectMemoryError(f"{self.root} is a file, not an object memory folder")
        if not index_path.exists():
            if not self.root.exists():
                if not create:
                    raise FileNotFoundError(f"no object memory at {self.root}: no such folder")
                self.root.mkdir(parents=True, exist_ok=True)
            elif any(self.root.iterdir()):
                raise ObjectMemoryError(
                    f"{self.root} is not an object memory: the folder is not empty and "
                    f"holds no {INDEX_NAME}"
                )
            elif not create:
                raise ObjectMemoryError(f"{self.root} is an empty folder, not an object memory")
        self._conn = index.connect(index_path, create)
        try:
            self._check_descriptor(descriptor, feature_dim)
        except BaseException:
            self._conn.close()
            raise
        self.objects_dir.mkdir(exist_ok=True)
        (self.root / _LOCK_NAME).touch(exist_ok=True)

    def _check_descriptor(self, descriptor: str | None, feature_dim: int | None) -> None:
        """Refuse a memory of another descriptor or dimension; record the descriptor if new."""
        if descriptor is None and feature_dim is None:
            return
        if descriptor is not None and (not isinstance(descriptor, str) or not descriptor):
            raise ObjectMemoryError(f"descriptor must be a non-empty str, got {descriptor!r}")
        with index.transaction(self._conn):
            row = self._conn.execute("SELECT value FROM meta WHERE key = 'descriptor'").fetchone()
            stored = None if row is None else row["value"]
            dim = self._memory_dim()
            if feature_dim is not None and dim is not None and int(feature_dim) != dim:
                raise ObjectMemoryError(
                    f"memory {self.root} holds features of dimension {dim} "
                    f"(descriptor {stored!r}), expected dimension {int(feature_dim)} "
                    f"(descriptor {descriptor!r}): refused, it would be misread"
                )
            if descriptor is None:
                return
            if stored is None:
                if dim is not None:
                    raise ObjectMemoryError(
                        f"memory {self.root} holds objects (features of dimension {dim}) but "
                        f"no descriptor record, expected descriptor {descriptor!r}: refused, "
                        "it cannot be checked and might be misread"
                    )
                self._conn.execute("INSERT INTO meta VALUES ('descriptor', ?)", (descriptor,))
            elif stored != descriptor:
                raise ObjectMemoryError(
                    f"memory {self.root} was written with descriptor {stored!r}, expected "
                    f"{descriptor!r}: refused, its features would be misread (use a memory "
                    "of this descriptor, or another folder)"
                )

    @property
    def descriptor(self) -> str | None:
        """Name of the descriptor the memory's features come from (None if not recorded)."""
        row = self._conn.execute("SELECT value FROM meta WHERE key = 'descriptor'").fetchone()
        return None if row is None else str(row["value"])

    # ---------------------------------------------------------------- basics
    def close(self) -> None:
        """Close the index connection."""
        self._conn.close()

    def __enter__(self) -> ObjectMemory:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"ObjectMemory({str(self.root)!r}, {len(self)} objects)"

    def __len__(self) -> int:
        return int(self._conn.execute("SELECT COUNT(*) FROM objects").fetchone()[0])

    def __contains__(self, object_id: object) -> bool:
        row = self._conn.execute("SELECT 1 FROM objects WHERE id = ?", (object_id,)).fetchone()
        return row is not None

    def ids(self) -> list[str]:
        """Ids of the stored objects, oldest first."""
        rows = self._conn.execute("SELECT id FROM objects ORDER BY number").fetchall()
        return [row["id"] for row in rows]

    def info(self, object_id: str) -> dict:
        """Index record of one object.

        Returns
        -------
        dict
            ``id``, ``name``, ``created``, ``updated`` (ISO 8601 UTC),
            ``task_count``, ``model_version`` (the record's revision),
            ``n_features``, ``n_centers``, ``feature_dim`` and ``files``:
            ``{role: {"path", "sha256", "size", "version"}}`` with paths
            relative to the memory folder.

        Raises
        ------
        UnknownObjectError
            If no object has this id.
        """
        obj, files = self._record(object_id)
        out = dict(obj)
        out.pop("number", None)
        out["files"] = {
            role: {k: row[k] for k in ("path", "sha256", "size", "version")}
            for role, row in files.items()
        }
        return out

    # ----------------------------------------------------------------- loads
    def load_model(self, object_id: str) -> TSDFVolume:
        """The object's TSDF model, checked against the index's SHA-256.

        Raises
        ------
        UnknownObjectError
            If no object has this id.
        MemoryFileError
            Naming the file and the object, if the file is missing or damaged.
        """
        return self._load(object_id, "model")[0]

    def load_features(self, object_id: str) -> np.ndarray:
        """The object's raw features, ``(n, D)`` float32; errors as :meth:`load_model`."""
        return self._load(object_id, "features")[0]

    def load_centers(self, object_id: str) -> np.ndarray:
        """The object's cluster centres, ``(K, D)`` float32; errors as :meth:`load_model`."""
        return self._load(object_id, "centers")[0]

    def all_centers(self) -> tuple[list[str], np.ndarray, np.ndarray]:
        """Every object's cluster centres stacked, for recognition.

        Returns
        -------
        ids : list of str
            The objects, oldest first.
        centers : (M, D) float32
            All centres; ``(0, 0)`` if the memory is empty.
        owner : (M,) int64
            Index into ``ids`` of the object each centre belongs to.
        """
        ids, arrays = [], []
        for object_id in self.ids():
            try:
                arrays.append(self.load_centers(object_id))
            except UnknownObjectError:  # removed by another process meanwhile
                continue
            ids.append(object_id)
        if not arrays:
            return [], np.zeros((0, 0), np.float32), np.zeros(0, np.int64)
        dims = {a.shape[1] for a in arrays}
        if len(dims) > 1:
            raise ObjectMemoryError(f"memory {self.root} mixes centre dimensions {sorted(dims)}")
        owner = np.repeat(np.arange(len(ids), dtype=np.int64), [len(a) for a in arrays])
        return ids, np.concatenate(arrays), owner

    # ---------------------------------------------------------------- writes
    def add(
        self,
        model: TSDFVolume,
        features: np.ndarray,
        centers: np.ndarray,
        name: str | None = None,
    ) -> str:
        """Store a new object; returns its id (``obj-000001``, ...).

        Parameters
        ----------
        model : TSDFVolume
            The object's model.
        features : (n, D) float array
            Raw features (stored as float32); ``D`` must match the objects
            already stored.
        centers : (K, D) float array
            Cluster centres of the features (stored as float32).
        name : str, optional
            A label for people.

        Raises
        ------
        ValueError
            If an argument is invalid (nothing is written then).
        """
        check_model(model)
        features = check_features(features, self._memory_dim())
        centers = check_centers(centers, features.shape[1])
        name = check_name(name)
        with self._writing():
            with index.transaction(self._conn):
                number = int(
                    self._conn.execute(
                        "SELECT value FROM meta WHERE key = 'next_object_number'"
                    ).fetchone()["value"]
                )
                self._conn.execute(
                    "UPDATE meta SET value = ? WHERE key = 'next_object_number'", (str(number + 1),)
                )
            object_id = f"obj-{number:06d}"
            folder = self.objects_dir / object_id
            folder.mkdir(exist_ok=True)
            written: list[Path] = []
            try:
                with file_lock(folder / _LOCK_NAME):
                    entries = [
                        self._write(folder, "model", 1, written, model=model),
                        self._write(folder, "features", 1, written, data=array_bytes(features)),
                        self._write(folder, "centers", 1, written, data=array_bytes(centers)),
                    ]
                    crash_point("add:files-written")
                    with index.transaction(self._conn):
                        dim = self._memory_dim()
                        if dim is not None and dim != features.shape[1]:
                            raise ValueError(
                                f"features must have shape (n, {dim}) like the stored objects, "
                                f"got {features.shape}"
                            )
                        now = _now()
                        self._conn.execute(
                            "INSERT INTO objects VALUES (?, ?, ?, ?, ?, 0, 1, ?, ?, ?)",
                            (
                                object_id,
                                number,
                                name,
                                now,
                                now,
                                len(features),
                                len(centers),
                                features.shape[1],
                            ),
                        )
                        self._insert_files(object_id, entries)
                        crash_point("add:before-commit")
            except BaseException:
                remove_quietly(folder)
                raise
        logger.info("stored %s (%s) in %s", object_id, name, self.root)
        return object_id

    def update(
        self,
        object_id: str,
        model: TSDFVolume | None = None,
        features: np.ndarray | None = None,
        centers: np.ndarray | None = None,
        increment_tasks: bool = True,
    ) -> int:
        """Replace some of an object's data and count another task; returns the revision.

        New files are written under the next revision's names, then the index
        is switched in one transaction, then the replaced files are deleted.
        Two updates of one object serialise: the second sees the first's
        revision and bumps it.

        Parameters
        ----------
        object_id : str
            The object.
        model : TSDFVolume, optional
            New model.
        features : (n, D) float array, optional
            New raw features, ``D`` as stored.
        centers : (K, D) float array, optional
            New cluster centres.
        increment_tasks : bool
            Add one to the object's ``task_count``.

        Returns
        -------
        int
            The record's revision (``model_version``) afterwards; unchanged if
            no data was given.

        Raises
        ------
        UnknownObjectError
            If no object has this id.
        ValueError
            If an argument is invalid (nothing is written then).
        """
        obj, _ = self._record(object_id)
        dim = obj["feature_dim"]
        if model is not None:
            check_model(model)
        if features is not None:
            features = check_features(features, dim)
        if centers is not None:
            centers = check_centers(centers, dim)
        with self._writing(), self._locked([object_id]) as records:
            obj, files = records[object_id]
            revision = obj["model_version"]
            new = revision + 1
            folder = self.objects_dir / object_id
            written: list[Path] = []
            entries = []
            try:
                if model is not None:
                    entries.append(self._write(folder, "model", new, written, model=model))
                    crash_point("update:model-written")
                if features is not None:
                    data = array_bytes(features)
                    entries.append(self._write(folder, "features", new, written, data=data))
                    crash_point("update:features-written")
                if centers is not None:
                    data = array_bytes(centers)
                    entries.append(self._write(folder, "centers", new, written, data=data))
                    crash_point("update:centers-written")
                if not entries:
                    new = revision
                with index.transaction(self._conn):
                    self._check_revision(object_id, revision)
                    self._update_files(object_id, entries)
                    self._conn.execute(
                        "UPDATE objects SET updated = ?, task_count = task_count + ?, "
                        "model_version = ?, n_features = ?, n_centers = ? WHERE id = ?",
                        (
                            _now(),
                            int(bool(increment_tasks)),
                            new,
                            obj["n_features"] if features is None else len(features),
                            obj["n_centers"] if centers is None else len(centers),
                            object_id,
                        ),
                    )
                    crash_point("update:before-commit")
            except BaseException:
                for path in written:
                    remove_quietly(path)
                raise
            crash_point("update:after-commit")
            for entry in entries:
                remove_quietly(self.root / files[entry["role"]]["path"])
        logger.info("updated %s to revision %d", object_id, new)
        return new

    def remove(self, object_id: str) -> None:
        """Forget an object: its index rows, then (best effort) its folder.

        Raises
        ------
        UnknownObjectError
            If no object has this id.
        """
        self._record(object_id)
        with self._writing(), self._locked([object_id]):
            with index.transaction(self._conn):
                self._check_revision(object_id, None)
                self._conn.execute("DELETE FROM files WHERE object_id = ?", (object_id,))
                self._conn.execute("DELETE FROM objects WHERE id = ?", (object_id,))
                crash_point("remove:before-commit")
            crash_point("remove:after-commit")
            remove_quietly(self.objects_dir / object_id)
        logger.info("removed %s from %s", object_id, self.root)

    def merge(self, keep_id: str, other_id: str) -> int:
        """Fold ``other_id`` into ``keep_id`` (one object stored twice); returns the revision.

        The kept record gets both objects' features and cluster centres
        concatenated (its own first), the sum of their task counts, the earlier
        creation time, its own name (the other's if it has none) and the model
        with more observed voxels (fewer ``weight == 0``; a tie keeps its own).
        The other record is removed. Files are written first, then one
        transaction switches the index.

        Raises
        ------
        UnknownObjectError
            If either id is unknown.
        ValueError
            If both ids are the same (nothing is written then).
        MemoryFileError
            If a file of either object is missing or damaged (nothing is
            written then).
        """
        if keep_id == other_id:
            raise ObjectMemoryError(f"cannot merge {keep_id} with itself")
        self._record(keep_id)
        self._record(other_id)
        with self._writing(), self._locked([keep_id, other_id]) as records:
            keep, keep_files = records[keep_id]
            other, other_files = records[other_id]
            keep_model, _ = self._load_row(keep_id, keep_files["model"], "model")
            other_model, other_bytes = self._load_row(other_id, other_files["model"], "model")
            parts = {
                role: [
                    self._load_row(keep_id, keep_files[role], role)[0],
                    self._load_row(other_id, other_files[role], role)[0],
                ]
                for role in ("features", "centers")
            }
            features = np.concatenate(parts["features"])
            centers = np.concatenate(parts["centers"])
            use_other = observed_voxels(other_model) > observed_voxels(keep_model)
            new = keep["model_version"] + 1
            folder = self.objects_dir / keep_id
            written: list[Path] = []
            try:
                entries = [
                    self._write(folder, "features", new, written, data=array_bytes(features)),
                    self._write(folder, "centers", new, written, data=array_bytes(centers)),
                ]
                if use_other:
                    entries.append(self._write(folder, "model", new, written, data=other_bytes))
                crash_point("merge:files-written")
                with index.transaction(self._conn):
                    self._check_revision(keep_id, keep["model_version"])
                    self._check_revision(other_id, other["model_version"])
                    self._update_files(keep_id, entries)
                    self._conn.execute(
                        "UPDATE objects SET name = ?, created = ?, updated = ?, task_count = ?, "
                        "model_version = ?, n_features = ?, n_centers = ? WHERE id = ?",
                        (
                            keep["name"] if keep["name"] is not None else other["name"],
                            min(keep["created"], other["created"]),
                            _now(),
                            keep["task_count"] + other["task_count"],
                            new,
                            len(features),
                            len(centers),
                            keep_id,
                        ),
                    )
                    self._conn.execute("DELETE FROM files WHERE object_id = ?", (other_id,))
                    self._conn.execute("DELETE FROM objects WHERE id = ?", (other_id,))
                    crash_point("merge:before-commit")
            except BaseException:
                for path in written:
                    remove_quietly(path)
                raise
            crash_point("merge:after-commit")
            for entry in entries:
                remove_quietly(self.root / keep_files[entry["role"]]["path"])
            remove_quietly(self.objects_dir / other_id)
        logger.info(
            "merged %s into %s (model of %s)", other_id, keep_id, other_id if use_other else keep_id
        )
        return new

    def verify(self, repair: bool = False) -> list[Problem]:
        """Check every indexed file and look for stray files.

        Errors: an indexed file is missing, its size or SHA-256 differs from
        the index, or it does not load. Warnings: files and folders under
        ``objects/`` that the index does not know (left by a crash or a failed
        write). Writers are held off while it runs.

        Parameters
        ----------
        repair : bool
            Delete the stray files and folders (never indexed data); their
            problems come back with ``repaired=True``.

        Returns
        -------
        list of Problem
            Empty if the memory is sound.
        """
        with file_lock(self.root / _LOCK_NAME):
            return verify_memory(self, repair)

    # -------------------------------------------------------------- internal
    def _unknown(self, object_id: str) -> UnknownObjectError:
        known = self.ids()
        shown = ", ".join(known[:5]) + (", ..." if len(known) > 5 else "")
        where = f"known ids: {shown}" if known else "the memory is empty"
        return UnknownObjectError(f"no object {object_id!r} in memory {self.root} ({where})")

    def _record(self, object_id: str) -> tuple[dict, dict[str, dict]]:
        """The object's row and its file rows by role, read in one snapshot."""
        with index.read(self._conn):
            obj = self._conn.execute("SELECT * FROM objects WHERE id = ?", (object_id,)).fetchone()
            rows = self._conn.execute(
                "SELECT * FROM files WHERE object_id = ?", (object_id,)
            ).fetchall()
        if obj is None:
            raise self._unknown(object_id)
        files = {row["role"]: dict(row) for row in rows}
        for role in ("model", "features", "centers"):
            if role not in files:
                raise MemoryFileError(f"object {object_id} has no {role} file in the index")
        return dict(obj), files

    def _memory_dim(self) -> int | None:
        row = self._conn.execute("SELECT feature_dim FROM objects LIMIT 1").fetchone()
        return None if row is None else int(row["feature_dim"])

    def _check_revision(self, object_id: str, revision: int | None) -> None:
        """Inside a transaction: the object still exists (at ``revision``, if given)."""
        row = self._conn.execute(
            "SELECT model_version FROM objects WHERE id = ?", (object_id,)
        ).fetchone()
        if row is None:
            raise self._unknown(object_id)
        if revision is not None and row["model_version"] != revision:
            raise ObjectMemoryError(
                f"object {object_id} changed during the write (revision {row['model_version']}, "
                f"expected {revision}); another process bypassed its lock"
            )

    @contextmanager
    def _writing(self) -> Iterator[None]:
        """Shared lock of the memory: writers run together, verify runs alone."""
        with file_lock(self.root / _LOCK_NAME, shared=True):
            yield

    @contextmanager
    def _locked(self, object_ids: list[str]) -> Iterator[dict[str, tuple[dict, dict]]]:
        """Lock objects (in id order, so no deadlock) and yield their fresh records."""
        with ExitStack() as stack:
            created = []
            for object_id in sorted(object_ids):
                folder = self.objects_dir / object_id
                if not folder.is_dir():
                    folder.mkdir(parents=True, exist_ok=True)
                    created.append(folder)
                stack.enter_context(file_lock(folder / _LOCK_NAME))
            try:
                records = {object_id: self._record(object_id) for object_id in object_ids}
            except UnknownObjectError:  # removed by another process while we waited
                for folder in created:
                    remove_quietly(folder)
                raise
            yield records

    def _write(
        self,
        folder: Path,
        role: str,
        version: int,
        written: list[Path],
        model: TSDFVolume | None = None,
        data: bytes | None = None,
    ) -> dict:
        """Write one file atomically under its versioned name; returns its index entry."""
        path = folder / file_name(role, version)
        written.append(path)
        if model is not None:
            model.save(path)
            data = path.read_bytes()
        else:
            atomic_write_bytes(path, data)
        return {
            "role": role,
            "path": path.relative_to(self.root).as_posix(),
            "sha256": sha256_bytes(data),
            "size": len(data),
            "version": version,
        }

    def _insert_files(self, object_id: str, entries: list[dict]) -> None:
        for e in entries:
            self._conn.execute(
                "INSERT INTO files VALUES (?, ?, ?, ?, ?, ?)",
                (object_id, e["role"], e["path"], e["sha256"], e["size"], e["version"]),
            )

    def _update_files(self, object_id: str, entries: list[dict]) -> None:
        for e in entries:
            self._conn.execute(
                "UPDATE files SET path = ?, sha256 = ?, size = ?, version = ? "
                "WHERE object_id = ? AND role = ?",
                (e["path"], e["sha256"], e["size"], e["version"], object_id, e["role"]),
            )

    def _load(self, object_id: str, role: str) -> tuple[object, bytes]:
        """Load a file of an object, retrying if a concurrent update replaced it."""
        for attempt in range(_LOAD_ATTEMPTS):
            obj, files = self._record(object_id)
            row = files[role]
            try:
                return self._load_row(object_id, row, role, obj)
            except MemoryFileError:
                if attempt + 1 == _LOAD_ATTEMPTS:
                    raise
                _, now = self._record(object_id)
                if now[role]["path"] == row["path"]:
                    raise
        raise AssertionError("unreachable")

    def _read_verified(self, object_id: str, row: dict) -> tuple[Path, bytes]:
        """Bytes of an indexed file after checking its size and SHA-256."""
        path = self.root / row["path"]
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise MemoryFileError(
                f"{row['role']} file {path} of object {object_id} is missing"
            ) from None
        except OSError as err:
            raise MemoryFileError(
                f"cannot read {row['role']} file {path} of object {object_id}: {err}"
            ) from None
        if len(data) != row["size"] or sha256_bytes(data) != row["sha256"]:
            raise MemoryFileError(
                f"{row['role']} file {path} of object {object_id} is damaged: its "
                f"{'size' if len(data) != row['size'] else 'SHA-256'} does not match the index"
            )
        return path, data

    def _load_row(
        self, object_id: str, row: dict, role: str, obj: dict | None = None
    ) -> tuple[object, bytes]:
        """Load the file of one index row; returns the object and the file's bytes."""
        path, data = self._read_verified(object_id, row)
        if role == "model":
            try:
                return TSDFVolume.load(path), data
            except TSDFFileError as err:
                raise MemoryFileError(f"model of object {object_id}: {err}") from None
        try:
            array = parse_array(data)
        except ValueError as err:
            raise MemoryFileError(f"{role} file {path} of object {object_id}: {err}") from None
        if array.ndim != 2 or array.dtype != np.float32:
            raise MemoryFileError(
                f"{role} file {path} of object {object_id} holds shape {array.shape} and dtype "
                f"{array.dtype}, expected a 2-D float32 array"
            )
        if obj is not None:
            n = obj["n_features"] if role == "features" else obj["n_centers"]
            if array.shape != (n, obj["feature_dim"]):
                raise MemoryFileError(
                    f"{role} file {path} of object {object_id} has shape {array.shape}, "
                    f"the index says ({n}, {obj['feature_dim']})"
                )
        return array, data
