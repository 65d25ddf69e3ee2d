"""Checking an object memory: indexed files and stray leftovers."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from . import index
from .errors import MemoryFileError
from .files import ROLES, remove_quietly

if TYPE_CHECKING:
    from .store import ObjectMemory

__all__ = ["Problem", "verify_memory"]

_LOCK_NAME = ".lock"


@dataclass(frozen=True)
class Problem:
    """One finding of :meth:`ObjectMemory.verify`.

    Attributes
    ----------
    severity : str
        ``"error"``: indexed data is missing or damaged. ``"warning"``: a file
        or folder the index does not know (e.g. left by a crash).
    message : str
        What is wrong, naming the file and the object.
    path : pathlib.Path or None
        The file or folder concerned.
    object_id : str or None
        The object concerned, if any.
    repaired : bool
        The stray file or folder was deleted by ``verify(repair=True)``.
    """

    severity: str
    message: str
    path: Path | None = None
    object_id: str | None = None
    repaired: bool = False

    def __str__(self) -> str:
        return f"{self.severity}: {self.message}" + (" (deleted)" if self.repaired else "")


def verify_memory(memory: ObjectMemory, repair: bool) -> list[Problem]:
    """Problems of ``memory``; see :meth:`ObjectMemory.verify` (the caller holds the lock)."""
    conn = memory._conn
    with index.read(conn):
        objects = {row["id"]: dict(row) for row in conn.execute("SELECT * FROM objects")}
        file_rows = [dict(row) for row in conn.execute("SELECT * FROM files")]
    problems = []
    by_object: dict[str, dict[str, dict]] = {object_id: {} for object_id in objects}
    for row in file_rows:
        if row["object_id"] in by_object:
            by_object[row["object_id"]][row["role"]] = row
    for object_id, obj in objects.items():
        for role in ROLES:
            row = by_object[object_id].get(role)
            if row is None:
                problems.append(
                    Problem(
                        "error",
                        f"object {object_id} has no {role} file in the index",
                        None,
                        object_id,
                    )
                )
                continue
            try:
                memory._load_row(object_id, row, role, obj)
            except MemoryFileError as err:
                problems.append(Problem("error", str(err), memory.root / row["path"], object_id))
    indexed = {memory.root / row["path"] for row in file_rows}
    problems.extend(_strays(memory.objects_dir, set(objects), indexed, repair))
    return problems


def _strays(objects_dir: Path, object_ids: set[str], indexed: set[Path], repair: bool) -> list:
    """Warnings for entries of ``objects/`` the index does not know; deleted with ``repair``."""
    found = []
    for entry in sorted(objects_dir.iterdir()) if objects_dir.is_dir() else []:
        if entry.is_dir() and entry.name in object_ids:
            for item in sorted(entry.iterdir()):
                if item.name != _LOCK_NAME and item not in indexed:
                    found.append((item, entry.name, f"unindexed file {item} of {entry.name}"))
        else:
            kind = "folder" if entry.is_dir() else "file"
            found.append((entry, None, f"unindexed {kind} {entry} (no such object in the index)"))
    problems = []
    for path, object_id, message in found:
        repaired = repair and remove_quietly(path)
        problems.append(Problem("warning", message, path, object_id, repaired))
    return problems
