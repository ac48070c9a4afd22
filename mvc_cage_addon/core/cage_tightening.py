# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Generate Cage's tightening step (cage_generation.py): cage vertices moved inwards one at a
time while every representative point stays inside at the clearance and no triangle crosses
another."""

from __future__ import annotations

import numpy as np

from .geometry import closest_point_on_triangle
from .triangle_tests import cross, intersecting_pairs, surface_distances


def vertex_normals(vertices, triangles) -> np.ndarray:
    face_cross = cross(vertices[triangles[:, 1]] - vertices[triangles[:, 0]],
                          vertices[triangles[:, 2]] - vertices[triangles[:, 0]])
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, triangles[:, k], face_cross)
    return normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)


class Tightener:
    """Moves cage vertices inwards one at a time (mirrored pairs together) while every
    representative stays inside at the clearance and no triangle crosses another."""

    def __init__(self, vertices, triangles, representatives, margin, mirror_of, axis):
        self.vertices = vertices.copy()
        self.triangles = triangles
        # Sorted along x: a box query is a slice, then a filter.
        self.representatives = representatives[np.argsort(representatives[:, 0], kind="stable")]
        self.sorted_x = self.representatives[:, 0].copy()
        # A lower bound of each representative's distance to the surface.
        self.lower = surface_distances(self.vertices, triangles, self.representatives,
                                       below=0.05)
        self.margin = margin
        self.mirror_of = mirror_of
        self.axis = axis
        self.vertex_faces = [[] for _ in range(len(vertices))]
        for f, face in enumerate(triangles.tolist()):
            for v in face:
                self.vertex_faces[v].append(f)
        self.neighbours = [set() for _ in range(len(vertices))]
        for face in triangles.tolist():
            for j in range(3):
                self.neighbours[face[j]].update((face[(j + 1) % 3], face[(j + 2) % 3]))

    def _allowed(self, moves: dict, step: float) -> bool:
        """Whether moving the vertices in moves ({index: position}, each by step) keeps every
        representative inside at the clearance and the surface free of self-intersections;
        when it does, the representatives' distance bounds are updated for the move."""
        vertices = self.vertices.copy()
        for v, position in moves.items():
            vertices[v] = position
        faces = sorted({f for v in moves for f in self.vertex_faces[v]})
        old = self.vertices[self.triangles[faces]]
        new = vertices[self.triangles[faces]]
        old_cross = cross(old[:, 1] - old[:, 0], old[:, 2] - old[:, 0])
        new_cross = cross(new[:, 1] - new[:, 0], new[:, 2] - new[:, 0])
        new_area = np.linalg.norm(new_cross, axis=1)
        cosine = (old_cross * new_cross).sum(axis=1) / np.maximum(
            np.linalg.norm(old_cross, axis=1) * new_area, 1e-300)
        if (cosine < 0.3).any() or (new_area < 1e-8).any():
            return False
        # The volume swept by each triangle: the tetrahedron of its old and new moved corner.
        tetrahedra = []
        for f in faces:
            face = self.triangles[f]
            moved = [j for j in range(3) if face[j] in moves]
            if len(moved) != 1:
                return False  # two moved corners (a vertex and its mirror) sweep no tetrahedron
            j = moved[0]
            tetrahedra.append([self.vertices[face[j]], vertices[face[j]],
                               vertices[face[(j + 1) % 3]], vertices[face[(j + 2) % 3]]])
        tetrahedra = np.array(tetrahedra)
        others = np.delete(self.vertices, list(moves), axis=0)
        if in_tetrahedra(others, tetrahedra).any():
            return False
        # Every point of the new triangles and of the swept volume lies within step of the old
        # triangles: only representatives whose distance bound is below step + margin can be
        # affected (the bound is kept at or below each one's distance to the surface).
        low = np.minimum(old.min(axis=(0, 1)), new.min(axis=(0, 1))) - self.margin
        high = np.maximum(old.max(axis=(0, 1)), new.max(axis=(0, 1))) + self.margin
        candidates = np.zeros(len(self.triangles), dtype=bool)
        candidates[faces] = True
        if len(intersecting_pairs(vertices, self.triangles, candidates)):
            return False
        relevant = self._near(low, high, step + self.margin, indices=True)
        near = self.representatives[relevant]
        distance = None
        if len(near):
            if in_tetrahedra(near, tetrahedra).any():
                return False
            # Capped: a distance known only to be above the cap is still a valid lower bound.
            distance = surface_distances(vertices, self.triangles[faces], near,
                                         below=2 * (step + self.margin))
            if (distance < self.margin).any():
                return False
        first, last = np.searchsorted(self.sorted_x, [low[0], high[0]])
        box = first + np.flatnonzero(((self.representatives[first:last, 1:] >= low[1:])
                                      & (self.representatives[first:last, 1:] <= high[1:]))
                                     .all(axis=1))
        self.lower[box] -= step
        if distance is not None:
            self.lower[relevant] = np.minimum(self.lower[relevant] + step, distance)
        return True

    def _near(self, low, high, bound: float, indices: bool = False):
        """The representatives in the box low-high whose distance bound is at most bound (their
        positions (K,3), or their indices)."""
        first, last = np.searchsorted(self.sorted_x, [low[0], high[0]])
        part = self.representatives[first:last]
        keep = first + np.flatnonzero((self.lower[first:last] <= bound)
                                      & (part[:, 1] >= low[1]) & (part[:, 1] <= high[1])
                                      & (part[:, 2] >= low[2]) & (part[:, 2] <= high[2]))
        return keep if indices else self.representatives[keep]

    def _estimated_step(self, v: int, direction: np.ndarray, limit: float) -> float:
        """How far v may move along direction, to first order: a representative at distance d
        from the triangles around v, whose nearest point has barycentric weight w on v, comes
        nearer by at most w times the step (at most limit, v's distance to the nearest
        representative less the margin)."""
        if limit <= 0:
            return 0.0
        faces = self.triangles[self.vertex_faces[v]]
        corners = self.vertices[faces]
        low = corners.min(axis=(0, 1)) - limit - self.margin
        high = corners.max(axis=(0, 1)) + limit + self.margin
        near = self._near(low, high, limit + self.margin)
        if len(near) == 0:
            return limit
        best = np.full(len(near), np.inf)
        weight = np.zeros(len(near))
        reach = limit + self.margin
        for face, (a, b, c) in zip(faces, corners):
            normal = cross(b - a, c - a)
            normal /= max(np.linalg.norm(normal), 1e-300)
            # Only those nearer than reach to the triangle's plane and box can limit the step.
            close = np.flatnonzero((np.abs((near - a) @ normal) < reach)
                                   & ((near >= np.minimum(np.minimum(a, b), c) - reach)
                                      & (near <= np.maximum(np.maximum(a, b), c) + reach))
                                   .all(axis=1))
            count = len(close)
            if count == 0:
                continue
            distance, bary = closest_point_on_triangle(near[close],
                                                       np.broadcast_to(a, (count, 3)),
                                                       np.broadcast_to(b, (count, 3)),
                                                       np.broadcast_to(c, (count, 3)))
            closer = distance < best[close]
            best[close[closer]] = distance[closer]
            weight[close[closer]] = bary[closer, list(face).index(v)]
        allowed = (best - self.margin) / np.maximum(weight, 1e-3)
        return float(min(limit, 0.9 * allowed.min()))

    def _gaps(self) -> np.ndarray:
        """(V,) distance from each cage vertex to its nearest representative, less the margin."""
        nearest = np.full(len(self.vertices), np.inf)
        reps = self.representatives
        for start in range(0, len(reps), 65536):
            chunk = reps[start:start + 65536]
            squared = ((self.vertices ** 2).sum(axis=1)[:, None] - 2 * self.vertices @ chunk.T
                       + (chunk ** 2).sum(axis=1)[None, :])
            nearest = np.minimum(nearest, squared.min(axis=1))
        return np.sqrt(np.maximum(nearest, 0.0)) - self.margin

    def run(self, passes: int, progress) -> None:
        order = [v for v in range(len(self.vertices)) if v <= self.mirror_of[v]]
        active = set(order)
        for sweep in range(passes):
            normals = vertex_normals(self.vertices, self.triangles)
            gaps = self._gaps()
            moved = set()
            for number, v in enumerate(order):
                if v not in active:
                    continue  # it could not move, and nothing around it has moved since
                mirror = int(self.mirror_of[v])
                if mirror != v and mirror in self.neighbours[v]:
                    continue
                direction = -normals[v]
                if mirror == v and self.axis is not None:
                    direction = direction.copy()
                    direction[self.axis] = 0.0
                first = self._estimated_step(v, direction, gaps[v])
                for step in (first, first / 3):
                    if step <= 0.25 * self.margin:
                        break  # not worth the checks: a fraction of the margin
                    position = self.vertices[v] + step * direction
                    moves = {v: position}
                    if mirror != v:
                        mirrored = position.copy()
                        mirrored[self.axis] = -mirrored[self.axis]
                        moves[mirror] = mirrored
                    if self._allowed(moves, step):
                        for w, p in moves.items():
                            self.vertices[w] = p
                        moved.update(moves)
                        break
                progress.report(sweep * len(order) + number, passes * len(order))
            if not moved:
                return
            active = set()
            for w in moved:
                active.add(w)
                active.update(self.neighbours[w])
            active = {min(w, int(self.mirror_of[w])) for w in active}


def in_tetrahedra(points: np.ndarray, tetrahedra: np.ndarray) -> np.ndarray:
    """(P,) bool: points (P,3) strictly inside any of tetrahedra (T,4,3)."""
    inside = np.zeros(len(points), dtype=bool)
    e1, e2, e3 = (tetrahedra[:, k] - tetrahedra[:, 0] for k in (1, 2, 3))
    # The inverse of the matrix with columns e1, e2, e3 has rows (e2 x e3, e3 x e1, e1 x e2) / det
    # (written out: LAPACK's per-call overhead dominates for 3 x 3 matrices).
    rows = np.stack([cross(e2, e3), cross(e3, e1), cross(e1, e2)], axis=1)
    determinant = np.einsum("ti,ti->t", e1, rows[:, 0])
    usable = np.abs(determinant) > 1e-18
    if not usable.any():
        return inside
    inverse = rows[usable] / determinant[usable, None, None]
    origin = tetrahedra[usable, 0]
    low, high = tetrahedra[usable].min(axis=1), tetrahedra[usable].max(axis=1)
    near = np.flatnonzero(((points > low.min(axis=0)) & (points < high.max(axis=0))).all(axis=1))
    for t in range(len(inverse)):
        box = near[((points[near] > low[t]) & (points[near] < high[t])).all(axis=1)]
        if len(box) == 0:
            continue
        coordinates = (points[box] - origin[t]) @ inverse[t].T
        # Strictly inside: the tetrahedron's own corners (the cage's vertices) are not.
        inside[box] |= ((coordinates > 1e-9).all(axis=1) & (coordinates.sum(axis=1) < 1 - 1e-9))
    return inside
