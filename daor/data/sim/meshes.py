"""The simulator's meshes: pybullet_data's named meshes and blobs, read from OBJ files,
decimated to what shows at 64×64, centred and scaled to a bounding-sphere radius of 1, and
where a mark sits on each."""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

import numpy as np

from daor.common.errors import InputError
from daor.data.sim.scene import MARK_SPOTS, NAMED_MESHES, NUM_BLOBS

#: The one line a user without the simulator's extra sees.
NO_PYBULLET = 'the simulator needs pybullet: pip install "daor[sim]"'


def require_pybullet():
    """The pybullet module; without it, an InputError that names the extra to install (the
    core of daor installs without pybullet, which compiles from source on most Pythons)."""
    try:
        with _banner_silenced():
            import pybullet
        import pybullet_data  # noqa: F401  (the meshes)
    except ModuleNotFoundError:
        raise InputError(NO_PYBULLET) from None
    return pybullet


@contextmanager
def _banner_silenced() -> Iterator[None]:
    """pybullet prints its build time from C as it is first imported, in every process;
    the file descriptors of stdout and stderr point at /dev/null meanwhile."""
    if "pybullet" in sys.modules:
        yield
        return
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    quiet = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(quiet, 1)
        os.dup2(quiet, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (quiet, *saved):
            os.close(fd)


def mesh_names() -> list[str]:
    """All mesh names: the named meshes first, then the blobs."""
    return list(NAMED_MESHES) + [f"blob{i:03d}" for i in range(NUM_BLOBS)]


def _mesh_file(name: str) -> tuple[Path, tuple[float, float, float]]:
    require_pybullet()
    import pybullet_data

    root = Path(pybullet_data.getDataPath())
    if name in NAMED_MESHES:
        rel, euler = NAMED_MESHES[name]
        return root / rel, euler
    if name.startswith("blob") and name[4:].isdigit() and int(name[4:]) < NUM_BLOBS:
        i = int(name[4:])
        return root / "random_urdfs" / f"{i:03d}" / f"{i:03d}.obj", (0.0, 0.0, 0.0)
    raise ValueError(f"unknown mesh {name!r}")


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and triangles (M, 3) of a Wavefront .obj; polygons are fanned."""
    vertices, triangles = [], []
    for line in path.read_text(errors="replace").splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            vertices.append([float(x) for x in parts[1:4]])
        elif parts[0] == "f":
            idx = [int(tok.split("/")[0]) for tok in parts[1:]]
            idx = [i - 1 if i > 0 else len(vertices) + i for i in idx]
            triangles.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
    return np.asarray(vertices, dtype=np.float64), np.asarray(triangles, dtype=np.int64)


def _euler_matrix(euler_deg: tuple[float, float, float]) -> np.ndarray:
    """Rotation matrix of XYZ Euler angles (applied x first), degrees."""
    ax, ay, az = np.radians(euler_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(ax), -math.sin(ax)], [0, math.sin(ax), math.cos(ax)]])
    ry = np.array([[math.cos(ay), 0, math.sin(ay)], [0, 1, 0], [-math.sin(ay), 0, math.cos(ay)]])
    rz = np.array([[math.cos(az), -math.sin(az), 0], [math.sin(az), math.cos(az), 0], [0, 0, 1]])
    return rz @ ry @ rx


MAX_TRIANGLES = 1200  # more detail is invisible at 64x64 and slows the renderer


def decimate(vertices: np.ndarray, triangles: np.ndarray,
             max_triangles: int = MAX_TRIANGLES) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: merge vertices on ever coarser grids until few enough triangles."""
    cell = 1.0 / 128
    while len(triangles) > max_triangles:
        keys = np.floor(vertices / cell).astype(np.int64)
        _, cluster, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        cluster = cluster.ravel()
        merged = np.zeros((len(counts), 3))
        np.add.at(merged, cluster, vertices)
        tri = cluster[triangles]
        tri = tri[(tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])]
        vertices, triangles = merged / counts[:, None], np.unique(tri, axis=0)
        cell *= 1.25
    return vertices, triangles


@lru_cache(maxsize=256)
def load_mesh(name: str) -> tuple[np.ndarray, np.ndarray]:
    """Unit mesh of `name`: flat-shaded triangle soup (3M, 3) and its normals (3M, 3).

    Centred on its bounding box, upright, scaled to bounding-sphere radius 1. Each triangle
    gets its own three vertices so its face normal shades it flatly (no textures: the body
    colour comes from the shared palette).
    """
    path, euler = _mesh_file(name)
    vertices, triangles = read_obj(path)
    vertices = vertices @ _euler_matrix(euler).T
    vertices -= (vertices.min(axis=0) + vertices.max(axis=0)) / 2
    vertices /= np.linalg.norm(vertices, axis=1).max()
    vertices, triangles = decimate(vertices, triangles)
    soup = vertices[triangles]  # (M, 3, 3)
    normals = np.cross(soup[:, 1] - soup[:, 0], soup[:, 2] - soup[:, 0])
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    keep = length[:, 0] > 1e-12
    normals = normals[keep] / length[keep]
    soup = soup[keep]
    return soup.reshape(-1, 3), np.repeat(normals, 3, axis=0)


def mark_pose(mesh: str, spot: str) -> tuple[np.ndarray, np.ndarray]:
    """Where a mark of `spot` sits on `mesh`: the surface point and the outward direction."""
    soup, _ = load_mesh(mesh)
    direction = np.asarray(MARK_SPOTS[spot], dtype=np.float64)
    direction /= np.linalg.norm(direction)
    point = soup[np.argmax(soup @ direction)]
    return point, direction
