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
from .tolerances import EXTRAPOLATE_BEYOND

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
        nodes = topology.centre + np.array([0.5, 1.0])[:, None, None] * radius * direction
        return cls(rows, s, nodes)

    def extrapolate(self, outputs: MeanValueCoordinates, half: MeanValueCoordinates) -> None:
        """Replace the far rows of outputs, evaluated at the nodes s = 1 (in place of the
        points), by the fit through them and half (the evaluation at the nodes s = 1/2)."""
        s = self.s
        v = 1.0 / s
        for name, k in LEADING_POWER.items():
            target = getattr(outputs, name)
            if target is None:
                continue
            if k == -1:  # in s, not 1/v: (v/2)^-1 (v - 1) overflows sooner
                at_half, at_one = 2.0 - 2.0 * s, 2.0 * s - 1.0
            else:
                at_half, at_one = (0.5 * v) ** k * (v - 1.0), v**k * (2.0 - v)
            shape = (-1,) + (1,) * (target.ndim - 1)
            with np.errstate(under="ignore"):
                target[self.rows] = (at_half.reshape(shape) * getattr(half, name)
                                     + at_one.reshape(shape) * target[self.rows])
        outputs.inside[self.rows] = False
        outputs.on_surface[self.rows] = False
