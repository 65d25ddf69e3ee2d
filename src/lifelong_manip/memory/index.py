"""The SQLite index of an object memory (``index.sqlite``).

Tables
------
``meta(key, value)``
    ``schema_version`` and ``next_object_number`` (the counter behind the
    object ids ``obj-000001``, ``obj-000002``, ...; ids are never reused).
``objects(id, number, name, created, updated, task_count, model_version,
n_features, n_centers, feature_dim)``
    One row per object. ``model_version`` is the record's revision: 1 after
    ``add``, incremented by every update and merge; files written at a
    revision carry it in their names.
``files(object_id, role, path, sha256, size, version)``
    The current file of each role (``model``, ``features``, ``centers``) of
    each object, its path relative to the memory folder, checksum, size in
    bytes and the revision that wrote it.

Writes run in ``BEGIN IMMEDIATE`` transactions with a busy timeout, so two
processes writing at once wait for each other instead of failing.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import ObjectMemoryError

__all__ = ["BUSY_TIMEOUT_S", "SCHEMA_VERSION", "connect", "read", "transaction"]

SCHEMA_VERSION = 1
BUSY_TIMEOUT_S = 30.0

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS objects (
    id TEXT PRIMARY KEY,
    number INTEGER NOT NULL UNIQUE,
    name TEXT,
    created TEXT NOT NULL,
    updated TEXT NOT NULL,
    task_count INTEGER NOT NULL,
    model_version INTEGER NOT NULL,
    n_features INTEGER NOT NULL,
    n_centers INTEGER NOT NULL,
    feature_dim INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS files (
    object_id TEXT NOT NULL REFERENCES objects(id) ON DELETE CASCADE,
    role TEXT NOT NULL CHECK (role IN ('model', 'features', 'centers')),
    path TEXT NOT NULL UNIQUE,
    sha256 TEXT NOT NULL,
    size INTEGER NOT NULL,
    version INTEGER NOT NULL,
    PRIMARY KEY (object_id, role)
);
"""


@contextmanager
def transaction(conn: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """A write transaction (``BEGIN IMMEDIATE``): committed on success, rolled back on error."""
    conn.execute("BEGIN IMMEDIATE")
    try:
        yield conn
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    conn.execute("COMMIT")


@contextmanager
def read(conn: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """A read transaction: every query in the block sees the same snapshot."""
    conn.execute("BEGIN")
    try:
        yield conn
    finally:
        conn.execute("COMMIT")


def connect(path: Path, create: bool) -> sqlite3.Connection:
    """Open (and with ``create`` initialise) the index at ``path``.

    Raises
    ------
    ObjectMemoryError
        If the file is not an object memory index or its schema version is
        newer than :data:`SCHEMA_VERSION`.
    """
    try:
        conn = sqlite3.connect(path, timeout=BUSY_TIMEOUT_S, isolation_level=None)
    except sqlite3.Error as err:
        raise ObjectMemoryError(f"cannot open the memory index {path}: {err}") from None
    conn.row_factory = sqlite3.Row
    try:
        conn.execute("PRAGMA foreign_keys = ON")
        conn.execute("PRAGMA synchronous = FULL")
        _check_or_create(conn, path, create)
    except sqlite3.DatabaseError as err:
        conn.close()
        raise ObjectMemoryError(f"{path} is not an object memory index: {err}") from None
    except BaseException:
        conn.close()
        raise
    return conn


def _tables(conn: sqlite3.Connection) -> set[str]:
    rows = conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'").fetchall()
    return {row["name"] for row in rows} - {"sqlite_sequence"}


def _check_or_create(conn: sqlite3.Connection, path: Path, create: bool) -> None:
    tables = _tables(conn)
    if not tables:
        if not create:
            raise ObjectMemoryError(f"{path} is an empty index, not an object memory")
        with transaction(conn):
            for statement in _SCHEMA.split(";"):
                if statement.strip():
                    conn.execute(statement)
            conn.execute(
                "INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),)
            )
            conn.execute("INSERT OR IGNORE INTO meta VALUES ('next_object_number', '1')")
        tables = _tables(conn)
    if "meta" not in tables:
        raise ObjectMemoryError(f"{path} is not an object memory index (no meta table)")
    row = conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
    try:
        version = int(row["value"])
    except (TypeError, ValueError):
        raise ObjectMemoryError(f"memory index {path} has no valid schema_version") from None
    if version > SCHEMA_VERSION:
        raise ObjectMemoryError(
            f"memory index {path} has schema version {version}, newer than this library "
            f"supports ({SCHEMA_VERSION}); upgrade lifelong-manip"
        )
    missing = {"meta", "objects", "files"} - tables
    if missing:
        raise ObjectMemoryError(f"memory index {path} lacks the tables {sorted(missing)}")
