# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The scalar order-1 path: gradients in each triangle's basis u_0, u_1, u_2 with scalar
coefficients, summed into vertices by one small matrix product per vertex (BLAS).

It starts from the order-0 path's intermediates (scalar_weights.OrderZeroTerms).

Example (raw weights and gradients of one point written into the outputs, as a chunk does):

    >>> import numpy as np
    >>> from mvc_cage_addon.core.cage import prepare_cage
    >>> from mvc_cage_addon.core.outputs import MeanValueCoordinates
    >>> from mvc_cage_addon.core.scalar_gradients import gradient_tables, write_rows
    >>> from mvc_cage_addon.core.scalar_weights import scalar_tables
    >>> cage = prepare_cage(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
    ...                     [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> outputs = MeanValueCoordinates.allocate(1, 4, order=1, unnormalised=False)
    >>> needs_vector, candidates, total = write_rows(
    ...     cage, scalar_tables(cage), gradient_tables(cage), np.array([[0.1, 0.2, 0.3]]),
    ...     slice(0, 1), outputs)
    >>> outputs.gradients.shape, needs_vector.tolist(), bool(total[0] > 0)
    ((1, 4, 3), [False], True)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import series
from .cage import CageTopology
from .corner_sums import write_raw_rows, write_vertex_rows
from .geometry import closest_point_on_triangle
from .outputs import MeanValueCoordinates
from .scalar_weights import ScalarTables, corner_weights, scalar_tables
from .tolerances import BAND_KAPPA, SCALAR_EQ1_SWITCH, SCALAR_GRADIENT_NEAR_SURFACE
from .vector_path import cross3
from .workspace import workspace


@dataclass(frozen=True)
class GradientTables:
    """Constant tables of the scalar order-1 path's vertex sums (see write_rows).

    classes : per valence v, (slots, rows, constants, omega_rows, normal_constants): slots, a
    slice of CageTopology.slot_vertices; rows (U_v * 3v,) rows of the coefficients (9F + F, P):
    beta (3 o, 3F) flattened as o 3F + j F + f, then omega / 2 (F); constants (U_v, 4, 3v):
    [p - centre; 1] of the vertex t[f, j + o]; omega_rows (U_v * v,) 9F + f of the vertex's
    corners; normal_constants (U_v, 6, v): 2 [A_j; e_j] of those corners (see
    write_rows).
    oriented_rows : (6F,) rows of [alpha; alpha'] (2E) giving A_j (on u_{j+1}) then B_j (on
    u_{j+2}) for the edges j = 0 1 2 as the triangle runs them.
    corner_vertices : (3F,) t[:, 0], t[:, 1], t[:, 2].
    """

    classes: tuple
    oriented_rows: np.ndarray
    corner_vertices: np.ndarray


def gradient_tables(topology: CageTopology) -> GradientTables:
    """The constant tables of write_rows for this cage (with the scalar tables they extend),
    built once and kept on it."""
    tables = scalar_tables(topology)
    return topology.derived_table("gradient_tables",
                                  lambda cage: build_gradient_tables(cage, tables))


def build_gradient_tables(topology: CageTopology, tables: ScalarTables) -> GradientTables:
    """The constant tables of write_rows for this cage, given its scalar tables
    (gradient_tables keeps them)."""
    tri = topology.triangles
    n_triangles = len(tri)
    p = topology.vertices - topology.centre
    slots = tables.corner_slots
    valence = np.zeros(len(topology.slot_vertices), dtype=np.int64)
    for corner_slot in slots:
        valence[:len(corner_slot)] += 1
    classes = []
    for v in np.unique(valence)[::-1]:
        members = np.flatnonzero(valence == v)
        corners = np.stack([slots[k][members] for k in range(v)], axis=1)  # (U_v, v), j F + f
        j, f = np.divmod(corners, n_triangles)
        offsets = np.arange(3)
        # rows[u, k, o] and the vertex t[f, j + o] it multiplies.
        rows = offsets[None, None, :] * 3 * n_triangles + corners[:, :, None]
        vertex = tri[f[:, :, None], (j[:, :, None] + offsets) % 3]
        constants = np.concatenate([p[vertex], np.ones(vertex.shape + (1,))], axis=-1)
        constants = constants.reshape(len(members), 3 * v, 4).transpose(0, 2, 1)
        # N_j = A_j + e_j x x (centred): A_j = p_{j+1} x p_{j+2}, e_j = p_{j+2} - p_{j+1}.
        after, before = p[tri[f, (j + 1) % 3]], p[tri[f, (j + 2) % 3]]  # (U_v, v, 3)
        cross = np.stack(cross3(np.moveaxis(after, -1, 0), np.moveaxis(before, -1, 0)), axis=-1)
        normal_constants = 2.0 * np.concatenate([cross, before - after], axis=-1)
        # Valences decrease along the slots, so each class is a contiguous range of them.
        classes.append((slice(members[0], members[-1] + 1), rows.ravel(),
                        np.ascontiguousarray(constants), (9 * n_triangles + f).ravel(),
                        np.ascontiguousarray(normal_constants.transpose(0, 2, 1))))
    te = topology.triangle_edges  # doubled-list index d: A_j = alpha_d, B_j = alpha_(d+E mod 2E)
    n_edges = len(topology.edges)
    oriented_rows = np.concatenate([te[:, j] for j in range(3)]
                                   + [(te[:, j] + n_edges) % (2 * n_edges) for j in range(3)])
    return GradientTables(tuple(classes), oriented_rows,
                          np.concatenate([tri[:, j] for j in range(3)]))


def near_surface(topology: CageTopology, x: np.ndarray, candidates, offset: int,
                 distance: float) -> np.ndarray:
    """Local rows (M,) int64 of the points x : (P,3) float64 closer than `distance` to a
    triangle, among the candidate pairs (support_plane.Candidates with global rows from
    `offset`; they include every pair whose support plane is that close)."""
    close = np.flatnonzero(np.abs(candidates.heights) < distance)
    if not len(close):
        return close
    rows = candidates.points[close] - offset
    corners = topology.vertices[topology.triangles[candidates.triangles[close]]]
    dist, _ = closest_point_on_triangle(x[rows], corners[:, 0], corners[:, 1], corners[:, 2])
    return np.unique(rows[dist < distance])


def write_rows(topology: CageTopology, tables: ScalarTables,
               gradient_tables: GradientTables, x: np.ndarray, piece: slice,
               outputs: MeanValueCoordinates) -> tuple:
    """Order 1 by the scalar path: writes the raw weights and gradients of rows `piece` of
    outputs for the points x : (P,3) float64.  Returns needs_vector : (P,) bool, the points to
    hand to the vector path, candidates (support_plane.Candidates, global rows, with grad set)
    and total : (P,) float64, each row's raw weight sum W.

    With H_e = theta_e / (2 |N_e|) and G_jk = N_j . N_k, w_j = sum_e H_e G_je / D and
    D grad w_j = sum_e G_je grad H_e + W N_j + N_j x eps,  eps = sum_e H_e (b_e - a_e),
    W = sum_j w_j (the W N_j and N_j x eps terms are sum_e H_e grad G_je less the gradient of D).
    The first and last terms lie in the basis u_0, u_1, u_2 of the triangle with scalar
    coefficients: grad H_e = alpha_e u_a + alpha'_e u_b from grad |u|^2 = -2 u and
    grad (u_a . u_b) = -(u_a + u_b); N_j x eps = t_{j+1} u_{j+2} - t_{j+2} u_{j+1},
    t_m = u_m . eps.  So grad w_j = sum_o beta_{j,o} u_{j+o} + omega N_j with omega = W / D and
    N_j = A_j + e_j x x (A_j = p_{j+1} x p_{j+2}, e_j = p_{j+2} - p_{j+1}).  The vertex sums,
    sum beta (p - x) and sum omega (A + e x x), are small matrix products per vertex with the
    constants [p; 1] and [A; e] (BLAS), then a few operations with x per vertex, instead of
    3-term sums per corner and component.  (N_j = sum_k G_jk u_k / D would lose (L / h)^2 at a
    height h over a face.)
    """
    ws = workspace
    n_edges, n_triangles = len(topology.edges), len(topology.triangles)
    n = len(x)
    w, needs_vector, candidates, terms = corner_weights(topology, tables, x, piece.start,
                                                        kappa=BAND_KAPPA[1],
                                                        remove_candidates=False)
    needs_vector[near_surface(topology, x, candidates, piece.start,
                              SCALAR_GRADIENT_NEAR_SURFACE * topology.diagonal)] = True
    shape = (n_triangles, n)
    det_scale = terms.det_scale  # 1 / (2 D)
    r_sq, c, s, q = terms.r_sq, terms.c, terms.s, terms.q
    gram = terms.gram  # G_{j, j+1}
    c_tri = terms.c_tri  # c_j
    f_tri = terms.f_tri  # F_j = 2 H_j

    # Per edge: alpha (on u_a) and alpha' (on u_b), stacked [alpha; alpha'] (2E, P).  Four
    # scratch rows per edge, each reused once its value is no longer needed.
    edge_scratch = ws.get("edge_scratch", (4, n_edges, n))
    l_sq = np.multiply(c, c, out=edge_scratch[0])
    l_sq += q  # L^2 = c^2 + |N|^2
    inv_l = np.divide(1.0, np.sqrt(l_sq, out=edge_scratch[1]), out=edge_scratch[1])
    sin = np.multiply(s, inv_l, out=edge_scratch[2])
    theta = np.multiply(terms.f, s, out=edge_scratch[3])
    cos = np.multiply(c, inv_l, out=ws.get("edge_cos", (n_edges, n)))
    eq1 = np.multiply(cos, sin, out=cos)
    eq1 -= theta
    sin3 = np.multiply(sin, sin, out=edge_scratch[0])  # in l_sq's rows: 1/L^2 = inv_l^2
    sin3 *= sin
    eq1 /= sin3
    if theta.min() < SCALAR_EQ1_SWITCH:  # rare: an edge seen under < 1e-3 (tiny or end-on)
        small = np.flatnonzero(theta < SCALAR_EQ1_SWITCH)
        eq1.flat[small] = series.eq1_series(theta.flat[small])
    # H_q = eq1 / (4 L^3), H_c = -1 / (2 L^2); alpha = 2 H_q (c - R_b) - H_c.  Everything below
    # is kept doubled (2 alpha, 2 t, 2 beta, omega / 2) and halved once by det_scale = 1 / (2D).
    inv_l2 = np.multiply(inv_l, inv_l, out=edge_scratch[2])  # -2 H_c, in sin's rows
    four_hq = np.multiply(eq1, inv_l2, out=eq1)
    four_hq *= inv_l
    alphas = ws.get("alpha", (2 * n_edges, n))
    end_r_sq = np.take(r_sq, tables.edge_ends, axis=0, mode="clip",
                       out=ws.get("edge_ends", (2 * n_edges, n)))
    alpha, alpha_b = alphas[:n_edges], alphas[n_edges:]
    np.subtract(c, end_r_sq[n_edges:], out=alpha)
    alpha *= four_hq
    alpha += inv_l2
    np.subtract(c, end_r_sq[:n_edges], out=alpha_b)
    alpha_b *= four_hq
    alpha_b += inv_l2

    # Per triangle, oriented: A_j on u_{j+1}, B_j on u_{j+2} (doubled alphas), q_j, R_j.
    oriented = np.take(alphas, gradient_tables.oriented_rows, axis=0, mode="clip",
                       out=ws.get("oriented", (6 * n_triangles, n)))
    a_tri = oriented[:3 * n_triangles].reshape((3,) + shape)
    b_tri = oriented[3 * n_triangles:].reshape((3,) + shape)
    q_and_r = ws.get("q_and_r", (6 * n_triangles, n))
    np.take(q, tables.gather_f[:3 * n_triangles], axis=0, mode="clip",
            out=q_and_r[:3 * n_triangles])
    np.take(r_sq, gradient_tables.corner_vertices, axis=0, mode="clip",
            out=q_and_r[3 * n_triangles:])
    q_tri = q_and_r[:3 * n_triangles].reshape((3,) + shape)
    r_tri = q_and_r[3 * n_triangles:].reshape((3,) + shape)

    coefficients = ws.get("coefficients", (10 * n_triangles, n))  # [beta (9F); omega / 2 (F)]
    beta = coefficients[:9 * n_triangles].reshape((3, 3) + shape)  # [o, j]: on u_{j+o}
    half_omega = coefficients[9 * n_triangles:]  # W / (2D); normal_constants are doubled
    np.add(w[0], w[1], out=half_omega)
    half_omega += w[2]
    half_omega *= det_scale
    # phi_k = H_{k+1} - H_{k+2}; t_i = phi_i R_i + phi_{i+1} c_{i+2} + phi_{i+2} c_{i+1}.
    phi = ws.get("phi", (3,) + shape)
    t = ws.get("t", (3,) + shape)
    tmp = ws.get("tmp", shape)
    for k in range(3):
        np.subtract(f_tri[(k + 1) % 3], f_tri[(k + 2) % 3], out=phi[k])
    for i in range(3):
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        np.multiply(phi[i], r_tri[i], out=t[i])
        t[i] += np.multiply(phi[i1], c_tri[i2], out=tmp)
        t[i] += np.multiply(phi[i2], c_tri[i1], out=tmp)

    for j in range(3):
        j1, j2 = (j + 1) % 3, (j + 2) % 3
        b0, b1, b2 = beta[0, j], beta[1, j], beta[2, j]
        np.multiply(gram[j2], a_tri[j2], out=b0)
        b0 += np.multiply(gram[j], b_tri[j1], out=tmp)
        np.multiply(q_tri[j], a_tri[j], out=b1)
        b1 += np.multiply(gram[j2], b_tri[j2], out=tmp)
        b1 -= t[j2]
        np.multiply(gram[j], a_tri[j1], out=b2)
        b2 += np.multiply(q_tri[j], b_tri[j], out=tmp)
        b2 += t[j1]
    beta *= det_scale

    # Candidates: their contributions leave the sums (fixed and put back by fix_and_normalise).
    point_index = candidates.points - piece.start
    triangle_index = candidates.triangles
    if len(point_index):
        tri = topology.triangles[triangle_index]  # (K,3)
        coefficient = beta[:, :, triangle_index, point_index]  # (3 o, 3 j, K)
        u = topology.vertices[tri] - x[point_index][:, None, :]  # (K, 3 corners, 3)
        grad = np.zeros((len(point_index), 3, 3))  # (K, component, corner j)
        omega_k = 2.0 * half_omega[triangle_index, point_index]
        for j in range(3):
            for o in range(3):
                grad[:, :, j] += coefficient[o, j][:, None] * u[:, (j + o) % 3]
            a, b = u[:, (j + 1) % 3].T, u[:, (j + 2) % 3].T
            for k, component in enumerate(cross3(a, b)):  # N_j
                grad[:, k, j] += omega_k * component
        candidates.grad = grad
        beta[:, :, triangle_index, point_index] = 0.0
        half_omega[triangle_index, point_index] = 0.0
        w[:, triangle_index, point_index] = 0.0
    else:
        candidates.grad = np.zeros((0, 3, 3))

    total = write_raw_rows(topology, 0, (w.reshape(-1, n), None, None), tables.corner_slots,
                           piece, outputs)
    # Vertex sums by BLAS: sum beta (p - c), sum beta, sum omega A, sum omega e per vertex; then
    # grad = sum beta (p - c) - (x - c) sum beta + sum omega A + (sum omega e) x (x - c).
    # (W N_j / D from the u_k expansion N_j = sum_k G_jk u_k / D would lose (L / h)^2 near a
    # face, h the height over it; A + e x x is exact up to the centred coordinates' size.)
    # Component-major sums (10, U, P): the combination below runs on contiguous (U, P) blocks.
    sums = ws.get("vertex_sums", (10, len(topology.slot_vertices), n))
    for members, rows, constants, omega_rows, normal_constants in gradient_tables.classes:
        gathered = np.take(coefficients, rows, axis=0, mode="clip",
                           out=ws.get(f"class_{len(rows)}", (len(rows), n)))
        np.matmul(constants, gathered.reshape(len(constants), -1, n),
                  out=sums[:4, members].transpose(1, 0, 2))
        gathered = np.take(coefficients, omega_rows, axis=0, mode="clip",
                           out=ws.get(f"omega_{len(omega_rows)}", (len(omega_rows), n)))
        np.matmul(normal_constants, gathered.reshape(len(constants), -1, n),
                  out=sums[4:, members].transpose(1, 0, 2))
    xc = np.ascontiguousarray((x - topology.centre).T)  # (3, P)
    grad_v = sums[:3]
    grad_v += sums[4:7]
    edge_sum = sums[7:]
    product = ws.get("vertex_tmp", sums.shape[1:])
    for k in range(3):
        k1, k2 = (k + 1) % 3, (k + 2) % 3
        grad_v[k] -= np.multiply(sums[3], xc[k], out=product)
        grad_v[k] += np.multiply(edge_sum[k1], xc[k2], out=product)
        grad_v[k] -= np.multiply(edge_sum[k2], xc[k1], out=product)
    write_vertex_rows(topology, outputs.gradients, piece, [((k,), grad_v[k]) for k in range(3)],
                      scratch=product)
    return needs_vector, candidates, total

