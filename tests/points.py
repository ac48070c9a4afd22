# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Test points of every kind relative to a cage, built deterministically (seeded)."""

import numpy as np


def winding_number(vertices, triangles, points):
    """Generalised winding number (1 inside, 0 outside) of points (N,3)."""
    a = vertices[triangles[:, 0]][None] - points[:, None]
    b = vertices[triangles[:, 1]][None] - points[:, None]
    c = vertices[triangles[:, 2]][None] - points[:, None]
    la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
    numerator = np.einsum("nfi,nfi->nf", a, np.cross(b, c))
    denominator = (la * lb * lc + np.einsum("nfi,nfi->nf", a, b) * lc
                   + np.einsum("nfi,nfi->nf", b, c) * la + np.einsum("nfi,nfi->nf", c, a) * lb)
    return 2 * np.arctan2(numerator, denominator).sum(axis=1) / (4 * np.pi)


def interior_points(vertices, triangles, count, rng):
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    found = []
    while sum(len(f) for f in found) < count:
        candidates = rng.uniform(low, high, (4 * count, 3))
        found.append(candidates[winding_number(vertices, triangles, candidates) > 0.5])
    return np.concatenate(found)[:count]


def _normals(vertices, triangles):
    n = np.cross(vertices[triangles[:, 1]] - vertices[triangles[:, 0]],
                 vertices[triangles[:, 2]] - vertices[triangles[:, 0]])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def near_face(vertices, triangles, distance, rng, count=1):
    """Points at `distance` (relative to the cage diagonal) inside from random faces."""
    size = np.linalg.norm(vertices.max(0) - vertices.min(0))
    normals = _normals(vertices, triangles)
    faces = rng.choice(len(triangles), count, replace=False)
    bary = rng.dirichlet([3, 3, 3], count)
    base = np.einsum("nk,nki->ni", bary, vertices[triangles[faces]])
    return base - distance * size * normals[faces]


def _on_edges(vertices, triangles, rng, count):
    """For the first edge of each of count random faces: (a point 0.3 to 0.7 along the edge,
    the unit mean outward normal of the edge's two faces), drawn one edge at a time (the caller
    may draw from rng between them)."""
    normals = _normals(vertices, triangles)
    for f in rng.choice(len(triangles), count, replace=False):
        i, j = triangles[f, 0], triangles[f, 1]
        other = [g for g in range(len(triangles)) if g != f and {i, j} <= set(triangles[g])][0]
        normal = normals[f] + normals[other]
        normal /= np.linalg.norm(normal)
        t = rng.uniform(0.3, 0.7)
        yield (1 - t) * vertices[i] + t * vertices[j], normal


def near_edge(vertices, triangles, distance, rng, count=1):
    size = np.linalg.norm(vertices.max(0) - vertices.min(0))
    return np.array([point - distance * size * normal
                     for point, normal in _on_edges(vertices, triangles, rng, count)])


def beside_edge(vertices, triangles, distance, rng, count=1):
    """Points beside random edges: a point of the edge (0.3 to 0.7 along it) moved by `distance`
    (relative to the cage diagonal) along the mean normal of its two faces, either way."""
    size = np.linalg.norm(vertices.max(0) - vertices.min(0))
    result = []
    for point, normal in _on_edges(vertices, triangles, rng, count):
        side = rng.choice([-1.0, 1.0])
        result.append(point + side * distance * size * normal)
    return np.array(result)


def near_vertex(vertices, triangles, distance, rng, count=1):
    size = np.linalg.norm(vertices.max(0) - vertices.min(0))
    normals = _normals(vertices, triangles)
    result = []
    for v in rng.choice(len(vertices), count, replace=False):
        inward = -normals[(triangles == v).any(axis=1)].sum(axis=0)
        inward /= np.linalg.norm(inward)
        result.append(vertices[v] + distance * size * inward)
    return np.array(result)


def far_outside(vertices, count, rng, factor=5.0):
    centre = vertices.mean(axis=0)
    size = np.linalg.norm(vertices.max(0) - vertices.min(0))
    directions = rng.normal(size=(count, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return centre + factor * size * directions


def support_plane_points(vertices, triangles, offsets, rng, inside=True, count=1, tries=2000):
    """Points in (offset 0) or beside the support plane of a triangle but not on the triangle.

    Returns (len(offsets)*count, 3): for each chosen (triangle, in-plane point) the point moved by
    each offset (relative to the cage diagonal) along the triangle's normal.  inside selects
    points inside or outside the cage.
    """
    size = np.linalg.norm(vertices.max(0) - vertices.min(0))
    normals = _normals(vertices, triangles)
    centre = vertices.mean(axis=0)
    result = []
    for _ in range(tries):
        f = rng.integers(len(triangles))
        p = vertices[triangles[f]]
        # A point in the plane, outside the triangle: an affine combination with a negative weight.
        bary = rng.uniform(-1.5, 1.5, 3)
        bary[rng.integers(3)] = -abs(bary[0]) - 0.2
        bary /= bary.sum()
        base = bary @ p
        if np.abs(bary).max() > 6:
            continue
        if not inside:
            base = base + (base - centre) * rng.uniform(0.1, 0.5)
            base -= np.dot(base - p[0], normals[f]) * normals[f]
        candidates = np.array([base + o * size * normals[f] for o in offsets])
        wn = winding_number(vertices, triangles, candidates)
        if np.all(wn > 0.99) if inside else np.all(wn < 0.01):
            result.extend(candidates)
            if len(result) >= count * len(offsets):
                return np.array(result)
    raise RuntimeError("no support-plane points found")


def spread_pins(vertices, count):
    """(count,) indices of vertices (V,3) far apart (greedy farthest point, from vertex 0), so
    that pins placed there are not coplanar."""
    chosen = [0]
    distance = np.linalg.norm(vertices - vertices[0], axis=1)
    for _ in range(count - 1):
        chosen.append(int(distance.argmax()))
        distance = np.minimum(distance, np.linalg.norm(vertices - vertices[chosen[-1]], axis=1))
    return np.array(chosen)
