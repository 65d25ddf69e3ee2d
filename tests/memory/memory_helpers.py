"""Test objects and tools shared by the memory tests."""

import hashlib
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np

from lifelong_manip.tsdf import TSDFConfig, TSDFVolume

D = 8  # feature dimension of the test objects


def make_volume(seed=0, observed_slices=10):
    """A 10 x 10 x 10 volume of 2 mm voxels holding a sphere; the first slices along x observed."""
    volume = TSDFVolume.from_bounds(np.zeros(3), np.full(3, 0.02), TSDFConfig(voxel_size=0.002))
    grid = np.stack(np.meshgrid(*(np.arange(10),) * 3, indexing="ij"), axis=-1)
    centre = volume.origin + 0.002 * grid
    radius = 0.005 + 0.0002 * seed
    d = np.linalg.norm(centre - 0.01, axis=-1) - radius
    volume.tsdf[:] = np.clip(d, -volume.truncation, volume.truncation)
    volume.weight[:observed_slices] = 1.0 + seed
    volume.color[...] = (seed * 40) % 256
    volume.carved[volume.tsdf > 0] = 1
    return volume


def make_arrays(seed=0, n=40, k=5, d=D):
    rng = np.random.default_rng(seed)
    return rng.random((n, d), dtype=np.float32), rng.random((k, d), dtype=np.float32)


def same_volume(a, b):
    return (
        all(np.array_equal(getattr(a, n), getattr(b, n)) for n in ("tsdf", "weight", "color"))
        and np.array_equal(a.carved, b.carved)
        and np.array_equal(a.origin, b.origin)
        and a.config == b.config
    )


def snapshot(root):
    """Every file's SHA-256 (but the index) and every index row."""
    root = Path(root)
    files = {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != "index.sqlite"
    }
    conn = sqlite3.connect(root / "index.sqlite")
    rows = {
        t: sorted(conn.execute(f"SELECT * FROM {t}").fetchall())
        for t in ("meta", "objects", "files")
    }
    conn.close()
    return files, rows


def run_child(code, *args, env=None, timeout=60):
    """Run ``python -c code args...`` with the test environment."""
    full_env = dict(os.environ)
    full_env.update(env or {})
    return subprocess.run(
        [sys.executable, "-c", code, *map(str, args)],
        env=full_env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
