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
identities lose digits at take the vector formulas.

Points farther than tolerances.FAR_FIELD diagonals take the vector formulas in a far-field form
(N = u_a x (p_b - p_a), det(A_T) = n_T . u_0) that avoids products of size r^2 cancelling.

Pairs whose point lies near the triangle's support plane (a 0/0 in the formula above) get their
contribution interpolated from evaluations off the plane (see tolerances.BAND_KAPPA).  Chunks
of points write raw sums and hand such pairs back; one pass after all chunks fixes them, detects
points on the surface and normalises.

Where is what (modules of this package):

    mvc.py               the public API: mean_value_coordinates, evaluate, MeanValueCoordinates
    chunks.py            chunk sizes, worker threads, and the path each chunk of points takes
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
    workspace.py         per-thread scratch arrays reused between chunks
    cage.py              validation, topology tables, the prepared-cage cache
    series.py            the eq_k helpers and their Taylor series
    tolerances.py        every numerical tolerance, with where its value comes from
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .cage import CageTopology, as_points, cached_cage, read_only
from .chunks import allocate, memory_per_point, run_chunks
from .normalise import fix_and_normalise
from .scalar_gradients import build_gradient_tables
from .scalar_weights import build_scalar_tables
from .tolerances import SCALAR_GRADIENT_SIZE_RATIO, SCALAR_WEIGHT_SIZE_RATIO

__all__ = [
    "MeanValueCoordinates",
    "mean_value_coordinates",
    "evaluate",
    "memory_per_point",
    "DEFAULT_MAX_MEMORY",
]

#: Default bound for the temporaries of all threads together.
DEFAULT_MAX_MEMORY = 256 * 2**20


@dataclass
class MeanValueCoordinates:
    """Normalised coordinates and their derivatives at N points for a cage of V vertices.

    weights : (N,V) float64, rows sum to 1.
    gradients : (N,V,3) d lambda_i / d x_a, or None (order < 1).
    hessians : (N,V,3,3) d2 lambda_i / dx_a dx_b, or None (order < 2).
    on_surface : (N,) bool, points on the cage (derivatives NaN there).
    inside : (N,) bool, points strictly inside a closed cage: the sign of the raw total weight,
        False outside the cage's bounding box, and inside.points_inside (exact ray parity)
        within 1e-6 of the diagonal from the surface (tolerances.SIGN_NEAR_SURFACE).
    raw_weights, raw_gradients, raw_hessians : the unnormalised w_i of the note's integral
        convention (half of Ju et al.'s pseudo-code weights) and their derivatives, when asked for.
    """

    weights: np.ndarray
    gradients: np.ndarray | None
    hessians: np.ndarray | None
    on_surface: np.ndarray
    inside: np.ndarray
    raw_weights: np.ndarray | None = None
    raw_gradients: np.ndarray | None = None
    raw_hessians: np.ndarray | None = None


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
    2 (+ Hessians).
    progress : called as progress(done_points, total_points); returning False cancels
    (ComputationCancelled).  max_memory : bound in bytes for the temporaries.  threads : worker
    threads (default: all cores).  unnormalised : also return the raw weights and derivatives.
    allow_open : accept open or non-manifold cages.  Raises CageError on bad input.

    Accuracy: every point not on the surface (within tolerances.SURFACE_DISTANCE = 1e-12 of
    the diagonal) gets finite weights, gradients and Hessians, down to that distance beside
    edges, vertices and faces.  Outside the cage the coordinates extrapolate: linear precision
    (|sum_i lambda_i p_i - x| / distance) holds to 1e-6 up to tolerances.EXTRAPOLATION_RANGE
    (1e4) diagonals from the cage's centre and degrades like eps r^2 beyond (about 1e-2 at
    1e6 diagonals); results stay finite.  Triangles much thinner than their length (aspect
    ratio longest edge^2 / twice the area above about 1e4) lose linear precision near their
    support planes.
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
    """mean_value_coordinates for an already prepared cage (see cage.prepare_cage)."""
    if order not in (0, 1, 2):
        raise ValueError(f"order must be 0, 1 or 2, got {order!r}")
    points = as_points(points)
    n_points = len(points)
    n_vertices = len(topology.vertices)
    threads = max(1, threads if threads is not None else (os.cpu_count() or 1))

    outputs = allocate(n_points, n_vertices, order, unnormalised)
    # The scalar paths, for cages without triangles too small for them (tolerances).
    tables = gradient_tables = None
    if order <= 1:
        ratio = _derived(topology, "smallest_triangle_ratio", _smallest_triangle_ratio)
        if order == 0 and ratio <= SCALAR_WEIGHT_SIZE_RATIO:
            tables = _derived(topology, "scalar_tables", build_scalar_tables)
        elif order == 1 and ratio <= SCALAR_GRADIENT_SIZE_RATIO:
            tables = _derived(topology, "scalar_tables", build_scalar_tables)
            gradient_tables = _derived(topology, "gradient_tables",
                                       lambda cage: build_gradient_tables(cage, tables))

    found = run_chunks(topology, points, order, outputs, tables, gradient_tables, threads,
                       max_memory, progress)
    fix_and_normalise(topology, points, order, outputs, found, threads)
    weights, gradients, hessians, on_surface, raw, inside = outputs
    result = MeanValueCoordinates(weights, gradients, hessians, on_surface, inside)
    if raw is not None:
        result.raw_weights, result.raw_gradients, result.raw_hessians = raw
    return result


def _derived(topology: CageTopology, name: str, build: Callable[[CageTopology], object]):
    """build(topology), kept in topology.derived: the topology is read-only, so the tables
    built from it stay valid for its lifetime (repeated evaluations of one cage skip 2-6 ms)."""
    value = topology.derived.get(name)
    if value is None:
        value = build(topology)
        read_only(value)
        topology.derived[name] = value
    return value


def _smallest_triangle_ratio(topology: CageTopology) -> float:
    """Diagonal over the longest edge of the smallest triangle (tolerances)."""
    corners = topology.vertices[topology.triangles]
    longest = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)
    return float(topology.diagonal / longest.min())

