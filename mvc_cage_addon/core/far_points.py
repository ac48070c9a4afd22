# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Points beyond tolerances.EXTRAPOLATE_BEYOND cage diagonals: fitted along their rays.

There the direct formulas lose about eps r^2 or more (r diagonals away), and return NaN once
p_k - x rounds to -x (about 1e14 to 1e18 diagonals, by cage).  Along a ray x = c + s R d from
the cage's centre c (d a unit direction, R = EXTRAPOLATE_BEYOND diagonals) every output is a
series in 1/s with a fixed leading power (measured: the ratio of each output between s and 2 s):

    lambda ~ s (a_0 + a_1 / s + ...),    grad lambda ~ a_0 + a_1 / s + ...,
    H lambda ~ (a_0 + a_1 / s + ...) / s^2,
    raw w ~ (...) / s^3,   raw grad w ~ (...) / s^4,   raw H w ~ (...) / s^5.

A far point is evaluated at the nodes s_j of tolerances.EXTRAPOLATION_NODES on its own ray (the
last, s = 1, in its own row) and each output f ~ s^-k P(1/s) is fitted through them, P of
degree (nodes - 1):

    f(s) = sum_j f(s_j) (s_j / s)^k L_j(1/s),   L_j the Lagrange basis on the nodes 1 / s_j,

exact at the nodes (continuous at the cut-off).  For the coordinates (k = -1) the coefficients
sum to 1 and reproduce x from the nodes' positions, for the gradients (k = 0) they sum to 1, and
the Hessians' identities are homogeneous: sum_i lambda_i = 1, sum_i lambda_i p_i = x,
sum_i grad lambda_i p_i^t = I, sum_i H lambda_i = 0 carry over from the nodes, with their
round-off scaled by the coefficients (about s for the coordinates, whose size is s too).

Open cages (allow_open) have no cancelling total: lambda tends to a limit instead of growing
like s, and a fit with an s term carries the nodes' round-off up like s (7e-3 of the row at 80
diagonals on a box with a face missing).  There the raw sums (times s^3, which would underflow
from about 1e100 diagonals) are fitted and then normalised (normalise.normalise_rows): within
6e-7, 2e-6, 5e-6 of the direct weights, gradients, Hessians at 200 diagonals.

Example (the coordinates of a point 1e100 diagonals away reproduce it):

    >>> import numpy as np
    >>> from mvc_cage_addon.core.mvc import mean_value_coordinates
    >>> vertices = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> triangles = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> x = np.array([[1e100, 2e100, -1e100]])
    >>> c = mean_value_coordinates(vertices, triangles, x, order=2)
    >>> bool(np.isfinite(c.hessians).all()), bool(abs(c.weights.sum() - 1) < 1e-12 * 1e100)
    (True, True)
    >>> bool(np.abs(c.weights @ vertices - x).max() < 1e-8 * 1e100), bool(c.inside[0])
    (True, False)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cage import CageTopology
from .normalise import normalise_rows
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
    EXTRAPOLATE_BEYOND diagonals (> 1); nodes : (len(NODES), M, 3) float64 the points at the
    NODES on their rays.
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
                    evaluations: list[MeanValueCoordinates], closed: bool) -> None:
        """Replace the far rows of outputs by the fit through the evaluations at the nodes.

        closed cages: outputs' far rows hold the evaluation at the last node and evaluations
        those at the others (NODES' order); every output is fitted.  Open cages: evaluations
        hold all nodes, with their raw sums (unnormalised); the raw sums are fitted and then
        normalised (without the cancellation of a closed cage's total their fit is the
        accurate one, while lambda ~ s does not hold there).
        """
        if closed:
            own = {name: getattr(outputs, name)[self.rows] for name in LEADING_POWER
                   if getattr(outputs, name) is not None}
            for name, values in own.items():
                getattr(outputs, name)[self.rows] = self.fit(
                    name, [getattr(e, name) for e in evaluations] + [values])
        else:
            # Fitted times s^3 (w ~ s^-3, which underflows from about 1e100 on): a factor
            # common to a row's w, grad w and H w leaves the coordinates unchanged.
            names = ("raw_weights", "raw_gradients", "raw_hessians")
            raw = [None if getattr(evaluations[0], name) is None
                   else self.fit(name, [getattr(e, name) for e in evaluations], shift=3)
                   for name in names]
            with np.errstate(under="ignore"):
                unscale = self.s ** -3.0
            for name, values in zip(names, raw):
                if getattr(outputs, name) is not None:
                    shape = (-1,) + (1,) * (values.ndim - 1)
                    with np.errstate(under="ignore"):
                        getattr(outputs, name)[self.rows] = values * unscale.reshape(shape)
            order = sum(a is not None for a in raw) - 1
            normalise_rows(*raw, order)
            for name, values in zip(("weights", "gradients", "hessians"), raw):
                if values is not None:
                    getattr(outputs, name)[self.rows] = values
        outputs.inside[self.rows] = False
        outputs.on_surface[self.rows] = False

    def fit(self, name: str, values: list[np.ndarray], shift: int = 0) -> np.ndarray:
        """The fit of output `name` (an attribute of MeanValueCoordinates) through its values
        (M, ...) at NODES, times s^shift."""
        k = LEADING_POWER[name] - shift
        shape = (-1,) + (1,) * (values[0].ndim - 1)
        with np.errstate(under="ignore"):
            return sum((node**shift * coefficient).reshape(shape) * value
                       for node, coefficient, value
                       in zip(NODES, fit_coefficients(self.s, k), values))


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
