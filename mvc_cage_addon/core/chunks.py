# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Chunks of points: their size, the worker threads, and the path each chunk takes.

A chunk writes the raw (unnormalised) rows of its points and returns the pairs near a support
plane (support_plane.Candidates).  The scalar paths are gated here, in two steps:
scalar_path_tables decides per cage (orders 0 and 1, cages without triangles too small for
them, see tolerances), evaluate_chunk per point (the points scalar_weights flags, and those the
raw sums put outside the cage, go to the vector path).  path_hook lets tests see which rows the
scalar path served.

Example (the raw rows of four points, in one chunk, then the pass after all chunks):

    >>> import numpy as np
    >>> from mvc_cage_addon.core.cage import prepare_cage
    >>> from mvc_cage_addon.core.chunks import run_chunks, scalar_path_tables
    >>> from mvc_cage_addon.core.normalise import fix_and_normalise
    >>> from mvc_cage_addon.core.outputs import MeanValueCoordinates
    >>> cage = prepare_cage(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
    ...                     [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> points = np.array([[0.1, 0.2, 0.3], [0.2, 0.2, 0.2], [2.0, 2.0, 2.0], [0.0, 0.0, 0.5]])
    >>> outputs = MeanValueCoordinates.allocate(len(points), 4, order=0, unnormalised=False)
    >>> tables, gradient_tables = scalar_path_tables(cage, 0)
    >>> found = run_chunks(cage, points, 0, outputs, tables, gradient_tables, threads=1,
    ...                    max_memory=2**20, progress=None)
    >>> fix_and_normalise(cage, points, 0, outputs, found, threads=1)
    >>> outputs.on_surface.tolist(), outputs.inside.tolist()
    ([False, False, False, True], [True, True, False, False])
    >>> np.round(outputs.weights[0], 12).tolist()
    [0.4, 0.1, 0.2, 0.3]
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from . import scalar_gradients, scalar_weights, vector_path
from .cage import CageTopology
from .corner_sums import write_raw_rows
from .errors import ComputationCancelled
from .outputs import MeanValueCoordinates
from .support_plane import Candidates, band_kappa, far_field_points
from .tolerances import SCALAR_GRADIENT_SIZE_RATIO, SCALAR_WEIGHT_SIZE_RATIO
from .workspace import workspace

# (point, triangle) pairs per chunk, per order: a chunk's temporaries stay in the L2/L3 caches
# while numpy's per-call overhead is amortised.  Chosen from interleaved chunk-size sweeps of the
# benchmark's cases (figures in docs/benchmarks.md; benchmark.py prints the order-0 kernel by
# chunk size).
PAIRS_PER_CHUNK = (48_000, 64_000, 32_000)
# Bytes of temporaries per (point, triangle) pair, per order: a chunk's tracemalloc peak plus
# 40% or more (figures in docs/benchmarks.md).
BYTES_PER_PAIR = (500, 1_100, 3_300)


#: Debug hook for tests: None, or a callable that evaluate_chunk calls once per chunk, from the
#: worker thread, as path_hook(order, rows, scalar) with rows : (P,) int64 the chunk's global
#: rows and scalar : (P,) bool, True where the scalar path's result was kept (False where the
#: vector path served the row).  Costs one test per chunk while None.
path_hook: Callable[[int, np.ndarray, np.ndarray], None] | None = None


def memory_per_point(triangle_count: int, order: int) -> int:
    """Bytes of temporaries the evaluation needs per point (outputs not included)."""
    return BYTES_PER_PAIR[order] * triangle_count


def scalar_path_tables(topology: CageTopology, order: int) -> tuple:
    """(tables, gradient_tables) for the scalar path of this order on this cage, None where the
    vector path must serve every point: order 2, and cages with triangles too small for the
    scalar identities (tolerances.SCALAR_WEIGHT_SIZE_RATIO, SCALAR_GRADIENT_SIZE_RATIO)."""
    tables = gradient_tables = None
    if order <= 1:
        ratio = topology.smallest_triangle_ratio()
        if order == 0 and ratio <= SCALAR_WEIGHT_SIZE_RATIO:
            tables = scalar_weights.scalar_tables(topology)
        elif order == 1 and ratio <= SCALAR_GRADIENT_SIZE_RATIO:
            tables = scalar_weights.scalar_tables(topology)
            gradient_tables = scalar_gradients.gradient_tables(topology)
    return tables, gradient_tables


def evaluate_chunk(topology: CageTopology, x: np.ndarray, order: int, piece: slice,
                   outputs: MeanValueCoordinates,
                   tables: scalar_weights.ScalarTables | None = None,
                   gradient_tables: scalar_gradients.GradientTables | None = None,
                   report: bool = True) -> Candidates:
    """Write the raw (unnormalised) rows `piece` of the outputs for the points x : (P,3)
    float64.  tables, gradient_tables : from scalar_path_tables (None: the vector path only).
    report : call path_hook (False for the vector-path pass over the rows the scalar path
    handed back).

    Returns the (point, triangle) pairs near a support plane or on the surface, for
    fix_and_normalise.  Arrays are laid out with the points last, (..., V|E|F, P), so that every
    gather by vertex, edge or triangle copies whole contiguous rows.  Orders 0 and 1 with tables
    use the scalar path for the points it is accurate for and the vector path for the others.
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if order == 0 and tables is not None:
            w, needs_vector, candidates, _ = scalar_weights.corner_weights(topology, tables, x,
                                                                           piece.start)
            total = write_raw_rows(topology, order, (w.reshape(-1, len(x)), None, None),
                                   tables.corner_slots, piece, outputs)
        elif order == 1 and gradient_tables is not None:
            needs_vector, candidates, total = scalar_gradients.write_rows(
                topology, tables, gradient_tables, x, piece, outputs)
        else:
            needs_vector = None
            far_field = far_field_points(topology, x)
            if far_field.any() and not far_field.all():  # one form per call: split the chunk
                candidates = evaluate_rows(topology, x, order, piece, outputs, far_field)
                candidates = evaluate_rows(topology, x, order, piece, outputs, ~far_field,
                                           candidates)
            else:
                w, grad, hess, det, r_t0_sq = vector_path.corner_terms(topology, x, order,
                                                                       bool(far_field.all()))
                kappa, _ = band_kappa(topology, x, order)
                candidates = Candidates.find(topology, det, r_t0_sq, kappa, w, grad, hess,
                                             piece.start)
                flat = tuple(None if a is None else a.reshape(a.shape[:-3] + (-1, len(x)))
                             for a in (w, grad, hess))
                write_raw_rows(topology, order, flat, topology.corner_slots, piece, outputs)
    if needs_vector is not None:
        # Outside the cage the sum over triangles cancels: the scalar path's round-off grows.
        orientation = 1.0 if topology.diagnostics.outward else -1.0
        needs_vector |= ~(total * orientation > 0)
        if needs_vector.any():
            candidates = evaluate_rows(topology, x, order, piece, outputs, needs_vector,
                                       candidates)
    if report and path_hook is not None:
        scalar = np.zeros(len(x), bool) if needs_vector is None else ~needs_vector
        path_hook(order, np.arange(piece.start, piece.stop), scalar)
    return candidates


def evaluate_rows(topology: CageTopology, x: np.ndarray, order: int, piece: slice,
                  outputs: MeanValueCoordinates, selected: np.ndarray,
                  candidates: Candidates | None = None) -> Candidates:
    """Evaluate the points selected : (P,) bool of the chunk x : (P,3) float64 by the vector
    path and write their raw rows; returns their candidates merged with `candidates` (those of
    the chunk's other rows)."""
    rows = np.flatnonzero(selected)
    global_rows = piece.start + rows
    sub = MeanValueCoordinates.allocate(len(rows), len(topology.vertices), order, False)
    vector = evaluate_chunk(topology, x[rows], order, slice(0, len(rows)), sub, report=False)
    for target, source in zip(outputs.sums[:order + 1], sub.sums):
        target[global_rows] = source
    moved = vector.shifted(global_rows)
    return moved if candidates is None else candidates.without(global_rows).merge(moved)


def chunk_size(n_points: int, n_triangles: int, order: int, threads: int, max_memory: int) -> int:
    """Points per chunk: within max_memory (bytes) for all threads, within PAIRS_PER_CHUNK, and
    equal chunks, a multiple of `threads` of them."""
    per_point = memory_per_point(n_triangles, order)
    by_memory = max(1, int(max_memory // (threads * per_point)))
    by_cache = max(1, PAIRS_PER_CHUNK[order] // n_triangles)
    chunk = min(by_memory, by_cache, max(1, -(-n_points // threads)))
    # Equal chunks, a multiple of `threads` of them: 5000 horse points in chunks of 653 left
    # one thread 3 full chunks and a 429-point one against the other's 4.
    rounds = -(-n_points // (threads * chunk))
    chunk = max(1, -(-n_points // (threads * rounds)))
    return chunk


def run_chunks(topology: CageTopology, points: np.ndarray, order: int,
               outputs: MeanValueCoordinates, tables: scalar_weights.ScalarTables | None,
               gradient_tables: scalar_gradients.GradientTables | None, threads: int,
               max_memory: int, progress: Callable[[int, int], bool | None] | None) -> list:
    """Evaluate all chunks of points : (N,3) float64 into the raw rows of outputs, on `threads`
    worker threads; returns every chunk's candidate pairs (support_plane.Candidates).  tables,
    gradient_tables : from scalar_path_tables.  progress as in mvc.evaluate
    (ComputationCancelled when it returns False)."""
    n_points = len(points)
    chunk = chunk_size(n_points, len(topology.triangles), order, threads, max_memory)
    cancelled = threading.Event()
    slices = [slice(start, min(start + chunk, n_points)) for start in range(0, n_points, chunk)]

    found: list = []  # candidate pairs of every chunk, fixed once all chunks are done

    def work(piece: slice) -> int:
        if not cancelled.is_set():
            found.append(evaluate_chunk(topology, points[piece], order, piece, outputs, tables,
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
            workspace.arrays.clear()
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
    workspace.arrays.clear()
    return found
