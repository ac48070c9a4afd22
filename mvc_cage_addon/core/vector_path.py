# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The vector formulas: per (point, edge) and per (point, triangle) terms with their closed-form
Jacobians and Hessians (the errata's corrected eq. 16/17).

Every point at order 2, and the points the scalar paths hand back at orders 0 and 1, take these.
Arrays are laid out component first and points last: a (3,V,P) array holds the vectors from P
points to V cage vertices.  Symmetric 3x3 Hessians are stored as their 6 upper-triangle
components in SYM order.

Example (the raw corner weights of a tetrahedron at one point; their sum is the raw W > 0):

    >>> import numpy as np
    >>> from mvc_cage_addon.core.cage import prepare_cage
    >>> from mvc_cage_addon.core.vector_path import corner_terms
    >>> cage = prepare_cage(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
    ...                     [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> w, grad, hess, det, r_t0_sq = corner_terms(cage, np.array([[0.1, 0.2, 0.3]]), order=1)
    >>> w.shape, grad.shape, hess is None, bool(w.sum() > 0)
    ((4, 3, 1), (3, 4, 3, 1), True, True)
"""

from __future__ import annotations

import numpy as np

from . import series
from .cage import CageTopology
from .workspace import workspace

# Upper-triangle components of a symmetric 3x3 matrix, in storage order.
SYM = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
SYM_INDEX = np.array([[0, 3, 4], [3, 1, 5], [4, 5, 2]])

# Added to |N| before dividing: leaves every |N| > 1e-284 unchanged and turns 0/0 into 0.
_TINY = 1e-300


def dot3(a, b):
    """a . b for a, b : (3,...) float64 (or sequences of three arrays); returns (...) float64.

    Sum over the first axis of a * b (faster here than einsum for three components).
    """
    result = a[0] * b[0]
    result += a[1] * b[1]
    result += a[2] * b[2]
    return result


def cross3(a, b) -> tuple:
    """a x b for a, b : (3,...) float64 (or sequences of three arrays); returns a tuple of
    three (...) float64 arrays."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _skew(e):
    """[e]_x as a nested tuple of (…) arrays: skew[k][l] (zeros as the float 0.0)."""
    return ((0.0, -e[2], e[1]), (e[2], 0.0, -e[0]), (-e[1], e[0], 0.0))


def edge_terms(a: np.ndarray, b: np.ndarray, ra: np.ndarray, rb: np.ndarray, e: np.ndarray,
               order: int, far_field: bool = False) -> tuple:
    """g = F N / 2 and its Jacobian and Hessian for the directed edge from a to b.

    a, b : (3,...) float64 vectors from the point to the edge's ends; ra, rb : (...) float64
    their norms; e : (3,...) float64 b - a (broadcastable).  Returns N (3,...), g (3,...),
    Jg (3,3,...) with Jg[k, l] = d g_k / d eta_l and Hg (3,6,...) in SYM storage, all float64;
    None for orders not asked for.  far_field : form N as a x e instead of a x b (the same
    vector; far from the edge a x b cancels and loses eps r / |e|, tolerances.FAR_FIELD).
    """
    normal = np.empty(np.broadcast_shapes(a.shape, b.shape))
    n0, n1, n2 = normal
    right = e if far_field else b
    np.multiply(a[1], right[2], out=n0)
    n0 -= a[2] * right[1]
    np.multiply(a[2], right[0], out=n1)
    n1 -= a[0] * right[2]
    np.multiply(a[0], right[1], out=n2)
    n2 -= a[1] * right[0]
    c = dot3(a, b)
    s = np.sqrt(dot3(normal, normal))
    length = ra * rb
    theta = np.arctan2(s, c)
    # F = theta / |N| = eq2(theta) / L has no cancellation; only s = 0 (the point on the line
    # through the edge) needs the limit 1/c, and there N = 0, so g = 0 whatever F is.
    f = theta / (s + _TINY)
    if order >= 1:
        degenerate = s == 0.0
        if degenerate.any():
            f = np.where(degenerate, 1.0 / np.where(c == 0.0, 1.0, c), f)
    half_f = np.multiply(f, 0.5, out=f)
    g = normal * half_f
    if order == 0:
        return normal, g, None, None

    inv_l2 = 1.0 / (length * length)
    sin = s / length
    cos = c / length
    e1 = series.eq1(theta, sin, cos)
    e1_l3 = e1 * inv_l2 / length
    n_cross_e = cross3((n0, n1, n2), e)  # grad q / 2
    sum_ab = (a[0] + b[0], a[1] + b[1], a[2] + b[2])  # -grad c
    grad_f = [e1_l3 * n_cross_e[k] + sum_ab[k] * inv_l2 for k in range(3)]
    skew = _skew(e)
    jg = np.empty((3, 3) + theta.shape)
    for k in range(3):
        half_n = 0.5 * normal[k]
        for col in range(3):
            np.multiply(half_n, grad_f[col], out=jg[k, col])
            if k != col:
                jg[k, col] += half_f * skew[k][col]
    if order == 1:
        return normal, g, jg, None

    e4 = series.eq4(theta, sin, cos)
    # The F_qq, F_qc, F_cc terms of H F, halved once here (hg = H(F N) / 2): c_qq = -eq4 / (2 L^5)
    # on (N x e)(N x e)^t, c_qc = -1 / L^4 on the cross terms, c_cc = c / L^4 on (a + b)(a + b)^t.
    half_inv_l4 = inv_l2 * inv_l2
    half_inv_l4 *= 0.5
    c_qq = -e4 * half_inv_l4 / length
    c_qc = -2.0 * half_inv_l4
    c_cc = 2.0 * c * half_inv_l4
    half_e1_l3 = 0.5 * e1_l3
    e_sq = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
    diagonal = half_e1_l3 * e_sq - inv_l2
    # H F / 2 = sum over (p, r) of A_p (N x e)_r + B_p (a + b)_r - e1_l3 e_p e_r / 2 (+ diagonal),
    # with A = c_qq (N x e) + c_qc (a + b), B = c_qc (N x e) + c_cc (a + b).
    a_vec = [c_qq * n_cross_e[p] + c_qc * sum_ab[p] for p in range(3)]
    b_vec = [c_qc * n_cross_e[p] + c_cc * sum_ab[p] for p in range(3)]
    hg = np.empty((3, 6) + theta.shape)
    half_grad_f = [0.5 * component for component in grad_f]
    for index, (p, r) in enumerate(SYM):
        hf = a_vec[p] * n_cross_e[r]
        hf += b_vec[p] * sum_ab[r]
        hf -= half_e1_l3 * (e[p] * e[r])
        if p == r:
            hf += diagonal
        for k in range(3):
            term = np.multiply(normal[k], hf, out=hg[k, index])
            if k != p:
                term += skew[k][p] * half_grad_f[r]
            if k != r:
                term += skew[k][r] * half_grad_f[p]
    return normal, g, jg, hg


def _corner_sum(values: np.ndarray) -> np.ndarray:
    """Sum of values : (...,3,P) over the corner axis: (...,P).  Explicit adds: a numpy sum over
    this short axis is slower (small inner loops)."""
    total = values[..., 0, :] + values[..., 1, :]
    total += values[..., 2, :]
    return total


def triangle_terms(normals: list, det: np.ndarray, m: np.ndarray, jm: np.ndarray | None,
                   hm: np.ndarray | None, order: int) -> tuple:
    """Corner contributions w_j^T and derivatives from the triangle's m and its derivatives.

    normals : three (3,...,P) float64 arrays N_j; det : (...,P) det(A_T); m : (3,...,P);
    jm : (3,3,...,P) or None; hm : (3,6,...,P) or None.  Returns w (...,3,P), grad (3,...,3,P)
    and hess (6,...,3,P) float64 (None for orders not asked for): the corner j on the
    second-to-last axis.
    """
    inv_det = 1.0 / det
    lead, last = det.shape[:-1], det.shape[-1:]
    w = np.empty(lead + (3,) + last)
    for j, nj in enumerate(normals):
        np.multiply(dot3(nj, m), inv_det, out=w[..., j, :])
    if order == 0:
        return w, None, None
    w_total = _corner_sum(w)
    grad = np.empty((3,) + lead + (3,) + last)
    for j, nj in enumerate(normals):
        for col in range(3):
            value = np.einsum("k...,k...->...", nj, jm[:, col])
            value += w_total * nj[col]
            np.multiply(value, inv_det, out=grad[col, ..., j, :])
    if order == 1:
        return w, grad, None
    grad_total = _corner_sum(grad)
    hess = np.empty((6,) + lead + (3,) + last)
    for j, nj in enumerate(normals):
        for index, (p, r) in enumerate(SYM):
            value = np.einsum("k...,k...->...", nj, hm[:, index])
            value += grad_total[r] * nj[p]
            value += grad_total[p] * nj[r]
            np.multiply(value, inv_det, out=hess[index, ..., j, :])
    return w, grad, hess


def triangle_normals(topology: CageTopology) -> np.ndarray:
    """(F,3) float64 (p1 - p0) x (p2 - p0) of every triangle (twice its area times its unit
    normal)."""
    corners = topology.vertices[topology.triangles]
    return np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])


def far_field_det(normals: np.ndarray, u0: np.ndarray) -> np.ndarray:
    """det(A_T) = u_0 . (u_1 x u_2) as n_T . u_0, without the cancellation of the triple product
    far away.  normals : (F,3) float64 triangle_normals; u0 : (3,F,...) float64 the vectors from
    the points to each triangle's corner 0.  Returns (F,...) float64."""
    return dot3(u0, normals.T.reshape((3, -1) + (1,) * (u0.ndim - 2)))


def corner_terms(topology: CageTopology, x: np.ndarray, order: int,
                 far_field: bool = False) -> tuple:
    """Corner contributions of every triangle at the points x : (P,3) float64, by the vector
    formulas.

    Returns w : (F,3,P), grad : (3,F,3,P) or None, hess : (6,F,3,P) or None (SYM order),
    det : (F,P) det(A_T), and r_t0_sq : (F,P) |u_{t[0]}|^2, all float64; the corner j on the
    second-to-last axis.  Some are scratch arrays of this thread (valid until its next call).
    far_field : the form for points far from the cage (edge_terms, tolerances.FAR_FIELD).
    """
    vertices = topology.vertices
    edges = topology.edges
    tri = topology.triangles
    te = topology.triangle_edges
    # (3, V, P): vectors from the points to the cage vertices, and their norms (V, P).
    u = vertices.T[:, :, None] - x.T[:, None, :]
    r = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    e = (vertices[edges[:, 1]] - vertices[edges[:, 0]]).T[:, :, None]
    normal, g, jg, hg = edge_terms(u[:, edges[:, 0]], u[:, edges[:, 1]], r[edges[:, 0]],
                                   r[edges[:, 1]], e, order, far_field)

    n_edges, n_triangles = len(edges), len(tri)

    def triangle_sum(values, name):
        """sum_j of the signed edge values over each triangle's edges, in this thread's
        scratch arrays (valid until the next call of the same name)."""
        lead, n = values.shape[:-2], values.shape[-1]
        signed = workspace.get(name + "_signed", lead + (2 * n_edges, n))
        signed[..., :n_edges, :] = values
        np.negative(values, out=signed[..., n_edges:, :])
        total = np.take(signed, te[:, 0], axis=-2, mode="clip",
                        out=workspace.get(name, lead + (n_triangles, n)))
        part = workspace.get(name + "_part", lead + (n_triangles, n))
        for j in (1, 2):
            total += np.take(signed, te[:, j], axis=-2, mode="clip", out=part)
        return total

    normal_d = np.concatenate([normal, -normal], axis=-2)
    normals = [np.take(normal_d, te[:, j], axis=-2) for j in range(3)]
    m = triangle_sum(g, "vector_m")
    jm = triangle_sum(jg, "vector_jm") if order >= 1 else None
    hm = triangle_sum(hg, "vector_hm") if order >= 2 else None
    if far_field:
        det = far_field_det(triangle_normals(topology), u[:, tri[:, 0]])
    else:
        det = dot3(u[:, tri[:, 0]], normals[0])  # (F,P)
    w, grad, hess = triangle_terms(normals, det, m, jm, hm, order)
    r_t0 = r[tri[:, 0]]
    return w, grad, hess, det, np.multiply(r_t0, r_t0, out=r_t0)

