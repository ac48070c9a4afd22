# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Enclosing decimation: edge collapses that keep a closed mesh around what it enclosed.

As in progressive hulls (Sander et al. 2000), the vertex an edge collapses to must lie on the
outer side of the planes of every triangle around the edge's two ends, so the coarser surface
stays outside the finer one; the collapses that add the least volume go first.  Collapses that
would break the 2-manifold (the link condition), flip a triangle or make the surface cross
itself are refused.

The work is done in rounds, vectorised with numpy: every edge's cost at once, then a set of the
cheapest collapses whose neighbourhoods do not touch, applied together; collapses whose new
triangles cross another triangle are undone and blocked for a few rounds.
"""

from __future__ import annotations

import numpy as np

from .triangle_tests import cross, intersecting_pairs

__all__ = ["HullDecimation"]

# The candidate must clear each plane by this much (in units of the mesh's size) so that round-off
# cannot put the coarser surface inside the finer one.
_PLANE_SLACK = 1e-9
# A collapse is refused when a remaining triangle turns by more than this (cosine).
_MIN_NORMAL_COSINE = 0.2
# Triangles with a quality (4 sqrt(3) area / sum of squared edges: 1 when equilateral) below
# this are penalised: a cage of slivers is hard to pose.
_QUALITY_FLOOR = 0.25
# Of the allowed collapses, each round considers the cheapest this fraction.
_ROUND_FRACTION = 0.3
# Edges evaluated per batch (about 7 KB of temporaries each: a batch stays in cache).
_EDGES_PER_BATCH = 512
# Rounds an edge whose collapse made the surface cross itself stays blocked.
_BLOCKED_ROUNDS = 3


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
        self.axis = half_space_axis
        self.size = float(np.ptp(self.positions, axis=0).max()) if len(self.positions) else 1.0
        self.blocked: dict[tuple[int, int], int] = {}
        # Edge costs of the last round (keys a * V + b, sorted) and the vertices whose
        # neighbourhood changed since.
        self.cache_keys = np.zeros(0, dtype=np.int64)
        self.cache_costs = np.zeros(0)
        self.cache_targets = np.zeros((0, 3))
        self.dirty = np.zeros(len(self.positions), dtype=bool)
        self.round = 0

    def final_count(self) -> int:
        """Vertices the finished cage will have (a mirrored half counts twice, less the plane)."""
        used = np.unique(self.faces)
        if self.axis is None:
            return len(used)
        plane = int((self.positions[used, self.axis] == 0.0).sum())
        return 2 * len(used) - plane

    # -- one round -----------------------------------------------------------------------
    def _tables(self):
        """Edges (E,2) with a < b and, per vertex, its faces padded with -1 (V,W)."""
        faces = self.faces
        corner_vertex = faces.ravel()
        order = np.argsort(corner_vertex, kind="stable")
        valence = np.bincount(corner_vertex, minlength=len(self.positions))
        width = int(valence.max())
        starts = np.concatenate([[0], np.cumsum(valence)[:-1]])
        slot = np.arange(len(order)) - starts[corner_vertex[order]]
        vertex_faces = np.full((len(self.positions), width), -1, dtype=np.int64)
        vertex_faces[corner_vertex[order], slot] = order // 3
        edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        edges = np.unique(np.sort(edges, axis=1), axis=0)
        return edges, vertex_faces, valence

    def _evaluate(self, edges, vertex_faces, valence):
        """Per edge: cost (inf when not allowed), target position, union faces (E,2W) and the
        vertices of those faces (E,6W) (-1 padded)."""
        a_index, b_index = edges[:, 0], edges[:, 1]
        fa, fb = vertex_faces[a_index], vertex_faces[b_index]
        faces = self.faces
        fa_vertices = np.where(fa[:, :, None] >= 0, faces[fa], -1)
        fb_vertices = np.where(fb[:, :, None] >= 0, faces[fb], -1)
        a_col, b_col = a_index[:, None, None], b_index[:, None, None]
        shared_in_a = (fa_vertices == b_col).any(axis=2)
        shared_in_b = (fb_vertices == a_col).any(axis=2)
        face_index = np.concatenate([fa, np.where(shared_in_b, -1, fb)], axis=1)
        valid = face_index >= 0
        kept = valid & ~np.concatenate([shared_in_a, np.zeros_like(shared_in_b)], axis=1)
        ok = shared_in_a.sum(axis=1) == 2
        # The link condition: a and b share exactly the two opposite vertices.  c is a common
        # neighbour when (b, c) is an edge too (looked up among the sorted edge keys).
        count = len(self.positions)
        both = np.concatenate([edges, edges[:, ::-1]])
        both = both[np.argsort(both[:, 0], kind="stable")]
        degree = np.bincount(both[:, 0], minlength=count)
        first_slot = np.concatenate([[0], np.cumsum(degree)[:-1]])
        slot = np.arange(len(both)) - first_slot[both[:, 0]]
        neighbours = np.full((count, int(degree.max())), -1, dtype=np.int64)
        neighbours[both[:, 0], slot] = both[:, 1]
        keys = edges[:, 0] * count + edges[:, 1]  # sorted: edges came from np.unique
        around_a = neighbours[a_index]
        probe = (np.minimum(around_a, b_index[:, None]) * count
                 + np.maximum(around_a, b_index[:, None]))
        found = np.searchsorted(keys, probe).clip(max=len(keys) - 1)
        common = ((keys[found] == probe) & (around_a >= 0) & (around_a != b_index[:, None])
                  ).sum(axis=1)
        ok &= common == 2
        ok &= valence[a_index] + valence[b_index] > 6  # not the last tetrahedron
        union_vertices = np.concatenate([fa_vertices, fb_vertices], axis=1).reshape(len(edges),
                                                                                   -1)
        costs = np.full(len(edges), np.inf)
        targets = np.zeros((len(edges), 3))
        # Pack each row's faces to the left and batch rows of similar width: padding to the
        # largest valence of the mesh would multiply the work.
        order = np.argsort(~valid, axis=1, kind="stable")
        packed_index = np.take_along_axis(face_index, order, axis=1)
        packed_valid = np.take_along_axis(valid, order, axis=1)
        packed_kept = np.take_along_axis(kept, order, axis=1)
        widths = packed_valid.sum(axis=1)
        # Costs of edges whose neighbourhood no collapse touched since are kept from before.
        keys = a_index * len(self.positions) + b_index
        known = np.zeros(len(edges), dtype=bool)
        if len(self.cache_keys):
            found = np.searchsorted(self.cache_keys, keys).clip(max=len(self.cache_keys) - 1)
            known = (self.cache_keys[found] == keys) & ~self.dirty[a_index] & ~self.dirty[b_index]
            costs[known] = self.cache_costs[found[known]]
            targets[known] = self.cache_targets[found[known]]
        rows = np.flatnonzero(ok & ~known)
        rows = rows[np.argsort(widths[rows], kind="stable")]
        for start in range(0, len(rows), _EDGES_PER_BATCH):
            part = rows[start:start + _EDGES_PER_BATCH]
            w = int(widths[part].max())
            costs[part], targets[part] = self._costs(a_index[part], b_index[part],
                                                     packed_index[part, :w],
                                                     packed_valid[part, :w],
                                                     packed_kept[part, :w])
        costs[~ok] = np.inf
        self.cache_keys, self.cache_costs, self.cache_targets = keys, costs.copy(), targets.copy()
        self.dirty[:] = False
        return costs, targets, face_index, union_vertices

    def _costs(self, a_index, b_index, face_index, valid, kept):
        k = len(a_index)
        centre = 0.5 * (self.positions[a_index] + self.positions[b_index])
        face_vertices = self.faces[np.where(valid, face_index, 0)]  # (k, width, 3)
        corners = self.positions[face_vertices] - centre[:, None, None, :]
        face_cross = cross(corners[:, :, 1] - corners[:, :, 0],
                           corners[:, :, 2] - corners[:, :, 0])
        double_area = np.linalg.norm(face_cross, axis=2)
        normals = face_cross / np.maximum(double_area, 1e-300)[:, :, None]
        offsets = np.einsum("kwj,kwj->kw", normals, corners[:, :, 0])
        weights = np.where(valid, double_area, 0.0)

        # Candidates: the ends, the midpoint and the quadric's minimiser (about the midpoint).
        quadric = np.einsum("kw,kwi,kwj->kij", weights, normals, normals)
        rhs = np.einsum("kw,kwi,kw->ki", weights, normals, offsets)
        regular = (1e-3 * np.trace(quadric, axis1=1, axis2=2) + 1e-300)[:, None, None] * np.eye(3)
        qem = np.linalg.solve(quadric + regular, rhs[:, :, None])[:, :, 0]
        a_local = self.positions[a_index] - centre
        candidates = np.stack([np.zeros((k, 3)), a_local, -a_local, qem], axis=1)  # (k, 4, 3)

        direction = (weights[:, :, None] * normals).sum(axis=1)
        on_plane = np.zeros(k, dtype=bool)
        if self.axis is not None:
            on_plane = ((self.positions[a_index, self.axis] == 0.0)
                        | (self.positions[b_index, self.axis] == 0.0))
            candidates[on_plane, :, self.axis] = -centre[on_plane, self.axis, None]
            direction[on_plane, self.axis] = 0.0
        direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-300)
        constraint = valid
        if self.axis is not None:
            # A candidate on the plane meets the cap's planes exactly: they would only block it.
            cap = np.abs(normals[:, :, self.axis]) > 1 - 1e-12
            constraint = valid & ~(on_plane[:, None] & cap)

        # Push each candidate out along the mean normal until it clears every plane.
        slack = _PLANE_SLACK * self.size
        gap = offsets[:, None, :] + slack - np.einsum("kwi,kci->kcw", normals, candidates)
        along = np.einsum("kwi,ki->kw", normals, direction)[:, None, :]
        violated = constraint[:, None, :] & (gap > 0)
        blocked = (violated & (along <= 1e-6)).any(axis=2)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(violated & (along > 1e-6), gap / np.maximum(along, 1e-6), 0.0)
        candidates = candidates + (step.max(axis=2) * (1 + 1e-9))[:, :, None] * direction[:, None]
        feasible = ~blocked
        if self.axis is not None:
            feasible &= candidates[:, :, self.axis] + centre[:, None, self.axis] >= -slack
            candidates[on_plane, :, self.axis] = -centre[on_plane, self.axis, None]
            # Exactly on the plane: the cap's own planes are then met exactly, not with slack.

        # The triangles after the collapse: b -> a, a at the candidate x.  A kept triangle has
        # one corner at a or b; with p, q its other corners in order, the new triangle is
        # (x, p, q): its doubled area vector is p x q + (q - p) x x and its volume term x . (p x q),
        # both linear in x, so nothing of size candidates x triangles x 3 x 3 is formed.
        is_end = ((face_vertices == a_index[:, None, None])
                  | (face_vertices == b_index[:, None, None]))
        moved_corner = is_end.argmax(axis=2)  # (k, width)
        rows_k = np.arange(k)[:, None]
        rows_w = np.arange(face_vertices.shape[1])[None, :]
        p = corners[rows_k, rows_w, (moved_corner + 1) % 3]  # (k, width, 3)
        q = corners[rows_k, rows_w, (moved_corner + 2) % 3]
        fixed_cross = cross(p, q)
        q_minus_p = q - p
        x = candidates[:, :, None, :]  # (k, 4, 1, 3)
        new_cross = fixed_cross[:, None] + cross(np.broadcast_to(q_minus_p[:, None],
                                                                 (k, 4) + q_minus_p.shape[1:]),
                                                 np.broadcast_to(x, (k, 4) + q_minus_p.shape[1:]))
        new_double_area = np.linalg.norm(new_cross, axis=-1)
        cosine = np.einsum("kcwi,kwi->kcw", new_cross, normals) / np.maximum(new_double_area,
                                                                              1e-300)
        live = kept[:, None, :]
        flipped = (live & ((cosine < _MIN_NORMAL_COSINE)
                           | (new_double_area < 1e-10 * self.size ** 2))).any(axis=2)
        feasible &= ~flipped
        old_volume = np.einsum("kwi,kwi->kw", corners[:, :, 0],
                               cross(corners[:, :, 1], corners[:, :, 2]))
        new_volume = np.einsum("kci,kwi->kcw", candidates, fixed_cross)
        added = (np.where(live, new_volume, 0.0).sum(axis=2)
                 - np.where(valid, old_volume, 0.0).sum(axis=1)[:, None]) / 6.0
        # Squared edges x-p, p-q, q-x.
        x_squared = (candidates * candidates).sum(axis=-1)[:, :, None]
        to_p = x_squared - 2 * np.einsum("kci,kwi->kcw", candidates, p) + (p * p).sum(-1)[:, None]
        to_q = x_squared - 2 * np.einsum("kci,kwi->kcw", candidates, q) + (q * q).sum(-1)[:, None]
        side = (q_minus_p * q_minus_p).sum(axis=-1)[:, None]
        edge_squares = to_p + to_q + side
        quality = 2 * np.sqrt(3) * new_double_area / np.maximum(edge_squares, 1e-300)
        worst = np.where(live, quality, 1.0).min(axis=2)
        longest = np.sqrt(np.maximum(np.where(live, np.maximum(np.maximum(to_p, to_q), side),
                                              0.0).max(axis=2), 0.0))
        # Least added volume first; among flat collapses, the short ones and the well-shaped.
        cost = (np.abs(added) + 0.01 * longest ** 3
                + 0.2 * longest ** 3 * np.clip(_QUALITY_FLOOR - worst, 0, None) / _QUALITY_FLOOR)
        cost = np.where(feasible, cost, np.inf)
        best = cost.argmin(axis=1)
        rows = np.arange(k)
        return cost[rows, best], candidates[rows, best] + centre

    def _round(self, count: int) -> int:
        """One round of collapses; returns how many were kept."""
        self.round += 1
        edges, vertex_faces, valence = self._tables()
        costs, targets, union_faces, union_vertices = self._evaluate(edges, vertex_faces, valence)
        for (a, b), until in list(self.blocked.items()):
            if until < self.round:
                del self.blocked[a, b]
        if self.blocked:
            keys = edges[:, 0] * len(self.positions) + edges[:, 1]
            blocked = np.array([a * len(self.positions) + b for a, b in self.blocked])
            costs[np.isin(keys, blocked)] = np.inf
        allowed = np.flatnonzero(np.isfinite(costs))
        if len(allowed) == 0:
            return 0
        allowed = allowed[np.argsort(costs[allowed], kind="stable")]
        allowed = allowed[:max(1, int(np.ceil(_ROUND_FRACTION * len(allowed))))]
        excess = self.final_count() - count
        locked = np.zeros(len(self.positions), dtype=bool)
        chosen = []
        removed = 0
        on_plane = (np.zeros(len(self.positions), dtype=bool) if self.axis is None
                    else self.positions[:, self.axis] == 0.0)
        for e in allowed.tolist():
            a, b = edges[e]
            if locked[a] or locked[b]:
                continue
            step = 1 if self.axis is None else (1 if on_plane[a] and on_plane[b] else 2)
            if removed + step > excess and removed > 0:
                break
            chosen.append(e)
            removed += step
            ring = union_vertices[e]
            locked[ring[ring >= 0]] = True
            if removed >= excess:
                break
        chosen = np.array(chosen, dtype=np.int64)
        saved_faces, saved_positions = self.faces.copy(), self.positions.copy()
        self._apply(edges[chosen], targets[chosen])
        # Undo the collapses whose new triangles cross another triangle, until none is left.
        active = np.ones(len(chosen), dtype=bool)
        while True:
            survivors = edges[chosen[active], 0]
            owner = np.full(len(self.positions), -1)
            owner[survivors] = np.flatnonzero(active)
            face_owner = owner[self.faces].max(axis=1)
            pairs = intersecting_pairs(self.positions, self.faces, face_owner >= 0)
            if len(pairs) == 0:
                break
            bad = np.unique(face_owner[pairs.ravel()])
            bad = bad[bad >= 0]
            active[bad] = False
            for a, b in edges[chosen[bad]].tolist():
                self.blocked[a, b] = self.round + _BLOCKED_ROUNDS
            self.faces, self.positions = saved_faces.copy(), saved_positions.copy()
            self._apply(edges[chosen[active]], targets[chosen[active]])
        for e in chosen[active].tolist():  # their neighbourhoods' costs must be recomputed
            ring = union_vertices[e]
            self.dirty[ring[ring >= 0]] = True
        return int(active.sum())

    def _apply(self, edges: np.ndarray, targets: np.ndarray) -> None:
        """Collapse independent edges (a, b) -> a at targets."""
        if len(edges) == 0:
            return
        a_index, b_index = edges[:, 0], edges[:, 1]
        self.positions[a_index] = targets
        remap = np.arange(len(self.positions))
        remap[b_index] = a_index
        faces = remap[self.faces]
        degenerate = ((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2])
                      | (faces[:, 2] == faces[:, 0]))
        self.faces = faces[~degenerate]

    def collapse_to(self, count: int, progress=None) -> int:
        """Collapse edges until final_count() <= count or no collapse is allowed; returns
        final_count().  progress(done, total) is called after each round."""
        start = self.final_count()
        idle = 0  # rounds in a row without a collapse (blocked edges may free up)
        while self.final_count() > count and idle <= _BLOCKED_ROUNDS:
            kept = self._round(count)
            idle = 0 if kept else idle + 1
            if kept == 0 and not self.blocked:
                break
            if progress is not None:
                progress(start - self.final_count(), max(start - count, 1))
        return self.final_count()

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """The current mesh, compacted: vertices (V,3), triangles (F,3)."""
        used, compact = np.unique(self.faces, return_inverse=True)
        return self.positions[used].copy(), compact.reshape(-1, 3)
