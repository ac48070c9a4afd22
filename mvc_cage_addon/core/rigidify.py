# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Rigidify and fit to shape: cage poses found by least squares on the deformation's derivatives.

f(x) = sum_i lambda_i(x) p_i is linear in the cage P (V,3): at a sample eta, J f = P^t G and
H f_c = sum_i P[i, c] H lambda_i, with G (V,3) the gradients and H lambda_i (3,3) the Hessians of
the coordinates.  So "as smooth (as affine) as possible, with these pins and handles" is a linear
least-squares problem in P, and one V x V matrix serves the x, y and z columns alike:

    smoothness  E(P) = l^2 / S sum_s sum_c ||H f_c(eta_s)||_F^2 = trace(P^t Q P)
    rigidity    A(P) = 1 / S sum_s ||J f(eta_s) - R_s||_F^2,  R_s the closest rotation (ARAP)
    soft rows   w / L^2 ||lambda(q)^t P - t||^2 (points, pins),  w ||P^t G(q) - M||_F^2 (frames)

with L the rest cage's size (cage_size: the diameter of the sphere about the vertex mean that
holds the vertices; unlike a bounding box, rotations leave it alone) and l^2 = trace of the
gradient sum over trace of the Hessian sum (energy_scale, a squared length set by the cage's
resolution: with it a bend's E and A are of one order, so rigidity = 1 balances smoothness = 1).
Every term is dimensionless: a weight means the same for a cage of size 0.01 and 100.

Hard pins are eliminated, hard handle rows are met in the least-squares sense (exactly when they
are consistent) through the SVD of their rows, and the rest is minimised over the null space of
those rows.  That reduced matrix is factored once by a symmetric eigen-decomposition, kept (a few
at a time) for the pinned set, the handle locations and the weights, so a solve with moved targets
is two matrix products.  Directions the constraints leave free (eigenvalues below UNDETERMINED
relative to the largest) keep the current pose: the limit of a vanishing regularisation toward
it, reported in the result's message.

Fit to shape minimises ||Lambda P - X'||^2 / (N L^2) + alpha E(P) for the cage of a bound mesh
with weights Lambda (N,V) and target positions X' (N,3).

The pieces, one module each: sampling.py (samples inside the rest cage), rotations.py (closest
rotations), least_squares.py (the constrained solves), solver.py (CageSolver: the energies and
solve), fit.py (fit to shape); the tolerances are in tolerances.py.  This module gathers their
public names.
"""

from .errors import RigidifyError
from .fit import fit_cage, fit_cage_result
from .least_squares import SolveResult
from .rotations import closest_rotations
from .sampling import DEFAULT_MARGIN, cage_size, sample_interior
from .solver import CageSolver
from .tolerances import MAX_SOFT_WEIGHT

__all__ = [
    "CageSolver",
    "SolveResult",
    "RigidifyError",
    "fit_cage",
    "fit_cage_result",
    "sample_interior",
    "closest_rotations",
    "DEFAULT_MARGIN",
    "MAX_SOFT_WEIGHT",
    "cage_size",
]
