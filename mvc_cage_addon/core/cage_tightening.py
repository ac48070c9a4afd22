# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Generate Cage's tightening step (cage_generation.py): cage vertices moved inwards while every
representative point stays inside at the clearance and no triangle crosses another.

The vertices are coloured so that no two of a colour share a triangle (a vertex and its mirror
image count as one); the vertices of a colour then move together, each triangle having at most
one moving corner: the volume it sweeps is the tetrahedron of its old and new moved corner and
its two others, and each move's checks are its own triangles' (vectorised over the colour).
Only the check that no triangle crosses another couples the moves: those whose triangles cross
are undone until none does.

A step is first estimated to first order from the representatives near the vertex's triangles;
a vertex its normal cannot move (a representative blocks it) slides instead: inwards, less the
direction towards the representative that blocks it.
"""

from __future__ import annotations

import numpy as np

from .geometry import closest_point_on_triangle
from .triangle_tests import cross, intersecting_pairs

__all__ = ["Tightener", "vertex_normals"]

#: A step is at most this many margins: larger ones pull in more representatives per check.
_STEP_CAP = 3.0
#: Steps tried in turn for a vertex, as fractions of its first-order estimate.
_STEP_FRACTIONS = (1.0, 1.0 / 3.0)
#: Cluster-triangle pairs enumerated per chunk (a few hundred bytes each).
_PAIRS_PER_CHUNK = 1 << 17
#: The lattice cells grouping representatives into clusters, in margins.
_CLUSTER_MARGINS = 2.0
#: The cells of the grid that finds clusters near a box, in margins.
_GRID_MARGINS = 8.0


def vertex_normals(vertices, triangles) -> np.ndarray:
    """(V,3) unit area-weighted normals of vertices (V,3) of triangles (F,3)."""
    face_cross = cross(vertices[triangles[:, 1]] - vertices[triangles[:, 0]],
                       vertices[triangles[:, 2]] - vertices[triangles[:, 0]])
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, triangles[:, k], face_cross)
    return normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)


def in_tetrahedra(points: np.ndarray, tetrahedra: np.ndarray) -> np.ndarray:
    """(K,) bool: each of points (K,3) strictly inside its tetrahedron of tetrahedra (K,4,3)
    (the tetrahedra's own corners are not; a flat tetrahedron holds nothing)."""
    e1, e2, e3 = (tetrahedra[:, k] - tetrahedra[:, 0] for k in (1, 2, 3))
    # The inverse of the matrix with columns e1, e2, e3 has rows (e2 x e3, e3 x e1, e1 x e2) / det
    # (written out: LAPACK's per-call overhead dominates for 3 x 3 matrices).
    rows = np.stack([cross(e2, e3), cross(e3, e1), cross(e1, e2)], axis=1)
    determinant = np.einsum("ti,ti->t", e1, rows[:, 0])
    usable = np.abs(determinant) > 1e-18
    coordinates = np.einsum("tij,tj->ti", rows, points - tetrahedra[:, 0])
    coordinates /= np.where(usable, determinant, 1.0)[:, None]
    return (usable & (coordinates > 1e-9).all(axis=1)
            & (coordinates.sum(axis=1) < 1 - 1e-9))


class Tightener:
    """Moves cage vertices inwards (a colour at a time, mirrored pairs together) while every
    representative stays inside at the clearance (margin) and no triangle crosses another.

    vertices (V,3), triangles (F,3) outward, representatives (N,3), in one frame; mirror_of (V,)
    each vertex's mirror image (itself on the plane or without symmetry); axis the mirror axis
    or None.  run() moves self.vertices.
    """

    def __init__(self, vertices, triangles, representatives, margin, mirror_of, axis):
        self.vertices = np.array(vertices, dtype=np.float64)
        self.triangles = np.asarray(triangles, dtype=np.int64)
        self.margin = float(margin)
        self._cluster(np.asarray(representatives, dtype=np.float64))
        self.mirror_of = np.asarray(mirror_of, dtype=np.int64)
        self.axis = axis
        count = len(self.vertices)
        # Each vertex's faces and its corner in them, padded with -1 (V,W).
        corner_vertex = self.triangles.ravel()
        order = np.argsort(corner_vertex, kind="stable")
        valence = np.bincount(corner_vertex, minlength=count)
        starts = np.concatenate([[0], np.cumsum(valence)[:-1]])
        slot = np.arange(len(order)) - starts[corner_vertex[order]]
        self.vertex_faces = np.full((count, int(valence.max())), -1, dtype=np.int64)
        self.vertex_corners = np.zeros_like(self.vertex_faces)
        self.vertex_faces[corner_vertex[order], slot] = order // 3
        self.vertex_corners[corner_vertex[order], slot] = order % 3
        self.neighbours = [set() for _ in range(count)]
        for face in self.triangles.tolist():
            for j in range(3):
                self.neighbours[face[j]].update((face[(j + 1) % 3], face[(j + 2) % 3]))
        self.colours = self._colours()

    # -- topology ---------------------------------------------------------------------------
    def _colours(self) -> list[np.ndarray]:
        """The movable vertices (v <= its mirror, not adjacent to it) in classes of which no
        two, nor their mirrors, share a triangle (greedy colouring, in index order)."""
        colour = {}
        for v in range(len(self.vertices)):
            mirror = int(self.mirror_of[v])
            if v > mirror or mirror in self.neighbours[v]:
                continue
            around = self.neighbours[v] | self.neighbours[mirror]
            taken = {colour.get(min(w, int(self.mirror_of[w]))) for w in around}
            colour[v] = next(c for c in range(len(around) + 2) if c not in taken)
        classes = {}
        for v, c in colour.items():
            classes.setdefault(c, []).append(v)
        return [np.array(classes[c], dtype=np.int64) for c in sorted(classes)]

    def _faces_of(self, moved: np.ndarray):
        """Faces around the vertices moved (K,): face indices (M,), the row in moved of their
        moving corner (M,) and that corner's position in the face (M,)."""
        faces = self.vertex_faces[moved]
        valid = faces >= 0
        owner = np.broadcast_to(np.arange(len(moved))[:, None], faces.shape)[valid]
        return faces[valid], owner, self.vertex_corners[moved][valid]

    # -- representatives near triangles -----------------------------------------------------
    def _cluster(self, representatives: np.ndarray) -> None:
        """Group the representatives by lattice cells of about the margin: a cluster is
        skipped whole when its bounding sphere (centre, radius) is far from a triangle."""
        key = np.floor(representatives / (_CLUSTER_MARGINS * self.margin)).astype(np.int64)
        _, cluster, sizes = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        cluster = cluster.ravel()
        order = np.argsort(cluster, kind="stable")
        self.representatives = representatives[order]
        self.cluster_start = np.concatenate([[0], np.cumsum(sizes)])
        self.cluster_of = cluster[order]
        centres = np.zeros((len(sizes), 3))
        np.add.at(centres, self.cluster_of, self.representatives)
        centres /= sizes[:, None]
        radius = np.zeros(len(sizes))
        np.maximum.at(radius, self.cluster_of,
                      np.linalg.norm(self.representatives - centres[self.cluster_of], axis=1))
        # Sorted by the cells of a coarser grid: the clusters near a box are those of the cells
        # the box covers, a slice each, then a filter.
        extent = float(np.ptp(centres, axis=0).max()) if len(centres) else 1.0
        self.grid_cell = max(_GRID_MARGINS * self.margin, extent / 64)
        self.grid_origin = centres.min(axis=0)
        index = np.floor((centres - self.grid_origin) / self.grid_cell).astype(np.int64)
        self.grid_shape = index.max(axis=0) + 1
        keys = (index[:, 0] * self.grid_shape[1] + index[:, 1]) * self.grid_shape[2] + index[:, 2]
        order = np.argsort(keys, kind="stable")
        self.cluster_order = order
        self.centres = centres[order]
        self.radius = radius[order]
        self.grid_start = np.searchsorted(keys[order], np.arange(int(self.grid_shape.prod()) + 1))

    def _box_clusters(self, low: np.ndarray, high: np.ndarray):
        """(cluster, box) index pairs (clusters in grid order) with the cluster's centre inside
        box low-high (B,3) grown by the largest cluster radius, in chunks (a generator)."""
        grow = float(self.radius.max()) if len(self.radius) else 0.0
        low, high = low - grow, high + grow
        top = self.grid_shape - 1
        first = np.clip(np.floor((low - self.grid_origin) / self.grid_cell), 0, top)
        last = np.clip(np.floor((high - self.grid_origin) / self.grid_cell), 0, top)
        first, last = first.astype(np.int64), last.astype(np.int64)
        span = np.where((high >= self.grid_origin).all(axis=1)
                        & (low <= self.grid_origin + self.grid_cell * (top + 1)).all(axis=1),
                        (last - first + 1).prod(axis=1), 0)
        # Every (box, grid cell) pair, then each cell's clusters.
        box = np.repeat(np.arange(len(low)), span)
        local = np.arange(int(span.sum())) - np.repeat(np.cumsum(span) - span, span)
        width = last - first + 1
        cell = first[box] + np.stack([local // (width[box, 1] * width[box, 2]),
                                      (local // width[box, 2]) % width[box, 1],
                                      local % width[box, 2]], axis=1)
        key = (cell[:, 0] * self.grid_shape[1] + cell[:, 1]) * self.grid_shape[2] + cell[:, 2]
        start, counts = self.grid_start[key], self.grid_start[key + 1] - self.grid_start[key]
        busy = counts > 0
        box, start, counts = box[busy], start[busy], counts[busy]
        total = np.cumsum(counts)
        chunk_start = 0
        while chunk_start < len(box):
            before = total[chunk_start] - counts[chunk_start]
            chunk_end = chunk_start + max(1, int(np.searchsorted(total[chunk_start:] - before,
                                                                 _PAIRS_PER_CHUNK)))
            n = counts[chunk_start:chunk_end]
            rows = np.repeat(box[chunk_start:chunk_end], n)
            cluster = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
                       + np.repeat(start[chunk_start:chunk_end], n))
            chunk_start = chunk_end
            centre = self.centres[cluster]
            keep = ((centre >= low[rows]) & (centre <= high[rows])).all(axis=1)
            yield cluster[keep], rows[keep]

    def _near_faces(self, corners: np.ndarray, reach: np.ndarray):
        """(representative, face row) pairs holding every representative within reach (M,) of
        its face, for faces' corners (M,3,3), and few others (a generator)."""
        low = corners.min(axis=1) - reach[:, None]
        high = corners.max(axis=1) + reach[:, None]
        for cluster, row in self._box_clusters(low, high):
            c = corners[row]
            distance, _ = closest_point_on_triangle(self.centres[cluster], c[:, 0], c[:, 1],
                                                    c[:, 2])
            keep = distance - self.radius[cluster] < reach[row]
            yield from self._members(cluster[keep], row[keep])

    def _nearest_first(self, corners, reach, allowed, faces):
        """As _near_faces, the clusters nearest to their face first, dropping those none of
        whose members can lower allowed (V,) at a corner of the face (faces (M,), the face
        indices of corners' rows): a member at distance d gives a step of at least
        0.9 (d - margin), d at least the cluster's distance less its radius."""
        low = corners.min(axis=1) - reach[:, None]
        high = corners.max(axis=1) + reach[:, None]
        found = []
        for cluster, row in self._box_clusters(low, high):
            c = corners[row]
            distance, _ = closest_point_on_triangle(self.centres[cluster], c[:, 0], c[:, 1],
                                                    c[:, 2])
            lower = distance - self.radius[cluster]
            keep = lower < reach[row]
            found.append((cluster[keep], row[keep], lower[keep]))
        if not found:
            return
        cluster, row, lower = (np.concatenate(part) for part in zip(*found))
        order = np.argsort(lower, kind="stable")
        cluster, row, lower = cluster[order], row[order], lower[order]
        batch = 1024
        for start in range(0, len(cluster), batch):
            part = slice(start, start + batch)
            useful = (0.9 * (lower[part] - self.margin)
                      < allowed[self.triangles[faces[row[part]]]].max(axis=1))
            yield from self._members(cluster[part][useful], row[part][useful])

    def _members(self, cluster: np.ndarray, row: np.ndarray):
        """The clusters' (in grid order) members paired with rows: (representative, row) index
        pairs, about _PAIRS_PER_CHUNK at a time (a generator)."""
        cluster = self.cluster_order[cluster]
        sizes = self.cluster_start[cluster + 1] - self.cluster_start[cluster]
        total = np.cumsum(sizes)
        start = 0
        while start < len(cluster):
            before = total[start] - sizes[start]
            end = start + max(1, int(np.searchsorted(total[start:] - before, _PAIRS_PER_CHUNK)))
            n = sizes[start:end]
            rep = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
                   + np.repeat(self.cluster_start[cluster[start:end]], n))
            yield rep, np.repeat(row[start:end], n)
            start = end

    # -- one colour -------------------------------------------------------------------------
    def _estimated_steps(self, limits: np.ndarray, directions: np.ndarray):
        """How far each vertex may move along directions (V,3), to first order: a
        representative at distance d from a triangle around v, whose nearest point there has
        barycentric weight w on v, comes nearer by w times the step times the cosine between the
        direction and the way from the representative to that point.  Returns the steps (V,)
        (at most limits (V,); 0 where limits is) and each vertex's limiting way (V,3) (unit;
        zero where nothing limits it)."""
        corners = self.vertices[self.triangles]
        allowed = np.maximum(limits, 0.0)
        blocking = np.zeros_like(self.vertices)
        face_limit = allowed[self.triangles]  # (F,3)
        faces = np.flatnonzero(face_limit.max(axis=1) > 0)
        reach = face_limit[faces].max(axis=1) + self.margin
        for rep, row in self._nearest_first(corners[faces], reach, allowed, faces):
            c = corners[faces[row]]
            points = self.representatives[rep]
            distance, bary = closest_point_on_triangle(points, c[:, 0], c[:, 1], c[:, 2])
            way = (np.einsum("ik,ikj->ij", bary, c) - points) / np.maximum(distance,
                                                                           1e-300)[:, None]
            vertex = self.triangles[faces[row]].ravel()  # (3P,): each pair's three corners
            approach = np.maximum(-np.einsum("ij,ij->i", directions[vertex],
                                             np.repeat(way, 3, axis=0)), 0.0)
            step = 0.9 * np.repeat(distance - self.margin, 3) / np.maximum(
                bary.ravel() * approach, 1e-3)
            np.minimum.at(allowed, vertex, step)
            # The way of the pair that set each vertex's smallest step (of those so far).
            limiting = np.flatnonzero(step == allowed[vertex])
            blocking[vertex[limiting]] = way[limiting // 3]
        return np.maximum(allowed, 0.0), blocking

    def _allowed(self, moved, targets, steps) -> np.ndarray:
        """(K,) bool: which moves of moved (K,) to targets (K,3) (each by at most steps (K,)),
        made together, keep every representative inside at the clearance, the triangles turned
        by less than about 73 degrees with some area, and sweep no cage vertex.  Mutual crossings
        are checked by the caller."""
        faces, owner, corner = self._faces_of(moved)
        ok = np.ones(len(moved), dtype=bool)
        new_vertices = self.vertices.copy()
        new_vertices[moved] = targets
        old = self.vertices[self.triangles[faces]]
        new = new_vertices[self.triangles[faces]]
        old_cross = cross(old[:, 1] - old[:, 0], old[:, 2] - old[:, 0])
        new_cross = cross(new[:, 1] - new[:, 0], new[:, 2] - new[:, 0])
        new_area = np.linalg.norm(new_cross, axis=1)
        cosine = np.einsum("ij,ij->i", old_cross, new_cross) / np.maximum(
            np.linalg.norm(old_cross, axis=1) * new_area, 1e-300)
        bad = (cosine < 0.3) | (new_area < 1e-8)
        ok[owner[bad]] = False
        # The volume each triangle sweeps: old and new moved corner, and its other two.
        rows = np.arange(len(faces))
        tetrahedra = np.stack([old[rows, corner], new[rows, corner],
                               new[rows, (corner + 1) % 3], new[rows, (corner + 2) % 3]], axis=1)
        # Cage vertices (old places, and the new ones of the other moves) swept over.
        points = np.concatenate([self.vertices, targets])
        t, p = (index.ravel() for index in np.indices((len(faces), len(points))))
        low, high = tetrahedra.min(axis=1), tetrahedra.max(axis=1)
        box = ((points[p] > low[t]) & (points[p] < high[t])).all(axis=1)
        t, p = t[box], p[box]
        hit = in_tetrahedra(points[p], tetrahedra[t])
        ok[owner[t[hit]]] = False
        # Representatives swept over, or nearer than the margin to a new triangle: every point
        # of both lies within the step of the old triangle.
        live = ok[owner]
        corners = old[live]
        reach = steps[owner[live]] + self.margin
        index = np.flatnonzero(live)
        new_live = new[live]
        for rep, row in self._near_faces(corners, reach):
            if len(rep) == 0:
                continue
            point = self.representatives[rep]
            swept = in_tetrahedra(point, tetrahedra[index[row]])
            c = new_live[row]
            distance, _ = closest_point_on_triangle(point, c[:, 0], c[:, 1], c[:, 2])
            failing = swept | (distance < self.margin)
            ok[owner[index[row[failing]]]] = False
        return ok

    def _move(self, nodes: np.ndarray, steps: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Move nodes (K,) (vertices whose mirrors move with them) by steps (K,) along
        directions (K,3) where allowed; returns (K,) bool, which moved."""
        targets = self.vertices[nodes] + steps[:, None] * directions
        mirrors = self.mirror_of[nodes]
        paired = np.flatnonzero(mirrors != nodes)
        mirrored = targets[paired].copy()
        if len(paired):
            mirrored[:, self.axis] = -mirrored[:, self.axis]  # exact: one coordinate negated
        moved = np.concatenate([nodes, mirrors[paired]])
        node_of = np.concatenate([np.arange(len(nodes)), paired])
        all_targets = np.concatenate([targets, mirrored])
        ok_moved = self._allowed(moved, all_targets, steps[node_of])
        ok = np.ones(len(nodes), dtype=bool)
        np.logical_and.at(ok, node_of, ok_moved)
        # Undo the moves whose triangles cross another triangle until none is left.
        while ok.any():
            live = ok[node_of]
            trial = self.vertices.copy()
            trial[moved[live]] = all_targets[live]
            faces, owner, _ = self._faces_of(moved[live])
            candidates = np.zeros(len(self.triangles), dtype=bool)
            candidates[faces] = True
            pairs = intersecting_pairs(trial, self.triangles, candidates)
            if len(pairs) == 0:
                self.vertices = trial
                break
            face_node = np.full(len(self.triangles), -1)
            face_node[faces] = node_of[np.flatnonzero(live)[owner]]
            crossing = face_node[pairs.ravel()]
            ok[crossing[crossing >= 0]] = False
        return ok

    def _gaps(self, reach: float) -> np.ndarray:
        """(V,) distance from each cage vertex to its nearest representative less the margin,
        where that is below reach (reach elsewhere)."""
        bound = reach + self.margin
        nearest = np.full(len(self.vertices), bound)
        for cluster, row in self._box_clusters(self.vertices - bound, self.vertices + bound):
            distance = (np.linalg.norm(self.centres[cluster] - self.vertices[row], axis=1)
                        - self.radius[cluster])
            keep = distance < bound
            for rep, rows in self._members(cluster[keep], row[keep]):
                np.minimum.at(nearest, rows, np.linalg.norm(self.representatives[rep]
                                                            - self.vertices[rows], axis=1))
        return nearest - self.margin

    def run(self, passes: int, progress) -> None:
        """Up to passes sweeps over the colours; a vertex is tried again only when it or a
        neighbour moved in the sweep before.  progress: the generator's stage tracker."""
        count = len(self.vertices)
        active = np.ones(count, dtype=bool)
        total = passes * max(len(self.colours), 1)
        for sweep in range(passes):
            normals = vertex_normals(self.vertices, self.triangles)
            limits = self._gaps(_STEP_CAP * self.margin)
            inward = -normals
            if self.axis is not None:
                inward[self.mirror_of == np.arange(count), self.axis] = 0.0
            estimates, blocking = self._estimated_steps(np.where(active, limits, 0.0), inward)
            all_directions = inward
            # A vertex its normal cannot move slides along the representative that blocks
            # it: the inward direction less its part towards that representative.
            along = np.einsum("ij,ij->i", inward, blocking)
            slide = inward - np.minimum(along, 0.0)[:, None] * blocking
            if self.axis is not None:
                slide[self.mirror_of == np.arange(count), self.axis] = 0.0
            length = np.linalg.norm(slide, axis=1)
            stuck = (active & (estimates <= 0.25 * self.margin) & (along < 0)
                     & (length > 0.2) & (limits > 0.25 * self.margin))
            stuck &= stuck[self.mirror_of]
            if stuck.any():
                slide /= np.maximum(length, 1e-300)[:, None]
                sliding, _ = self._estimated_steps(np.where(stuck, limits, 0.0), slide)
                use = stuck & (sliding > 0.25 * self.margin)
                use &= use[self.mirror_of]
                all_directions = np.where(use[:, None], slide, inward)
                estimates = np.where(use, sliding, estimates)
            moved_any = np.zeros(count, dtype=bool)
            for number, colour in enumerate(self.colours):
                progress.report(sweep * len(self.colours) + number, total)
                nodes = colour[active[colour]]
                if len(nodes) == 0:
                    continue
                directions = all_directions[nodes]
                mirrors = self.mirror_of[nodes]
                estimate = np.minimum(estimates[nodes], estimates[mirrors])
                pending = np.ones(len(nodes), dtype=bool)
                for fraction in _STEP_FRACTIONS:
                    steps = fraction * estimate
                    # Not worth the checks below a fraction of the margin.
                    pending &= steps > 0.25 * self.margin
                    if not pending.any():
                        break
                    ok = self._move(nodes[pending], steps[pending], directions[pending])
                    done = np.flatnonzero(pending)[ok]
                    moved_any[nodes[done]] = True
                    moved_any[self.mirror_of[nodes[done]]] = True
                    pending[done] = False
            if not moved_any.any():
                return
            active = moved_any.copy()
            for w in np.flatnonzero(moved_any):
                active[list(self.neighbours[w])] = True
            active |= active[self.mirror_of]
