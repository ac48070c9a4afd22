# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Every numerical tolerance of the core, with where its value comes from.

Lengths are relative to the cage's bounding-box diagonal unless said otherwise.
"""

#: A point closer than this to the cage surface is treated as lying on it: its coordinates are the
#: exact linear interpolation of the face/edge/vertex and its derivatives are NaN.  At this distance
#: the MVC differ from that interpolation by less than float64 resolves, and the derivatives would
#: be dominated by the eps (L/d)^2 loss described in the errata (about 1e8 relative).
SURFACE_DISTANCE = 1e-12

#: Below this angle (radians) the eq_k helpers use their Taylor series.  The closed forms lose about
#: eps/theta^2 (eq1) and eps/theta^4 (eq4): 9e-16 and 4e-15 at theta = 0.5.  Above it the series,
#: with SERIES_TERMS terms in theta^2, is below 1e-17 relative (ratio of terms ~ theta^2/pi^2).
SERIES_SWITCH_ANGLE = 0.5
SERIES_TERMS = 14

#: Support-plane band, per derivative order: a (point, triangle) pair whose distance h to the
#: triangle's support plane is below BAND_KAPPA[order] * dist(point, triangle) has its contribution
#: interpolated from BAND_NODES evaluations at heights +-1, 2, 3 BAND_KAPPA[order] * dist off the
#: plane.  The general closed forms lose eps/kappa^(order+1) (errata); interpolation with 2n
#: equispaced nodes spanning +-n kappa dist errs by about (n kappa)^(2n) times a modest constant
#: (nearest complex singularity at distance dist).  Balanced (round-off / truncation):
#: order 0: 2e-12 / 4e-23, order 1: 2e-11 / 3e-14, order 2: 2e-10 / 4e-11.
BAND_KAPPA = (1e-4, 3e-3, 1e-2)
BAND_NODES = 6

#: Order 2 at points outside the cage's bounding sphere (centred on the vertex mean) uses a wider
#: band with more nodes.  There the per-triangle Hessians cancel by factors up to ~1e4 in the sum
#: over the cage, which magnifies both errors above.  Chosen by a sweep of kappa and node count
#: (worst Hessian error at 2-5x the character cage's size against the 60-digit reference; figures
#: in docs/benchmarks.md): 2.5e-2 with 10 nodes sits between the round-off side
#: (eps/kappa^3 = 1.4e-11) and the truncation side ((5 kappa)^10 = 9e-10) of that minimum.
#: Inside the sphere the narrow band is as accurate and has fewer band pairs.
FAR_BAND_KAPPA = 2.5e-2
FAR_BAND_NODES = 10

#: Relative size below which a triangle counts as degenerate (area / diagonal^2).
DEGENERATE_AREA = 1e-14

#: The scalar order-0 path (dot products, Lagrange and Binet-Cauchy identities) loses about
#: eps (L/d)^2 within d of a vertex, eps / sin^2(theta) beside an edge's segment and
#: eps (D/l)^2 at distance D from triangles of size l.  Points within SCALAR_NEAR_VERTEX (of the
#: diagonal) of a vertex, with sin(theta) < SCALAR_NEAR_EDGE for an edge seen from its inner side,
#: or farther than SCALAR_FAR from every vertex take the vector path: the loss stays below
#: about 1e4 eps = 2e-12 relative.
SCALAR_NEAR_VERTEX = 1e-2
SCALAR_NEAR_EDGE = 1e-2
SCALAR_FAR = 1.0

#: Below this angle the scalar order-1 path takes eq1 from its series.  The closed form loses
#: eps / theta^2 (2e-10 at 1e-3), but eq1 enters grad H_e only through H_q grad q, which is theta
#: times smaller than the H_c grad c term (|grad q| = 2 |N x e| ~ L^2 theta |e|): the loss in the
#: gradient is about eps / theta = 2e-13.  The series (SERIES_TERMS terms) is exact to 1e-17 there.
SCALAR_EQ1_SWITCH = 1e-3

#: The scalar order-1 path is used only for cages whose smallest triangle (its longest edge) is
#: at least 1/SCALAR_GRADIENT_SIZE_RATIO of the diagonal.  Its u_k basis is conditioned like
#: D / l for a triangle of size l at distance D, and the gradients lose about 4e-3 eps (D/l)^3
#: (fitted on a square frustum with a tiny top face, against the vector formulas; figures in
#: docs/benchmarks.md).  At 300: about 3e-11.  Other cages take the vector formulas for order 1.
#: The Ju and test cages are at 2-30.
SCALAR_GRADIENT_SIZE_RATIO = 300.0

#: The scalar order-1 path's gradients lose about 10 eps L / d at a distance d from a face, a few
#: times more than the vector formulas, and faster below 1e-10: they reached 4x the accuracy
#: target 30 eps / d near 2e-12 (figures in docs/benchmarks.md).  Points closer than
#: this (of the diagonal) to a triangle take the vector formulas for order 1.
SCALAR_GRADIENT_NEAR_SURFACE = 1e-8

#: Likewise for the scalar order-0 path, which loses about eps (D/l)^2 (same frustum; figures in
#: docs/benchmarks.md).  At 3000: about 3e-11, well below the weights' 1e-9.
SCALAR_WEIGHT_SIZE_RATIO = 3000.0

#: Points farther than FAR_FIELD diagonals from the cage's centre take the vector formulas in
#: their far-field form: N = u_a x (p_b - p_a) and det(A_T) = n_T . u_0 instead of u_a x u_b and
#: u_0 . (u_1 x u_2), the same quantities without products of size r^2 (r diagonals away)
#: cancelling to size r l (edges of length l), which lost eps r / l in each and made linear
#: precision fall like eps r^3 instead of eps r^2 (figures in docs/benchmarks.md).
#: Nearer points keep the standard form, unchanged to the bit (the test points reach 5).
FAR_FIELD = 10.0

#: The inside flag is the sign of the raw total weight (the alternating hits of every direction
#: make it positive inside, negative outside).  Within this distance (of the diagonal) of a
#: triangle that sign can be round-off: det(A_T) of a sliver of area A at a height h over it is
#: 2 A h against a round-off of eps |u|^3 (a point 1.5e-11 from a sliver of area 4e-7 flipped).
#: Such points take inside.points_inside; points outside the bounding box are outside.
SIGN_NEAR_SURFACE = 1e-6

#: Extrapolation range, for the bind's report (blender/bind_job.py counts the vertices beyond it).
#: Evaluated directly, linear precision (|sum_i lambda_i p_i - x| / distance) stays within 1e-6
#: up to here and loses about eps r^2 at r diagonals beyond (worst over the fuzz test's cages:
#: 3.9e-7 at 1e4, 2.4e-6 at 3e4; figures in docs/benchmarks.md).  Points beyond
#: EXTRAPOLATE_BEYOND are fitted instead, and their linear precision holds at every distance
#: (worst 7e-11 over the long fuzz mode's 60 cages, 4053 points from 50 to 1e300 diagonals).
#: The range still matters for a bind: the coordinates grow like r and the bind stores them in
#: float32, which puts deformed positions off by about 6e-8 of the distance (6e-4 cage diagonals
#: at 1e4).
EXTRAPOLATION_RANGE = 1e4

#: Points farther than EXTRAPOLATE_BEYOND diagonals from the cage's centre are not evaluated
#: directly: each output is fitted along the point's ray from the centre through evaluations at
#: EXTRAPOLATION_NODES (in units of EXTRAPOLATE_BEYOND diagonals; the last in the point's own
#: row), as s^-k P(1/s), P of degree 3 (far_points.py).  The direct formulas' round-off grows
#: fast with the distance (relative to the row's largest value, at 30 / 100 / 1e3 diagonals on the
#: 320-triangle fuzz recipe: weights 3e-8 / 3e-7 / 4e-5, Hessians 7e-5 / 4e-3 / 2), they return
#: NaN from about 1e14 to 1e18 diagonals (by cage), and the fit's truncation falls like
#: EXTRAPOLATE_BEYOND^-4: the cut-off balances the two.  Against the 150-digit reference (six
#: cages, the Ju ones included, 3 directions at 1e4 and 1e12 diagonals; the fit's error is the
#: same at every distance beyond the cut-off), worst relative error of weights (order 0) /
#: gradients (order 1) / Hessians, for cut-offs 30, 50, 100: 5.9e-6 / 1.4e-5 / 1.8e-4,
#: 8.0e-7 / 1.9e-5 / 1.0e-3, 7.3e-7 / 5.5e-5 / 9.4e-3; with two nodes (1/2, 1) at 50:
#: 2.8e-4 / 5.3e-4 / 9.3e-4 (figures in docs/benchmarks.md).  Rows nearer than the
#: cut-off are unchanged to the bit; the far rows cost four evaluations instead of one.
EXTRAPOLATE_BEYOND = 50.0
EXTRAPOLATION_NODES = (0.125, 0.25, 0.5, 1.0)

# -- rigidify and fit to shape (least_squares.py, solver.py) -----------------------------------

#: Eigenvalues of the reduced system below this fraction of the largest count as free directions.
#: The affine null space of Q sits below 2e-16 of its largest eigenvalue; the first non-affine
#: eigenvalue at 1e-3 (Ju armadillo cage), 4e-3 (horse), 4e-4 (642-vertex icosphere), S = 2000
#: and the default margin.
UNDETERMINED = 1e-11

#: Singular values of the hard handle rows below this fraction of the largest are dependent rows:
#: dropped, and the handles solved in the least-squares sense.
DEPENDENT_ROWS = 1e-9

#: A hard constraint residual above this (in cage sizes) is reported as conflicting.
CONFLICT = 1e-9

#: The largest soft weight (pins and handles); larger ones are refused: use a hard constraint.
#: A soft row of weight w stiffens its direction w times more than the energies do, so the
#: reduced system's condition number grows like w.  Measured on the 60-vertex character cage of
#: the tests (feet pinned, one point handle): the soft pose is the hard one's to 8e-10 of the
#: cage size at w = 1e6, 1e-6 at 1e9 and only 2e-3 at 1e12.
MAX_SOFT_WEIGHT = 1e6
