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
formed (see _scalar_corner_weights).  Order 1 extends it: each corner's gradient is written in
the triangle's basis u_0, u_1, u_2 with scalar coefficients, and the sums into vertices are one
small matrix product per vertex (see _scalar_gradients).  Order 2 and the points the scalar
identities lose digits at take the vector formulas.

Pairs whose point lies near the triangle's support plane (a 0/0 in the formula above) get their
contribution interpolated from evaluations off the plane (see tolerances.BAND_KAPPA).  Chunks
of points write raw sums and hand such pairs back; one pass after all chunks fixes them, detects
points on the surface and normalises.
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from . import series
from .cage import CageTopology, as_points, cached_cage, read_only
from .errors import ComputationCancelled
from .geometry import closest_point_on_triangle
from .tolerances import (
    BAND_KAPPA,
    BAND_NODES,
    FAR_BAND_KAPPA,
    FAR_BAND_NODES,
    SCALAR_EQ1_SWITCH,
    SCALAR_FAR,
    SCALAR_GRADIENT_SIZE_RATIO,
    SCALAR_NEAR_EDGE,
    SCALAR_NEAR_VERTEX,
    SCALAR_WEIGHT_SIZE_RATIO,
    SURFACE_DISTANCE,
)

__all__ = [
    "MeanValueCoordinates",
    "mean_value_coordinates",
    "evaluate",
    "memory_per_point",
    "DEFAULT_MAX_MEMORY",
]

#: Default bound for the temporaries of all threads together.
DEFAULT_MAX_MEMORY = 256 * 2**20

# Pairs per chunk that keep a chunk's temporaries in the L2/L3 caches while amortising numpy's
# per-call overhead (~200 us per order-0 chunk).  Order 0: flat within this machine's noise
# (+-15%) from 24k to 64k pairs, slower at 16k and below and at 96k and above (horse and
# icosphere cases of scripts/benchmark.py, 2 threads).
# Order 1 (its scalar path): 32k was ~10% slower than 48k-64k in both cases in two interleaved
# sweeps, 64k-128k flat (2026-12-16, Skylake-SP machine).
# Order 2 (the vector path: per-call overheads weigh more): 24k-36k were 15-20% faster than
# 12k in four interleaved rounds of both cases (best 1615-1655 against 1948 ns/pair on the horse,
# 1506-1517 against 1898 on the icosphere), same machine.
_PAIRS_PER_CHUNK = (48_000, 64_000, 32_000)
# Bytes of temporaries per (point, triangle) pair: tracemalloc peaks of 248, 759, 2302 per pair
# of a chunk (icosphere with 1280 triangles, 2000 points, one thread; order 2 keeps its triangle
# sums' scratch arrays between chunks; 2255-2267 with its 32k chunks), plus 40% or more.
_BYTES_PER_PAIR = (500, 1_100, 3_300)

# Upper-triangle components of a symmetric 3x3 matrix, in storage order.
_SYM = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
_SYM_INDEX = np.array([[0, 3, 4], [3, 1, 5], [4, 5, 2]])
def _nodes(count: int) -> np.ndarray:
    """Band interpolation nodes in units of kappa * dist: +-1 .. +-count/2."""
    return np.array([float(k) for k in range(-(count // 2), count // 2 + 1) if k != 0])


# (kappa, nodes) of the support-plane band: per order, and for order 2 far outside the cage.
_BAND = tuple((kappa, _nodes(BAND_NODES)) for kappa in BAND_KAPPA)
_FAR_BAND = (FAR_BAND_KAPPA, _nodes(FAR_BAND_NODES))


def _band_kappa(topology: CageTopology, x: np.ndarray, order: int):
    """Band width per point x (P,3) at this order (see tolerances): kappa (P,) and far (P,) bool,
    the points of order 2 outside the cage's bounding sphere (they get the wider band)."""
    far = np.zeros(len(x), dtype=bool)
    if order == 2:
        far = ((x - topology.centre) ** 2).sum(axis=1) > topology.radius ** 2
    return np.where(far, FAR_BAND_KAPPA, BAND_KAPPA[order]), far


# Added to |N| before dividing: leaves every |N| > 1e-284 unchanged and turns 0/0 into 0.
_TINY = 1e-300


@dataclass
class MeanValueCoordinates:
    """Normalised coordinates and their derivatives at N points for a cage of V vertices.

    weights : (N,V) float64, rows sum to 1.
    gradients : (N,V,3) d lambda_i / d x_a, or None (order < 1).
    hessians : (N,V,3,3) d2 lambda_i / dx_a dx_b, or None (order < 2).
    on_surface : (N,) bool, points on the cage (derivatives NaN there).
    inside : (N,) bool, points strictly inside a closed cage (from the sign of the raw weights).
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


def memory_per_point(triangle_count: int, order: int) -> int:
    """Bytes of temporaries the evaluation needs per point (outputs not included)."""
    return _BYTES_PER_PAIR[order] * triangle_count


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

    per_point = memory_per_point(len(topology.triangles), order)
    by_memory = max(1, int(max_memory // (threads * per_point)))
    by_cache = max(1, _PAIRS_PER_CHUNK[order] // len(topology.triangles))
    chunk = min(by_memory, by_cache, max(1, -(-n_points // threads)))
    # Equal chunks, a multiple of `threads` of them: 5000 horse points in chunks of 653 left
    # one thread 3 full chunks and a 429-point one against the other's 4.
    rounds = -(-n_points // (threads * chunk))
    chunk = max(1, -(-n_points // (threads * rounds)))

    outputs = _allocate(n_points, n_vertices, order, unnormalised)
    # The scalar paths, for cages without triangles too small for them (tolerances).
    tables = gradient_tables = None
    if order <= 1:
        ratio = _derived(topology, "smallest_triangle_ratio", _smallest_triangle_ratio)
        if order == 0 and ratio <= SCALAR_WEIGHT_SIZE_RATIO:
            tables = _derived(topology, "scalar_tables", _scalar_tables)
        elif order == 1 and ratio <= SCALAR_GRADIENT_SIZE_RATIO:
            tables = _derived(topology, "scalar_tables", _scalar_tables)
            gradient_tables = _derived(topology, "gradient_tables",
                                       lambda cage: _gradient_tables(cage, tables))

    cancelled = threading.Event()
    slices = [slice(start, min(start + chunk, n_points)) for start in range(0, n_points, chunk)]

    found: list = []  # candidate pairs of every chunk, fixed once all chunks are done

    def work(piece: slice) -> int:
        if not cancelled.is_set():
            found.append(_evaluate_chunk(topology, points[piece], order, piece, outputs, tables,
                                         gradient_tables))
        return piece.stop - piece.start

    done = 0
    if threads == 1 or len(slices) == 1:
        try:
            for piece in slices:
                done += work(piece)
                if progress is not None and progress(done, n_points) is False:
                    raise ComputationCancelled("mean value coordinates cancelled")
        finally:
            _workspace.arrays.clear()
    else:
        with ThreadPoolExecutor(max_workers=threads) as pool:
            # Submit in a bounded window so that a cancel stops the work promptly.
            pending = []
            iterator = iter(slices)
            try:
                for piece in iterator:
                    pending.append(pool.submit(work, piece))
                    if len(pending) >= 2 * threads:
                        done += pending.pop(0).result()
                        if progress is not None and progress(done, n_points) is False:
                            cancelled.set()
                            raise ComputationCancelled("mean value coordinates cancelled")
                for future in pending:
                    done += future.result()
                    if progress is not None and progress(done, n_points) is False:
                        cancelled.set()
                        raise ComputationCancelled("mean value coordinates cancelled")
            finally:
                cancelled.set()  # lets queued chunks return at once after an error
    # Worker threads end with their pool; the calling thread (Blender's main one) keeps no
    # scratch arrays after the call.
    _workspace.arrays.clear()
    _fix_and_normalise(topology, points, order, outputs, found, threads)
    weights, gradients, hessians, on_surface, raw, inside = outputs
    result = MeanValueCoordinates(weights, gradients, hessians, on_surface, inside)
    if raw is not None:
        result.raw_weights, result.raw_gradients, result.raw_hessians = raw
    return result


# ---------------------------------------------------------------------------------------------
# Per (point, edge) terms


def _dot(a, b):
    """Sum over the first axis of a * b (faster here than einsum for three components)."""
    result = a[0] * b[0]
    result += a[1] * b[1]
    result += a[2] * b[2]
    return result


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _skew(e):
    """[e]_x as a nested tuple of (…) arrays: skew[k][l] (zeros as the float 0.0)."""
    return ((0.0, -e[2], e[1]), (e[2], 0.0, -e[0]), (-e[1], e[0], 0.0))


def _edge_terms(a, b, ra, rb, e, order):
    """g = F N / 2 and its Jacobian and Hessian for the directed edge from a to b.

    a, b : (3,...) vectors from the point to the edge's ends; ra, rb : (...) their norms;
    e : (3,...) b - a (broadcastable).  Returns N (3,...), g (3,...), Jg (3,3,...) with
    Jg[k, l] = d g_k / d eta_l and Hg (3,6,...) in _SYM storage; None for orders not asked for.
    """
    normal = np.empty(np.broadcast_shapes(a.shape, b.shape))
    n0, n1, n2 = normal
    np.multiply(a[1], b[2], out=n0)
    n0 -= a[2] * b[1]
    np.multiply(a[2], b[0], out=n1)
    n1 -= a[0] * b[2]
    np.multiply(a[0], b[1], out=n2)
    n2 -= a[1] * b[0]
    c = _dot(a, b)
    s = np.sqrt(_dot(normal, normal))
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
    m = _cross((n0, n1, n2), e)
    sum_ab = (a[0] + b[0], a[1] + b[1], a[2] + b[2])
    grad_f = [e1_l3 * m[k] + sum_ab[k] * inv_l2 for k in range(3)]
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
    # Halved once here (hg = H(F N) / 2): c_mm = -eq4 / (2 L^5), c_ms = -1 / L^4, c_ss = c / L^4.
    half_inv_l4 = inv_l2 * inv_l2
    half_inv_l4 *= 0.5
    c_mm = -e4 * half_inv_l4 / length
    c_ms = -2.0 * half_inv_l4
    c_ss = 2.0 * c * half_inv_l4
    half_e1_l3 = 0.5 * e1_l3
    e_sq = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
    diagonal = half_e1_l3 * e_sq - inv_l2
    # H F / 2 = sum over (p, r) of A_p m_r + B_p s_r - e1_l3 e_p e_r / 2 (+ diagonal), with
    # A = c_mm m + c_ms s, B = c_ms m + c_ss s, m = N x e, s = a + b.
    a_vec = [c_mm * m[p] + c_ms * sum_ab[p] for p in range(3)]
    b_vec = [c_ms * m[p] + c_ss * sum_ab[p] for p in range(3)]
    hg = np.empty((3, 6) + theta.shape)
    half_grad_f = [0.5 * component for component in grad_f]
    for index, (p, r) in enumerate(_SYM):
        hf = a_vec[p] * m[r]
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


# ---------------------------------------------------------------------------------------------
# Per (point, triangle) terms


def _triangle_terms(normals, det, m, jm, hm, order):
    """Corner contributions w_j^T and derivatives from the triangle's m and its derivatives.

    normals : three (3,...,P) arrays N_j; det : (...,P) det(A_T); m : (3,...,P); jm : (3,3,...,P);
    hm : (3,6,...,P).  Returns w (...,3,P), grad (3,...,3,P), hess (6,...,3,P): the corner j on
    the second-to-last axis.
    """
    inv_det = 1.0 / det
    lead, last = det.shape[:-1], det.shape[-1:]
    w = np.empty(lead + (3,) + last)
    for j, nj in enumerate(normals):
        np.multiply(_dot(nj, m), inv_det, out=w[..., j, :])
    if order == 0:
        return w, None, None
    # Explicit adds: a sum over this short middle axis is ~3x slower in numpy (small inner loops).
    w_total = w[..., 0, :] + w[..., 1, :]
    w_total += w[..., 2, :]
    grad = np.empty((3,) + lead + (3,) + last)
    for j, nj in enumerate(normals):
        for col in range(3):
            value = np.einsum("k...,k...->...", nj, jm[:, col])
            value += w_total * nj[col]
            np.multiply(value, inv_det, out=grad[col, ..., j, :])
    if order == 1:
        return w, grad, None
    grad_total = grad[..., 0, :] + grad[..., 1, :]
    grad_total += grad[..., 2, :]
    hess = np.empty((6,) + lead + (3,) + last)
    for j, nj in enumerate(normals):
        for index, (p, r) in enumerate(_SYM):
            value = np.einsum("k...,k...->...", nj, hm[:, index])
            value += grad_total[r] * nj[p]
            value += grad_total[p] * nj[r]
            np.multiply(value, inv_det, out=hess[index, ..., j, :])
    return w, grad, hess


def _band_terms(topology, points, triangles, heights, distances, order, kappa, nodes):
    """Contributions of (point, triangle) pairs near the triangle's support plane.

    points : (K,3); triangles : (K,) int; heights : (K,) signed distance to the support plane;
    distances : (K,) distance to the triangle; kappa : the band width; nodes : (M,) heights in
    units of kappa * distance.  Evaluates the closed forms at those heights off the plane and
    interpolates (Lagrange) to the point's own height.  Returns like _triangle_terms with (K,)
    trailing shape.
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
        n, g, jg, hg = _edge_terms(u[:, start], u[:, end], r[start], r[end], e, order)
        normals.append(n)
        m = m + g
        if order >= 1:
            jm = jm + jg
        if order >= 2:
            hm = hm + hg
    det = u[0, 0] * normals[0][0] + u[1, 0] * normals[0][1] + u[2, 0] * normals[0][2]
    w, grad, hess = _triangle_terms(normals, det, m, jm, hm, order)  # (node, corner, pair)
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


# ---------------------------------------------------------------------------------------------
# A chunk of points


def _reduce_corners(flat: np.ndarray, slots: tuple, name: str = "reduce"):
    """Sum corner contributions flat (...,3F,P) into the used vertices: (...,U,P), the vertices in
    CageTopology.slot_vertices order; slots : CageTopology.corner_slots for that corner layout.
    Scratch arrays of this thread's workspace."""
    lead, n = flat.shape[:-2], flat.shape[-1]
    # mode="clip": with the default "raise", take buffers its output (3x slower here).
    total = np.take(flat, slots[0], axis=-2, mode="clip",
                    out=_workspace.get(name, lead + (len(slots[0]), n)))
    rows = math.prod(lead) * n
    scratch = _workspace.get(name + "_part", (rows * len(slots[0]),))
    for index in slots[1:]:
        part = scratch[:rows * len(index)].reshape(lead + (len(index), n))
        np.take(flat, index, axis=-2, mode="clip", out=part)
        total[..., :len(index), :] += part
    return total


def _evaluate_chunk(topology: CageTopology, x: np.ndarray, order: int, piece: slice, outputs,
                    tables: _ScalarTables | None = None,
                    gradient_tables: _GradientTables | None = None) -> _Candidates:
    """Write the raw (unnormalised) rows `piece` of the outputs for the points x (P,3).

    Returns the (point, triangle) pairs near a support plane or on the surface, for
    _fix_and_normalise.  Arrays are laid out with the points last, (..., V|E|F, P), so that every
    gather by vertex, edge or triangle copies whole contiguous rows.  Orders 0 and 1 with tables
    use the scalar path for the points it is accurate for and the vector path for the others.
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if order == 0 and tables is not None:
            w, slow, candidates = _scalar_corner_weights(topology, tables, x, piece.start)
            total = _write_raw_rows(topology, order, (w.reshape(-1, len(x)), None, None),
                                    tables.corner_slots, piece, outputs)
        elif order == 1 and gradient_tables is not None:
            slow, candidates, total = _scalar_gradients(topology, tables, gradient_tables, x,
                                                        piece, outputs)
        else:
            w, grad, hess, det, r_t0_sq = _vector_corner_terms(topology, x, order)
            slow = None
            kappa, _ = _band_kappa(topology, x, order)
            candidates = _Candidates.find(topology, det, r_t0_sq, kappa, w, grad, hess,
                                          piece.start)
            flat = tuple(None if a is None else a.reshape(a.shape[:-3] + (-1, len(x)))
                         for a in (w, grad, hess))
            total = _write_raw_rows(topology, order, flat, topology.corner_slots, piece, outputs)
    if slow is not None:
        # Outside the cage the sum over triangles cancels: the scalar path's round-off grows.
        orientation = 1.0 if topology.diagnostics.outward else -1.0
        slow |= ~(total * orientation > 0)
        if slow.any():
            rows = np.flatnonzero(slow)
            global_rows = piece.start + rows
            sub = _allocate(len(rows), len(topology.vertices), order, False)
            vector = _evaluate_chunk(topology, x[rows], order, slice(0, len(rows)), sub)
            for k in range(order + 1):
                outputs[k][global_rows] = sub[k]
            candidates = candidates.without(global_rows).merge(vector.shifted(global_rows))
    return candidates


@dataclass
class _Candidates:
    """(point, triangle) pairs near a support plane or on the surface, with their current
    contributions (so that a fix can add the difference to the raw vertex sums).

    points : (K,) global rows; triangles : (K,) int; heights : (K,) signed distance to the
    support plane; w : (K,3) corner weights; grad : (K,3,3) [pair, component, corner] or None;
    hess : (K,6,3) or None.
    """

    points: np.ndarray
    triangles: np.ndarray
    heights: np.ndarray
    w: np.ndarray
    grad: np.ndarray | None
    hess: np.ndarray | None

    @classmethod
    def find(cls, topology, det, r_t0_sq, kappa, w, grad, hess, offset) -> _Candidates:
        """Pairs with det^2 < (kappa 2A)^2 |u_t0|^2 + (tol 2A)^2, a superset of the band and
        the surface: det = -2 area h, h the signed distance to the support plane, and the band
        is |h| < kappa dist <= kappa |u_t0|, the surface |h| <= tol.  kappa : (P,) per point."""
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

    def select(self, keep) -> _Candidates:
        return _Candidates(self.points[keep], self.triangles[keep], self.heights[keep],
                           self.w[keep], None if self.grad is None else self.grad[keep],
                           None if self.hess is None else self.hess[keep])

    def without(self, rows) -> _Candidates:
        return self.select(~np.isin(self.points, rows))

    def shifted(self, rows) -> _Candidates:
        """Local rows 0..n-1 of a sub-evaluation mapped to global rows."""
        moved = self.select(slice(None))
        moved.points = rows[self.points]
        return moved

    def merge(self, other) -> _Candidates:
        def join(a, b):
            return None if a is None else np.concatenate([a, b])

        return _Candidates(np.concatenate([self.points, other.points]),
                           np.concatenate([self.triangles, other.triangles]),
                           np.concatenate([self.heights, other.heights]),
                           np.concatenate([self.w, other.w]), join(self.grad, other.grad),
                           join(self.hess, other.hess))


def _allocate(n_points: int, n_vertices: int, order: int, unnormalised: bool):
    """Output arrays: (weights, gradients, hessians, on_surface, raw, inside); raw is None or
    (raw_weights, raw_gradients, raw_hessians)."""
    raw = None
    if unnormalised:
        raw = (np.empty((n_points, n_vertices)),
               np.empty((n_points, n_vertices, 3)) if order >= 1 else None,
               np.empty((n_points, n_vertices, 3, 3)) if order >= 2 else None)
    return (np.empty((n_points, n_vertices)),
            np.empty((n_points, n_vertices, 3)) if order >= 1 else None,
            np.empty((n_points, n_vertices, 3, 3)) if order >= 2 else None,
            np.zeros(n_points, dtype=bool),
            raw,
            np.zeros(n_points, dtype=bool))


def _vector_corner_terms(topology: CageTopology, x: np.ndarray, order: int):
    """Corner contributions by the vector formulas: w (F,3,P), grad, hess, det (F,P), |u_t0|^2."""
    vertices = topology.vertices
    edges = topology.edges
    tri = topology.triangles
    te = topology.triangle_edges
    # (3, V, P): vectors from the points to the cage vertices, and their norms (V, P).
    u = vertices.T[:, :, None] - x.T[:, None, :]
    r = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    e = (vertices[edges[:, 1]] - vertices[edges[:, 0]]).T[:, :, None]
    normal, g, jg, hg = _edge_terms(u[:, edges[:, 0]], u[:, edges[:, 1]], r[edges[:, 0]],
                                    r[edges[:, 1]], e, order)

    n_edges, n_triangles = len(edges), len(tri)

    def triangle_sum(values, name):
        """sum_j of the signed edge values over each triangle's edges, in this thread's
        scratch arrays (valid until the next call of the same name)."""
        lead, n = values.shape[:-2], values.shape[-1]
        signed = _workspace.get(name + "_signed", lead + (2 * n_edges, n))
        signed[..., :n_edges, :] = values
        np.negative(values, out=signed[..., n_edges:, :])
        total = np.take(signed, te[:, 0], axis=-2, mode="clip",
                        out=_workspace.get(name, lead + (n_triangles, n)))
        part = _workspace.get(name + "_part", lead + (n_triangles, n))
        for j in (1, 2):
            total += np.take(signed, te[:, j], axis=-2, mode="clip", out=part)
        return total

    normal_d = np.concatenate([normal, -normal], axis=-2)
    normals = [np.take(normal_d, te[:, j], axis=-2) for j in range(3)]
    m = triangle_sum(g, "vector_m")
    jm = triangle_sum(jg, "vector_jm") if order >= 1 else None
    hm = triangle_sum(hg, "vector_hm") if order >= 2 else None
    det = _dot(u[:, tri[:, 0]], normals[0])  # (F,P)
    w, grad, hess = _triangle_terms(normals, det, m, jm, hm, order)
    r_t0 = r[tri[:, 0]]
    return w, grad, hess, det, np.multiply(r_t0, r_t0, out=r_t0)


@dataclass(frozen=True)
class _ScalarTables:
    """Constant tables of the scalar order-0 path (see _scalar_corner_weights).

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


def _scalar_tables(topology: CageTopology) -> _ScalarTables:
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
    return _ScalarTables(linear=np.ascontiguousarray(np.vstack(rows)),
                         half_scale=0.5 * scale[:, None],
                         edge_length_sq=(edge * edge).sum(1, keepdims=True),
                         edge_ends=np.concatenate([edges[:, 0], edges[:, 1]]),
                         gather_rc=gather_rc, gather_h=gather_h, corner_slots=corner_slots,
                         band_offset=SURFACE_DISTANCE * diagonal / BAND_KAPPA[0],
                         near_vertex_sq=(SCALAR_NEAR_VERTEX * diagonal) ** 2,
                         far_sq=(SCALAR_FAR * diagonal) ** 2)


class _Workspace(threading.local):
    """Per-thread scratch arrays reused across chunks.

    Fresh temporaries of a chunk's size (~1 MB) come from mmap here and page-fault on first
    touch: reusing them made the scalar path 2.5x faster on one thread (scripts/benchmark.py).
    """

    def __init__(self):
        self.arrays: dict = {}

    def get(self, name: str, shape: tuple, dtype=np.float64) -> np.ndarray:
        array = self.arrays.get(name)
        if array is None or array.shape != shape:
            array = self.arrays[name] = np.empty(shape, dtype)
        return array


_workspace = _Workspace()


def _scalar_corner_weights(topology: CageTopology, tables: _ScalarTables, x: np.ndarray,
                           offset: int, kappa: float = BAND_KAPPA[0], zero: bool = True):
    """Order-0 corner weights from dot products only: w (3,F,P) corner-major, slow (P,),
    candidates.

    With R_k = |u_k|^2 and c_j = u_{j+1} . u_{j+2} = (R_{j+1} + R_{j+2} - |edge_j|^2) / 2:
    |N_j|^2 = R_{j+1} R_{j+2} - c_j^2 (Lagrange) and N_j . N_k = c_j c_k - c_l R_l
    (Binet-Cauchy), so w_j = sum_k h_k N_j . N_k / det with h_k = theta_k / (2 |N_k|).  These
    cancel near a vertex, near an edge's segment and far away: such points are flagged `slow`
    for the vector path (as are rows that came out NaN, on the line through an edge).  Values of
    the three corners (edges) are stacked so that each step is one numpy call over 3F rows:
    numpy's per-call overhead, not arithmetic, bounds how small (cache-resident) a chunk can be.
    The returned w is scratch space of this thread, valid until its next call.  kappa : the band
    width the candidates must cover (a superset of |h| < kappa dist); zero : take the candidates'
    contributions out of w (else the caller does).
    """
    ws = _workspace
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
    # Beside an edge's segment: sin(theta) < SCALAR_NEAR_EDGE with theta near pi.
    slow = h.max(axis=0) > np.pi - SCALAR_NEAR_EDGE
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
    candidates = _Candidates(offset + point_index, triangle_index,
                             -BAND_KAPPA[0] * det[triangle_index, point_index],
                             w[:, triangle_index, point_index].T, None, None)
    if zero:
        w[:, triangle_index, point_index] = 0.0
    return w, slow, candidates


@dataclass(frozen=True)
class _GradientTables:
    """Constant tables of the scalar order-1 path's vertex sums (see _scalar_gradients).

    classes : per valence v, (slots, rows, constants, omega_rows, normal_constants): slots, a
    slice of CageTopology.slot_vertices; rows (U_v * 3v,) rows of the coefficients (9F + F, P):
    beta (3 o, 3F) flattened as o 3F + j F + f, then omega / 2 (F); constants (U_v, 4, 3v):
    [p - centre; 1] of the vertex t[f, j + o]; omega_rows (U_v * v,) 9F + f of the vertex's
    corners; normal_constants (U_v, 6, v): 2 [A_j; e_j] of those corners (see
    _scalar_gradients).
    oriented_rows : (6F,) rows of [alpha; alpha'] (2E) giving A_j (on u_{j+1}) then B_j (on
    u_{j+2}) for the edges j = 0 1 2 as the triangle runs them.
    corner_vertices : (3F,) t[:, 0], t[:, 1], t[:, 2].
    """

    classes: tuple
    oriented_rows: np.ndarray
    corner_vertices: np.ndarray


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


def _gradient_tables(topology: CageTopology, tables: _ScalarTables) -> _GradientTables:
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
        cross = np.stack(_cross(np.moveaxis(after, -1, 0), np.moveaxis(before, -1, 0)), axis=-1)
        normal_constants = 2.0 * np.concatenate([cross, before - after], axis=-1)
        # Valences decrease along the slots, so each class is a contiguous range of them.
        classes.append((slice(members[0], members[-1] + 1), rows.ravel(),
                        np.ascontiguousarray(constants), (9 * n_triangles + f).ravel(),
                        np.ascontiguousarray(normal_constants.transpose(0, 2, 1))))
    te = topology.triangle_edges  # doubled-list index d: A_j = alpha_d, B_j = alpha_(d+E mod 2E)
    n_edges = len(topology.edges)
    oriented_rows = np.concatenate([te[:, j] for j in range(3)]
                                   + [(te[:, j] + n_edges) % (2 * n_edges) for j in range(3)])
    return _GradientTables(tuple(classes), oriented_rows,
                           np.concatenate([tri[:, j] for j in range(3)]))


def _scalar_gradients(topology: CageTopology, tables: _ScalarTables,
                      gradient_tables: _GradientTables, x: np.ndarray, piece: slice, outputs):
    """Order 1 by the scalar path: writes raw weights and gradients of rows `piece`; returns
    (slow (P,), candidates, total (P,)).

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
    ws = _workspace
    n_vertices, n_edges, n_triangles = (len(topology.vertices), len(topology.edges),
                                        len(topology.triangles))
    n = len(x)
    w, slow, candidates = _scalar_corner_weights(topology, tables, x, piece.start,
                                                 kappa=BAND_KAPPA[1], zero=False)
    shape = (n_triangles, n)
    linear = ws.get("linear", (n_triangles + n_vertices + n_edges, n))
    det_scale = ws.get("inv_det", shape)  # 1 / (2 D)
    r_sq = linear[n_triangles:n_triangles + n_vertices]
    c = linear[n_triangles + n_vertices:]
    ends = ws.get("ends", (2 * n_edges, n))
    s, q = ends[:n_edges], ends[n_edges:]
    f_edge = ws.get("hh", (2 * n_edges, n))[:n_edges]  # theta / |N|
    g = ws.get("g", (3,) + shape)  # G_{j, j+1}
    cc = ws.get("cr", (6 * n_triangles, n))[:3 * n_triangles].reshape((3,) + shape)  # c_j
    hc = ws.get("hs", (6 * n_triangles, n))[:3 * n_triangles].reshape((3,) + shape)  # 2 H_j

    # Per edge: alpha (on u_a) and alpha' (on u_b), stacked [alpha; alpha'] (2E, P).
    e_tmp = ws.get("edge_tmp", (4, n_edges, n))
    l_sq, inv_l, sin, theta = e_tmp
    np.multiply(c, c, out=l_sq)
    l_sq += q
    np.sqrt(l_sq, out=inv_l)
    np.divide(1.0, inv_l, out=inv_l)
    np.multiply(s, inv_l, out=sin)
    np.multiply(f_edge, s, out=theta)
    cos = np.multiply(c, inv_l, out=ws.get("edge_cos", (n_edges, n)))
    eq1 = np.multiply(cos, sin, out=cos)
    eq1 -= theta
    sin3 = np.multiply(sin, sin, out=l_sq)  # l_sq no longer needed: 1/L^2 = inv_l^2
    sin3 *= sin
    eq1 /= sin3
    if theta.min() < SCALAR_EQ1_SWITCH:  # rare: an edge seen under < 1e-3 (tiny or end-on)
        small = np.flatnonzero(theta < SCALAR_EQ1_SWITCH)
        eq1.flat[small] = series.eq1_series(theta.flat[small])
    # H_q = eq1 / (4 L^3), H_c = -1 / (2 L^2); alpha = 2 H_q (c - R_b) - H_c.  Everything below
    # is kept doubled (2 alpha, 2 t, 2 beta, omega / 2) and halved once by det_scale = 1 / (2D).
    inv_l2 = np.multiply(inv_l, inv_l, out=sin)  # -2 H_c
    four_hq = np.multiply(eq1, inv_l2, out=eq1)
    four_hq *= inv_l
    ab = ws.get("alpha", (2 * n_edges, n))
    rab = np.take(r_sq, tables.edge_ends, axis=0, mode="clip",
                  out=ws.get("edge_ends", (2 * n_edges, n)))
    alpha, alpha_b = ab[:n_edges], ab[n_edges:]
    np.subtract(c, rab[n_edges:], out=alpha)
    alpha *= four_hq
    alpha += inv_l2
    np.subtract(c, rab[:n_edges], out=alpha_b)
    alpha_b *= four_hq
    alpha_b += inv_l2

    # Per triangle, oriented: A_j on u_{j+1}, B_j on u_{j+2} (doubled alphas), q_j, R_j.
    oriented = np.take(ab, gradient_tables.oriented_rows, axis=0, mode="clip",
                       out=ws.get("oriented", (6 * n_triangles, n)))
    a_c = oriented[:3 * n_triangles].reshape((3,) + shape)
    b_c = oriented[3 * n_triangles:].reshape((3,) + shape)
    qr = ws.get("qr", (6 * n_triangles, n))
    np.take(q, tables.gather_h[:3 * n_triangles], axis=0, mode="clip", out=qr[:3 * n_triangles])
    np.take(r_sq, gradient_tables.corner_vertices, axis=0, mode="clip", out=qr[3 * n_triangles:])
    q_c = qr[:3 * n_triangles].reshape((3,) + shape)
    r_c = qr[3 * n_triangles:].reshape((3,) + shape)

    coefficients = ws.get("coefficients", (10 * n_triangles, n))  # [beta (9F); omega / 2 (F)]
    beta = coefficients[:9 * n_triangles].reshape((3, 3) + shape)  # [o, j]: on u_{j+o}
    half_omega = coefficients[9 * n_triangles:]  # W / (2D); normal_constants are doubled
    np.add(w[0], w[1], out=half_omega)
    half_omega += w[2]
    half_omega *= det_scale
    # phi_k = H_{k+1} - H_{k+2}; t_m = phi_m R_m + phi_{m+1} c_{m+2} + phi_{m+2} c_{m+1}.
    phi = ws.get("phi", (3,) + shape)
    t = ws.get("t", (3,) + shape)
    tmp = ws.get("tmp", shape)
    for k in range(3):
        np.subtract(hc[(k + 1) % 3], hc[(k + 2) % 3], out=phi[k])
    for m in range(3):
        m1, m2 = (m + 1) % 3, (m + 2) % 3
        np.multiply(phi[m], r_c[m], out=t[m])
        t[m] += np.multiply(phi[m1], cc[m2], out=tmp)
        t[m] += np.multiply(phi[m2], cc[m1], out=tmp)

    for j in range(3):
        j1, j2 = (j + 1) % 3, (j + 2) % 3
        b0, b1, b2 = beta[0, j], beta[1, j], beta[2, j]
        np.multiply(g[j2], a_c[j2], out=b0)
        b0 += np.multiply(g[j], b_c[j1], out=tmp)
        np.multiply(q_c[j], a_c[j], out=b1)
        b1 += np.multiply(g[j2], b_c[j2], out=tmp)
        b1 -= t[j2]
        np.multiply(g[j], a_c[j1], out=b2)
        b2 += np.multiply(q_c[j], b_c[j], out=tmp)
        b2 += t[j1]
    beta *= det_scale

    # Candidates: their contributions leave the sums (fixed and put back by _fix_and_normalise).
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
            for k, component in enumerate(_cross(a, b)):  # N_j
                grad[:, k, j] += omega_k * component
        candidates.grad = grad
        beta[:, :, triangle_index, point_index] = 0.0
        half_omega[triangle_index, point_index] = 0.0
        w[:, triangle_index, point_index] = 0.0
    else:
        candidates.grad = np.zeros((0, 3, 3))

    total = _write_raw_rows(topology, 0, (w.reshape(-1, n), None, None), tables.corner_slots,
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
    _write_vertex_rows(topology, outputs[1], piece, [((k,), grad_v[k]) for k in range(3)],
                       scratch=product)
    return slow, candidates, total


def _write_vertex_rows(topology, target, piece, blocks, scratch=None) -> None:
    """Write target[piece] (P,V,...) from blocks: (index, block) pairs, block (U,P) the values
    of target[:, :, *index] for the used vertices in slot order (CageTopology.slot_vertices).

    One 2-D transposed copy per component: 2.6x faster here than one 3-D transpose of the
    stacked components.  scratch : optional (V,P) array for the reordering gather.
    """
    slot_vertices = topology.slot_vertices
    all_used = len(slot_vertices) == target.shape[1]
    if not all_used:
        target[piece] = 0.0
    for index, block in blocks:
        if all_used:  # back to vertex order: one gather of rows, then the transposed write
            ordered = np.take(block, topology.slot_inverse, axis=0, mode="clip", out=scratch)
            target[(piece, slice(None)) + index] = ordered.T
        else:
            target[(piece, slot_vertices) + index] = block.T


def _write_raw_rows(topology, order, corners, slots, piece, outputs) -> np.ndarray:
    """Sum corners into vertices and write the raw rows `piece`; returns their totals (P,).

    corners : (w (3F,P), grad (3,3F,P) or None, hess (6,3F,P) or None) in the corner layout of
    slots (see _reduce_corners).
    """
    w, grad, hess = corners
    weights_out, gradients_out, hessians_out = outputs[:3]
    w_v = _reduce_corners(w, slots)  # (U,P)
    _write_vertex_rows(topology, weights_out, piece, [((), w_v)])
    if order >= 1:
        grad_v = _reduce_corners(grad, slots, "reduce_grad")  # (3,U,P)
        _write_vertex_rows(topology, gradients_out, piece, [((k,), grad_v[k]) for k in range(3)])
    if order >= 2:
        hess_v = _reduce_corners(hess, slots, "reduce_hess")  # (6,U,P) in _SYM order
        _write_vertex_rows(topology, hessians_out, piece,
                           [((a, b), hess_v[_SYM_INDEX[a, b]]) for a in range(3) for b in range(3)])
    return w_v.sum(axis=0)


def _fix_and_normalise(topology, points, order, outputs, found, threads) -> None:
    """Fix support-plane pairs and surface points in the raw rows, then normalise every row."""
    weights, gradients, hessians, on_surface, raw, inside = outputs
    tri = topology.triangles
    found = [c for c in found if c is not None and len(c.points)]
    surface: dict = {}
    if found:
        candidates = found[0]
        for other in found[1:]:
            candidates = candidates.merge(other)
        corners = topology.vertices[tri[candidates.triangles]]
        dist, bary = closest_point_on_triangle(points[candidates.points], corners[:, 0],
                                               corners[:, 1], corners[:, 2])
        touching = np.flatnonzero(dist <= SURFACE_DISTANCE * topology.diagonal)
        for k in touching:
            p = candidates.points[k]
            if p not in surface or dist[k] < surface[p][0]:
                surface[p] = (dist[k], candidates.triangles[k], bary[k])
        on_surface[candidates.points[touching]] = True
        kappa, far = _band_kappa(topology, points[candidates.points], order)
        in_band = ~on_surface[candidates.points] & (np.abs(candidates.heights) < kappa * dist)
        # Put every candidate's contribution back into the sums: the band's interpolated one,
        # or the closed form's where the pair is off the band (surface rows are replaced below).
        # Once for all chunks: these many small numpy calls cost 1-2 ms a call whatever the
        # number of pairs (per chunk, order 0 on the Ju horse went from 90 to 137 ns/pair).
        for band, (width, nodes) in ((in_band & ~far, _BAND[order]), (in_band & far, _FAR_BAND)):
            if not band.any():
                continue
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                bw, bg, bh = _band_terms(topology, points[candidates.points[band]],
                                         candidates.triangles[band], candidates.heights[band],
                                         dist[band], order, width, nodes)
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
            full = candidates.hess[keep].transpose(0, 2, 1)[..., _SYM_INDEX]
            np.add.at(hessians, (rows, columns), full.reshape(-1, 3, 3))
    if raw is not None:
        for target, source in zip(raw, (weights, gradients, hessians)):
            if target is not None:
                target[:] = source

    orientation = 1.0 if topology.diagnostics.outward else -1.0
    row_bytes = weights.shape[1] * 8 * (1 + 3 * (order >= 1) + 9 * (order >= 2)) * 4
    block = max(1, (8 * 2**20) // row_bytes)

    def normalise(piece: slice) -> None:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            total = weights[piece].sum(axis=1)
            inside[piece] = total * orientation > 0
            inv_total = (1.0 / total)[:, None]
            lam = weights[piece]
            lam *= inv_total
            if order >= 1:
                g = gradients[piece]
                # Per component: operations on (P,V,3) with a broadcast last axis run inner
                # loops of length 3 (4x slower here).
                g_total = np.empty((len(g), 1, 3))  # (P,1,3)
                for k in range(3):
                    np.sum(g[:, :, k], axis=1, out=g_total[:, 0, k])
            if order >= 2:
                # H lambda = (H w - lam H W - (g G^t + G g^t) / W + 2 lam G G^t / W) / W with
                # g = grad w, G = grad W, per component (a, b) on (P,V) views.
                h = hessians[piece]
                scaled_total = g_total[:, 0] * inv_total  # (P,3) G / W
                term = np.empty(lam.shape)
                for a, b in _SYM:
                    component = h[:, :, a, b]
                    per_point = component.sum(axis=1)
                    per_point -= 2.0 * g_total[:, 0, a] * scaled_total[:, b]
                    component -= np.multiply(lam, per_point[:, None], out=term)
                    component -= np.multiply(g[:, :, a], scaled_total[:, b, None], out=term)
                    component -= np.multiply(g[:, :, b], scaled_total[:, a, None], out=term)
                    component *= inv_total
                    if a != b:
                        h[:, :, b, a] = component
            if order >= 1:
                for k in range(3):
                    component = g[:, :, k]
                    component -= lam * g_total[:, :, k]
                g.reshape(len(g), -1)[:] *= inv_total

    blocks = [slice(a, min(a + block, len(weights))) for a in range(0, len(weights), block)]
    if threads > 1 and len(blocks) > 1:
        with ThreadPoolExecutor(max_workers=threads) as pool:
            list(pool.map(normalise, blocks))
    else:
        for piece in blocks:
            normalise(piece)

    if surface:
        rows = np.fromiter(surface.keys(), dtype=np.int64)
        weights[rows] = 0.0
        for row, (_, t, bc) in zip(rows, surface.values()):
            np.add.at(weights[row], tri[t], bc)
        if raw is not None:
            raw[0][rows] = np.nan
        for array in (gradients, hessians) + ((raw[1], raw[2]) if raw else ()):
            if array is not None:
                array[rows] = np.nan
        inside[rows] = False
