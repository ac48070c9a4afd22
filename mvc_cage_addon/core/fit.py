# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Fit to shape: the cage pose whose deformation of a bound mesh best matches target positions.

Minimises ||Lambda P - X'||^2 / (N L^2) + alpha E(P) for weights Lambda (N,V) and targets X' (N,3),
with E the smoothness energy of a solver.CageSolver (alpha > 0 needs one).

    >>> import numpy as np
    >>> from mvc_cage_addon.core.fit import fit_cage
    >>> weights = np.array([[1., 0], [0, 1], [0.5, 0.5]])
    >>> cage = np.array([[0., 0, 0], [2, 0, 0]])
    >>> bool(np.allclose(fit_cage(weights, weights @ cage), cage, atol=1e-12))
    True
"""

from __future__ import annotations

import numpy as np

from .errors import RigidifyError
from .least_squares import SolveResult, back_substitute, factorise, finite_array


def _fit_key(weights: np.ndarray, smoothness: float, pins: np.ndarray) -> tuple:
    # O(N V) fingerprint of the weights, so an edited array is not mistaken for a cached one.
    ramp = np.linspace(1.0, 2.0, len(weights))
    return (weights.shape, weights.dtype.str, weights.sum(axis=0).tobytes(),
            (ramp @ weights).tobytes(), smoothness, pins.tobytes())


# Rows of the weights converted to float64 at a time (8 MiB at V = 128).
_FIT_ROWS = 8192


def _blocks(weights: np.ndarray):
    """(slice, float64 block) pairs of the rows of weights; raises on NaN."""
    for start in range(0, len(weights), _FIT_ROWS):
        piece = slice(start, min(start + _FIT_ROWS, len(weights)))
        block = np.asarray(weights[piece], dtype=np.float64)
        if not np.isfinite(block).all():
            raise RigidifyError("weights have NaN or infinite values")
        yield piece, block


def _residual_products(weights: np.ndarray, targets: np.ndarray, pose: np.ndarray):
    """(W^t (X' - W P) (V,3), row misfits |W P - X'| (N,)), one pass over the weights."""
    product = np.zeros(pose.shape)
    misfit = np.empty(len(targets))
    for piece, block in _blocks(weights):
        residual = targets[piece] - block @ pose
        product += block.T @ residual
        misfit[piece] = np.sqrt((residual**2).sum(axis=1))
    return product, misfit


def fit_cage_result(weights, targets, solver=None,
                    smoothness: float = 0.0, pinned=None, current=None) -> SolveResult:
    """fit_cage, returning the SolveResult: vertices, soft_residual (the largest misfit in cage
    sizes), energy (None without a solver) and message.  current (V,3): the pose the directions
    the targets leave free keep (default: the solver's rest pose, else zeros).  weights may be
    float32 (a transposed view of the stored binding's): they are read in float64 blocks."""
    weights = np.asarray(weights)
    if weights.ndim != 2 or weights.dtype.kind not in "fiu":
        raise RigidifyError(f"weights must be an (N, V) float array, got {weights.shape}")
    n_points, n_vertices = weights.shape
    targets = finite_array(targets, "targets", (n_points, 3))
    smoothness = float(smoothness)
    if not (np.isfinite(smoothness) and smoothness >= 0):
        raise RigidifyError("smoothness must be finite and >= 0")
    if solver is None:
        if smoothness > 0:
            raise RigidifyError("a smoothness term needs a CageSolver (solver=...)")
        size = float(np.linalg.norm(np.ptp(targets, axis=0))) or 1.0
        quadratic_extra = None
        rest = None
    else:
        if n_vertices != len(solver.rest_vertices):
            raise RigidifyError(f"weights have {n_vertices} columns, the cage "
                                f"{len(solver.rest_vertices)} vertices")
        size = solver.size
        quadratic_extra = smoothness * solver.Q
        rest = solver.rest_vertices
    pins = np.zeros(0, dtype=np.int64)
    pin_positions = np.zeros((0, 3))
    if pinned is not None:
        pins = np.asarray(pinned[0], dtype=np.int64).reshape(-1)
        pin_positions = finite_array(pinned[1], "pinned positions", (len(pins), 3))
        if len(pins) and (pins.min() < 0 or pins.max() >= n_vertices):
            raise RigidifyError(f"pinned indices must lie in 0..{n_vertices - 1}")
        if len(np.unique(pins)) != len(pins):
            raise RigidifyError("a cage vertex is pinned twice")
        if len(pins) == n_vertices:
            raise RigidifyError(f"all {n_vertices} cage vertices are pinned: none is free")
    if current is None:
        current = rest if rest is not None else np.zeros((n_vertices, 3))
    else:
        current = finite_array(current, "current", (n_vertices, 3))

    scale = 1.0 / (n_points * size**2)
    cache = solver.fit_cache if solver is not None else None
    key = _fit_key(weights, smoothness, pins)
    factor = cache.get(key) if cache is not None else None
    if factor is None:
        quadratic = np.zeros((n_vertices, n_vertices))
        for _, block in _blocks(weights):
            quadratic += block.T @ block
        quadratic *= scale
        if quadratic_extra is not None:
            quadratic = quadratic + quadratic_extra
        factor = factorise(pins, quadratic, np.zeros((0, n_vertices)))
        if cache is not None:
            cache[key] = factor
            while len(cache) > 2:
                cache.popitem(last=False)
    linear = np.zeros((n_vertices, 3))
    for piece, block in _blocks(weights):
        linear += block.T @ targets[piece]
    pose = back_substitute(factor, linear * scale, np.zeros((0, 3)), pin_positions, current)
    # Two steps of iterative refinement: the residual's normal equations recover the digits the
    # squared condition number of Lambda^t Lambda costs.
    for _ in range(2):
        product, misfit = _residual_products(weights, targets, pose)
        correction = product * scale
        if quadratic_extra is not None:
            correction -= quadratic_extra @ pose
        pose[factor.free] += factor.inverse @ correction[factor.free]
    _, misfit = _residual_products(weights, targets, pose)
    energy = solver.energy(pose) if solver is not None else None
    notes = []
    if factor.free_dimensions:
        notes.append(f"under-determined: the targets leave {factor.free_dimensions} "
                     "direction(s) per coordinate free; those keep the current pose")
    message = (f"fitted {len(factor.free)} cage vertices to {n_points} targets: largest misfit "
               f"{misfit.max() / size:.2e} of the cage size")
    total = float((misfit**2).sum() * scale + (smoothness * energy if solver else 0.0))
    return SolveResult(
        vertices=pose, energy=energy, rigidity_energy=None, objective=total,
        constraint_residual=0.0, soft_residual=float(misfit.max() / size),
        energies=np.array([total]), rigidity_energies=np.zeros(0),
        message="; ".join([message] + notes), warnings=tuple(notes),
        regularised=bool(factor.free_dimensions), free_dimensions=factor.free_dimensions)


def fit_cage(weights, targets, solver=None, smoothness: float = 0.0,
             pinned=None) -> np.ndarray:
    """Cage pose P (V,3) minimising ||Lambda P - X'||^2 / (N L^2) + smoothness E(P).

    weights : (N,V) Lambda, the bound mesh's coordinates; targets : (N,3) X'.
    solver : the rest cage's CageSolver (needed when smoothness > 0; gives L and the free
    directions' fallback, the rest pose); pinned : (indices, positions), hard.
    With smoothness = 0 and N >> V well spread, a mesh deformed by a cage gives that cage back.
    fit_cage_result (or CageSolver.fit) returns the SolveResult (misfit, message).
    """
    return fit_cage_result(weights, targets, solver, smoothness, pinned).vertices
