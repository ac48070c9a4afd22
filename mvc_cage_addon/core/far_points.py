"""Points beyond tolerances.EXTRAPOLATE_BEYOND cage diagonals: pulled back and extrapolated.

There the direct formulas lose about eps r^2 (r diagonals away) and overflow or return NaN once
p_k - x rounds to -x (about 1e14 to 1e18 diagonals, by cage).  Along a ray x = c + s R d from
the cage's centre c (d a unit direction, s in units of R = EXTRAPOLATE_BEYOND diagonals) every
output is a Laurent series in 1/s whose leading power is fixed (measured: the ratio of each
output between s and 2 s, and the 150-digit reference):

    lambda ~ s (a + b / s + ...),   grad lambda ~ a + b / s,   H lambda ~ (a + b / s) / s^2,
    raw w ~ (a + b / s) / s^3,      raw grad ~ ... / s^4,      raw H ~ ... / s^5.

A far point takes two evaluations, at s = 1/2 and s = 1 on its own ray (one of them in its own
row), and each output f ~ s^-k (a + b / s) is the two-term fit through them:

    f(s) = f_half (v/2)^k (v - 1) + f_one v^k (2 - v),   v = 1 / s,

exact at both nodes.  Its coefficients are affine (sum 1) for the coordinates and gradients and
the identities sum_i lambda_i = 1, sum_i lambda_i p_i = x, sum_i grad lambda_i p_i^t = I, and
sum_i H lambda_i = 0, sum_i H lambda_i p_i = 0 are linear, so they carry over from the nodes
with their round-off, scaled by the coefficients.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cage import CageTopology
from .outputs import MeanValueCoordinates
from .tolerances import EXTRAPOLATE_BEYOND, EXTRAPOLATION_NODES

#: The nodes of the fit, in units of EXTRAPOLATE_BEYOND diagonals along each far point's ray;
#: the last one (1.0) is evaluated in the point's own row.
NODES = EXTRAPOLATION_NODES

#: Leading power k (output ~ s^-k) of each array of MeanValueCoordinates, by attribute.
LEADING_POWER = {"weights": -1, "gradients": 0, "hessians": 2,
                 "raw_weights": 3, "raw_gradients": 4, "raw_hessians": 5}


@dataclass(frozen=True)
class FarRows:
    """The rows of an evaluation beyond EXTRAPOLATE_BEYOND diagonals.

    rows : (M,) int64; s : (M,) float64 their distance from the centre in units of
    EXTRAPOLATE_BEYOND diagonals (> 1); nodes : (2, M, 3) float64 the points at s = 1/2 and 1 on
    their rays.
    """

    rows: np.ndarray
    s: np.ndarray
    nodes: np.ndarray

    @classmethod
    def find(cls, topology: CageTopology, points: np.ndarray) -> FarRows | None:
        """The far rows of points : (N,3) float64, or None when there are none."""
        offset = points - topology.centre
        # Scaled by the largest component: the squared norm of 1e300 overflows.  That component
        # is at least 1/sqrt(3) of the norm, a cheap first cut.
        scale = np.abs(offset).max(axis=1)
        radius = EXTRAPOLATE_BEYOND * topology.diagonal
        rows = np.flatnonzero(scale > radius / np.sqrt(3.0))
        unit = offset[rows] / scale[rows, None]
        length = np.sqrt((unit**2).sum(axis=1))
        s = (scale[rows] / radius) * length
        keep = s > 1.0
        if not keep.any():
            return None
        rows, unit, length, s = rows[keep], unit[keep], length[keep], s[keep]
        direction = unit / length[:, None]
        nodes = topology.centre + np.array(NODES)[:, None, None] * radius * direction
        return cls(rows, s, nodes)

    def extrapolate(self, outputs: MeanValueCoordinates,
                    nearer: list[MeanValueCoordinates]) -> None:
        """Replace the far rows of outputs, evaluated at the last node (in place of the
        points), by the fit through them and nearer (the evaluations at the other nodes, in
        NODES' order)."""
        evaluations = [*nearer, None]
        for name, k in LEADING_POWER.items():
            target = getattr(outputs, name)
            if target is None:
                continue
            shape = (-1,) + (1,) * (target.ndim - 1)
            with np.errstate(under="ignore"):
                fit = sum(coefficient.reshape(shape)
                          * (target[self.rows] if e is None else getattr(e, name))
                          for coefficient, e in zip(fit_coefficients(self.s, k), evaluations))
            target[self.rows] = fit
        outputs.inside[self.rows] = False
        outputs.on_surface[self.rows] = False


def fit_coefficients(s: np.ndarray, k: int) -> list[np.ndarray]:
    """Coefficients (one (M,) array per node) of the fit f(s) = s^-k P(1/s), P of degree
    len(NODES) - 1, through the values at NODES, at s : (M,) float64 (units of
    EXTRAPOLATE_BEYOND diagonals)."""
    u = 1.0 / s
    nodes_u = [1.0 / node for node in NODES]
    result = []
    for j, (node, node_u) in enumerate(zip(NODES, nodes_u)):
        lagrange = np.ones_like(s)
        for m, other_u in enumerate(nodes_u):
            if m != j:
                lagrange = lagrange * ((u - other_u) / (node_u - other_u))
        with np.errstate(under="ignore"):
            # (node / s)^k; for k = -1 as s / node, not 1 / (node u): u underflows sooner.
            scale = s / node if k == -1 else (node * u) ** k
        result.append(scale * lagrange)
    return result
