"""The object memory: remembered TSDF models, features and cluster centres.

A memory is a folder with an SQLite index and one folder per object, written
so that a crash or a second robot writing at the same time never loses or
damages a record; see :mod:`lifelong_manip.memory.store` for the layout.
"""

from .errors import MemoryFileError, ObjectMemoryError, UnknownObjectError
from .index import SCHEMA_VERSION
from .store import INDEX_NAME, ObjectMemory, observed_voxels
from .verify import Problem

__all__ = [
    "INDEX_NAME",
    "SCHEMA_VERSION",
    "MemoryFileError",
    "ObjectMemory",
    "ObjectMemoryError",
    "Problem",
    "UnknownObjectError",
    "observed_voxels",
]
