# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""3D Mean Value Coordinates (Ju, Schaefer, Warren 2005) with exact gradients and Hessians.

Per triangle T and point eta (note, eq. 6-10): with u_k = p_k - eta, the directed edge j of T runs
from t[j+1] to t[j+2], N_j = u_{t[j+1]} x u_{t[j+2]}, and

    m_T = sum_j g_j,   g_j = F_j N_j / 2,   F_j = theta_j / |N_j|,   w_i^T = N_i . m_T / det(A_T).

g and F belong to the cage edge (g flips sign with the edge direction), so they are computed once
per (point, edge).  F is a function of q = |N|^2 and c = a . b only, so its derivatives are short:

    F_q = eq1 / (2 L^3),  F_c = -1 / L^2,  F_qq = -eq4 / (4 L^5),  F_qc = 1 / L^4,  F_cc = 2c / L^4,

with L = |a| |b|, grad q = 2 N x e, grad c = -(a + b), H q = 2 (|e|^2 I - e e^t), H c = 2 I.  From
sum_k w_k u_k = m (eq. 8), A grad_c w = d_c m + W e_c and A H_cd w = d_cd m + d_d W e_c + d_c W e_d,
where the rows of A^-1 are N_i / det(A).  This is the errata's corrected eq. 16/17 in compact form.

Weights alone (order 0) take a scalar path for most points: |u|^2 and det(A_T) are linear in
[x, 1, |x|^2] (one matrix product), u_a . u_b = (|u_a|^2 + |u_b|^2 - |b - a|^2) / 2, |N|^2
follows from Lagrange's identity and every N_j . N_k from Binet-Cauchy's, so no 3-vectors are
formed (scalar_weights.py).  Order 1 extends it: each corner's gradient is written in
the triangle's basis u_0, u_1, u_2 with scalar coefficients, and the sums into vertices are one
small matrix product per vertex (scalar_gradients.py).  Order 2 and the points the scalar
identities lose digits at take the vector formulas (vector_path.py).

Points farther than tolerances.FAR_FIELD diagonals take the vector formulas in a far-field form
(N = u_a x (p_b - p_a), det(A_T) = n_T . u_0) that avoids products of size r^2 cancelling.
Points farther than tolerances.EXTRAPOLATE_BEYOND diagonals are not evaluated directly: their
outputs are fitted along their ray from the cage's centre through four evaluations nearer in
(far_points.py).

Pairs whose point lies near the triangle's support plane (a 0/0 in the formula above) get their
contribution interpolated from evaluations off the plane (support_plane.py, and
tolerances.BAND_KAPPA).  Chunks of points write raw sums and hand such pairs back (chunks.py);
one pass after all chunks fixes them, detects points on the surface and normalises
(normalise.py).

Where is what (modules of this package):

    mvc.py               the public API: mean_value_coordinates, evaluate (MeanValueCoordinates
                         from outputs.py)
    chunks.py            chunk sizes, worker threads, and the path each chunk of points takes
    far_points.py        points beyond tolerances.EXTRAPOLATE_BEYOND: evaluated at nodes on
                         their rays and fitted (the far-field asymptotics)
    vector_path.py       the vector formulas: edge and triangle terms, their closed-form
                         Jacobians and Hessians (every point at order 2)
    scalar_weights.py    the scalar order-0 path (dot products, Lagrange, Binet-Cauchy)
    scalar_gradients.py  the scalar order-1 path (gradients in each triangle's u_k basis)
    support_plane.py     the 0/0 on a triangle's support plane: candidate pairs, band
                         interpolation (and the wider far band), surface detection
    corner_sums.py       sums from triangle corners into vertices, written into the outputs
    normalise.py         the pass after all chunks: fix pairs, normalise, surface rows, and
                         the inside flag where the total's sign is unreliable
    inside.py            robust inside test (bounding box, ray parity, exact plane signs)
    outputs.py           MeanValueCoordinates, also the arrays the chunks write into
    workspace.py         per-thread scratch arrays reused between chunks
    cage.py              validation, topology tables, the prepared-cage cache
    series.py            the eq_k helpers and their Taylor series
    tolerances.py        every numerical tolerance, with where its value comes from

Example (in a tetrahedron the coordinates are the barycentric ones):

    >>> import numpy as np
    >>> from mvc_cage_addon.core.mvc import mean_value_coordinates
    >>> vertices = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> triangles = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> c = mean_value_coordinates(vertices, triangles, [[0.1, 0.2, 0.3]], order=2)
    >>> c.weights.shape, c.gradients.shape, c.hessians.shape
    ((1, 4), (1, 4, 3), (1, 4, 3, 3))
    >>> np.round(c.weights, 12).tolist(), bool(c.inside[0])
    ([[0.4, 0.1, 0.2, 0.3]], True)
    >>> np.allclose(c.gradients[0], [[-1, -1, -1], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    True
"""

from __future__ import annotations

import os
from collections.abc import Callable

from .cage import CageTopology, as_points, cached_cage
from .chunks import memory_per_point, run_chunks, scalar_path_tables
from .far_points import FarRows
from .normalise import fix_and_normalise
from .outputs import MeanValueCoordinates

__all__ = [
    "MeanValueCoordinates",
    "mean_value_coordinates",
    "evaluate",
    "memory_per_point",
    "DEFAULT_MAX_MEMORY",
]

#: Default bound for the temporaries of all threads together.
DEFAULT_MAX_MEMORY = 256 * 2**20


def mean_value_coordinates(
    cage_vertices,
    cage_triangles,
    points,
    order: int = 2,
    *,
    progress: Callable[[int, int], bool | None] | None = None,
    max_memory: int = DEFAULT_MAX_MEMORY,
    threads: int | None = None,
    unnormalised: bool = False,
    allow_open: bool = False,
) -> MeanValueCoordinates:
    """Mean value coordinates of points w.r.t. a closed triangle cage, with derivatives.

    cage_vertices : (V,3) float; cage_triangles : (F,3) int, closed, consistently oriented
    (outward or inward); points : (N,3) float.  order : 0 (weights), 1 (+ gradients),
    2 (+ Hessians).  Returns MeanValueCoordinates: weights (N,V), gradients (N,V,3) and
    hessians (N,V,3,3) float64, on_surface and inside (N,) bool.
    progress : called as progress(done_points, total_points); returning False cancels
    (ComputationCancelled).  max_memory : bound in bytes for the temporaries.  threads : worker
    threads (default: all cores).  unnormalised : also return the raw weights and derivatives.
    allow_open : accept open or non-manifold cages.  Raises CageError on bad input.

    Accuracy: every point not on the surface (within tolerances.SURFACE_DISTANCE = 1e-12 of
    the diagonal) gets finite weights, gradients and Hessians, down to that distance beside
    edges, vertices and faces, and out to any distance where the coordinates (of size r at r
    diagonals) are representable: 1e300 diagonals is fine.  Outside the cage the coordinates
    extrapolate.  Up to tolerances.EXTRAPOLATE_BEYOND (50) diagonals from the cage's centre
    (the mean of its vertices) they are evaluated directly; farther points are fitted along
    their ray through evaluations at 6.25, 12.5, 25 and 50 diagonals (far_points.py: each far
    row costs four evaluations).  There, at every distance, rows sum to 1 (to 1e-13 of the
    row's largest coordinate) and linear precision (|sum_i lambda_i p_i - x| / distance)
    holds to 1e-10; against a 150-digit reference the weights are within about 1e-6, the
    gradients 2e-5 and the Hessians 1e-3 of the row's largest value (the direct formulas
    reach 4e-5 in the weights and 2 in the Hessians at 1e3 diagonals).  inside and on_surface
    are False there.  For open cages (allow_open) the raw sums are fitted and normalised.
    tolerances.EXTRAPOLATION_RANGE (1e4) is where the bind reports vertices, whose float32
    weights of size r lose about 6e-8 of the distance.  Triangles much thinner than their
    length (aspect ratio longest edge^2 / twice the area above about 1e4) lose linear
    precision near their support planes.  inside is the sign of the raw total weight, False
    outside the cage's bounding box, and inside.points_inside (exact ray parity) within 1e-6
    of the diagonal from the surface (tolerances.SIGN_NEAR_SURFACE).
    """
    topology = cached_cage(cage_vertices, cage_triangles, allow_open=allow_open)
    return evaluate(topology, points, order, progress=progress, max_memory=max_memory,
                    threads=threads, unnormalised=unnormalised)


def evaluate(
    topology: CageTopology,
    points,
    order: int = 2,
    *,
    progress: Callable[[int, int], bool | None] | None = None,
    max_memory: int = DEFAULT_MAX_MEMORY,
    threads: int | None = None,
    unnormalised: bool = False,
) -> MeanValueCoordinates:
    """mean_value_coordinates for an already prepared cage (cage.prepare_cage or
    cage.cached_cage) and points : (N,3) float; returns MeanValueCoordinates as there."""
    if order not in (0, 1, 2):
        raise ValueError(f"order must be 0, 1 or 2, got {order!r}")
    points = as_points(points)
    n_points = len(points)
    n_vertices = len(topology.vertices)
    threads = max(1, threads if threads is not None else (os.cpu_count() or 1))

    far = FarRows.find(topology, points)
    if far is not None:  # each far row is evaluated at its node s = 1 in its own row
        points = points.copy()
        points[far.rows] = far.nodes[-1]
    outputs = MeanValueCoordinates.allocate(n_points, n_vertices, order, unnormalised)
    tables, gradient_tables = scalar_path_tables(topology, order)
    found = run_chunks(topology, points, order, outputs, tables, gradient_tables, threads,
                       max_memory, progress)
    fix_and_normalise(topology, points, order, outputs, found, threads)
    if far is not None:
        closed = topology.diagnostics.closed
        evaluations = []
        for nodes in far.nodes[:-1] if closed else far.nodes:
            node = MeanValueCoordinates.allocate(len(far.rows), n_vertices, order,
                                                 unnormalised or not closed)
            found = run_chunks(topology, nodes, order, node, tables, gradient_tables, threads,
                               max_memory, None)
            fix_and_normalise(topology, nodes, order, node, found, threads)
            evaluations.append(node)
        far.extrapolate(outputs, evaluations, closed)
    return outputs

