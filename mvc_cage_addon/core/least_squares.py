# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Constrained least squares on cage poses: hard pins and rows eliminated, the rest factored once.

min over P (V,3) of P^t K P / 2 - P^t b with pinned vertices P[i] = p_i and hard rows C P = D met
in the least-squares sense: factorise() does the work that does not depend on the right-hand
sides (an SVD of the hard rows, an eigen-decomposition of K on their null space), and
back_substitute() solves for given right-hand sides with two matrix products.  Directions K
leaves free (eigenvalues below tolerances.UNDETERMINED relative to the largest) keep the current
pose.

    >>> import numpy as np
    >>> from mvc_cage_addon.core.least_squares import back_substitute, factorise
    >>> path = np.array([[1., -1, 0], [-1, 2, -1], [0, -1, 1]])  # K of a three-vertex chain
    >>> factor = factorise(np.array([0]), path, np.zeros((0, 3)))
    >>> pose = back_substitute(factor, np.zeros((3, 3)), np.zeros((0, 3)),
    ...                        np.array([[1., 2, 3]]), np.zeros((3, 3)))
    >>> pose.round(12).tolist()  # the chain follows its one pin
    [[1.0, 2.0, 3.0], [1.0, 2.0, 3.0], [1.0, 2.0, 3.0]]
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import RigidifyError
from .tolerances import DEPENDENT_ROWS, MAX_SOFT_WEIGHT, UNDETERMINED


@dataclass
class SolveResult:
    """A solved cage pose and how well it met its constraints.

    vertices : (V,3) float64, the cage pose.
    energy : smoothness energy E(P) of the pose (0 for an affine image of the rest cage), or
        None for a fit without a solver.
    rigidity_energy : A(P), 0 for a rigid motion of the rest cage; None when rigidity is 0
        (CageSolver.rigidity_energy computes it for any pose).
    objective : the minimised total (weighted energies plus soft constraint terms).
    constraint_residual : largest hard-constraint residual in rest-cage sizes (positions
        divided by L, frame handles' Jacobian entries as they are).
    soft_residual : largest soft-constraint residual, same units (fit: the largest misfit).
    energies : (k+1,) objective of the smoothness-only start and after each of the k
        local/global iterations; rigidity_energies : (k+1,) A(P) of the same poses (empty
        without rigidity).
    message : one line saying what was solved and anything notable (always set).
    warnings : the notable things, one string each.
    regularised : some directions were left free and keep the current pose.
    free_dimensions : how many (per coordinate).
    conflicting : the hard constraints could not all be met.
    """

    vertices: np.ndarray
    energy: float | None
    rigidity_energy: float | None
    objective: float
    constraint_residual: float
    soft_residual: float
    energies: np.ndarray
    rigidity_energies: np.ndarray
    message: str
    warnings: tuple = ()
    regularised: bool = False
    free_dimensions: int = 0
    conflicting: bool = False
    iterations: int = 0


def finite_array(array, name: str, shape: tuple) -> np.ndarray:
    """array as float64 of this shape (-1 allowed), or RigidifyError naming it."""
    try:
        value = np.asarray(array, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise RigidifyError(f"{name} must be numbers: {error}") from None
    if value.shape != shape:
        try:
            value = value.reshape(shape)
        except ValueError:
            raise RigidifyError(f"{name} must have shape {shape}, got {value.shape}") from None
    if not np.isfinite(value).all():
        raise RigidifyError(f"{name} has NaN or infinite values")
    return value


def constraint_weight(value, name: str) -> float:
    """inf (hard) for None, else a finite positive float."""
    if value is None:
        return np.inf
    weight = float(value)
    if np.isnan(weight) or weight <= 0:
        raise RigidifyError(f"{name} weight must be positive (None or inf: hard), got {value!r}")
    if np.isfinite(weight) and weight > MAX_SOFT_WEIGHT:
        raise RigidifyError(f"{name} weight {weight:g} is above the largest soft weight, at most "
                            f"{MAX_SOFT_WEIGHT:g}: make it hard (None or inf) instead")
    return weight


@dataclass
class ConstraintRows:
    """Constraint rows C (m,V) with right-hand sides D (m,3) and weights w (m,), inf = hard.
    Every row is in length units (frame rows scaled by L), so residuals compare."""

    rows: list = field(default_factory=list)
    rhs: list = field(default_factory=list)
    weights: list = field(default_factory=list)

    def add(self, rows, rhs, weight):
        self.rows.append(np.atleast_2d(rows))
        self.rhs.append(np.atleast_2d(rhs))
        self.weights.append(np.full(len(np.atleast_2d(rows)), weight))

    def arrays(self, n_vertices: int):
        if not self.rows:
            return np.zeros((0, n_vertices)), np.zeros((0, 3)), np.zeros(0)
        return np.vstack(self.rows), np.vstack(self.rhs), np.concatenate(self.weights)


@dataclass
class Factor:
    """Everything of a solve that does not depend on the target positions."""

    free: np.ndarray  # (f,) free vertex indices
    pinned: np.ndarray  # (p,) hard-pinned vertex indices
    system_free: np.ndarray  # (f,f) the quadratic form K (energies, soft rows) on free rows
    system_pinned: np.ndarray  # (f,p) its coupling to the pinned vertices
    hard_free: np.ndarray  # (h,f) hard rows on the free vertices
    hard_pinned: np.ndarray  # (h,p)
    particular: np.ndarray  # (f,h) least-squares solution operator of the hard rows
    inverse: np.ndarray  # (f,f) solution operator within the hard rows' null space
    keep: np.ndarray  # (f,f) projector onto the free directions (they keep the current pose);
    # (0,0) when there are none
    free_dimensions: int
    dependent_rows: int


def factorise(pinned: np.ndarray, quadratic: np.ndarray, hard_rows: np.ndarray,
              reference: np.ndarray | None = None) -> Factor:
    """Solution operators of min P^t K P / 2 - P^t b with pins and hard rows C P = D.

    The hard rows' SVD on the free vertices gives their least-squares solution operator and an
    orthonormal basis of their null space; K restricted to it is eigen-decomposed once.
    reference (V,V): the part of K that sets the scale of the free-direction cut-off (the
    energies without the soft rows, whose weights would otherwise move it); default K.
    """
    n_vertices = len(quadratic)
    free = np.setdiff1d(np.arange(n_vertices), pinned)
    hard_free, hard_pinned = hard_rows[:, free], hard_rows[:, pinned]
    dependent = 0
    null = None
    particular = np.zeros((len(free), 0))
    if len(hard_rows):
        u, sigma, vt = np.linalg.svd(hard_free, full_matrices=True)
        rank = int((sigma > DEPENDENT_ROWS * sigma.max()).sum()) if sigma.size else 0
        dependent = len(hard_rows) - rank
        particular = (vt[:rank].T / sigma[:rank]) @ u[:, :rank].T
        null = vt[rank:].T  # (f, f - rank), orthonormal
    reduced = quadratic[np.ix_(free, free)]
    if null is not None:
        reduced = null.T @ reduced @ null
    values, vectors = np.linalg.eigh(0.5 * (reduced + reduced.T))
    largest = max(float(values[-1]) if values.size else 0.0, 0.0)
    if reference is not None and values.size:
        # Relative to the energies, not to a soft row's scale: a heavy soft handle must not
        # push the energies' own directions below the cut-off.
        scale = reference[np.ix_(free, free)]
        if null is not None:
            scale = null.T @ scale @ null
        largest = max(float(np.linalg.eigvalsh(0.5 * (scale + scale.T))[-1]), 0.0) or largest
    good = values > UNDETERMINED * largest if largest > 0 else np.zeros(len(values), bool)
    if null is not None:
        vectors = null @ vectors
    determined = vectors[:, good]
    loose = vectors[:, ~good]
    return Factor(free, pinned, quadratic[np.ix_(free, free)],
                   quadratic[np.ix_(free, pinned)], hard_free, hard_pinned, particular,
                   (determined / values[good]) @ determined.T,
                   loose @ loose.T if loose.shape[1] else np.zeros((0, 0)),
                   int((~good).sum()), dependent)


def back_substitute(factor: Factor, linear: np.ndarray, hard_rhs: np.ndarray,
                    pinned_positions: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Minimise P^t K P / 2 - P^t linear over P with the pins and hard rows (least squares)."""
    free, pinned = factor.free, factor.pinned
    pose = np.empty_like(current)
    pose[pinned] = pinned_positions
    gradient = linear[free]
    if len(pinned):
        gradient = gradient - factor.system_pinned @ pinned_positions
    if factor.particular.shape[1]:
        base = factor.particular @ (hard_rhs - factor.hard_pinned @ pinned_positions)
        gradient = gradient - factor.system_free @ base
    else:
        base = np.zeros((len(free), 3))
    solution = base + factor.inverse @ gradient
    if factor.free_dimensions:
        solution += factor.keep @ (current[free] - base)
    pose[free] = solution
    return pose
