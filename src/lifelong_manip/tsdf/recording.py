"""Real RGB-D recordings in the 7-Scenes / 3DMatch folder layout, and their fusion.

Layout
------
A recording is one folder of frames::

    frame-000000.color.png    (or .color.jpg) colour image, 8-bit, 3 channels
    frame-000000.depth.png    16-bit depth, ``depth_scale`` units per metre
    frame-000000.pose.txt     4x4 ``T_world_cam`` (camera to world), 16 numbers
    ...
    camera-intrinsics.txt     3x3 ``K`` (here or in the parent folder)

3DMatch keeps ``camera-intrinsics.txt`` at the scene level (the parent of the
``seq-XX`` folders); 7-Scenes ships none, pass ``intrinsics=`` instead. The
values commonly used for 7-Scenes (the Kinect v1 defaults) are
``fx = fy = 585, cx = 320, cy = 240`` at 640 x 480, available as
:data:`SEVEN_SCENES_INTRINSICS`.

Depth values 0 and 65535 are invalid (7-Scenes marks holes with 65535). 3DMatch
marks frames without a usable pose with ``inf`` / ``NaN`` in their pose file;
such frames are skipped with a warning. Camera axes are OpenCV's (x right,
y down, z forward), as in :class:`~lifelong_manip.geometry.camera.CameraModel`.

Fusion
------
:func:`fuse_recording` fuses a recording into one :class:`TSDFVolume` whose
object frame *is* the world frame of the poses (``T_world_obj = I``).
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..geometry.camera import CameraModel
from ..geometry.frame import RGBDFrame, decode_depth, encode_depth
from .volume import TSDFConfig, TSDFVolume

__all__ = [
    "SEVEN_SCENES_INTRINSICS",
    "FuseStats",
    "RecordingFolder",
    "frusta_bounds",
    "fuse_recording",
    "read_intrinsics",
    "read_pose",
    "write_recording",
]

logger = logging.getLogger(__name__)

SEVEN_SCENES_INTRINSICS: tuple[float, float, float, float] = (585.0, 585.0, 320.0, 240.0)
"""``(fx, fy, cx, cy)`` commonly used for 7-Scenes' 640 x 480 Kinect images."""

INTRINSICS_FILE = "camera-intrinsics.txt"
_DEPTH_RE = re.compile(r"^frame-(.+)\.depth\.png$")
_INVALID_DEPTH = np.iinfo(np.uint16).max
# A pose rotation further than this from orthonormal is rejected, nearer ones are projected.
_ROTATION_TOLERANCE = 1e-3


# --------------------------------------------------------------------- parsing
def _read_numbers(path: Path, count: int, what: str) -> np.ndarray:
    """The whitespace-separated numbers of a text file, exactly ``count`` of them."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} file {path} does not exist") from None
    tokens = text.split()
    try:
        values = np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError:
        raise ValueError(f"malformed {what} file {path}: it holds a non-number") from None
    if values.size != count:
        raise ValueError(
            f"malformed {what} file {path}: expected {count} numbers, found {values.size}"
        )
    return values


def read_pose(path: str | Path) -> np.ndarray | None:
    """Read a ``frame-XXXXXX.pose.txt`` file.

    Parameters
    ----------
    path : str or pathlib.Path
        Text file of 16 whitespace-separated numbers, a row-major 4x4 matrix.

    Returns
    -------
    (4, 4) float64 or None
        ``T_world_cam`` (camera to world); the rotation is projected onto the
        nearest rotation matrix when it is off by less than 1e-3 (text rounding).
        ``None`` when the file holds ``inf`` or ``NaN`` (3DMatch's mark of a bad
        frame).

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        If it does not hold 16 numbers or is not a rigid transform.
    """
    path = Path(path)
    T = _read_numbers(path, 16, "pose").reshape(4, 4)
    if not np.all(np.isfinite(T)):
        return None
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
        raise ValueError(f"pose file {path}: last row must be [0 0 0 1], got {T[3].tolist()}")
    R = T[:3, :3]
    if np.abs(R @ R.T - np.eye(3)).max() > _ROTATION_TOLERANCE or np.linalg.det(R) <= 0:
        raise ValueError(f"pose file {path}: the upper-left 3x3 block is not a rotation")
    u, _, vt = np.linalg.svd(R)
    T = T.copy()
    T[:3, :3] = u @ vt
    T[3] = [0.0, 0.0, 0.0, 1.0]
    return T


def read_intrinsics(path: str | Path) -> np.ndarray:
    """Read a ``camera-intrinsics.txt`` file.

    Parameters
    ----------
    path : str or pathlib.Path
        Text file of 9 whitespace-separated numbers, the row-major 3x3 ``K``.

    Returns
    -------
    (3, 3) float64
        ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, pixels.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        If it does not hold 9 numbers.
    """
    return _read_numbers(Path(path), 9, "intrinsics").reshape(3, 3)


def _intrinsics_matrix(intrinsics: object) -> np.ndarray:
    """``K (3, 3)`` from ``(fx, fy, cx, cy)`` or a 3x3 matrix."""
    arr = np.asarray(intrinsics, dtype=np.float64)
    if arr.shape == (4,):
        fx, fy, cx, cy = arr
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    if arr.shape == (3, 3):
        return arr.copy()
    raise ValueError(f"intrinsics must be (fx, fy, cx, cy) or a 3x3 K, got shape {arr.shape}")


# ------------------------------------------------------------------ the folder
class RecordingFolder:
    """A 7-Scenes / 3DMatch style recording: frames with depth, colour and pose.

    Frames are addressed by their position ``i`` in :attr:`frame_ids` (sorted
    by name, frames with an invalid pose left out), not by the number in
    their file name.

    Parameters
    ----------
    path : str or pathlib.Path
        The folder holding ``frame-XXXXXX.*`` files.
    depth_scale : float
        Depth image units per metre (1000: millimetres, 7-Scenes and 3DMatch).
    intrinsics : (4,) or (3, 3) array_like, optional
        ``(fx, fy, cx, cy)`` or ``K`` in pixels; overrides
        ``camera-intrinsics.txt``. Required when the recording has no such file
        (7-Scenes: use :data:`SEVEN_SCENES_INTRINSICS`).
    mask_dir : str or pathlib.Path, optional
        Folder of object masks ``frame-XXXXXX.mask.png`` or ``frame-XXXXXX.png``
        (nonzero = object pixel), same size as the depth images.

    Raises
    ------
    FileNotFoundError
        If the folder, a frame's pose file or the mask folder is missing, or no
        intrinsics file is found and none is given.
    ValueError
        If the folder holds no frames (or none with a valid pose), or a pose or
        intrinsics file is malformed.
    """

    def __init__(
        self,
        path: str | Path,
        depth_scale: float = 1000.0,
        intrinsics: object = None,
        mask_dir: str | Path | None = None,
    ) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise FileNotFoundError(f"recording folder {self.path} does not exist")
        if not (np.isfinite(depth_scale) and depth_scale > 0):
            raise ValueError(f"depth_scale must be positive, got {depth_scale}")
        self.depth_scale = float(depth_scale)
        self.mask_dir = None if mask_dir is None else Path(mask_dir)
        if self.mask_dir is not None and not self.mask_dir.is_dir():
            raise FileNotFoundError(f"mask folder {self.mask_dir} does not exist")
        self.K = self._find_intrinsics(intrinsics)
        self._ids, self._poses = self._scan_frames()
        height, width = self._read_depth_units(self._ids[0]).shape
        self._camera = CameraModel(width, height, self.K)
        logger.info("recording %s: %d frames of %d x %d", self.path, len(self._ids), width, height)

    # -------------------------------------------------------------- discovery
    def _find_intrinsics(self, intrinsics: object) -> np.ndarray:
        if intrinsics is not None:
            return _intrinsics_matrix(intrinsics)
        for folder in (self.path, self.path.parent):
            candidate = folder / INTRINSICS_FILE
            if candidate.is_file():
                logger.debug("intrinsics from %s", candidate)
                return read_intrinsics(candidate)
        raise FileNotFoundError(
            f"no {INTRINSICS_FILE} in {self.path} or {self.path.parent}; pass the "
            "intrinsics explicitly (7-Scenes: fx=fy=585, cx=320, cy=240)"
        )

    def _scan_frames(self) -> tuple[list[str], list[np.ndarray]]:
        names = sorted(p.name for p in self.path.glob("frame-*.depth.png"))
        ids = [m.group(1) for m in map(_DEPTH_RE.match, names) if m]
        if not ids:
            raise ValueError(f"recording folder {self.path} holds no frame-*.depth.png files")
        kept, poses, skipped = [], [], []
        for frame_id in ids:
            pose_path = self.path / f"frame-{frame_id}.pose.txt"
            if not pose_path.is_file():
                raise FileNotFoundError(f"frame {frame_id} has no pose file {pose_path}")
            pose = read_pose(pose_path)
            if pose is None:
                skipped.append(frame_id)
                continue
            kept.append(frame_id)
            poses.append(pose)
        if skipped:
            logger.warning(
                "%s: skipped %d frame(s) whose pose is inf/NaN: %s",
                self.path,
                len(skipped),
                ", ".join(skipped[:10]) + (" ..." if len(skipped) > 10 else ""),
            )
        if not kept:
            raise ValueError(f"recording folder {self.path} has no frame with a valid pose")
        return kept, poses

    # ------------------------------------------------------------- container
    def __len__(self) -> int:
        return len(self._ids)

    def __iter__(self) -> Iterator[RGBDFrame]:
        return self.frames()

    @property
    def frame_ids(self) -> list[str]:
        """Names of the usable frames, e.g. ``"000042"`` for ``frame-000042.*``."""
        return list(self._ids)

    @property
    def image_shape(self) -> tuple[int, int]:
        """``(H, W)`` of the depth images."""
        return self._camera.shape

    def indices(self, limit: int | None = None, stride: int = 1) -> list[int]:
        """Positions ``0, stride, 2 * stride, ...``, at most ``limit`` of them."""
        if stride < 1:
            raise ValueError(f"stride must be >= 1, got {stride}")
        if limit is not None and limit < 1:
            raise ValueError(f"limit must be >= 1, got {limit}")
        return list(range(0, len(self), stride))[:limit]

    def frames(self, limit: int | None = None, stride: int = 1) -> Iterator[RGBDFrame]:
        """Iterate over every ``stride``-th frame, at most ``limit`` of them."""
        for i in self.indices(limit, stride):
            yield self.frame(i)

    # ---------------------------------------------------------------- frames
    def _check_index(self, i: int) -> str:
        if not -len(self) <= i < len(self):
            raise IndexError(f"frame index {i} out of range for {len(self)} frames")
        return self._ids[i]

    def pose(self, i: int) -> np.ndarray:
        """``T_world_cam (4, 4)`` float64 of frame ``i``."""
        self._check_index(i)
        return self._poses[i].copy()

    def camera(self, i: int) -> CameraModel:
        """The camera of frame ``i``: shared intrinsics, that frame's ``T_world_cam``."""
        self._check_index(i)
        return self._camera.with_pose(self._poses[i])

    def depth(self, i: int) -> np.ndarray:
        """Depth of frame ``i``, ``(H, W) float32`` metres; 0 = invalid (0 or 65535 in the file)."""
        units = self._read_depth_units(self._check_index(i))
        if units.shape != self.image_shape:
            raise ValueError(
                f"depth image of frame {self._ids[i]} is {units.shape[1]} x {units.shape[0]}, "
                f"the recording's first is {self.image_shape[1]} x {self.image_shape[0]}"
            )
        units = np.where(units == _INVALID_DEPTH, 0, units)
        return decode_depth(units, self.depth_scale)

    def rgb(self, i: int) -> np.ndarray:
        """Colour of frame ``i``, ``(H, W, 3) uint8`` RGB, resized to the depth size if needed."""
        frame_id = self._check_index(i)
        path = self._color_path(frame_id)
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise ValueError(f"cannot read colour image {path}")
        height, width = self.image_shape
        if image.shape[:2] != (height, width):
            logger.warning(
                "colour image %s is %d x %d, resized to the depth size %d x %d",
                path,
                image.shape[1],
                image.shape[0],
                width,
                height,
            )
            image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)

    def mask(self, i: int) -> np.ndarray | None:
        """Object mask of frame ``i``, ``(H, W) bool`` (True = object); None without a mask folder.

        Raises
        ------
        FileNotFoundError
            If a mask folder is set but holds no mask for this frame.
        ValueError
            If the mask cannot be read or its size differs from the depth image.
        """
        frame_id = self._check_index(i)
        if self.mask_dir is None:
            return None
        candidates = [
            self.mask_dir / f"frame-{frame_id}.mask.png",
            self.mask_dir / f"frame-{frame_id}.png",
        ]
        path = next((p for p in candidates if p.is_file()), None)
        if path is None:
            raise FileNotFoundError(
                f"no mask for frame {frame_id}: neither {candidates[0]} nor {candidates[1]}"
            )
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise ValueError(f"cannot read mask image {path}")
        if image.ndim == 3:
            image = image.max(axis=2)
        if image.shape != self.image_shape:
            raise ValueError(
                f"mask {path} has shape {image.shape}, the depth images {self.image_shape}"
            )
        return image > 0

    def frame(self, i: int) -> RGBDFrame:
        """Frame ``i`` as an :class:`RGBDFrame`; its ``time`` is the position ``i``.

        The layout stores no time stamps, so ``time`` only orders the frames.
        """
        i = int(i)
        return RGBDFrame(self.rgb(i), self.depth(i), self.camera(i), time=float(i % len(self)))

    # --------------------------------------------------------------- helpers
    def _color_path(self, frame_id: str) -> Path:
        for ext in ("png", "jpg"):
            path = self.path / f"frame-{frame_id}.color.{ext}"
            if path.is_file():
                return path
        raise FileNotFoundError(
            f"frame {frame_id} has no colour image {self.path / f'frame-{frame_id}.color.png'}"
            " (or .jpg)"
        )

    def _read_depth_units(self, frame_id: str) -> np.ndarray:
        path = self.path / f"frame-{frame_id}.depth.png"
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise ValueError(f"cannot read depth image {path}")
        if image.dtype != np.uint16 or image.ndim != 2:
            raise ValueError(
                f"depth image {path} must be single-channel 16-bit, got {image.dtype} "
                f"with shape {image.shape}"
            )
        return image


# ---------------------------------------------------------------------- fusion
@dataclass(frozen=True)
class FuseStats:
    """What :func:`fuse_recording` did.

    Attributes
    ----------
    n_frames : int
        Frames integrated.
    shape : tuple of int
        Voxels ``(nx, ny, nz)`` of the volume.
    voxel_size : float
        Voxel edge, metres.
    bounds : (2, 3) float64
        World box covered by the volume (min corner, max corner), metres.
    nbytes : int
        Memory of the voxel arrays, bytes.
    seconds : float
        Wall time of reading and integrating the frames (bounds and allocation
        excluded), seconds.
    integrate_seconds : float
        Part of ``seconds`` spent in :meth:`TSDFVolume.integrate`.
    """

    n_frames: int
    shape: tuple[int, int, int]
    voxel_size: float
    bounds: np.ndarray
    nbytes: int
    seconds: float
    integrate_seconds: float

    @property
    def fps(self) -> float:
        """Frames fused per second of :attr:`seconds`."""
        return self.n_frames / self.seconds if self.seconds > 0 else float("inf")

    @property
    def n_voxels(self) -> int:
        """Number of voxels."""
        return int(np.prod(self.shape))


def frusta_bounds(cameras: Sequence[CameraModel], near: float, far: float) -> np.ndarray:
    """World box ``(2, 3)`` holding every camera's view frustum between ``near`` and ``far``.

    A frustum is convex, so the box of all the frusta's corners is the box of
    their union.
    """
    corners = np.concatenate([cam.frustum_corners(near, far) for cam in cameras])
    return np.stack([corners.min(axis=0), corners.max(axis=0)])


def _masked_bounds(
    folder: RecordingFolder, indices: Sequence[int], max_depth: float, margin: float
) -> np.ndarray:
    """World box ``(2, 3)`` of the masked pixels' back-projected points, grown by ``margin``."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for i in indices:
        depth = _clip_depth(folder.depth(i), max_depth)
        points = folder.camera(i).depth_to_points(depth, mask=folder.mask(i), frame="world")
        if len(points):
            lo = np.minimum(lo, points.min(axis=0))
            hi = np.maximum(hi, points.max(axis=0))
    if not np.all(hi >= lo):
        raise ValueError(
            f"no masked pixel with a valid depth below {max_depth} m in {folder.path}; "
            "cannot bound the object"
        )
    return np.stack([lo - margin, hi + margin])


def _clip_depth(depth: np.ndarray, max_depth: float) -> np.ndarray:
    """``depth`` with readings beyond ``max_depth`` marked invalid (0)."""
    return np.where(depth <= max_depth, depth, np.float32(0.0)).astype(np.float32)


def fuse_recording(
    folder: RecordingFolder | str | Path,
    voxel_size: float,
    frames: int | None = None,
    stride: int = 1,
    max_depth: float = 3.0,
    near: float = 0.1,
    use_masks: bool | None = None,
    margin: float | None = None,
    config: TSDFConfig | None = None,
) -> tuple[TSDFVolume, FuseStats]:
    """Fuse a recording into one TSDF volume in the world frame of its poses.

    Every selected frame is integrated with ``T_cam_obj = inv(T_world_cam)``
    (the volume's object frame is the world frame, ``T_world_obj = I``). Depth
    readings beyond ``max_depth`` are dropped.

    The volume covers, without masks, the box of the union of the frames' view
    frusta between ``near`` and ``max_depth``; with masks, the box of the masked
    pixels' back-projected points grown by ``margin`` (an extra pass over the
    frames), and only masked pixels make surface while the others carve free
    space.

    Parameters
    ----------
    folder : RecordingFolder or path
        The recording (a path is opened with the default depth scale and the
        folder's intrinsics file).
    voxel_size : float
        Voxel edge, metres.
    frames : int, optional
        Fuse at most this many frames (after ``stride``).
    stride : int
        Fuse every ``stride``-th frame.
    max_depth : float
        Far end of the used depth range, metres.
    near : float
        Near end of the frusta used for the bounds, metres.
    use_masks : bool, optional
        Use the folder's masks; default: when it has a mask folder.
    margin : float, optional
        Growth of the masked-points box, metres; default
        ``max(config.margin, truncation + voxel_size)``, room for the
        truncation band around the surface.
    config : TSDFConfig, optional
        Truncation, weight cap and memory limit; its ``voxel_size`` is replaced by
        ``voxel_size``. Default: the library defaults (5-voxel truncation, 1 GiB).

    Returns
    -------
    volume : TSDFVolume
        The fused volume, object frame = world frame.
    stats : FuseStats
        Frames fused, volume size and timing.

    Raises
    ------
    ValueError
        For a non-positive voxel size or depth range, a volume larger than the
        memory limit, or masks that see nothing; and the folder's errors.
    """
    if not isinstance(folder, RecordingFolder):
        folder = RecordingFolder(folder)
    base = config or TSDFConfig()
    config = TSDFConfig(
        voxel_size=voxel_size,
        truncation_voxels=base.truncation_voxels,
        max_weight=base.max_weight,
        margin=base.margin,
        memory_limit_bytes=base.memory_limit_bytes,
    )
    if not (np.isfinite(max_depth) and 0 < near < max_depth):
        raise ValueError(f"need 0 < near < max_depth, got near={near}, max_depth={max_depth}")
    if use_masks is None:
        use_masks = folder.mask_dir is not None
    if use_masks and folder.mask_dir is None:
        raise ValueError(f"use_masks needs a mask folder for {folder.path}")
    indices = folder.indices(frames, stride)

    if use_masks:
        margin = max(config.margin, config.truncation + voxel_size) if margin is None else margin
        bounds = _masked_bounds(folder, indices, max_depth, margin)
    else:
        bounds = frusta_bounds([folder.camera(i) for i in indices], near, max_depth)
    volume = TSDFVolume.from_bounds(bounds[0], bounds[1], config)
    logger.info(
        "fusing %d frames into a %s volume of %g mm voxels (%.0f MiB)",
        len(indices),
        " x ".join(map(str, volume.shape)),
        voxel_size * 1000,
        volume.nbytes / 2**20,
    )

    start = time.perf_counter()
    integrate_seconds = 0.0
    for n, i in enumerate(indices, 1):
        camera = folder.camera(i)
        depth = _clip_depth(folder.depth(i), max_depth)
        mask = folder.mask(i) if use_masks else None
        rgb = folder.rgb(i)
        t0 = time.perf_counter()
        volume.integrate(depth, camera, camera.T_cam_world, mask=mask, rgb=rgb)
        integrate_seconds += time.perf_counter() - t0
        logger.debug("fused frame %d / %d (%s)", n, len(indices), folder.frame_ids[i])
    seconds = time.perf_counter() - start

    stats = FuseStats(
        n_frames=len(indices),
        shape=tuple(int(s) for s in volume.shape),
        voxel_size=float(voxel_size),
        bounds=volume.bounds,
        nbytes=volume.nbytes,
        seconds=seconds,
        integrate_seconds=integrate_seconds,
    )
    logger.info("fused %d frames in %.2f s (%.1f frames/s)", stats.n_frames, seconds, stats.fps)
    return volume, stats


# ---------------------------------------------------------------------- writing
def write_recording(
    path: str | Path,
    frames: Sequence[RGBDFrame],
    depth_scale: float = 1000.0,
    color_ext: str = "png",
    masks: Sequence[np.ndarray] | None = None,
    mask_dir: str | Path | None = None,
) -> Path:
    """Write frames as a recording in the layout :class:`RecordingFolder` reads.

    Writes ``frame-XXXXXX.{color.<ext>,depth.png,pose.txt}`` numbered from 0
    and ``camera-intrinsics.txt`` from the first frame's camera. Useful to
    export simulated frames for tools that read 7-Scenes / 3DMatch data.

    Parameters
    ----------
    path : str or pathlib.Path
        Folder to write; created if missing.
    frames : sequence of RGBDFrame
        Frames sharing one set of intrinsics; ``camera.T_world_cam`` is the pose.
    depth_scale : float
        Depth units per metre of the 16-bit depth images.
    color_ext : {"png", "jpg"}
        Colour image format.
    masks : sequence of (H, W) bool, optional
        Object masks, one per frame, written to ``mask_dir`` as
        ``frame-XXXXXX.mask.png`` (255 = object).
    mask_dir : str or pathlib.Path, optional
        Folder of the masks; default ``<path>/masks``.

    Returns
    -------
    pathlib.Path
        The recording folder.

    Raises
    ------
    ValueError
        For no frames, differing intrinsics, a bad extension, a depth beyond 16
        bits or a mask count that does not match.
    """
    path = Path(path)
    if not frames:
        raise ValueError("write_recording needs at least one frame")
    if color_ext not in ("png", "jpg"):
        raise ValueError(f"color_ext must be 'png' or 'jpg', got {color_ext!r}")
    if masks is not None and len(masks) != len(frames):
        raise ValueError(f"got {len(masks)} masks for {len(frames)} frames")
    K = frames[0].camera.K
    path.mkdir(parents=True, exist_ok=True)
    np.savetxt(path / INTRINSICS_FILE, K, fmt="%.10g", delimiter="\t")
    for n, frame in enumerate(frames):
        if not np.allclose(frame.camera.K, K):
            raise ValueError(f"frame {n} has other intrinsics than frame 0")
        stem = path / f"frame-{n:06d}"
        cv2.imwrite(f"{stem}.depth.png", encode_depth(frame.depth, depth_scale))
        cv2.imwrite(f"{stem}.color.{color_ext}", cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR))
        np.savetxt(f"{stem}.pose.txt", frame.camera.T_world_cam, fmt="%.10e")
    if masks is not None:
        mask_path = path / "masks" if mask_dir is None else Path(mask_dir)
        mask_path.mkdir(parents=True, exist_ok=True)
        for n, mask in enumerate(masks):
            image = np.where(np.asarray(mask, dtype=bool), 255, 0).astype(np.uint8)
            cv2.imwrite(str(mask_path / f"frame-{n:06d}.mask.png"), image)
    logger.info("wrote %d frames to %s", len(frames), path)
    return path
