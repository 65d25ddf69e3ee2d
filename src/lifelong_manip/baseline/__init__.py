"""The baseline of Mitash et al. 2020: an occupancy-grid estimate tracked by ICP, every object new.

- :mod:`.occupancy`: :class:`OccupancyGrid` (occupied / free / unseen cells in the
  object frame, initialised from the first view like the TSDF model);
- :mod:`lifelong_manip.geometry.icp`: point-to-plane ICP of the observed object
  points against the grid's occupied cells (re-exported here);
- :mod:`.estimator`: the :class:`ObjectEstimator` interface both systems plug into
  the pipeline through, the baseline's :class:`OccupancyEstimator` and the
  proposed system's :class:`TSDFEstimator`.

The baseline reads and writes no object memory (``tests/baseline`` checks it).
"""

from ..geometry.icp import ICPConfig, ICPResult, icp_point_to_plane
from .estimator import (
    ObjectEstimator,
    OccupancyEstimator,
    OccupancyEstimatorConfig,
    TSDFEstimator,
    UpdateResult,
)
from .occupancy import FREE, OCCUPIED, UNSEEN, OccupancyConfig, OccupancyGrid

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNSEEN",
    "ICPConfig",
    "ICPResult",
    "ObjectEstimator",
    "OccupancyConfig",
    "OccupancyEstimator",
    "OccupancyEstimatorConfig",
    "OccupancyGrid",
    "TSDFEstimator",
    "UpdateResult",
    "icp_point_to_plane",
]
