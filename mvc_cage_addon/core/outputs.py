# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""MeanValueCoordinates: the result of an evaluation, and the arrays every chunk writes its rows
into while it runs (raw sums first; normalise.py turns them into the coordinates in place).

Example:

    >>> from mvc_cage_addon.core.outputs import MeanValueCoordinates
    >>> outputs = MeanValueCoordinates.allocate(5, 8, order=1, unnormalised=True)
    >>> outputs.weights.shape, outputs.gradients.shape, outputs.hessians
    ((5, 8), (5, 8, 3), None)
    >>> [None if a is None else a.shape for a in outputs.raw_sums]
    [(5, 8), (5, 8, 3), None]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class MeanValueCoordinates:
    """Normalised coordinates and their derivatives at N points for a cage of V vertices.

    weights : (N,V) float64, rows sum to 1.
    gradients : (N,V,3) float64 d lambda_i / d x_a, or None (order < 1).
    hessians : (N,V,3,3) float64 d2 lambda_i / dx_a dx_b, or None (order < 2).
    on_surface : (N,) bool, points on the cage (derivatives NaN there).
    inside : (N,) bool, points strictly inside a closed cage (the sign of the raw total weight,
        corrected where it is unreliable: normalise.fix_inside).
    raw_weights, raw_gradients, raw_hessians : the unnormalised w_i of the note's integral
        convention (half of Ju et al.'s pseudo-code weights) and their derivatives, when asked for.

    During the evaluation weights, gradients and hessians hold the raw sums that the chunks
    write row by row (chunks.py), until normalise.py copies them to the raw_* arrays (when
    asked for) and normalises them in place.
    """

    weights: np.ndarray
    gradients: np.ndarray | None
    hessians: np.ndarray | None
    on_surface: np.ndarray
    inside: np.ndarray
    raw_weights: np.ndarray | None = None
    raw_gradients: np.ndarray | None = None
    raw_hessians: np.ndarray | None = None

    @classmethod
    def allocate(cls, n_points: int, n_vertices: int, order: int,
                 unnormalised: bool) -> MeanValueCoordinates:
        """Uninitialised arrays for order 0, 1 or 2 (and the raw_* ones when unnormalised);
        the flags start False."""
        raw = (None, None, None)
        if unnormalised:
            raw = (np.empty((n_points, n_vertices)),
                   np.empty((n_points, n_vertices, 3)) if order >= 1 else None,
                   np.empty((n_points, n_vertices, 3, 3)) if order >= 2 else None)
        return cls(np.empty((n_points, n_vertices)),
                   np.empty((n_points, n_vertices, 3)) if order >= 1 else None,
                   np.empty((n_points, n_vertices, 3, 3)) if order >= 2 else None,
                   np.zeros(n_points, dtype=bool),
                   np.zeros(n_points, dtype=bool),
                   *raw)

    @property
    def sums(self) -> tuple:
        """(weights, gradients, hessians), None for the orders not computed."""
        return self.weights, self.gradients, self.hessians

    @property
    def raw_sums(self) -> tuple:
        """(raw_weights, raw_gradients, raw_hessians), None where not asked for."""
        return self.raw_weights, self.raw_gradients, self.raw_hessians
