"""Perception from RGB-D alone: the table plane and the single object's pixels."""

from .segmentation import SegmentationConfig, find_table, segment_object

__all__ = ["SegmentationConfig", "find_table", "segment_object"]
