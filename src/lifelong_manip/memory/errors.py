"""Exceptions raised by the object memory.

All are ``ValueError`` subclasses, so a command line tool can report any of
them as a plain error.
"""

from __future__ import annotations

__all__ = ["MemoryFileError", "ObjectMemoryError", "UnknownObjectError"]


class ObjectMemoryError(ValueError):
    """The object memory is unusable or an operation on it is invalid."""


class MemoryFileError(ObjectMemoryError):
    """A file of a stored object is missing, damaged or does not match the index."""


class UnknownObjectError(ObjectMemoryError, KeyError):
    """No object with the requested id is stored.

    A ``KeyError`` as well as a ``ValueError``; unlike a plain ``KeyError`` its
    message prints without quotes.
    """

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""
