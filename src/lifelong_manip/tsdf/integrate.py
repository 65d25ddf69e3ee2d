"""The projective TSDF update with free-space carving (numba kernel).

Each voxel centre is moved into the camera frame and projected to its
nearest pixel. With ``sdf = depth(pixel) - z(voxel)``:

- the pixel is invalid (no depth): nothing is learnt;
- ``sdf < -truncation``: the voxel is hidden behind what the pixel sees: unchanged;
- ``sdf > truncation``: the voxel lies in observed free space in front of whatever
  the pixel shows (object, table, arm): it is **carved**, i.e. fused with the value
  ``+truncation``. To stay conservative at silhouettes, where a voxel of the
  object can project onto a background pixel next to the object's edge, carving
  compares against the *carving depth*, the minimum valid depth of the pixel's
  3 x 3 neighbourhood (0 if any of them is invalid), see :func:`carving_depth`.
  A voxel in front of an object pixel that fails that test is still fused with
  ``+truncation`` (the classic TSDF clamp) but not flagged as carved; one in
  front of a non-object pixel is left alone;
- ``|sdf| <= truncation`` and the pixel shows the object: a surface observation,
  fused with the value ``sdf`` (and the pixel's colour);
- ``|sdf| <= truncation`` and the pixel shows something else: unchanged, since that
  surface says nothing about the object.

Fusion is the usual running weighted average with unit observation weight,
the weight capped at ``max_weight``. A carved voxel is also flagged: it was
seen in free space beyond the truncation, so it is not part of the object
even if later observations near an edge average its distance below zero.
"""

from __future__ import annotations

import cv2
import numba as nb
import numpy as np

__all__ = [
    "BLOCK",
    "PIXEL_INVALID",
    "PIXEL_OBJECT",
    "PIXEL_OTHER",
    "carving_depth",
    "integrate_kernel",
    "pixel_labels",
]

#: Pixel labels of :func:`pixel_labels`.
PIXEL_INVALID, PIXEL_OTHER, PIXEL_OBJECT = 0, 1, 2


def carving_depth(depth: np.ndarray) -> np.ndarray:
    """The minimum depth of each pixel's 3 x 3 neighbourhood, ``(H, W) float32``.

    0 (no carving) next to an invalid pixel. OpenCV erosion.
    """
    d = np.where(depth > 0, depth, 0.0).astype(np.float32)
    return cv2.erode(d, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)


def pixel_labels(depth: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """Label every pixel invalid, other or object, ``(H, W) uint8``.

    ``mask`` True marks object pixels; ``None`` makes every valid pixel an object pixel.
    """
    valid = depth > 0
    labels = np.where(valid, PIXEL_OBJECT, PIXEL_INVALID).astype(np.uint8)
    if mask is not None:
        labels[valid & ~mask] = PIXEL_OTHER
    return labels


#: Edge of the voxel blocks that are culled or carved as a whole.
BLOCK = 8


@nb.njit(fastmath=True, cache=True, nogil=True, inline="always")
def _update_voxel(tsdf, weight, color, i, j, k, value, max_weight, rgb, v, u, use_color):
    w = weight[i, j, k]
    new_w = w + 1.0
    tsdf[i, j, k] = (tsdf[i, j, k] * w + value) / new_w
    weight[i, j, k] = min(new_w, max_weight)
    if use_color:
        for c in range(3):
            color[i, j, k, c] = np.uint8((color[i, j, k, c] * w + rgb[v, u, c]) / new_w + 0.5)


@nb.njit(fastmath=True, cache=True, nogil=True)
def _all_carved(carved, i0, i1, j0, j1, k0, k1):
    for i in range(i0, i1):
        for j in range(j0, j1):
            for k in range(k0, k1):
                if carved[i, j, k] == 0:
                    return False
    return True


@nb.njit(parallel=True, fastmath=True, cache=True, nogil=True)
def integrate_kernel(
    tsdf,
    weight,
    color,
    carved,
    origin,
    voxel_size,
    T_cam_obj,
    fx,
    fy,
    cx,
    cy,
    depth,
    carve,
    labels,
    rgb,
    truncation,
    max_weight,
    use_color,
    skip_carved=False,
):
    """Fuse one depth image into the voxel arrays in place (numba, parallel over blocks).

    The volume is walked in blocks of ``BLOCK^3`` voxels. A block whose image
    footprint (its corners' projection, grown by a pixel) lies outside the image,
    shows only invalid pixels, or sees only surfaces nearer than the block by more
    than the truncation is skipped; a block that lies entirely in observed free
    space (every footprint pixel valid and farther than the block by more than
    the truncation) is carved without projecting its voxels. Every other block is
    updated voxel by voxel. The result is the same as updating every voxel.

    Parameters
    ----------
    tsdf, weight : (nx, ny, nz) float32
    color : (nx, ny, nz, 3) uint8
    carved : (nx, ny, nz) uint8
        Set to 1 where a voxel is carved (seen as free space beyond the truncation).
    origin : (3,) float64
        Object-frame centre of voxel (0, 0, 0).
    voxel_size : float
    T_cam_obj : (4, 4) float64
        Pose of the volume's frame in the camera frame.
    fx, fy, cx, cy : float
        Pinhole intrinsics (pixels).
    depth : (H, W) float32
        Metres, 0 = invalid.
    carve : (H, W) float32
        Carving depth from :func:`carving_depth`.
    labels : (H, W) uint8
        From :func:`pixel_labels`.
    rgb : (H, W, 3) uint8
        Colour image (ignored unless ``use_color``).
    truncation, max_weight : float
    use_color : bool
    skip_carved : bool
        Leave alone the blocks whose every voxel is already carved (known free
        space), whatever this frame sees there.

    Returns
    -------
    int
        Number of voxels updated.
    """
    nx, ny, nz = tsdf.shape
    height, width = depth.shape
    R = T_cam_obj[:3, :3]
    t = T_cam_obj[:3, 3]
    trunc = np.float32(truncation)
    nbx = (nx + BLOCK - 1) // BLOCK
    nby = (ny + BLOCK - 1) // BLOCK
    nbz = (nz + BLOCK - 1) // BLOCK
    n_blocks = nbx * nby * nbz
    updated = np.zeros(n_blocks, dtype=np.int64)
    for b in nb.prange(n_blocks):
        bi = b // (nby * nbz)
        bj = (b // nbz) % nby
        bk = b % nbz
        i0, j0, k0 = bi * BLOCK, bj * BLOCK, bk * BLOCK
        i1, j1, k1 = min(i0 + BLOCK, nx), min(j0 + BLOCK, ny), min(k0 + BLOCK, nz)
        # Footprint of the block's voxel centres: project the 8 corners.
        zmin, zmax = 1e30, -1e30  # finite: fastmath assumes no infinities
        umin, umax, vmin, vmax = 1e30, -1e30, 1e30, -1e30
        for ci in (i0, i1 - 1):
            for cj in (j0, j1 - 1):
                for ck in (k0, k1 - 1):
                    px = origin[0] + ci * voxel_size
                    py = origin[1] + cj * voxel_size
                    pz = origin[2] + ck * voxel_size
                    x = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz + t[0]
                    y = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz + t[1]
                    z = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz + t[2]
                    zmin = min(zmin, z)
                    zmax = max(zmax, z)
                    if z > 1e-6:
                        u = fx * x / z + cx
                        v = fy * y / z + cy
                        umin, umax = min(umin, u), max(umax, u)
                        vmin, vmax = min(vmin, v), max(vmax, v)
        if zmax <= 1e-6:
            continue  # entirely behind the camera
        if skip_carved and _all_carved(carved, i0, i1, j0, j1, k0, k1):
            continue
        carve_all = False
        if zmin > 1e-6:
            pu0 = int(np.floor(umin + 0.5)) - 1
            pu1 = int(np.floor(umax + 0.5)) + 1
            pv0 = int(np.floor(vmin + 0.5)) - 1
            pv1 = int(np.floor(vmax + 0.5)) + 1
            if pu1 < 0 or pv1 < 0 or pu0 >= width or pv0 >= height:
                continue  # outside the image
            inside = pu0 >= 0 and pv0 >= 0 and pu1 < width and pv1 < height
            cmin, dmax = 1e30, 0.0
            for pv in range(max(pv0, 0), min(pv1, height - 1) + 1):
                for pu in range(max(pu0, 0), min(pu1, width - 1) + 1):
                    cmin = min(cmin, carve[pv, pu])
                    if labels[pv, pu] != 0:
                        dmax = max(dmax, depth[pv, pu])
            if dmax < zmin - trunc:
                continue  # only invalid pixels or surfaces in front of the block
            carve_all = inside and cmin - zmax > trunc
        count = 0
        if carve_all:
            for i in range(i0, i1):
                for j in range(j0, j1):
                    for k in range(k0, k1):
                        w = weight[i, j, k]
                        new_w = w + 1.0
                        tsdf[i, j, k] = (tsdf[i, j, k] * w + trunc) / new_w
                        weight[i, j, k] = min(new_w, max_weight)
                        carved[i, j, k] = 1
            updated[b] = (i1 - i0) * (j1 - j0) * (k1 - k0)
            continue
        for i in range(i0, i1):
            px = origin[0] + i * voxel_size
            for j in range(j0, j1):
                py = origin[1] + j * voxel_size
                for k in range(k0, k1):
                    pz = origin[2] + k * voxel_size
                    z = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz + t[2]
                    if z <= 1e-6:
                        continue
                    x = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz + t[0]
                    y = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz + t[1]
                    uf = fx * x / z + cx
                    vf = fy * y / z + cy
                    if uf < -0.5 or vf < -0.5 or uf >= width - 0.5 or vf >= height - 0.5:
                        continue
                    u = int(uf + 0.5)
                    v = int(vf + 0.5)
                    label = labels[v, u]
                    if label == 0:
                        continue
                    sdf = depth[v, u] - z
                    if sdf < -trunc:
                        continue  # hidden behind what the pixel sees
                    if sdf > trunc:
                        if carve[v, u] - z > trunc:
                            carved[i, j, k] = 1
                        elif label != 2:
                            continue  # maybe the object, next to its silhouette
                        value, fuse_color = trunc, False
                    elif label == 2:
                        value, fuse_color = sdf, use_color
                    else:
                        continue  # near a surface that is not the object's
                    _update_voxel(
                        tsdf, weight, color, i, j, k, value, max_weight, rgb, v, u, fuse_color
                    )
                    count += 1
        updated[b] = count
    return updated.sum()
