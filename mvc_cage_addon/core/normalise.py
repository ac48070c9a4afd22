# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The pass after all chunks: fix the support-plane pairs, copy the raw sums when asked for, turn
the raw sums w, grad w, H w into the coordinates lambda = w / W and their derivatives, set the
inside flag (fix_inside where the total's sign is unreliable), and give points on the surface
their exact linear interpolation (and NaN derivatives).

See chunks.py's docstring for an example.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .cage import CageTopology
from .inside import points_inside
from .outputs import MeanValueCoordinates
from .support_plane import fix_pairs
from .vector_path import SYM


def fix_inside(topology: CageTopology, points: np.ndarray, inside: np.ndarray,
               check: np.ndarray) -> None:
    """Correct inside : (N,) bool where the sign of the raw total is unreliable: points outside
    the cage's bounding box are outside (far away the total cancels to round-off, and its sign
    with it), and the rows check : (M,) int (points within tolerances.SIGN_NEAR_SURFACE of a
    triangle, or whose total is not a nonzero number) take inside.points_inside.

    points : (N,3) float64, all points of the evaluation.
    """
    used = topology.vertices[topology.slot_vertices]
    low, high = used.min(axis=0), used.max(axis=0)
    inside &= ((points >= low) & (points <= high)).all(axis=1)
    if len(check):
        inside[check] = points_inside(topology.vertices, topology.triangles, points[check])


def normalise_rows(weights: np.ndarray, gradients: np.ndarray | None,
                   hessians: np.ndarray | None, order: int) -> np.ndarray:
    """Turn raw rows w : (P,V), grad w : (P,V,3), H w : (P,V,3,3) (None above order) into
    lambda = w / W and its derivatives, in place; returns the totals W : (P,)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        total = weights.sum(axis=1)
        inv_total = (1.0 / total)[:, None]
        lam = weights
        lam *= inv_total
        if order >= 1:
            grad = gradients
            # Per component: operations on (P,V,3) with a broadcast last axis run inner
            # loops of length 3 (slower).
            grad_total = np.empty((len(grad), 1, 3))  # (P,1,3) grad W
            for k in range(3):
                np.sum(grad[:, :, k], axis=1, out=grad_total[:, 0, k])
        if order >= 2:
            # H lambda = (H w - lam H W - (d G^t + G d^t) / W + 2 lam G G^t / W) / W with
            # d = grad w, G = grad W, per component (a, b) on (P,V) views.
            hess = hessians
            scaled_total = grad_total[:, 0] * inv_total  # (P,3) G / W
            term = np.empty(lam.shape)
            for a, b in SYM:
                component = hess[:, :, a, b]
                per_point = component.sum(axis=1)
                per_point -= 2.0 * grad_total[:, 0, a] * scaled_total[:, b]
                component -= np.multiply(lam, per_point[:, None], out=term)
                component -= np.multiply(grad[:, :, a], scaled_total[:, b, None], out=term)
                component -= np.multiply(grad[:, :, b], scaled_total[:, a, None], out=term)
                component *= inv_total
                if a != b:
                    hess[:, :, b, a] = component
        if order >= 1:
            for k in range(3):
                component = grad[:, :, k]
                component -= lam * grad_total[:, :, k]
            grad.reshape(len(grad), -1)[:] *= inv_total
    return total


def fix_and_normalise(topology: CageTopology, points: np.ndarray, order: int,
                      outputs: MeanValueCoordinates, found: list, threads: int) -> None:
    """Fix support-plane pairs and surface points in the raw rows of outputs, then normalise
    every row in place.

    points : (N,3) float64, all points of the evaluation; found : the candidate pairs of every
    chunk (chunks.run_chunks); threads : worker threads for the normalisation.
    """
    weights, gradients, hessians = outputs.sums
    inside = outputs.inside
    tri = topology.triangles
    surface, close = fix_pairs(topology, points, order, outputs, found)
    for target, source in zip(outputs.raw_sums, outputs.sums):
        if target is not None:
            target[:] = source

    orientation = 1.0 if topology.diagnostics.outward else -1.0
    row_bytes = weights.shape[1] * 8 * (1 + 3 * (order >= 1) + 9 * (order >= 2)) * 4
    block = max(1, (8 * 2**20) // row_bytes)

    unsure = np.zeros(len(weights), dtype=bool)  # totals that are not a nonzero number

    def normalise(piece: slice) -> None:
        total = normalise_rows(weights[piece], None if gradients is None else gradients[piece],
                               None if hessians is None else hessians[piece], order)
        with np.errstate(invalid="ignore"):
            inside[piece] = total * orientation > 0
            unsure[piece] = ~(np.isfinite(total) & (total != 0.0))

    blocks = [slice(a, min(a + block, len(weights))) for a in range(0, len(weights), block)]
    if threads > 1 and len(blocks) > 1:
        with ThreadPoolExecutor(max_workers=threads) as pool:
            list(pool.map(normalise, blocks))
    else:
        for piece in blocks:
            normalise(piece)

    check = np.union1d(close, np.flatnonzero(unsure))
    fix_inside(topology, points, inside, check[~outputs.on_surface[check]])  # surface: False
    if surface:
        rows = np.fromiter(surface.keys(), dtype=np.int64)
        weights[rows] = 0.0
        for row, (_, t, bc) in zip(rows, surface.values()):
            np.add.at(weights[row], tri[t], bc)
        if outputs.raw_weights is not None:
            outputs.raw_weights[rows] = np.nan
        for array in (gradients, hessians, outputs.raw_gradients, outputs.raw_hessians):
            if array is not None:
                array[rows] = np.nan
        inside[rows] = False
