"""The output arrays of one evaluation, which every chunk writes its rows into.

Example:

    >>> from mvc_cage_addon.core.outputs import Outputs
    >>> outputs = Outputs.allocate(5, 8, order=1, unnormalised=True)
    >>> outputs.weights.shape, outputs.gradients.shape, outputs.hessians
    ((5, 8), (5, 8, 3), None)
    >>> [None if a is None else a.shape for a in outputs.raw_sums]
    [(5, 8), (5, 8, 3), None]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Outputs:
    """Arrays for N points and a cage of V vertices, filled row by row.

    weights : (N,V) float64; gradients : (N,V,3) float64 or None (order < 1); hessians :
    (N,V,3,3) float64 or None (order < 2).  The chunks write raw sums into them, normalise.py
    turns them into the coordinates in place.
    on_surface, inside : (N,) bool.
    raw_weights, raw_gradients, raw_hessians : like weights, gradients, hessians, or None: the
    raw sums copied before normalising (allocated only when asked for).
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
    def allocate(cls, n_points: int, n_vertices: int, order: int, unnormalised: bool) -> Outputs:
        """Uninitialised arrays for order 0, 1 or 2; the flags start False."""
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
