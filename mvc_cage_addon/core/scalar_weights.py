# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The scalar order-0 path: corner weights from dot products only (no 3-vectors formed).

|u|^2 and det(A_T) are linear in [x, 1, |x|^2] (one matrix product), u_a . u_b follows from
|u_a|^2, |u_b|^2 and the edge length, |N|^2 from Lagrange's identity and every N_j . N_k from
Binet-Cauchy's.  Points where these identities lose digits are flagged for the vector path.

Example (raw corner weights of a tetrahedron at one point, corner-major (3,F,P)):

    >>> import numpy as np
    >>> from mvc_cage_addon.core.cage import prepare_cage
    >>> from mvc_cage_addon.core.scalar_weights import corner_weights, scalar_tables
    >>> cage = prepare_cage(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
    ...                     [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> w, needs_vector, candidates, terms = corner_weights(
    ...     cage, scalar_tables(cage), np.array([[0.1, 0.2, 0.3]]), offset=0)
    >>> w.shape, needs_vector.tolist(), terms.gram.shape
    ((3, 4, 1), [False], (3, 4, 1))
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cage import CageTopology
from .support_plane import Candidates
from .tolerances import (
    BAND_KAPPA,
    SCALAR_FAR,
    SCALAR_NEAR_EDGE,
    SCALAR_NEAR_VERTEX,
    SURFACE_DISTANCE,
)
from .workspace import workspace


@dataclass(frozen=True)
class ScalarTables:
    """Constant tables of the scalar order-0 path (see corner_weights).

    linear : (F+V, 5) rows giving det(A_T) * scale_T and |u_i|^2 as linear forms of
    [x, 1, |x|^2] (coordinates centred on CageTopology.centre), scale_T =
    1 / (BAND_KAPPA[0] 2 area_T), so that the band test is |row| < a bound per point.
    """

    linear: np.ndarray
    half_scale: np.ndarray  # (F,1) scale_T / 2
    edge_length_sq: np.ndarray  # (E,1) |p_b - p_a|^2
    edge_ends: np.ndarray  # (2E,) [edges[:, 0], edges[:, 1]]
    # (6F,) rows of [|u|^2 (V), c (E)]: c of the edges opposite corners 0 1 2, then |u|^2 of
    # corners 2 0 1; and of [F (E), F q (E)]: F of the edges 0 1 2, then F q of 0 1 2.
    gather_rc: np.ndarray
    gather_f: np.ndarray
    corner_slots: tuple  # CageTopology.corner_slots for the corner-major layout j F + f
    band_offset: float  # SURFACE_DISTANCE * diagonal / BAND_KAPPA[0]
    near_vertex_sq: float
    far_sq: float


def scalar_tables(topology: CageTopology) -> ScalarTables:
    """The constant tables of corner_weights for this cage, built once and kept on it."""
    return topology.derived_table("scalar_tables", build_scalar_tables)


def build_scalar_tables(topology: CageTopology) -> ScalarTables:
    """The constant tables of corner_weights for this cage (scalar_tables keeps them)."""
    centre = topology.centre
    p = topology.vertices - centre
    tri = topology.triangles
    t0, t1, t2 = (p[tri[:, k]] for k in range(3))
    area_normal = np.cross(t1 - t0, t2 - t0)  # 2 area_T n_T
    scale = 1.0 / (BAND_KAPPA[0] * 2.0 * topology.areas)
    rows = [  # det(A_T) = (p_0 - x) . area_normal
        np.hstack([-area_normal, (t0 * area_normal).sum(1, keepdims=True),
                   np.zeros((len(area_normal), 1))]) * scale[:, None],
        np.hstack([-2.0 * p, (p * p).sum(1, keepdims=True), np.ones((len(p), 1))]),  # |p - x|^2
    ]
    edges = topology.edges
    n_vertices, n_edges, n_triangles = len(p), len(edges), len(tri)
    edge = p[edges[:, 1]] - p[edges[:, 0]]
    te = topology.triangle_edges % n_edges
    gather_rc = np.concatenate([n_vertices + te[:, j] for j in range(3)]
                               + [tri[:, k] for k in (2, 0, 1)])
    gather_f = np.concatenate([te[:, j] for j in range(3)] + [n_edges + te[:, j] for j in range(3)])
    corner_slots = tuple((index % 3) * n_triangles + index // 3
                         for index in topology.corner_slots)
    diagonal = topology.diagonal
    return ScalarTables(linear=np.ascontiguousarray(np.vstack(rows)),
                        half_scale=0.5 * scale[:, None],
                        edge_length_sq=(edge * edge).sum(1, keepdims=True),
                        edge_ends=np.concatenate([edges[:, 0], edges[:, 1]]),
                        gather_rc=gather_rc, gather_f=gather_f, corner_slots=corner_slots,
                        band_offset=SURFACE_DISTANCE * diagonal / BAND_KAPPA[0],
                        near_vertex_sq=(SCALAR_NEAR_VERTEX * diagonal) ** 2,
                        far_sq=(SCALAR_FAR * diagonal) ** 2)


@dataclass(frozen=True)
class OrderZeroTerms:
    """What corner_weights computes on the way that the scalar order-1 path (scalar_gradients)
    reuses.  Views into this thread's workspace: valid until its next corner_weights call.

    Per cage vertex i, edge e = (a, b) and triangle T, with the corner (or edge) j = 0 1 2 of
    T on the first axis of the (3,F,P) arrays:
    r_sq : (V,P) R_i = |u_i|^2.  c : (E,P) u_a . u_b.  s : (E,P) |N_e|.  q : (E,P) |N_e|^2.
    f : (E,P) F_e = theta_e / |N_e|.  gram : (3,F,P) G_{j,j+1} = N_j . N_{j+1}.
    c_tri, f_tri : (3,F,P) c and F of the edge opposite corner j.  det_scale : (F,P)
    1 / (2 det A_T).
    """

    r_sq: np.ndarray
    c: np.ndarray
    s: np.ndarray
    q: np.ndarray
    f: np.ndarray
    gram: np.ndarray
    c_tri: np.ndarray
    f_tri: np.ndarray
    det_scale: np.ndarray


def corner_weights(topology: CageTopology, tables: ScalarTables, x: np.ndarray,
                   offset: int, kappa: float = BAND_KAPPA[0], remove_candidates: bool = True):
    """Order-0 corner weights from dot products only, for the points x (P,3) float64 of the
    chunk whose first global row is offset.

    Returns w : (3,F,P) float64 corner-major (scratch space of this thread, valid until its
    next call), needs_vector : (P,) bool, the points to hand to the vector path, candidates :
    support_plane.Candidates, and the OrderZeroTerms the order-1 path reuses.

    With R_k = |u_k|^2 and c_j = u_{j+1} . u_{j+2} = (R_{j+1} + R_{j+2} - |edge_j|^2) / 2:
    |N_j|^2 = R_{j+1} R_{j+2} - c_j^2 (Lagrange) and N_j . N_k = c_j c_k - c_l R_l
    (Binet-Cauchy), so w_j = sum_k F_k N_j . N_k / (2 det) with F_k = theta_k / |N_k|.  These
    cancel near a vertex, near an edge's segment and far away: such points need the vector path
    (as do points where theta comes out NaN beside an edge, and rows whose total comes out NaN:
    evaluate_chunk adds those).
    Values of the three corners (edges) are stacked so that each step is one numpy call over 3F
    rows: numpy's per-call overhead, not arithmetic, bounds how small (cache-resident) a chunk
    can be.  kappa : the band width the candidates must cover (a superset of |h| < kappa dist);
    remove_candidates : take the candidates' contributions out of w (else the caller does).
    """
    ws = workspace
    n_vertices, n_edges, n_triangles = (len(topology.vertices), len(topology.edges),
                                        len(topology.triangles))
    n = len(x)
    xc = x - topology.centre
    augmented = ws.get("augmented", (5, n))
    augmented[:3] = xc.T
    augmented[3] = 1.0
    np.einsum("ij,ij->i", xc, xc, out=augmented[4])
    # rows: det(A_T) * scale_T (F), |u_i|^2 (V), c_e (E)
    linear = ws.get("linear", (n_triangles + n_vertices + n_edges, n))
    np.matmul(tables.linear, augmented, out=linear[:n_triangles + n_vertices])
    det = linear[:n_triangles]
    r_sq = linear[n_triangles:n_triangles + n_vertices]
    c = linear[n_triangles + n_vertices:]

    # mode="clip" on every take: with the default "raise", take buffers its output (slower).
    # Per edge: R_a and R_b, then (in the same rows) s = |N| and q = |N|^2.
    edge_rows = np.take(r_sq, tables.edge_ends, axis=0, mode="clip",
                        out=ws.get("edge_s_q", (2 * n_edges, n)))
    r_a, r_b = edge_rows[:n_edges], edge_rows[n_edges:]
    np.add(r_a, r_b, out=c)
    c -= tables.edge_length_sq
    c *= 0.5
    r_a *= r_b  # R_a R_b
    c_sq = np.multiply(c, c, out=r_b)
    q = np.subtract(r_a, c_sq, out=c_sq)
    s = np.sqrt(q, out=r_a)
    f_terms = ws.get("f_terms", (2 * n_edges, n))  # [F (E); F q (E)]
    theta = np.arctan2(s, c, out=f_terms[:n_edges])
    # Beside an edge's segment: sin(theta) < SCALAR_NEAR_EDGE with theta near pi.  Within about
    # sqrt(eps) |edge| of the segment, Lagrange's |N|^2 = R_a R_b - c^2 rounds below zero and theta
    # is NaN: written as "not <=" so that those points are flagged too (NaN > x is False).
    needs_vector = ~(theta.max(axis=0) <= np.pi - SCALAR_NEAR_EDGE)
    nearest = r_sq.min(axis=0)
    needs_vector |= nearest < tables.near_vertex_sq
    needs_vector |= nearest > tables.far_sq
    np.multiply(theta, s, out=f_terms[n_edges:])  # theta |N| = F q
    f = np.divide(theta, s, out=theta)  # F = theta / |N|; the 1/2 of w is in half_scale

    shape = (n_triangles, n)
    c_and_r = np.take(linear[n_triangles:], tables.gather_rc, axis=0, mode="clip",
                      out=ws.get("c_and_r", (6 * n_triangles, n)))
    c_tri = c_and_r[:3 * n_triangles].reshape((3,) + shape)  # c0 c1 c2
    r_tri = c_and_r[3 * n_triangles:].reshape((3,) + shape)  # R2 R0 R1
    f_and_fq = np.take(f_terms, tables.gather_f, axis=0, mode="clip",
                       out=ws.get("f_and_fq", (6 * n_triangles, n)))
    f_tri = f_and_fq[:3 * n_triangles].reshape((3,) + shape)  # F0 F1 F2
    fq_tri = f_and_fq[3 * n_triangles:].reshape((3,) + shape)  # F q of 0 1 2
    # Corner-shifted products are taken in two pieces (no shifted copies): index j + 1 is
    # [1:3] then [0], index j + 2 is [2] then [0:2].
    # gram_j = N_j . N_{j+1} = c_j c_{j+1} - c_{j+2} R_{j+2}
    gram = ws.get("gram", (3,) + shape)
    np.multiply(c_tri[0:2], c_tri[1:3], out=gram[0:2])
    np.multiply(c_tri[2], c_tri[0], out=gram[2])
    c_r = r_tri  # c_{j+2} R_{j+2}, in place of R (not needed after)
    c_r[0] *= c_tri[2]
    c_r[1:3] *= c_tri[0:2]
    gram -= c_r
    # w_j = F_j q_j + F_{j+1} gram_j + F_{j+2} gram_{j+2}
    w = ws.get("w", (3,) + shape)
    np.multiply(f_tri[1:3], gram[0:2], out=w[0:2])
    np.multiply(f_tri[0], gram[2], out=w[2])
    product = np.multiply(f_tri, gram, out=c_r)
    w[0] += product[2]
    w[1:3] += product[0:2]
    w += fq_tri

    # Band and surface candidates: |h_T| < kappa (|x - centre| + radius) + tol, a superset of
    # |h_T| < kappa dist(x, T) and of |h_T| <= tol (|det| scale_T = |h_T| / kappa).
    bound = np.sqrt(augmented[4])
    bound += topology.radius
    bound *= kappa / BAND_KAPPA[0]
    bound += tables.band_offset
    det_scale = ws.get("det_scale", shape)
    # |det| in det_scale's rows before they get 1 / (2 det A_T).
    near = np.less(np.abs(det, out=det_scale), bound, out=ws.get("near", shape, bool))
    np.divide(tables.half_scale, det, out=det_scale)
    w *= det_scale
    flat = np.flatnonzero(near)
    triangle_index, point_index = np.divmod(flat, n)
    candidates = Candidates(offset + point_index, triangle_index,
                            -BAND_KAPPA[0] * det[triangle_index, point_index],
                            w[:, triangle_index, point_index].T, None, None)
    if remove_candidates:
        w[:, triangle_index, point_index] = 0.0
    terms = OrderZeroTerms(r_sq=r_sq, c=c, s=s, q=q, f=f, gram=gram, c_tri=c_tri, f_tri=f_tri,
                           det_scale=det_scale)
    return w, needs_vector, candidates, terms
