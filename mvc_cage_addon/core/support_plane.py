# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Pairs whose point lies near the triangle's support plane (the 0/0 of the closed forms there).

Chunks collect such (point, triangle) pairs as Candidates, with their contribution taken out
of the raw sums; fix_pairs, run once after all chunks, detects points on the surface and puts
every other pair's contribution back: interpolated from evaluations at heights off the plane
for the pairs inside the band (tolerances.BAND_KAPPA, FAR_BAND_KAPPA), the closed form's for
the others.

Example (a point on the support plane of the tetrahedron's face z = 0, outside that face):

    >>> import numpy as np
    >>> from mvc_cage_addon.core.cage import prepare_cage
    >>> from mvc_cage_addon.core.support_plane import BAND, band_terms
    >>> cage = prepare_cage(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
    ...                     [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> kappa, nodes = BAND[0]
    >>> w, grad, hess = band_terms(cage, np.array([[2.0, 2.0, 0.0]]), np.array([0]),
    ...                            np.array([0.0]), np.array([2.0]), 0, kappa, nodes)
    >>> w.shape, grad is None, bool(np.isfinite(w).all())
    ((3, 1), True, True)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cage import CageTopology
from .geometry import closest_point_on_triangle
from .outputs import MeanValueCoordinates
from .tolerances import (
    BAND_KAPPA,
    BAND_NODES,
    FAR_BAND_KAPPA,
    FAR_BAND_NODES,
    FAR_FIELD,
    SIGN_NEAR_SURFACE,
    SURFACE_DISTANCE,
)
from .vector_path import SYM_INDEX, edge_terms, triangle_terms


def _nodes(count: int) -> np.ndarray:
    """Band interpolation nodes in units of kappa * dist: +-1 .. +-count/2."""
    return np.array([float(k) for k in range(-(count // 2), count // 2 + 1) if k != 0])


# (kappa, nodes) of the support-plane band: per order, and for order 2 far outside the cage.
BAND = tuple((kappa, _nodes(BAND_NODES)) for kappa in BAND_KAPPA)
FAR_BAND = (FAR_BAND_KAPPA, _nodes(FAR_BAND_NODES))


def band_kappa(topology: CageTopology, x: np.ndarray, order: int) -> tuple:
    """Band width per point x : (P,3) float64 at this order (see tolerances): kappa (P,)
    float64 and far (P,) bool, the points of order 2 outside the cage's bounding sphere (they
    get the wider band)."""
    far = np.zeros(len(x), dtype=bool)
    if order == 2:
        far = ((x - topology.centre) ** 2).sum(axis=1) > topology.radius ** 2
    return np.where(far, FAR_BAND_KAPPA, BAND_KAPPA[order]), far


def far_field_points(topology: CageTopology, x: np.ndarray) -> np.ndarray:
    """(P,) bool: the points x : (P,3) float64 farther than tolerances.FAR_FIELD diagonals from
    the cage's centre (they take the vector formulas' far-field form)."""
    return ((x - topology.centre) ** 2).sum(axis=1) > (FAR_FIELD * topology.diagonal) ** 2


def band_terms(topology: CageTopology, points: np.ndarray, triangles: np.ndarray,
               heights: np.ndarray, distances: np.ndarray, order: int, kappa: float,
               nodes: np.ndarray, far_field: bool = False) -> tuple:
    """Contributions of (point, triangle) pairs near the triangle's support plane.

    points : (K,3) float64; triangles : (K,) int; heights : (K,) float64 signed distance to the
    support plane; distances : (K,) float64 distance to the triangle; kappa : the band width;
    nodes : (M,) float64 heights in units of kappa * distance.  Evaluates the closed forms at
    those heights off the plane and interpolates (Lagrange) to the point's own height.
    Returns w : (3,K), grad : (3,3,K) [component, corner, pair] or None, hess : (6,3,K) or None,
    float64.  far_field : the closed forms' far-field form (vector_path.edge_terms).
    """
    normal = topology.normals[triangles]  # (K,3)
    step = kappa * distances  # (K,)
    foot = points - heights[:, None] * normal
    offsets = nodes[None, :, None] * step[:, None, None]
    samples = foot[:, None, :] + offsets * normal[:, None]
    corners = topology.vertices[topology.triangles[triangles]]  # (K,3 corners,3)
    # u[xyz, corner, node, pair] = p_corner - sample: the pairs last, so that every operation
    # runs over K contiguous elements (with the nodes last it ran inner loops of 6).
    u = corners[:, None, :, :] - samples[:, :, None, :]
    u = np.ascontiguousarray(u.transpose(3, 2, 1, 0))
    r = np.sqrt((u * u).sum(axis=0))  # (corner, node, pair)
    m = jm = hm = 0.0
    normals = []
    for j in range(3):
        start, end = (j + 1) % 3, (j + 2) % 3
        e = (corners[:, end] - corners[:, start]).T[:, None, :]  # (3,1,K)
        n, g, jg, hg = edge_terms(u[:, start], u[:, end], r[start], r[end], e, order, far_field)
        normals.append(n)
        m = m + g
        if order >= 1:
            jm = jm + jg
        if order >= 2:
            hm = hm + hg
    if far_field:  # n_T . u_0 (vector_path.far_field_det)
        n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]).T  # (3,K)
        det = u[0, 0] * n[0] + u[1, 0] * n[1] + u[2, 0] * n[2]
    else:
        det = u[0, 0] * normals[0][0] + u[1, 0] * normals[0][1] + u[2, 0] * normals[0][2]
    w, grad, hess = triangle_terms(normals, det, m, jm, hm, order)  # (node, corner, pair)
    # Lagrange basis at t = height / step over the nodes, (K, 6).
    t = heights / step
    basis = np.ones((len(t), len(nodes)))
    for i, node_i in enumerate(nodes):
        for k, node_k in enumerate(nodes):
            if k != i:
                basis[:, i] *= (t - node_k) / (node_i - node_k)
    # w (node, corner, K); grad and hess (C, node, corner, K).
    w = np.einsum("njk,kn->jk", w, basis)
    grad = None if grad is None else np.einsum("cnjk,kn->cjk", grad, basis)
    hess = None if hess is None else np.einsum("cnjk,kn->cjk", hess, basis)
    return w, grad, hess


@dataclass
class Candidates:
    """(point, triangle) pairs near a support plane or on the surface, with their current
    contributions (so that a fix can add the difference to the raw vertex sums).

    points : (K,) int64 global rows; triangles : (K,) int64; heights : (K,) float64 signed
    distance to the support plane; w : (K,3) float64 corner weights; grad : (K,3,3) float64
    [pair, component, corner] or None; hess : (K,6,3) float64 (SYM order) or None.
    """

    points: np.ndarray
    triangles: np.ndarray
    heights: np.ndarray
    w: np.ndarray
    grad: np.ndarray | None
    hess: np.ndarray | None

    @classmethod
    def find(cls, topology: CageTopology, det: np.ndarray, r_t0_sq: np.ndarray,
             kappa: np.ndarray, w: np.ndarray, grad: np.ndarray | None,
             hess: np.ndarray | None, offset: int) -> Candidates:
        """Pairs with det^2 < (kappa 2A)^2 |u_t0|^2 + (tol 2A)^2, a superset of the band and
        the surface: det = -2 area h, h the signed distance to the support plane, and the band
        is |h| < kappa dist <= kappa |u_t0|, the surface |h| <= tol.

        det, r_t0_sq : (F,P) float64; kappa : (P,) float64 per point; w, grad, hess : as
        vector_path.corner_terms returns them, the pairs found are set to 0 there; offset : the
        global row of the chunk's first point.
        """
        two_area = 2.0 * topology.areas
        threshold = r_t0_sq * (two_area ** 2)[:, None]
        threshold *= (kappa ** 2)[None, :]
        threshold += ((SURFACE_DISTANCE * topology.diagonal * two_area) ** 2)[:, None]
        det_sq = np.multiply(det, det, out=np.empty_like(det))
        triangle_index, point_index = np.nonzero(det_sq < threshold)
        two_area = two_area[:, None]
        heights = det[triangle_index, point_index] / -two_area[triangle_index, 0]
        # Separated advanced indices put the pair axis first: (K, [C,] 3).  The pairs are taken
        # out of the sums (they may be 0/0 on a plane) and put back, fixed or not, later.
        found = cls(offset + point_index, triangle_index, heights,
                    w[triangle_index, :, point_index],
                    None if grad is None else grad[:, triangle_index, :, point_index],
                    None if hess is None else hess[:, triangle_index, :, point_index])
        w[triangle_index, :, point_index] = 0.0
        if grad is not None:
            grad[:, triangle_index, :, point_index] = 0.0
        if hess is not None:
            hess[:, triangle_index, :, point_index] = 0.0
        return found

    def select(self, keep) -> Candidates:
        """The pairs keep selects (a (K,) bool mask, indices or a slice)."""
        return Candidates(self.points[keep], self.triangles[keep], self.heights[keep],
                          self.w[keep], None if self.grad is None else self.grad[keep],
                          None if self.hess is None else self.hess[keep])

    def without(self, rows: np.ndarray) -> Candidates:
        """The pairs whose point is not among rows : (R,) int global rows."""
        return self.select(~np.isin(self.points, rows))

    def shifted(self, rows: np.ndarray) -> Candidates:
        """Local rows 0..n-1 of a sub-evaluation mapped to global rows : (n,) int."""
        moved = self.select(slice(None))
        moved.points = rows[self.points]
        return moved

    def merge(self, other: Candidates) -> Candidates:
        """Both sets of pairs, self's first."""

        def join(a, b):
            return None if a is None else np.concatenate([a, b])

        return Candidates(np.concatenate([self.points, other.points]),
                          np.concatenate([self.triangles, other.triangles]),
                          np.concatenate([self.heights, other.heights]),
                          np.concatenate([self.w, other.w]), join(self.grad, other.grad),
                          join(self.hess, other.hess))


def fix_pairs(topology: CageTopology, points: np.ndarray, order: int, outputs: MeanValueCoordinates,
              found: list) -> tuple:
    """Detect surface points among the candidate pairs found (a list of Candidates, or None,
    per chunk) and put every other pair's contribution back into the raw rows of outputs.

    points : (N,3) float64, all points of the evaluation.

    Returns the surface points: {row: (distance, triangle, barycentric (3,))}, the closest
    triangle of each (outputs.on_surface is set for them), and close : (M,) int64 the rows of
    the points within tolerances.SIGN_NEAR_SURFACE of a triangle (surface points included).
    """
    weights, gradients, hessians = outputs.sums
    on_surface = outputs.on_surface
    tri = topology.triangles
    found = [c for c in found if c is not None and len(c.points)]
    surface: dict = {}
    close = np.zeros(0, dtype=np.int64)
    if found:
        candidates = found[0]
        for other in found[1:]:
            candidates = candidates.merge(other)
        corners = topology.vertices[tri[candidates.triangles]]
        dist, bary = closest_point_on_triangle(points[candidates.points], corners[:, 0],
                                               corners[:, 1], corners[:, 2])
        touching = np.flatnonzero(dist <= SURFACE_DISTANCE * topology.diagonal)
        close = np.unique(candidates.points[dist < SIGN_NEAR_SURFACE * topology.diagonal])
        for k in touching:
            p = candidates.points[k]
            if p not in surface or dist[k] < surface[p][0]:
                surface[p] = (dist[k], candidates.triangles[k], bary[k])
        on_surface[candidates.points[touching]] = True
        kappa, far = band_kappa(topology, points[candidates.points], order)
        in_band = ~on_surface[candidates.points] & (np.abs(candidates.heights) < kappa * dist)
        # Put every candidate's contribution back into the sums: the band's interpolated one,
        # or the closed form's where the pair is off the band (surface rows are replaced below).
        # Once for all chunks: these many small numpy calls cost the same whatever the number
        # of pairs, too much per chunk (figures in docs/benchmarks.md).
        far_field = far_field_points(topology, points[candidates.points])
        for band, (width, nodes), field in (
                (in_band & ~far & ~far_field, BAND[order], False),
                (in_band & ~far & far_field, BAND[order], True),
                (in_band & far & ~far_field, FAR_BAND, False),
                (in_band & far & far_field, FAR_BAND, True)):
            if not band.any():
                continue
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                bw, bg, bh = band_terms(topology, points[candidates.points[band]],
                                        candidates.triangles[band], candidates.heights[band],
                                        dist[band], order, width, nodes, field)
            candidates.w[band] = bw.T
            if order >= 1:
                candidates.grad[band] = bg.transpose(2, 0, 1)
            if order >= 2:
                candidates.hess[band] = bh.transpose(2, 0, 1)
        keep = ~on_surface[candidates.points]
        rows = np.repeat(candidates.points[keep], 3)
        columns = tri[candidates.triangles[keep]].ravel()
        np.add.at(weights, (rows, columns), candidates.w[keep].ravel())
        if order >= 1:  # (K, component, corner) -> (K, corner, component)
            np.add.at(gradients, (rows, columns),
                      candidates.grad[keep].transpose(0, 2, 1).reshape(-1, 3))
        if order >= 2:
            full = candidates.hess[keep].transpose(0, 2, 1)[..., SYM_INDEX]
            np.add.at(hessians, (rows, columns), full.reshape(-1, 3, 3))
    return surface, close
