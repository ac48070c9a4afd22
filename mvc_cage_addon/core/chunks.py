"""Chunks of points: their size, the worker threads, and the path each chunk takes.

A chunk writes the raw (unnormalised) rows of its points and returns the pairs near a support
plane (support_plane.Candidates); evaluate_chunk picks the scalar path (orders 0 and 1, where
the cage allows it) or the vector path, and sends the points the scalar path flags to the
vector path.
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
from .support_plane import Candidates, band_kappa, far_field_points
from .workspace import workspace

# Pairs per chunk that keep a chunk's temporaries in the L2/L3 caches while amortising numpy's
# per-call overhead (~200 us per order-0 chunk).  Order 0: flat within this machine's noise
# (+-15%) from 24k to 64k pairs, slower at 16k and below and at 96k and above (horse and
# icosphere cases of scripts/benchmark.py, 2 threads).
# Order 1 (its scalar path): 32k was ~10% slower than 48k-64k in both cases in two interleaved
# sweeps, 64k-128k flat (2026-12-16, Skylake-SP machine).
# Order 2 (the vector path: per-call overheads weigh more): 24k-36k were 15-20% faster than
# 12k in four interleaved rounds of both cases (best 1615-1655 against 1948 ns/pair on the horse,
# 1506-1517 against 1898 on the icosphere), same machine.
PAIRS_PER_CHUNK = (48_000, 64_000, 32_000)
# Bytes of temporaries per (point, triangle) pair: tracemalloc peaks of 248, 759, 2302 per pair
# of a chunk (icosphere with 1280 triangles, 2000 points, one thread; order 2 keeps its triangle
# sums' scratch arrays between chunks; 2255-2267 with its 32k chunks), plus 40% or more.
BYTES_PER_PAIR = (500, 1_100, 3_300)


def memory_per_point(triangle_count: int, order: int) -> int:
    """Bytes of temporaries the evaluation needs per point (outputs not included)."""
    return BYTES_PER_PAIR[order] * triangle_count


def allocate(n_points: int, n_vertices: int, order: int, unnormalised: bool):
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


def evaluate_chunk(topology: CageTopology, x: np.ndarray, order: int, piece: slice, outputs,
                   tables: scalar_weights.ScalarTables | None = None,
                   gradient_tables: scalar_gradients.GradientTables | None = None) -> Candidates:
    """Write the raw (unnormalised) rows `piece` of the outputs for the points x (P,3).

    Returns the (point, triangle) pairs near a support plane or on the surface, for
    fix_and_normalise.  Arrays are laid out with the points last, (..., V|E|F, P), so that every
    gather by vertex, edge or triangle copies whole contiguous rows.  Orders 0 and 1 with tables
    use the scalar path for the points it is accurate for and the vector path for the others.
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if order == 0 and tables is not None:
            w, slow, candidates = scalar_weights.corner_weights(topology, tables, x, piece.start)
            total = write_raw_rows(topology, order, (w.reshape(-1, len(x)), None, None),
                                   tables.corner_slots, piece, outputs)
        elif order == 1 and gradient_tables is not None:
            slow, candidates, total = scalar_gradients.write_rows(topology, tables,
                                                                  gradient_tables, x, piece,
                                                                  outputs)
        else:
            far_field = far_field_points(topology, x)
            if far_field.any() and not far_field.all():  # one form per call: split the chunk
                candidates = evaluate_rows(topology, x, order, piece, outputs, far_field)
                return evaluate_rows(topology, x, order, piece, outputs, ~far_field, candidates)
            w, grad, hess, det, r_t0_sq = vector_path.corner_terms(topology, x, order,
                                                                   bool(far_field.all()))
            slow = None
            kappa, _ = band_kappa(topology, x, order)
            candidates = Candidates.find(topology, det, r_t0_sq, kappa, w, grad, hess,
                                         piece.start)
            flat = tuple(None if a is None else a.reshape(a.shape[:-3] + (-1, len(x)))
                         for a in (w, grad, hess))
            total = write_raw_rows(topology, order, flat, topology.corner_slots, piece, outputs)
    if slow is not None:
        # Outside the cage the sum over triangles cancels: the scalar path's round-off grows.
        orientation = 1.0 if topology.diagnostics.outward else -1.0
        slow |= ~(total * orientation > 0)
        if slow.any():
            candidates = evaluate_rows(topology, x, order, piece, outputs, slow, candidates)
    return candidates


def evaluate_rows(topology: CageTopology, x: np.ndarray, order: int, piece: slice, outputs,
                  selected: np.ndarray, candidates: Candidates | None = None) -> Candidates:
    """Evaluate the selected points (P,) bool of the chunk x (P,3) by the vector path and write
    their raw rows; returns candidates (of the chunk's other rows) merged with theirs."""
    rows = np.flatnonzero(selected)
    global_rows = piece.start + rows
    sub = allocate(len(rows), len(topology.vertices), order, False)
    vector = evaluate_chunk(topology, x[rows], order, slice(0, len(rows)), sub)
    for k in range(order + 1):
        outputs[k][global_rows] = sub[k]
    moved = vector.shifted(global_rows)
    return moved if candidates is None else candidates.without(global_rows).merge(moved)


def chunk_size(n_points: int, n_triangles: int, order: int, threads: int, max_memory: int) -> int:
    """Points per chunk: within max_memory for all threads, within PAIRS_PER_CHUNK, and equal
    chunks, a multiple of `threads` of them."""
    per_point = memory_per_point(n_triangles, order)
    by_memory = max(1, int(max_memory // (threads * per_point)))
    by_cache = max(1, PAIRS_PER_CHUNK[order] // n_triangles)
    chunk = min(by_memory, by_cache, max(1, -(-n_points // threads)))
    # Equal chunks, a multiple of `threads` of them: 5000 horse points in chunks of 653 left
    # one thread 3 full chunks and a 429-point one against the other's 4.
    rounds = -(-n_points // (threads * chunk))
    chunk = max(1, -(-n_points // (threads * rounds)))
    return chunk


def run_chunks(topology: CageTopology, points: np.ndarray, order: int, outputs, tables,
               gradient_tables, threads: int, max_memory: int,
               progress: Callable[[int, int], bool | None] | None) -> list:
    """Evaluate all chunks of points (N,3) into the raw rows of outputs, on `threads` worker
    threads; returns every chunk's candidate pairs (support_plane.Candidates).  progress as in
    mvc.evaluate (ComputationCancelled when it returns False)."""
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
