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
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from .cage import as_points, cached_cage
from .errors import CageError, ComputationCancelled
from .geometry import closest_point_on_triangle
from .inside import points_inside
from .mvc import mean_value_coordinates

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

#: Default sample margin from the cage surface, in cage sizes (cage_size).  The Hessians grow like
#: 1/distance near the surface; at 1% the Ju armadillo and horse cages keep most of their volume.
DEFAULT_MARGIN = 0.01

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

# Factorisations kept per solver: a live session alternates few pin and handle sets.
_FACTORS_KEPT = 4

# Candidate points per round of sampling at most, and rounds before giving up.
_MAX_CANDIDATES = 400_000
_SAMPLING_ROUNDS = 4


class RigidifyError(CageError):
    """A rigidify or fit-to-shape problem that cannot be posed: nothing constrained, every
    vertex pinned, NaN in a pin or handle, a frame handle on the cage surface, or a cage too thin
    for the sample margin.  A subclass of CageError (and so of ValueError)."""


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


# ---------------------------------------------------------------------------------------------
# Sampling


def cage_size(topology) -> float:
    """L of a prepared cage: twice the largest distance of a vertex from the vertex mean.
    Invariant under rigid motions and linear in scale, so energies and weights are too."""
    return 2.0 * float(topology.radius)


def _far_from_surface(vertices: np.ndarray, triangles: np.ndarray, points: np.ndarray,
                      margin: float) -> np.ndarray:
    """(N,) bool, points at least margin from every triangle.  Bounding spheres of the
    triangles rule out most pairs; the exact distance runs on the rest."""
    corners = vertices[triangles]
    centres = corners.mean(axis=1)
    radii = np.sqrt(((corners - centres[:, None]) ** 2).sum(axis=2)).max(axis=1)
    far = np.ones(len(points), dtype=bool)
    chunk = max(1, 2_000_000 // len(triangles))
    for start in range(0, len(points), chunk):
        x = points[start:start + chunk]
        d2 = ((x * x).sum(1)[:, None] + (centres * centres).sum(1)[None]
              - 2 * x @ centres.T)
        near = np.sqrt(np.maximum(d2, 0)) - radii[None] < margin
        rows, faces = np.nonzero(near)
        if len(rows):
            t = corners[faces]
            dist, _ = closest_point_on_triangle(x[rows], t[:, 0], t[:, 1], t[:, 2])
            close = np.zeros(len(x), dtype=bool)
            close[rows[dist < margin]] = True
            far[start:start + chunk] = ~close
    return far


def sample_interior(vertices, triangles, count: int = 2000, margin: float | None = None,
                    seed: int = 0) -> tuple[np.ndarray, str]:
    """About count points spread through the closed cage, at least margin from its surface.

    vertices : (V,3); triangles : (F,3); margin : absolute length (default DEFAULT_MARGIN times
    cage_size).  A jittered grid (one seeded random point per cell) over the
    bounding box, filtered by an inside test and the margin, refined until count points pass;
    then count of them chosen at random.  Returns samples (S,3) float64, S <= count, and a
    warning ('' if S == count).  Raises RigidifyError when no point can be placed.
    """
    topology = cached_cage(vertices, triangles)
    vertices, triangles = topology.vertices, topology.triangles
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    extent = np.maximum(high - low, 1e-12 * topology.diagonal)
    if margin is None:
        margin = DEFAULT_MARGIN * cage_size(topology)
    rng = np.random.default_rng(seed)
    volume = abs(topology.diagnostics.signed_volume)
    # A ball inside the cage has at most its volume: no point is farther from the surface.
    if margin >= (3 * volume / (4 * np.pi)) ** (1 / 3):
        raise RigidifyError(
            f"no sample point can lie inside the cage at least {margin:.3g} from its surface: "
            "the cage is too thin for the margin (pass a smaller margin, or samples)")
    # The share of the bounding box farther than margin inside, as if the cage were a ball of
    # radius 3 volume / area (exact for a ball, right to first order for a slab): most cages
    # need one round.
    radius = 3 * volume / topology.areas.sum()
    inner = volume * max(1 - margin / radius, 0.0) ** 3
    fraction = min(max(inner / np.prod(extent), 1e-4), 1.0) / 1.1
    found = np.zeros((0, 3))
    for _ in range(_SAMPLING_ROUNDS):
        cells = int(min(_MAX_CANDIDATES, 1.3 * count / fraction))
        step = (np.prod(extent) / cells) ** (1 / 3)
        shape = np.maximum(np.ceil(extent / step).astype(int), 1)
        grid = np.indices(shape).reshape(3, -1).T
        candidates = low + (grid + rng.random(grid.shape)) * (extent / shape)
        keep = points_inside(vertices, triangles, candidates)
        kept = candidates[keep]
        kept = kept[_far_from_surface(vertices, triangles, kept, margin)]
        if len(kept) > len(found):
            found = kept
        if len(found) >= count or cells >= _MAX_CANDIDATES:
            break
        fraction = max(len(kept) / len(candidates), 1e-4) / 1.2
    if len(found) == 0:
        raise RigidifyError(
            f"no sample point lies inside the cage at least {margin:.3g} from its surface: the "
            "cage is too thin for the margin (pass a smaller margin, or samples)")
    warning = ""
    if len(found) > count:
        found = found[np.sort(rng.choice(len(found), count, replace=False))]
    elif len(found) < count:
        warning = (f"only {len(found)} of {count} samples fit inside the cage at least "
                   f"{margin:.3g} from its surface")
    return found, warning


def _svd_rotations(matrices: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(matrices)
    flip = np.linalg.det(u @ vt) < 0
    u[flip, :, 2] *= -1
    return u @ vt


# Index tables of the 3x3 cofactors: C[i, j] = x[i1, j1] x[i2, j2] - x[i1, j2] x[i2, j1].
_NEXT = np.array([1, 2, 0])
_AFTER = np.array([2, 0, 1])
_I1, _J1 = np.meshgrid(_NEXT, _NEXT, indexing="ij")
_I2, _J2 = np.meshgrid(_AFTER, _AFTER, indexing="ij")


def _cofactors(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cofactor matrices and determinants of matrices stored component-major, x (3,3,S)."""
    c = x[_I1, _J1] * x[_I2, _J2] - x[_I1, _J2] * x[_I2, _J1]
    return c, (x[0] * c[0]).sum(axis=0)


def closest_rotations(jacobians: np.ndarray) -> np.ndarray:
    """(S,3,3) rotations (det +1) closest in Frobenius norm to the (S,3,3) matrices.

    Matrices with a clearly positive determinant take the scaled Newton iteration for the polar
    factor, X <- (g X + X^-t / g) / 2 with g = |det X|^(-1/3) (Higham), about six steps of a few
    vector operations instead of one LAPACK call per matrix (5-10x faster at S = 2000); the
    others (the closest rotation is then not the polar factor), near-singular ones and any that
    do not converge take the SVD.
    """
    jacobians = np.asarray(jacobians, dtype=np.float64)
    rotations = np.empty_like(jacobians)
    x = np.ascontiguousarray(jacobians.transpose(1, 2, 0))  # (3,3,S): whole-array operations
    cofactor, det = _cofactors(x)
    scale = np.sqrt((x**2).sum(axis=(0, 1)) / 3)
    newton = det > 1e-6 * scale**3
    x, cofactor, det = x[:, :, newton], cofactor[:, :, newton], det[newton]
    converged = np.zeros(x.shape[2], dtype=bool)
    for _ in range(30):
        gamma = np.abs(det) ** (-1 / 3)
        step = 0.5 * (gamma * x + cofactor / (gamma * det))
        converged = np.abs(step - x).max(axis=(0, 1)) <= 1e-14
        x = step
        if converged.all():
            break
        cofactor, det = _cofactors(x)
    rotations[newton] = x.transpose(2, 0, 1)
    fallback = ~newton
    fallback[np.flatnonzero(newton)[~converged]] = True
    if fallback.any():
        rotations[fallback] = _svd_rotations(jacobians[fallback])
    return rotations


# ---------------------------------------------------------------------------------------------
# Constraints


def _finite(array, name: str, shape: tuple) -> np.ndarray:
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


def _weight(value, name: str) -> float:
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
class _Rows:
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
class _Factor:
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


def _factorise(pinned: np.ndarray, quadratic: np.ndarray, hard_rows: np.ndarray,
               reference: np.ndarray | None = None) -> _Factor:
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
    return _Factor(free, pinned, quadratic[np.ix_(free, free)],
                   quadratic[np.ix_(free, pinned)], hard_free, hard_pinned, particular,
                   (determined / values[good]) @ determined.T,
                   loose @ loose.T if loose.shape[1] else np.zeros((0, 0)),
                   int((~good).sum()), dependent)


# ---------------------------------------------------------------------------------------------
# The solver


class CageSolver:
    """Smoothness and rigidity energies of a rest cage, and the least-squares poses they give.

    rest_vertices : (V,3) the cage at bind; triangles : (F,3) int, closed.
    samples : (S,3) points inside the rest cage, or None to place sample_count of them
    (sample_interior with margin, an absolute length, default DEFAULT_MARGIN sizes, and seed).

    Attributes: samples (S,3); size L (cage_size of the rest cage); energy_scale l^2; Q (V,V) with
    E(P) = trace(P^t Q P); M (V,V) = 1/S sum_s G_s G_s^t; gradients (V,3S) the sample
    gradients, column 3 s + a;
    warnings (tuple of str, e.g. fewer samples than asked).  Memory: Q and M 8 V^2 bytes each,
    gradients 24 V S bytes, each kept factorisation about 24 V^2 bytes (at most four).
    progress(done, total) is called as the samples' derivatives are evaluated (the bulk of the
    precompute); returning False cancels (RigidifyError).
    Raises CageError for a bad cage, RigidifyError when no sample can be placed.
    """

    def __init__(self, rest_vertices, triangles, samples=None, sample_count: int = 2000,
                 margin: float | None = None, seed: int = 0, progress=None):
        topology = cached_cage(rest_vertices, triangles)
        self.rest_vertices = np.array(topology.vertices)
        self.triangles = np.array(topology.triangles)
        self.size = cage_size(topology)
        self.margin = DEFAULT_MARGIN * self.size if margin is None else float(margin)
        warnings = []
        if samples is None:
            samples, warning = sample_interior(self.rest_vertices, self.triangles, sample_count,
                                               self.margin, seed)
            if warning:
                warnings.append(warning)
        else:
            samples = as_points(samples, "samples")
            if len(samples) == 0:
                raise RigidifyError("samples is empty")
        try:
            coordinates = mean_value_coordinates(self.rest_vertices, self.triangles, samples,
                                                 order=2, progress=progress)
        except ComputationCancelled:
            raise RigidifyError("the solver's precompute was cancelled") from None
        bad = ~np.isfinite(coordinates.hessians).all(axis=(1, 2, 3))
        if bad.any():  # samples on the surface have NaN derivatives
            samples = samples[~bad]
            warnings.append(f"{int(bad.sum())} samples on the cage surface were dropped")
            if len(samples) == 0:
                raise RigidifyError("every sample lies on the cage surface")
            coordinates.hessians = coordinates.hessians[~bad]
            coordinates.gradients = coordinates.gradients[~bad]
        self.samples = samples
        n_samples, n_vertices = len(samples), len(self.rest_vertices)
        hessians = coordinates.hessians.transpose(1, 0, 2, 3).reshape(n_vertices, -1)
        raw = hessians @ hessians.T / n_samples
        del hessians, coordinates.hessians
        self.gradients = np.ascontiguousarray(
            coordinates.gradients.transpose(1, 0, 2).reshape(n_vertices, 3 * n_samples))
        self.M = self.gradients @ self.gradients.T / n_samples
        self.M = 0.5 * (self.M + self.M.T)
        self.energy_scale = float(np.trace(self.M) / np.trace(raw))
        self.Q = (0.5 * self.energy_scale) * (raw + raw.T)
        self.warnings = tuple(warnings)
        self._factors: OrderedDict = OrderedDict()
        self._handle_cache: OrderedDict = OrderedDict()
        self._fit_cache: OrderedDict = OrderedDict()

    # -- energies -------------------------------------------------------------------------

    def energy(self, vertices) -> float:
        """Smoothness energy E(P) = trace(P^t Q P) >= 0 of a pose P (V,3)."""
        p = self._pose(vertices, "vertices")
        # Q is positive semi-definite: a negative value is round-off around 0 (affine poses).
        return max(float(np.einsum("ic,ic->", p, self.Q @ p)), 0.0)

    def jacobians(self, vertices) -> np.ndarray:
        """(S,3,3) J f at the samples for the pose P (V,3): J[s, c, a] = d f_c / d x_a."""
        p = self._pose(vertices, "vertices")
        return (p.T @ self.gradients).reshape(3, -1, 3).transpose(1, 0, 2)

    def rigidity_energy(self, vertices) -> float:
        """A(P) = 1/S sum_s ||J f(eta_s) - R_s||_F^2 with R_s the closest rotations."""
        jacobians = self.jacobians(vertices)
        return float(((jacobians - closest_rotations(jacobians)) ** 2).sum() / len(jacobians))

    def _pose(self, vertices, name: str) -> np.ndarray:
        return _finite(vertices, name, self.rest_vertices.shape)

    # -- handles --------------------------------------------------------------------------

    def handle_rows(self, locations) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Coordinates (K,V), gradients (K,V,3) and inside flags (K,) at handle locations
        (K,3) in rest space, cached per location."""
        locations = _finite(locations, "handle locations", (-1, 3))
        key = locations.tobytes()
        if key not in self._handle_cache:
            mvc = mean_value_coordinates(self.rest_vertices, self.triangles, locations, order=1)
            self._handle_cache[key] = (mvc.weights, mvc.gradients, mvc.inside)
            while len(self._handle_cache) > 16:
                self._handle_cache.popitem(last=False)
        self._handle_cache.move_to_end(key)
        return self._handle_cache[key]

    def _constraints(self, pinned, point_handles, frame_handles):
        """Parse the constraints into hard pins, soft and hard rows; and warnings."""
        n_vertices = len(self.rest_vertices)
        warnings = []
        pin_index = np.zeros(0, dtype=np.int64)
        pin_position = np.zeros((0, 3))
        pin_weight = np.zeros(0)
        if pinned is not None:
            if len(pinned) not in (2, 3):
                raise RigidifyError("pinned must be (indices, positions) or (indices, positions,"
                                    " weights)")
            try:
                pin_index = np.asarray(pinned[0], dtype=np.int64).reshape(-1)
            except (TypeError, ValueError):
                raise RigidifyError("pinned indices must be integers") from None
            pin_position = _finite(pinned[1], "pinned positions", (len(pin_index), 3))
            weights = pinned[2] if len(pinned) == 3 else None
            weights = np.broadcast_to(np.inf if weights is None else
                                      np.asarray(weights, dtype=float), pin_index.shape)
            pin_weight = np.array([_weight(None if np.isinf(w) else w, "pin") for w in weights])
            if len(pin_index) and (pin_index.min() < 0 or pin_index.max() >= n_vertices):
                raise RigidifyError(f"pinned indices must lie in 0..{n_vertices - 1}")
            if len(np.unique(pin_index)) != len(pin_index):
                raise RigidifyError("a cage vertex is pinned twice")
        point_handles = list(point_handles or ())
        frame_handles = list(frame_handles or ())
        if len(pin_index) == 0 and not point_handles and not frame_handles:
            raise RigidifyError("nothing to solve for: no pinned vertices and no handles")
        hard = np.isinf(pin_weight)
        if hard.sum() == n_vertices:
            raise RigidifyError(f"all {n_vertices} cage vertices are pinned: none is free")

        locations, targets, kinds, weights = [], [], [], []
        for k, handle in enumerate(point_handles):
            if len(handle) not in (2, 3):
                raise RigidifyError(f"point handle {k} must be (location, target[, weight])")
            locations.append(_finite(handle[0], f"point handle {k} location", (3,)))
            targets.append(_finite(handle[1], f"point handle {k} target", (3,)))
            kinds.append("point")
            weights.append(_weight(handle[2] if len(handle) == 3 else None, f"point handle {k}"))
        for k, handle in enumerate(frame_handles):
            if len(handle) not in (2, 3):
                raise RigidifyError(f"frame handle {k} must be (location, matrix[, weight])")
            locations.append(_finite(handle[0], f"frame handle {k} location", (3,)))
            targets.append(_finite(handle[1], f"frame handle {k} matrix", (3, 3)))
            kinds.append("frame")
            weights.append(_weight(handle[2] if len(handle) == 3 else None, f"frame handle {k}"))

        rows = _Rows()
        for i, position, weight in zip(pin_index[~hard], pin_position[~hard], pin_weight[~hard]):
            row = np.zeros(n_vertices)
            row[i] = 1.0
            rows.add(row, position, weight)
        if locations:
            coords, grads, inside = self.handle_rows(np.array(locations))
            for k, (kind, target, weight) in enumerate(zip(kinds, targets, weights)):
                if kind == "point":
                    rows.add(coords[k], target, weight)
                else:
                    if not np.isfinite(grads[k]).all():
                        raise RigidifyError(f"a frame handle at {locations[k]} lies on the cage "
                                            "surface, where the Jacobian is undefined")
                    # Row a of G^t P is column a of J f = M: (G^t P)[a, c] = M[c, a].
                    rows.add(grads[k].T * self.size, target.T * self.size, weight)
            outside = [k for k in range(len(kinds)) if not inside[k]]
            if outside:
                warnings.append(f"{len(outside)} handle(s) lie outside the cage (allowed: they "
                                "act through the extrapolated coordinates)")
        return pin_index[hard], pin_position[hard], rows, warnings

    # -- factorisation --------------------------------------------------------------------

    def _factor(self, key, pinned: np.ndarray, quadratic, hard_rows: np.ndarray):
        """_factorise, cached by key (the pinned set, handle rows and weights); quadratic is
        called for K (V,V) on a miss only."""
        if key not in self._factors:
            system, reference = quadratic()
            self._factors[key] = _factorise(pinned, system, hard_rows, reference)
            while len(self._factors) > _FACTORS_KEPT:
                self._factors.popitem(last=False)
        self._factors.move_to_end(key)
        return self._factors[key]

    @staticmethod
    def _back_substitute(factor: _Factor, linear: np.ndarray, hard_rhs: np.ndarray,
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

    # -- solve ----------------------------------------------------------------------------

    def solve(self, pinned=None, point_handles=(), frame_handles=(), rigidity: float = 0.0,
              iterations: int = 10, current=None, smoothness: float = 1.0) -> SolveResult:
        """The cage pose minimising smoothness E + rigidity A + soft constraint terms.

        pinned : (indices (k,), positions (k,3)[, weights (k,) or scalar]).
        point_handles : [(q (3,), t (3,)[, weight]), ...]: f(q) = t, q in rest space.
        frame_handles : [(q (3,), M (3,3)[, weight]), ...]: J f(q) = M (rotation and scale).
            A frame handle with a position is a frame handle plus a point handle at q.
        A weight of None or inf makes the constraint hard (the default); a finite positive one
        adds weight / L^2 ||residual||^2 (frame rows: weight ||J f - M||_F^2).
        rigidity : ARAP weight (0: smoothness only); iterations : local/global steps.
        current : (V,3) pose the free directions keep (default the rest pose).
        Raises RigidifyError for problems that cannot be posed (see the class); returns a pose
        with a message for under-determined and conflicting ones.
        """
        smoothness, rigidity = float(smoothness), float(rigidity)
        if not (np.isfinite(smoothness) and smoothness >= 0 and np.isfinite(rigidity)
                and rigidity >= 0) or smoothness + rigidity == 0:
            raise RigidifyError("smoothness and rigidity must be finite, >= 0, not both 0")
        if isinstance(iterations, bool) or not isinstance(iterations, (int, np.integer)) \
                or iterations < 1:
            raise RigidifyError(f"iterations must be a whole number of at least 1, got "
                                f"{iterations!r}")
        current = self.rest_vertices if current is None else self._pose(current, "current")
        pins, pin_positions, rows, warnings = self._constraints(pinned, point_handles,
                                                                frame_handles)
        n_vertices = len(self.rest_vertices)
        matrix, rhs, weights = rows.arrays(n_vertices)
        hard = np.isinf(weights)
        soft_rows, soft_rhs = matrix[~hard], rhs[~hard]
        soft_scale = weights[~hard] / self.size**2
        hard_rows, hard_rhs = matrix[hard], rhs[hard]
        soft_linear = (soft_rows.T * soft_scale) @ soft_rhs
        key_base = (pins.tobytes(), hard_rows.tobytes(), soft_rows.tobytes(),
                    soft_scale.tobytes(), smoothness)

        def factor_for(weight):
            def quadratic():
                energies = smoothness * self.Q + weight * self.M
                if not len(soft_rows):
                    return energies, None
                return energies + (soft_rows.T * soft_scale) @ soft_rows, energies
            return self._factor((*key_base, weight), pins, quadratic, hard_rows)

        n_samples = len(self.samples)

        def measure(pose):
            """Objective, A(P) (None without rigidity), the closest rotations and E(P)."""
            energy = self.energy(pose)
            total = smoothness * energy
            if len(soft_rows):
                total += float((soft_scale[:, None] * (soft_rows @ pose - soft_rhs) ** 2).sum())
            if rigidity == 0:
                return total, None, None, energy
            jacobians = self.jacobians(pose)
            rotations = closest_rotations(jacobians)
            arap = float(((jacobians - rotations) ** 2).sum() / n_samples)
            return total + rigidity * arap, arap, rotations, energy

        first = factor_for(0.0)
        pose = self._back_substitute(first, soft_linear, hard_rhs, pin_positions, current)
        total, arap, rotations, energy = measure(pose)
        energies, araps = [total], [arap]
        factor, done = first, 0
        if rigidity > 0:
            factor = factor_for(rigidity)
            for _ in range(int(iterations)):
                # Global step for the local step's rotations (row 3 s + a of flat: R_s[:, a]).
                flat = rotations.transpose(0, 2, 1).reshape(-1, 3)
                linear = soft_linear + (rigidity / n_samples) * (self.gradients @ flat)
                pose = self._back_substitute(factor, linear, hard_rhs, pin_positions, current)
                total, arap, rotations, energy = measure(pose)
                energies.append(total)
                araps.append(arap)
                done += 1
                if abs(energies[-2] - total) <= 1e-12 * max(abs(total), 1e-300):
                    break

        residual = (float(np.abs(hard_rows @ pose - hard_rhs).max()) / self.size
                    if len(hard_rows) else 0.0)
        soft_residual = (float(np.abs(soft_rows @ pose - soft_rhs).max()) / self.size
                         if len(soft_rows) else 0.0)
        notes = list(self.warnings) + warnings
        free_dimensions = max(first.free_dimensions if rigidity == 0 else 0,
                              factor.free_dimensions)
        if free_dimensions:
            notes.append(f"under-determined: the constraints leave {free_dimensions} "
                         "direction(s) per coordinate free; those keep the current pose (add "
                         "pins or handles: 4 non-coplanar points or a frame handle fix the "
                         "affine part)")
        conflicting = residual > CONFLICT
        if conflicting:
            notes.append(f"conflicting hard constraints, met in the least-squares sense "
                         f"(largest residual {residual:.2e} of the cage size)")
        elif factor.dependent_rows:
            notes.append(f"{factor.dependent_rows} redundant hard constraint row(s)")
        summary = (f"solved {len(factor.free)} free vertices ({len(pins)} pinned, "
                   f"{len(point_handles or ())} point and {len(frame_handles or ())} frame "
                   f"handles), energy {energy:.3g}")
        if rigidity > 0:
            summary += f", rigidity energy {arap:.3g} after {done} iteration(s)"
        return SolveResult(
            vertices=pose, energy=energy, rigidity_energy=arap, objective=total,
            constraint_residual=residual, soft_residual=soft_residual,
            energies=np.array(energies),
            rigidity_energies=np.array(araps if rigidity > 0 else [], dtype=float),
            message="; ".join([summary] + notes), warnings=tuple(notes),
            regularised=bool(free_dimensions), free_dimensions=int(free_dimensions),
            conflicting=conflicting, iterations=done)

    # -- fit to shape ---------------------------------------------------------------------

    def fit(self, weights, targets, smoothness: float = 0.0, pinned=None,
            current=None) -> SolveResult:
        """Cage pose whose deformation of a bound mesh best matches targets (see fit_cage)."""
        return fit_cage_result(weights, targets, self, smoothness, pinned, current)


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


def fit_cage_result(weights, targets, solver: CageSolver | None = None,
                    smoothness: float = 0.0, pinned=None, current=None) -> SolveResult:
    """fit_cage, returning the SolveResult: vertices, soft_residual (the largest misfit in cage
    sizes), energy (None without a solver) and message.  current (V,3): the pose the directions
    the targets leave free keep (default: the solver's rest pose, else zeros).  weights may be
    float32 (a transposed view of the stored binding's): they are read in float64 blocks."""
    weights = np.asarray(weights)
    if weights.ndim != 2 or weights.dtype.kind not in "fiu":
        raise RigidifyError(f"weights must be an (N, V) float array, got {weights.shape}")
    n_points, n_vertices = weights.shape
    targets = _finite(targets, "targets", (n_points, 3))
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
        pin_positions = _finite(pinned[1], "pinned positions", (len(pins), 3))
        if len(pins) and (pins.min() < 0 or pins.max() >= n_vertices):
            raise RigidifyError(f"pinned indices must lie in 0..{n_vertices - 1}")
        if len(np.unique(pins)) != len(pins):
            raise RigidifyError("a cage vertex is pinned twice")
        if len(pins) == n_vertices:
            raise RigidifyError(f"all {n_vertices} cage vertices are pinned: none is free")
    if current is None:
        current = rest if rest is not None else np.zeros((n_vertices, 3))
    else:
        current = _finite(current, "current", (n_vertices, 3))

    scale = 1.0 / (n_points * size**2)
    cache = solver._fit_cache if solver is not None else None
    key = _fit_key(weights, smoothness, pins)
    factor = cache.get(key) if cache is not None else None
    if factor is None:
        quadratic = np.zeros((n_vertices, n_vertices))
        for _, block in _blocks(weights):
            quadratic += block.T @ block
        quadratic *= scale
        if quadratic_extra is not None:
            quadratic = quadratic + quadratic_extra
        factor = _factorise(pins, quadratic, np.zeros((0, n_vertices)))
        if cache is not None:
            cache[key] = factor
            while len(cache) > 2:
                cache.popitem(last=False)
    linear = np.zeros((n_vertices, 3))
    for piece, block in _blocks(weights):
        linear += block.T @ targets[piece]
    pose = CageSolver._back_substitute(factor, linear * scale, np.zeros((0, 3)), pin_positions,
                                       current)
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


def fit_cage(weights, targets, solver: CageSolver | None = None, smoothness: float = 0.0,
             pinned=None) -> np.ndarray:
    """Cage pose P (V,3) minimising ||Lambda P - X'||^2 / (N L^2) + smoothness E(P).

    weights : (N,V) Lambda, the bound mesh's coordinates; targets : (N,3) X'.
    solver : the rest cage's CageSolver (needed when smoothness > 0; gives L and the free
    directions' fallback, the rest pose); pinned : (indices, positions), hard.
    With smoothness = 0 and N >> V well spread, a mesh deformed by a cage gives that cage back.
    fit_cage_result (or CageSolver.fit) returns the SolveResult (misfit, message).
    """
    return fit_cage_result(weights, targets, solver, smoothness, pinned).vertices
