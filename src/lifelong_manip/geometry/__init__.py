"""Geometry shared by every module: SE(3), SO(3) sampling, cameras, boxes, Chamfer, planes."""
