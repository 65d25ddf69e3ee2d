"""TSDF object models: fusion with free-space carving, surface S, conservative volume U.

See :mod:`lifelong_manip.tsdf.volume` for the voxel layout and the sign
convention (d > 0 free, d < 0 inside or behind the surface, weight 0 unseen).
"""

from .integrate import carving_depth, integrate_kernel, pixel_labels
from .storage import FORMAT_NAME, SCHEMA_VERSION, TSDFFileError, load_volume, save_volume
from .volume import TSDFConfig, TSDFVolume, occluded_region_endpoints

__all__ = [
    "FORMAT_NAME",
    "SCHEMA_VERSION",
    "TSDFConfig",
    "TSDFFileError",
    "TSDFVolume",
    "carving_depth",
    "integrate_kernel",
    "load_volume",
    "occluded_region_endpoints",
    "pixel_labels",
    "save_volume",
]
