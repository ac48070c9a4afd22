"""The scalar order-0 path: corner weights from dot products only (no 3-vectors formed).

|u|^2 and det(A_T) are linear in [x, 1, |x|^2] (one matrix product), u_a . u_b follows from
|u_a|^2, |u_b|^2 and the edge length, |N|^2 from Lagrange's identity and every N_j . N_k from
Binet-Cauchy's.  Points where these identities lose digits are flagged for the vector path.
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
    # corners 2 0 1; and of [h (E), h q (E)]: h of the edges 0 1 2, then h q of 0 1 2.
    gather_rc: np.ndarray
    gather_h: np.ndarray
    corner_slots: tuple  # CageTopology.corner_slots for the corner-major layout j F + f
    band_offset: float  # SURFACE_DISTANCE * diagonal / BAND_KAPPA[0]
    near_vertex_sq: float
    far_sq: float


def build_scalar_tables(topology: CageTopology) -> ScalarTables:
    centre = topology.centre
    p = topology.vertices - centre
    tri = topology.triangles
    t0, t1, t2 = (p[tri[:, k]] for k in range(3))
    m = np.cross(t1 - t0, t2 - t0)
    scale = 1.0 / (BAND_KAPPA[0] * 2.0 * topology.areas)
    rows = [
        np.hstack([-m, (t0 * m).sum(1, keepdims=True), np.zeros((len(m), 1))]) * scale[:, None],
        np.hstack([-2.0 * p, (p * p).sum(1, keepdims=True), np.ones((len(p), 1))]),  # |p - x|^2
    ]
    edges = topology.edges
    n_vertices, n_edges, n_triangles = len(p), len(edges), len(tri)
    edge = p[edges[:, 1]] - p[edges[:, 0]]
    te = topology.triangle_edges % n_edges
    gather_rc = np.concatenate([n_vertices + te[:, j] for j in range(3)]
                               + [tri[:, k] for k in (2, 0, 1)])
    gather_h = np.concatenate([te[:, j] for j in range(3)] + [n_edges + te[:, j] for j in range(3)])
    corner_slots = tuple((index % 3) * n_triangles + index // 3
                         for index in topology.corner_slots)
    diagonal = topology.diagonal
    return ScalarTables(linear=np.ascontiguousarray(np.vstack(rows)),
                        half_scale=0.5 * scale[:, None],
                        edge_length_sq=(edge * edge).sum(1, keepdims=True),
                        edge_ends=np.concatenate([edges[:, 0], edges[:, 1]]),
                        gather_rc=gather_rc, gather_h=gather_h, corner_slots=corner_slots,
                        band_offset=SURFACE_DISTANCE * diagonal / BAND_KAPPA[0],
                        near_vertex_sq=(SCALAR_NEAR_VERTEX * diagonal) ** 2,
                        far_sq=(SCALAR_FAR * diagonal) ** 2)


def corner_weights(topology: CageTopology, tables: ScalarTables, x: np.ndarray,
                   offset: int, kappa: float = BAND_KAPPA[0], zero: bool = True):
    """Order-0 corner weights from dot products only: w (3,F,P) corner-major, slow (P,),
    candidates.

    With R_k = |u_k|^2 and c_j = u_{j+1} . u_{j+2} = (R_{j+1} + R_{j+2} - |edge_j|^2) / 2:
    |N_j|^2 = R_{j+1} R_{j+2} - c_j^2 (Lagrange) and N_j . N_k = c_j c_k - c_l R_l
    (Binet-Cauchy), so w_j = sum_k h_k N_j . N_k / det with h_k = theta_k / (2 |N_k|).  These
    cancel near a vertex, near an edge's segment and far away: such points are flagged `slow`
    for the vector path (as are points where theta came out NaN, beside an edge).  Values of
    the three corners (edges) are stacked so that each step is one numpy call over 3F rows:
    numpy's per-call overhead, not arithmetic, bounds how small (cache-resident) a chunk can be.
    The returned w is scratch space of this thread, valid until its next call.  kappa : the band
    width the candidates must cover (a superset of |h| < kappa dist); zero : take the candidates'
    contributions out of w (else the caller does).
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

    # mode="clip" on every take: with the default "raise", take buffers its output (3x slower).
    ends = np.take(r_sq, tables.edge_ends, axis=0, mode="clip",
                   out=ws.get("ends", (2 * n_edges, n)))
    ra, rb = ends[:n_edges], ends[n_edges:]
    np.add(ra, rb, out=c)
    c -= tables.edge_length_sq
    c *= 0.5
    ra *= rb
    q = np.multiply(c, c, out=rb)
    np.subtract(ra, q, out=q)
    s = np.sqrt(q, out=ra)
    hh = ws.get("hh", (2 * n_edges, n))  # [h (E), h q (E)]
    h = np.arctan2(s, c, out=hh[:n_edges])
    # Beside an edge's segment: sin(theta) < SCALAR_NEAR_EDGE with theta near pi.  Within about
    # sqrt(eps) |edge| of the segment, Lagrange's |N|^2 = R_a R_b - c^2 rounds below zero and theta
    # is NaN: written as "not <=" so that those points are flagged too (NaN > x is False).
    slow = ~(h.max(axis=0) <= np.pi - SCALAR_NEAR_EDGE)
    nearest = r_sq.min(axis=0)
    slow |= nearest < tables.near_vertex_sq
    slow |= nearest > tables.far_sq
    np.multiply(h, s, out=hh[n_edges:])  # theta |N| = h q
    h /= s  # theta / |N|; the 1/2 of h = theta / (2 |N|) is in half_scale

    shape = (n_triangles, n)
    cr = np.take(linear[n_triangles:], tables.gather_rc, axis=0, mode="clip",
                 out=ws.get("cr", (6 * n_triangles, n)))
    cc = cr[:3 * n_triangles].reshape((3,) + shape)  # c0 c1 c2
    rr = cr[3 * n_triangles:].reshape((3,) + shape)  # R2 R0 R1
    hs = np.take(hh, tables.gather_h, axis=0, mode="clip",
                 out=ws.get("hs", (6 * n_triangles, n)))
    hc = hs[:3 * n_triangles].reshape((3,) + shape)  # h0 h1 h2
    hq = hs[3 * n_triangles:].reshape((3,) + shape)  # h q of 0 1 2
    # Corner-shifted products are taken in two pieces (no shifted copies): index j + 1 is
    # [1:3] then [0], index j + 2 is [2] then [0:2].
    # g_j = N_j . N_{j+1} = c_j c_{j+1} - c_{j+2} R_{j+2}
    g = ws.get("g", (3,) + shape)
    np.multiply(cc[0:2], cc[1:3], out=g[0:2])
    np.multiply(cc[2], cc[0], out=g[2])
    rr[0] *= cc[2]
    rr[1:3] *= cc[0:2]
    g -= rr
    # w_j = h_j q_j + h_{j+1} g_j + h_{j+2} g_{j+2}
    w = ws.get("w", (3,) + shape)
    np.multiply(hc[1:3], g[0:2], out=w[0:2])
    np.multiply(hc[0], g[2], out=w[2])
    product = np.multiply(hc, g, out=rr)
    w[0] += product[2]
    w[1:3] += product[0:2]
    w += hq

    # Band and surface candidates: |h_T| < kappa (|x - centre| + radius) + tol, a superset of
    # |h_T| < kappa dist(x, T) and of |h_T| <= tol (|det| scale_T = |h_T| / kappa).
    bound = np.sqrt(augmented[4])
    bound += topology.radius
    bound *= kappa / BAND_KAPPA[0]
    bound += tables.band_offset
    inv_det = ws.get("inv_det", shape)
    near = np.less(np.abs(det, out=inv_det), bound, out=ws.get("near", shape, bool))
    np.divide(tables.half_scale, det, out=inv_det)
    w *= inv_det
    flat = np.flatnonzero(near)
    triangle_index, point_index = np.divmod(flat, n)
    candidates = Candidates(offset + point_index, triangle_index,
                            -BAND_KAPPA[0] * det[triangle_index, point_index],
                            w[:, triangle_index, point_index].T, None, None)
    if zero:
        w[:, triangle_index, point_index] = 0.0
    return w, slow, candidates

