"""Test-only hook that kills the process at a named point of a write.

Setting the environment variable ``LIFELONG_MANIP_CRASH_AT`` to one of
:data:`CRASH_POINTS` makes the process that reaches that point kill itself
with ``SIGKILL`` (no cleanup, no ``finally`` blocks, like a power cut). The
crash-safety tests use it to check that the memory stays consistent; it has no
use outside of them. When the variable is unset the hook costs one dictionary
lookup.
"""

from __future__ import annotations

import os
import signal

__all__ = ["CRASH_ENV", "CRASH_POINTS", "crash_point"]

CRASH_ENV = "LIFELONG_MANIP_CRASH_AT"

CRASH_POINTS = (
    "add:files-written",
    "add:before-commit",
    "update:model-written",
    "update:features-written",
    "update:centers-written",
    "update:before-commit",
    "update:after-commit",
    "merge:files-written",
    "merge:before-commit",
    "merge:after-commit",
    "remove:before-commit",
    "remove:after-commit",
)


def crash_point(name: str) -> None:
    """Kill this process with ``SIGKILL`` if ``LIFELONG_MANIP_CRASH_AT`` equals ``name``."""
    if os.environ.get(CRASH_ENV) == name:
        os.kill(os.getpid(), signal.SIGKILL)
