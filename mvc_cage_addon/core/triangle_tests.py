# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Triangle-mesh measurements the cage generator needs: triangle-pair intersections,
point-to-surface distances and enclosed volumes (numpy only, bounded memory).
"""

from __future__ import annotations

import numpy as np

from .geometry import closest_point_on_triangle

__all__ = ["segments_cross_triangles", "intersecting_pairs", "surface_distances",
           "enclosed_volume", "cross"]

# Pairs of triangles tested per chunk (each pair costs a few hundred bytes of temporaries).
_PAIRS_PER_CHUNK = 200_000


def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Cross products of (..., 3) arrays (np.cross's axis handling costs more than the product
    for the small arrays of the cage generator's inner loops)."""
    u0, u1, u2 = u[..., 0], u[..., 1], u[..., 2]
    v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0], axis=-1)


def segments_cross_triangles(start: np.ndarray, end: np.ndarray, a: np.ndarray, b: np.ndarray,
                             c: np.ndarray, tolerance: float = 1e-12) -> np.ndarray:
    """Whether each segment start-end crosses (or touches) its triangle abc.

    All arguments (K,3) float64, one segment per triangle.  Returns (K,) bool.  A segment in the
    triangle's plane counts as not crossing (the edge-against-triangle tests of the other
    triangle of a pair catch coplanar overlaps only partly: see intersecting_pairs).
    """
    direction = end - start
    edge1 = b - a
    edge2 = c - a
    p = cross(direction, edge2)
    determinant = np.einsum("ij,ij->i", edge1, p)
    scale = (np.linalg.norm(edge1, axis=1) * np.linalg.norm(edge2, axis=1)
             * np.linalg.norm(direction, axis=1))
    usable = np.abs(determinant) > 1e-12 * np.maximum(scale, 1e-300)
    inverse = np.where(usable, 1.0 / np.where(usable, determinant, 1.0), 0.0)
    s = start - a
    u = np.einsum("ij,ij->i", s, p) * inverse
    q = cross(s, edge1)
    v = np.einsum("ij,ij->i", direction, q) * inverse
    t = np.einsum("ij,ij->i", edge2, q) * inverse
    return (usable & (u >= -tolerance) & (v >= -tolerance) & (u + v <= 1 + tolerance)
            & (t >= -tolerance) & (t <= 1 + tolerance))


def _pairs_intersect(vertices: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """For triangle index rows first (K,3) and second (K,3): whether each pair intersects away
    from the vertices they share.  Pairs sharing an edge are never flagged (a fold there shows
    as a flipped normal instead); pairs sharing one vertex test only the edges opposite it."""
    shared = (first[:, :, None] == second[:, None, :])
    shared_count = shared.any(axis=2).sum(axis=1)
    result = np.zeros(len(first), dtype=bool)
    # Disjoint pairs: any of the six edges against the other triangle.
    disjoint = np.flatnonzero(shared_count == 0)
    if len(disjoint):
        f, s = first[disjoint], second[disjoint]
        hit = np.zeros(len(disjoint), dtype=bool)
        for (mine, other) in ((f, s), (s, f)):
            a, b, c = (vertices[other[:, k]] for k in range(3))
            for j in range(3):
                hit |= segments_cross_triangles(vertices[mine[:, j]],
                                                vertices[mine[:, (j + 1) % 3]], a, b, c)
        result[disjoint] = hit
    # One shared vertex: the edge opposite it in each triangle against the other one.  The
    # tolerance is negative so that the shared vertex itself does not count.
    single = np.flatnonzero(shared_count == 1)
    if len(single):
        f, s = first[single], second[single]
        position_in_first = shared[single].any(axis=2).argmax(axis=1)
        position_in_second = shared[single].any(axis=1).argmax(axis=1)
        rows = np.arange(len(single))
        hit = np.zeros(len(single), dtype=bool)
        for (mine, other, corner) in ((f, s, position_in_first), (s, f, position_in_second)):
            a, b, c = (vertices[other[:, k]] for k in range(3))
            start = vertices[mine[rows, (corner + 1) % 3]]
            end = vertices[mine[rows, (corner + 2) % 3]]
            hit |= segments_cross_triangles(start, end, a, b, c, tolerance=-1e-12)
        result[single] = hit
    return result


def intersecting_pairs(vertices: np.ndarray, triangles: np.ndarray,
                       candidates: np.ndarray | None = None) -> np.ndarray:
    """Pairs of triangles of a mesh that intersect each other (self-intersections).

    vertices : (V,3) float64; triangles : (F,3) int.  candidates : (F,) bool, test only pairs
    with at least one candidate triangle (default all).  Returns (K,2) int64 triangle indices,
    i < j.  Pairs are culled by their bounding boxes first, in chunks.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    corners = vertices[triangles]
    low, high = corners.min(axis=1), corners.max(axis=1)
    count = len(triangles)
    rows = np.arange(count) if candidates is None else np.flatnonzero(candidates)
    if count == 0 or len(rows) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    # A uniform grid of cells about the size of the triangles: each triangle is listed in the
    # cells its box overlaps, and two triangles are paired in the first cell both boxes share
    # (so each pair once, without sorting the pairs).
    extent = (high - low).max(axis=1)
    size = max(float(np.quantile(extent, 0.75)), 1e-300)
    span = float((high.max(axis=0) - low.min(axis=0)).max())
    size = max(size, span / 256)
    while True:
        cell_low = np.floor((low - low.min(axis=0)) / size).astype(np.int64)
        cell_high = np.floor((high - low.min(axis=0)) / size).astype(np.int64)
        cells_per = (cell_high - cell_low + 1).prod(axis=1)
        if cells_per.sum() <= 8 * count + 65536:
            break
        size *= 2  # a few large triangles would be listed in too many cells
    shape = cell_high.max(axis=0) + 1
    # Every (cell, triangle) entry, sorted by cell.
    entry_triangle = np.repeat(np.arange(count), cells_per)
    local = np.arange(int(cells_per.sum())) - np.repeat(np.cumsum(cells_per) - cells_per,
                                                         cells_per)
    widths = cell_high - cell_low + 1
    offset = np.stack([local // (widths[entry_triangle, 1] * widths[entry_triangle, 2]),
                       (local // widths[entry_triangle, 2]) % widths[entry_triangle, 1],
                       local % widths[entry_triangle, 2]], axis=1)
    entry_cell = cell_low[entry_triangle] + offset
    entry_key = (entry_cell[:, 0] * shape[1] + entry_cell[:, 1]) * shape[2] + entry_cell[:, 2]
    order = np.argsort(entry_key, kind="stable")
    sorted_key, sorted_triangle = entry_key[order], entry_triangle[order]
    is_candidate = np.zeros(count, dtype=bool)
    is_candidate[rows] = True
    mine = np.flatnonzero(is_candidate[entry_triangle])
    first = np.searchsorted(sorted_key, entry_key[mine], side="left")
    last = np.searchsorted(sorted_key, entry_key[mine], side="right")
    counts = last - first
    found = []
    chunk_start = 0
    while chunk_start < len(mine):
        # As many entries as keep the pairs of one chunk under _PAIRS_PER_CHUNK.
        total = np.cumsum(counts[chunk_start:])
        chunk_end = chunk_start + max(1, int(np.searchsorted(total, _PAIRS_PER_CHUNK)))
        part = slice(chunk_start, chunk_end)
        chunk_start = chunk_end
        n = counts[part]
        if n.sum() == 0:
            continue
        here = np.repeat(mine[part], n)
        i = entry_triangle[here]
        j = sorted_triangle[np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
                            + np.repeat(first[part], n)]
        # Once per pair: i < j when both are candidates, and in the first shared cell only.
        keep = (i != j) & ((i < j) | ~is_candidate[j])
        keep &= (entry_cell[here] == np.maximum(cell_low[i], cell_low[j])).all(axis=1)
        i, j = i[keep], j[keep]
        keep = ((low[i] <= high[j]) & (high[i] >= low[j])).all(axis=1)
        i, j = i[keep], j[keep]
        if len(i) == 0:
            continue
        hit = _pairs_intersect(vertices, triangles[i], triangles[j])
        found.append(np.stack([np.minimum(i[hit], j[hit]), np.maximum(i[hit], j[hit])], axis=1))
    if not found:
        return np.zeros((0, 2), dtype=np.int64)
    pairs = np.concatenate(found)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def surface_distances(vertices: np.ndarray, triangles: np.ndarray, points: np.ndarray,
                      below: float | None = None, max_pairs: int = 2_000_000) -> np.ndarray:
    """Distance from each point to the nearest triangle (unsigned), in chunks of points.

    vertices : (V,3); triangles : (F,3); points : (N,3).  below : when given, distances at or
    above it are only known to be >= below (returned as below): a triangle whose plane is at
    least that far is skipped, which makes the test of a clearance cheap.  Returns (N,) float64.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    points = np.asarray(points, dtype=np.float64)
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    normals = cross(b - a, c - a)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    offsets = np.einsum("ij,ij->i", normals, a)
    result = np.full(len(points), np.inf if below is None else float(below))
    chunk = max(1, max_pairs // max(len(triangles), 1))
    for start in range(0, len(points), chunk):
        x = points[start:start + chunk]
        if below is None:
            i, j = np.indices((len(x), len(triangles))).reshape(2, -1)
        else:
            height = np.abs(x @ normals.T - offsets)
            i, j = np.nonzero(height < below)
        if len(i) == 0:
            continue
        distance, _ = closest_point_on_triangle(x[i], a[j], b[j], c[j])
        nearest = result[start:start + chunk]
        np.minimum.at(nearest, i, distance)
    return result


def enclosed_volume(vertices: np.ndarray, triangles: np.ndarray) -> float:
    """Signed volume enclosed by a closed triangle mesh (positive when outward oriented), by the
    divergence theorem about the vertices' centre.  vertices (V,3), triangles (F,3)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    if len(triangles) == 0:
        return 0.0
    centre = vertices.mean(axis=0)
    a, b, c = (vertices[np.asarray(triangles)[:, k]] - centre for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)
