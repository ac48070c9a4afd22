# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Test cages: convex, non-convex, jittered sphere, a voxel character, and the Ju 2005 cages."""

from pathlib import Path

import numpy as np

# The Ju, Schaefer, Warren 2005 models and cages (BSD 2-Clause, see data/ju2005/README.md).
DATA = Path(__file__).resolve().parent / "data" / "ju2005"

# Corners of the unit cube's faces, by outward axis direction, counter-clockwise seen from outside.
_FACE_QUADS = {
    (-1, 0): [(0, 0, 0), (0, 0, 1), (0, 1, 1), (0, 1, 0)],
    (1, 0): [(1, 0, 0), (1, 1, 0), (1, 1, 1), (1, 0, 1)],
    (-1, 1): [(0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1)],
    (1, 1): [(0, 1, 0), (0, 1, 1), (1, 1, 1), (1, 1, 0)],
    (-1, 2): [(0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 0, 0)],
    (1, 2): [(0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)],
}


def voxel_cage(cells) -> tuple[np.ndarray, np.ndarray]:
    """Closed outward-oriented triangle mesh bounding a union of unit voxels.

    cells : iterable of integer (i, j, k).  Returns V (n,3) float, F (m,3) int.
    """
    cells = {tuple(c) for c in cells}
    index: dict = {}
    triangles = []
    for cell in sorted(cells):
        for (sign, axis), quad in _FACE_QUADS.items():
            neighbour = list(cell)
            neighbour[axis] += sign
            if tuple(neighbour) in cells:
                continue
            ids = []
            for corner in quad:
                key = tuple(c + o for c, o in zip(cell, corner))
                ids.append(index.setdefault(key, len(index)))
            triangles += [(ids[0], ids[1], ids[2]), (ids[0], ids[2], ids[3])]
    vertices = np.array(sorted(index, key=index.get), dtype=float)
    return vertices, np.array(triangles)


def cube() -> tuple[np.ndarray, np.ndarray]:
    return voxel_cage([(0, 0, 0)])


def l_shape() -> tuple[np.ndarray, np.ndarray]:
    """Non-convex: support planes of the inner faces cross the interior."""
    return voxel_cage([(0, 0, 0), (1, 0, 0), (0, 1, 0)])


def character() -> tuple[np.ndarray, np.ndarray]:
    """A blocky biped: legs, torso, arms and head, lightly jittered (seeded)."""
    cells = [(0, 0, 0), (2, 0, 0), (0, 0, 1), (2, 0, 1)]  # legs
    cells += [(x, 0, z) for x in range(3) for z in (2, 3)]  # torso
    cells += [(-1, 0, 3), (-2, 0, 3), (3, 0, 3), (4, 0, 3)]  # arms
    cells += [(1, 0, 4)]  # head
    vertices, triangles = voxel_cage(cells)
    rng = np.random.default_rng(7)
    return vertices + rng.uniform(-0.05, 0.05, vertices.shape), triangles


def icosphere(subdivisions: int = 1) -> tuple[np.ndarray, np.ndarray]:
    t = (1 + 5**0.5) / 2
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t),
         (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
         (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
         (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    vertices = [np.array(p, float) / np.linalg.norm(p) for p in v]
    faces = f
    for _ in range(subdivisions):
        cache: dict = {}

        def midpoint(i, j, cache=cache):
            key = (min(i, j), max(i, j))
            if key not in cache:
                p = vertices[i] + vertices[j]
                vertices.append(p / np.linalg.norm(p))
                cache[key] = len(vertices) - 1
            return cache[key]

        new_faces = []
        for a, b, c in faces:
            ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
            new_faces += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new_faces
    return np.array(vertices), np.array(faces)


def jittered_sphere() -> tuple[np.ndarray, np.ndarray]:
    vertices, triangles = icosphere(1)
    rng = np.random.default_rng(3)
    return vertices * rng.uniform(0.8, 1.2, (len(vertices), 1)), triangles


def tiny_top_frustum(top: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """A square frustum whose top face has half-size `top`: from its lower half, the top's edges
    subtend angles below 1e-3 (the scalar order-1 path's eq1 series branch)."""
    bottom = [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)]
    upper = [(x * top, y * top, 1.0) for x, y, _ in bottom]
    vertices = np.array(bottom + upper, dtype=float)
    triangles = np.array([(0, 2, 1), (0, 3, 2), (4, 5, 6), (4, 6, 7)]
                         + [t for k in range(4) for t in ((k, (k + 1) % 4, 4 + (k + 1) % 4),
                                                          (k, 4 + (k + 1) % 4, 4 + k))])
    return vertices, triangles


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n,3) and triangles (m,3) of a triangle-only Wavefront OBJ file."""
    vertices, faces = [], []
    with open(path) as handle:
        for line in handle:
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "v":
                vertices.append([float(x) for x in parts[1:4]])
            elif parts[0] == "f":
                faces.append([int(x.split("/")[0]) - 1 for x in parts[1:4]])
    return np.array(vertices), np.array(faces)


def ju_cage(name: str) -> tuple[np.ndarray, np.ndarray]:
    """'horse' or 'armadillo' rest cage from tests/data/ju2005."""
    file = {"horse": "horse/bounding_meshb.obj", "armadillo": "armadillo/bounding_mesh.obj"}[name]
    return read_obj(DATA / file)


#: The core tests' cage catalogue: name -> function returning (vertices (n,3) float, triangles
#: (m,3) int).  The Ju cages need the data at DATA (conftest.cage_params marks them).
CATALOGUE = {
    "cube": cube,
    "l_shape": l_shape,
    "jittered_sphere": jittered_sphere,
    "character": character,
    "tiny_top_frustum": tiny_top_frustum,
    "horse": lambda: ju_cage("horse"),
    "armadillo": lambda: ju_cage("armadillo"),
}
