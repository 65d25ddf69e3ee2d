"""Evaluation code: drives the simulator and reads its ground truth for the metrics."""

from .recognition import render_recording

__all__ = ["render_recording"]
