# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Enclosing decimation: edge collapses that keep a closed mesh around what it enclosed.

As in progressive hulls (Sander et al. 2000), the vertex an edge collapses to must lie on the
outer side of the planes of every triangle around the edge's two ends, so the coarser surface
stays outside the finer one; the collapse that adds the least volume goes first.  Collapses that
would break the 2-manifold (the link condition), flip a triangle or make the surface cross
itself are refused.  numpy only; costs of the edges around a collapse are computed in one batch.
"""

from __future__ import annotations

import heapq

import numpy as np

from .triangle_tests import segments_cross_triangles

__all__ = ["HullDecimation"]

# The candidate must clear each plane by this much (in units of the mesh's size) so that round-off
# cannot put the coarser surface inside the finer one.
_PLANE_SLACK = 1e-9
# A collapse is refused when a remaining triangle turns by more than this (cosine).
_MIN_NORMAL_COSINE = 0.2
# Triangles with a quality (4 sqrt(3) area / sum of squared edges: 1 when equilateral) below
# this are penalised: a cage of slivers is hard to pose.
_QUALITY_FLOOR = 0.25


class HullDecimation:
    """A closed, outward triangle mesh reduced by enclosing edge collapses.

    vertices (V,3) float64, triangles (F,3) int64, outward.  half_space_axis: keep every vertex
    at coordinate >= 0 on that axis, vertices at 0 staying at 0 (the half of a mirrored cage).
    Call collapse_to(count); then mesh() gives the compacted vertices and triangles.
    """

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray,
                 half_space_axis: int | None = None):
        self.positions = np.array(vertices, dtype=np.float64)
        self.faces = np.array(triangles, dtype=np.int64)
        self.face_alive = np.ones(len(self.faces), dtype=bool)
        self.vertex_alive = np.zeros(len(self.positions), dtype=bool)
        self.vertex_alive[np.unique(self.faces)] = True
        self.axis = half_space_axis
        self.vertex_faces: list[set[int]] = [set() for _ in range(len(self.positions))]
        for f, face in enumerate(self.faces.tolist()):
            for v in face:
                self.vertex_faces[v].add(f)
        self.stamp = np.zeros(len(self.positions), dtype=np.int64)
        corners = self.positions[self.faces]
        self.low, self.high = corners.min(axis=1), corners.max(axis=1)
        self.size = float(np.ptp(self.positions, axis=0).max()) if len(self.positions) else 1.0
        self.heap: list = []
        self._neighbour_cache: dict[int, set[int]] = {}

    # -- counting ------------------------------------------------------------------------
    def on_plane(self, v: int) -> bool:
        return self.axis is not None and self.positions[v, self.axis] == 0.0

    def final_count(self) -> int:
        """Vertices the finished cage will have (a mirrored half counts twice, less the plane)."""
        alive = int(self.vertex_alive.sum())
        if self.axis is None:
            return alive
        plane = int((self.vertex_alive & (self.positions[:, self.axis] == 0.0)).sum())
        return 2 * alive - plane

    def neighbours(self, v: int) -> set[int]:
        cached = self._neighbour_cache.get(v)
        if cached is not None:
            return cached
        result = set()
        for f in self.vertex_faces[v]:
            result.update(self.faces[f].tolist())
        result.discard(v)
        self._neighbour_cache[v] = result
        return result

    # -- costs ---------------------------------------------------------------------------
    def _edges_around(self, vertices) -> list[tuple[int, int]]:
        edges = set()
        for v in vertices:
            for w in self.neighbours(v):
                edges.add((min(v, w), max(v, w)))
        return sorted(edges)

    def _evaluate(self, edges: list[tuple[int, int]]):
        """Cost and target position of collapsing each edge (inf when not allowed)."""
        count = len(edges)
        costs = np.full(count, np.inf)
        targets = np.zeros((count, 3))
        rows, face_lists, removed_lists = [], [], []
        for row, (a, b) in enumerate(edges):
            fa, fb = self.vertex_faces[a], self.vertex_faces[b]
            shared = fa & fb
            if len(shared) != 2:
                continue
            opposite = set()
            for f in shared:
                opposite.update(self.faces[f].tolist())
            opposite -= {a, b}
            if self.neighbours(a) & self.neighbours(b) != opposite:
                continue  # the link condition: the collapse would pinch the surface
            if len((self.neighbours(a) | self.neighbours(b)) - {a, b}) <= 2:
                continue  # a tetrahedron: nothing left to collapse
            rows.append(row)
            face_lists.append(sorted(fa | fb))
            removed_lists.append(shared)
        if not rows:
            return costs, targets
        width = max(len(f) for f in face_lists)
        k = len(rows)
        face_index = np.zeros((k, width), dtype=np.int64)
        valid = np.zeros((k, width), dtype=bool)
        kept = np.zeros((k, width), dtype=bool)
        for i, (faces, removed) in enumerate(zip(face_lists, removed_lists)):
            face_index[i, :len(faces)] = faces
            valid[i, :len(faces)] = True
            kept[i, :len(faces)] = [f not in removed for f in faces]
        ends = np.array([edges[r] for r in rows], dtype=np.int64)
        a_index, b_index = ends[:, 0], ends[:, 1]
        centre = 0.5 * (self.positions[a_index] + self.positions[b_index])
        face_vertices = self.faces[face_index]  # (k, width, 3)
        corners = self.positions[face_vertices] - centre[:, None, None, :]
        cross = np.cross(corners[:, :, 1] - corners[:, :, 0], corners[:, :, 2] - corners[:, :, 0])
        double_area = np.linalg.norm(cross, axis=2)
        normals = cross / np.maximum(double_area, 1e-300)[:, :, None]
        offsets = np.einsum("kwj,kwj->kw", normals, corners[:, :, 0])
        weights = np.where(valid, double_area, 0.0)

        # Candidates: the ends, the midpoint and the quadric's minimiser (about the midpoint).
        quadric = np.einsum("kw,kwi,kwj->kij", weights, normals, normals)
        rhs = np.einsum("kw,kwi,kw->ki", weights, normals, offsets)
        regular = 1e-3 * np.trace(quadric, axis1=1, axis2=2)[:, None, None] * np.eye(3)
        qem = np.linalg.solve(quadric + regular + 1e-300 * np.eye(3), rhs[:, :, None])[:, :, 0]
        a_local = self.positions[a_index] - centre
        candidates = np.stack([np.zeros((k, 3)), a_local, -a_local, qem], axis=1)  # (k, 4, 3)

        direction = (weights[:, :, None] * normals).sum(axis=1)
        on_plane = np.zeros(k, dtype=bool)
        if self.axis is not None:
            on_plane = ((self.positions[a_index, self.axis] == 0.0)
                        | (self.positions[b_index, self.axis] == 0.0))
            candidates[on_plane, :, self.axis] = -centre[on_plane, self.axis]
            direction[on_plane, self.axis] = 0.0
        direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-300)

        # Push each candidate out along the mean normal until it clears every plane.
        slack = _PLANE_SLACK * self.size
        gap = offsets[:, None, :] + slack - np.einsum("kwi,kci->kcw", normals, candidates)
        along = np.einsum("kwi,ki->kw", normals, direction)[:, None, :]
        violated = valid[:, None, :] & (gap > 0)
        blocked = (violated & (along <= 1e-6)).any(axis=2)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(violated & (along > 1e-6), gap / along, 0.0).max(axis=2)
        candidates = candidates + (step * (1 + 1e-9))[:, :, None] * direction[:, None, :]
        feasible = ~blocked
        if self.axis is not None:
            feasible &= candidates[:, :, self.axis] + centre[:, None, self.axis] >= -slack
            candidates[on_plane, :, self.axis] = -centre[on_plane, self.axis]

        # The triangles after the collapse: b -> a, a at the candidate.
        is_end = (face_vertices == a_index[:, None, None]) | (face_vertices == b_index[:, None, None])
        new_corners = np.where(is_end[:, None, :, :, None], candidates[:, :, None, None, :],
                               corners[:, None, :, :, :])  # (k, 4, width, 3, 3)
        new_cross = np.cross(new_corners[..., 1, :] - new_corners[..., 0, :],
                             new_corners[..., 2, :] - new_corners[..., 0, :])
        new_double_area = np.linalg.norm(new_cross, axis=-1)
        cosine = np.einsum("kcwi,kwi->kcw", new_cross, normals) / np.maximum(new_double_area,
                                                                              1e-300)
        live = kept[:, None, :]
        flipped = (live & ((cosine < _MIN_NORMAL_COSINE)
                           | (new_double_area < 1e-10 * self.size ** 2))).any(axis=2)
        feasible &= ~flipped
        old_volume = np.einsum("kwi,kwi->kw", corners[:, :, 0],
                               np.cross(corners[:, :, 1], corners[:, :, 2]))
        new_volume = np.einsum("kcwi,kcwi->kcw", new_corners[..., 0, :],
                               np.cross(new_corners[..., 1, :], new_corners[..., 2, :]))
        added = (np.where(live, new_volume, 0.0).sum(axis=2)
                 - np.where(valid, old_volume, 0.0).sum(axis=1)[:, None]) / 6.0
        edge_squares = sum(((new_corners[..., (j + 1) % 3, :] - new_corners[..., j, :]) ** 2)
                           .sum(axis=-1) for j in range(3))
        quality = 2 * np.sqrt(3) * new_double_area / np.maximum(edge_squares, 1e-300)
        worst = np.where(live, quality, 1.0).min(axis=2)
        longest = np.sqrt(np.where(live, edge_squares, 0.0).max(axis=2) / 2)
        # Least added volume first; among flat collapses, the short ones and the well-shaped.
        cost = (np.abs(added) + 0.01 * longest ** 3
                + 0.2 * longest ** 3 * np.clip(_QUALITY_FLOOR - worst, 0, None) / _QUALITY_FLOOR)
        cost = np.where(feasible, cost, np.inf)
        best = cost.argmin(axis=1)
        picked = cost[np.arange(k), best]
        rows = np.array(rows)
        costs[rows] = picked
        targets[rows] = candidates[np.arange(k), best] + centre
        return costs, targets

    def _push(self, edges: list[tuple[int, int]]) -> None:
        if not edges:
            return
        costs, targets = self._evaluate(edges)
        for (a, b), cost, target in zip(edges, costs.tolist(), targets):
            if cost < np.inf:
                heapq.heappush(self.heap, (cost, a, b, int(self.stamp[a]), int(self.stamp[b]),
                                           target))

    # -- collapsing ----------------------------------------------------------------------
    def _crosses_others(self, a: int, b: int, target: np.ndarray) -> bool:
        """Would the triangles around a and b, after the collapse, cross another triangle?"""
        changed = sorted((self.vertex_faces[a] | self.vertex_faces[b])
                         - (self.vertex_faces[a] & self.vertex_faces[b]))
        faces = self.faces[changed].copy()
        faces[faces == b] = a
        positions = self.positions
        corners = positions[faces]
        corners[faces == a] = target
        low, high = corners.min(axis=1), corners.max(axis=1)
        # One box around all the changed triangles first: a cheap cull of the whole mesh.
        box_low, box_high = low.min(axis=0), high.max(axis=0)
        near = np.flatnonzero(self.face_alive
                              & (self.high[:, 0] >= box_low[0]) & (self.low[:, 0] <= box_high[0])
                              & (self.high[:, 1] >= box_low[1]) & (self.low[:, 1] <= box_high[1])
                              & (self.high[:, 2] >= box_low[2]) & (self.low[:, 2] <= box_high[2]))
        overlap = ((low[:, None, :] <= self.high[near][None, :, :]).all(axis=2)
                   & (high[:, None, :] >= self.low[near][None, :, :]).all(axis=2))
        mine, other = np.nonzero(overlap)
        other = near[other]
        if len(mine) == 0:
            return False
        other_faces = self.faces[other]
        # Triangles sharing a vertex with the changed ones are their neighbours: skip them (the
        # normal test above keeps those folds out).
        share = ((other_faces[:, :, None] == faces[mine][:, None, :]).any(axis=(1, 2))
                 | (other_faces == b).any(axis=1))
        mine, other, other_faces = mine[~share], other[~share], other_faces[~share]
        if len(mine) == 0:
            return False
        p, q = corners[mine], positions[other_faces]
        for (first, second) in ((p, q), (q, p)):
            for j in range(3):
                if segments_cross_triangles(first[:, j], first[:, (j + 1) % 3], second[:, 0],
                                            second[:, 1], second[:, 2]).any():
                    return True
        return False

    def _collapse(self, a: int, b: int, target: np.ndarray) -> None:
        self._neighbour_cache.clear()
        shared = self.vertex_faces[a] & self.vertex_faces[b]
        for f in shared:
            self.face_alive[f] = False
            for v in self.faces[f].tolist():
                self.vertex_faces[v].discard(f)
        for f in self.vertex_faces[b]:
            self.faces[f][self.faces[f] == b] = a
        self.vertex_faces[a] |= self.vertex_faces[b]
        self.vertex_faces[b] = set()
        self.vertex_alive[b] = False
        self.positions[a] = target
        changed = np.array(sorted(self.vertex_faces[a]), dtype=np.int64)
        corners = self.positions[self.faces[changed]]
        self.low[changed], self.high[changed] = corners.min(axis=1), corners.max(axis=1)
        ring = self.neighbours(a)
        for v in ring | {a, b}:
            self.stamp[v] += 1
        self._push(self._edges_around(ring | {a}))

    def collapse_to(self, count: int, progress=None) -> int:
        """Collapse edges until final_count() <= count or no collapse is allowed; returns
        final_count().  progress(done, total) may return False to stop early."""
        if not self.heap:
            self._push(self._edges_around(np.flatnonzero(self.vertex_alive).tolist()))
        start = self.final_count()
        done = 0
        while self.heap and self.final_count() > count:
            cost, a, b, stamp_a, stamp_b, target = heapq.heappop(self.heap)
            if (not self.vertex_alive[a] or not self.vertex_alive[b]
                    or self.stamp[a] != stamp_a or self.stamp[b] != stamp_b):
                continue
            if self._crosses_others(a, b, target):
                continue
            self._collapse(a, b, target)
            done += 1
            if progress is not None and done % 64 == 0:
                if progress(start - self.final_count(), max(start - count, 1)) is False:
                    break
        return self.final_count()

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """The current mesh, compacted: vertices (V,3), triangles (F,3)."""
        faces = self.faces[self.face_alive]
        used, compact = np.unique(faces, return_inverse=True)
        return self.positions[used].copy(), compact.reshape(-1, 3)
