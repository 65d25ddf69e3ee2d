"""The machine a run or a benchmark ran on (absolute times mean little without it)."""

from __future__ import annotations

import os
import subprocess

__all__ = ["cpu_model", "machine"]


def cpu_model() -> str:
    """The CPU's model name as ``lscpu`` reports it, or ``"unknown"``."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    for line in out.splitlines():
        if line.startswith("Model name"):
            return line.split(":", 1)[1].strip()
    return "unknown"


def machine() -> str:
    """One line: the CPU model and the number of logical cores."""
    return f"{cpu_model()}, {os.cpu_count()} logical cores"
