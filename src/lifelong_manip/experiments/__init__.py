"""Evaluation code: drives the simulator and reads its ground truth for the metrics."""

from .recognition import object_folders, render_object_recording, render_recording

__all__ = ["object_folders", "render_object_recording", "render_recording"]
