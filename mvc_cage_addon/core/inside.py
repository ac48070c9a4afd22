# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Robust inside/outside test of points against a closed triangle cage.

A point outside the cage's bounding box is outside.  Every other point casts three rays in fixed
generic directions and counts the triangles each ray crosses (parity).  The crossing test uses
one side value per undirected edge, shared by the two triangles of that edge, so a ray passing
through an edge or a vertex is still counted consistently (it is credited to exactly one of the
triangles around it).  Points whose three rays disagree (a ray grazing a silhouette within
round-off) get the generalised winding number (solid angles, van Oosterom and Strackee) instead.
Which side of a triangle's plane the point lies on is decided exactly (rational arithmetic) when
float64 cannot tell, so points within round-off of the surface (beside slivers too) are right.

Everything the rays need is linear in the point, so a chunk of points costs three matrix
products and a few boolean operations per (point, triangle) pair.

Example (a unit tetrahedron; the last point is outside its bounding box):

    >>> import numpy as np
    >>> from mvc_cage_addon.core.inside import points_inside
    >>> vertices = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> triangles = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> points_inside(vertices, triangles, [[0.1, 0.2, 0.3], [0.5, 0.5, 0.5], [2, 2, 2]]).tolist()
    [True, False, False]
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

__all__ = ["points_inside", "winding_numbers"]

#: Bound in bytes for the temporaries of one call (chunks of points).  Chunks this small keep the
#: boolean temporaries in cache.
DEFAULT_MAX_MEMORY = 16 * 2**20

# Three fixed unit directions, generic for axis-aligned cages (no coordinate is a simple ratio of
# another) and far from one another.
_DIRECTIONS = np.array([
    [0.5406, 0.3144, 0.7804],
    [-0.6873, 0.6419, 0.3400],
    [0.1947, -0.8231, 0.5334],
])
_DIRECTIONS /= np.linalg.norm(_DIRECTIONS, axis=1, keepdims=True)

# Bytes per (point, triangle) pair per chunk: the (E,P) side values (E = 3F/2 for a closed cage),
# the (F,P) heights and about six (F,P) boolean temporaries.
_BYTES_PER_PAIR = 8 * 3 // 2 + 8 + 8


def _edges(triangles: np.ndarray):
    """Undirected edges (E,2), and per triangle the edge index (F,3) of edge j = (t[j+1], t[j+2])
    and whether the triangle runs it against the stored direction (F,3) bool."""
    directed = np.stack([triangles[:, [1, 2]], triangles[:, [2, 0]], triangles[:, [0, 1]]], axis=1)
    low = directed.min(axis=2)
    high = directed.max(axis=2)
    keys = low.astype(np.int64) * (int(triangles.max()) + 1) + high
    unique, index = np.unique(keys.ravel(), return_inverse=True)
    size = int(triangles.max()) + 1
    edges = np.stack([unique // size, unique % size], axis=1)
    return edges, index.reshape(-1, 3), directed[:, :, 0] != low


def _exact_height_signs(vertices, triangles, points) -> np.ndarray:
    """Exact signs (K,) of n . (p0 - x) for triangles (K,3) and points (K,3), n = (p1 - p0) x
    (p2 - p0): rational arithmetic on the float64 inputs."""
    signs = np.empty(len(points), dtype=np.int8)
    for k, (triangle, x) in enumerate(zip(triangles, points)):
        p0, p1, p2 = ([Fraction(float(c)) for c in vertices[i]] for i in triangle)
        a = [p1[i] - p0[i] for i in range(3)]
        b = [p2[i] - p0[i] for i in range(3)]
        u = [p0[i] - Fraction(float(x[i])) for i in range(3)]
        value = ((a[1] * b[2] - a[2] * b[1]) * u[0] + (a[2] * b[0] - a[0] * b[2]) * u[1]
                 + (a[0] * b[1] - a[1] * b[0]) * u[2])
        signs[k] = (value > 0) - (value < 0)
    return signs


def winding_numbers(vertices: np.ndarray, triangles: np.ndarray, points: np.ndarray,
                    chunk: int = 256) -> np.ndarray:
    """Generalised winding numbers (N,) of points (N,3): +-1 inside a closed cage, 0 outside.

    Solid angle of each triangle by van Oosterom and Strackee's formula,
    tan(omega / 2) = u0 . (u1 x u2) / (r0 r1 r2 + (u0 . u1) r2 + (u1 . u2) r0 + (u2 . u0) r1),
    with u_k = p_k - x.  Exact up to round-off but slow (arctan2 per pair): points_inside
    uses it only where its rays disagree.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    points = np.asarray(points, dtype=np.float64)
    result = np.empty(len(points))
    corners = [vertices[triangles[:, k]] for k in range(3)]
    for start in range(0, len(points), chunk):
        x = points[start:start + chunk, None, :]
        u0, u1, u2 = (c[None] - x for c in corners)
        r0, r1, r2 = (np.sqrt((u * u).sum(axis=2)) for u in (u0, u1, u2))
        numerator = (u0 * np.cross(u1, u2)).sum(axis=2)
        denominator = (r0 * r1 * r2 + (u0 * u1).sum(axis=2) * r2 + (u1 * u2).sum(axis=2) * r0
                       + (u2 * u0).sum(axis=2) * r1)
        result[start:start + chunk] = np.arctan2(numerator, denominator).sum(axis=1)
    return result / (2.0 * np.pi)


def points_inside(vertices: np.ndarray, triangles: np.ndarray, points: np.ndarray,
                  *, max_memory: int = DEFAULT_MAX_MEMORY) -> np.ndarray:
    """Which points lie inside a closed triangle cage (either orientation).

    vertices : (V,3) float64; triangles : (F,3) int, a closed surface; points : (N,3) float64.
    Returns (N,) bool.  Points within round-off of the surface may go either way.
    max_memory : bound in bytes for the temporaries.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    points = np.asarray(points, dtype=np.float64)
    inside = np.zeros(len(points), dtype=bool)
    if len(points) == 0 or len(triangles) == 0:
        return inside
    used = vertices[np.unique(triangles)]
    low, high = used.min(axis=0), used.max(axis=0)
    candidates = np.flatnonzero(((points >= low) & (points <= high)).all(axis=1))
    if len(candidates) == 0:
        return inside

    # Coordinates about the box centre: the linear forms below then lose only eps times the
    # cage's size, not times its distance from the origin.
    centre = 0.5 * (low + high)
    p = vertices - centre
    edges, triangle_edges, against = _edges(triangles)
    a, b = p[edges[:, 0]], p[edges[:, 1]]
    p0 = p[triangles[:, 0]]
    normals = np.cross(p[triangles[:, 1]] - p0, p[triangles[:, 2]] - p0)  # (F,3)
    height_constant = (normals * p0).sum(axis=1)
    # The ray x + t d crosses triangle T iff the projection of x along d lies inside T's
    # projection (the three edge sides agree, after undoing the direction each triangle runs its
    # edges in) and T lies ahead: sign(n . (p0 - x)) = sign(n . d).
    e0, e1, e2 = triangle_edges.T
    flip01 = (against[:, 0] ^ against[:, 1])[:, None]
    flip12 = (against[:, 1] ^ against[:, 2])[:, None]
    per_direction = []
    for d in _DIRECTIONS:
        side_normals = np.cross(d, b - a)  # (E,3): side of x = sign(side_normal . (x - a))
        side_constants = (side_normals * a).sum(axis=1)
        behind = ((normals @ d) <= 0.0)[:, None]
        per_direction.append((side_normals, side_constants, behind))

    # Round-off bound of a height n . x - n . p0 (centred): n loses about eps |e1| |e2| per
    # component and the dot products eps |n| (|x| + |p0|); |x| is at most the box's half diagonal.
    # Within the bound (a point within round-off of a triangle's plane, e.g. beside a sliver) the
    # sign is recomputed exactly.
    edge_products = (np.linalg.norm(p[triangles[:, 1]] - p0, axis=1)
                     * np.linalg.norm(p[triangles[:, 2]] - p0, axis=1))
    height_bound = (64 * np.finfo(float).eps * edge_products
                    * (np.linalg.norm(p0, axis=1) + 0.5 * np.linalg.norm(high - low)))[:, None]

    chunk = max(1, int(max_memory // (_BYTES_PER_PAIR * len(triangles))))
    votes = np.zeros(len(candidates), dtype=np.int8)
    for start in range(0, len(candidates), chunk):
        rows = candidates[start:start + chunk]
        x = points[rows] - centre  # (P,3)
        heights = normals @ x.T  # (F,P): n . (x - p0) once height_constant is taken off
        heights -= height_constant[:, None]
        positive_height = heights < 0.0  # n . (p0 - x) > 0
        in_plane = None
        unsure = np.abs(heights) < height_bound
        if unsure.any():
            triangle_index, point_index = np.nonzero(unsure)
            signs = _exact_height_signs(vertices, triangles[triangle_index],
                                        points[rows[point_index]])
            positive_height[triangle_index, point_index] = signs > 0
            if (signs == 0).any():  # x in the plane: the ray cannot cross that triangle
                in_plane = np.zeros_like(unsure)
                in_plane[triangle_index[signs == 0], point_index[signs == 0]] = True
        count = votes[start:start + chunk]
        for side_normals, side_constants, behind in per_direction:
            side = side_normals @ x.T  # (E,P)
            side = side > side_constants[:, None]
            s0, s1, s2 = side[e0], side[e1], side[e2]
            crossed = np.equal(s0 ^ s1, flip01, out=s0)
            crossed &= np.equal(s1 ^ s2, flip12, out=s1)
            crossed &= positive_height ^ behind
            if in_plane is not None:
                crossed &= ~in_plane
            count += (np.count_nonzero(crossed, axis=0) & 1).astype(np.int8)
    inside[candidates] = votes >= 2
    # Rays that disagree graze an edge or vertex within round-off: decide by the winding number.
    split = np.flatnonzero((votes == 1) | (votes == 2))
    if len(split):
        winding = winding_numbers(vertices, triangles, points[candidates[split]])
        inside[candidates[split]] = np.abs(winding) > 0.5
    return inside
