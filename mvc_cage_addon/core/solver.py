# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""CageSolver: the smoothness and rigidity energies of a rest cage, and the poses they give.

See rigidify.py for the energies; least_squares.py solves the constrained problems.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from .cage import as_points, cached_cage
from .errors import ComputationCancelled, RigidifyError
from .fit import fit_cage_result
from .least_squares import (
    ConstraintRows,
    SolveResult,
    back_substitute,
    constraint_weight,
    factorise,
    finite_array,
)
from .mvc import mean_value_coordinates
from .rotations import closest_rotations
from .sampling import DEFAULT_MARGIN, cage_size, sample_interior
from .tolerances import CONFLICT

# Factorisations kept per solver: a live session alternates few pin and handle sets.
_FACTORS_KEPT = 4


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
        self.fit_cache: OrderedDict = OrderedDict()  # fit.fit_cage_result's factors

    def memory_bytes(self) -> int:
        """Bytes the solver holds: Q, M, the sample gradients and the kept factorisations."""
        total = self.Q.nbytes + self.M.nbytes + self.gradients.nbytes
        for factor in self._factors.values():
            total += sum(getattr(factor, name).nbytes for name in
                         ("system_free", "system_pinned", "inverse", "keep", "particular"))
        return total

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
        return finite_array(vertices, name, self.rest_vertices.shape)

    # -- handles --------------------------------------------------------------------------

    def handle_rows(self, locations) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Coordinates (K,V), gradients (K,V,3) and inside flags (K,) at handle locations
        (K,3) in rest space, cached per location."""
        locations = finite_array(locations, "handle locations", (-1, 3))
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
            pin_position = finite_array(pinned[1], "pinned positions", (len(pin_index), 3))
            weights = pinned[2] if len(pinned) == 3 else None
            weights = np.broadcast_to(np.inf if weights is None else
                                      np.asarray(weights, dtype=float), pin_index.shape)
            pin_weight = np.array([constraint_weight(None if np.isinf(w) else w, "pin")
                                   for w in weights])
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
            locations.append(finite_array(handle[0], f"point handle {k} location", (3,)))
            targets.append(finite_array(handle[1], f"point handle {k} target", (3,)))
            kinds.append("point")
            weights.append(constraint_weight(handle[2] if len(handle) == 3 else None,
                                             f"point handle {k}"))
        for k, handle in enumerate(frame_handles):
            if len(handle) not in (2, 3):
                raise RigidifyError(f"frame handle {k} must be (location, matrix[, weight])")
            locations.append(finite_array(handle[0], f"frame handle {k} location", (3,)))
            targets.append(finite_array(handle[1], f"frame handle {k} matrix", (3, 3)))
            kinds.append("frame")
            weights.append(constraint_weight(handle[2] if len(handle) == 3 else None,
                                             f"frame handle {k}"))

        rows = ConstraintRows()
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
        """factorise, cached by key (the pinned set, handle rows and weights); quadratic is
        called on a miss only, for (K (V,V), the energies part of K or None: see factorise)."""
        if key not in self._factors:
            system, reference = quadratic()
            self._factors[key] = factorise(pinned, system, hard_rows, reference)
            while len(self._factors) > _FACTORS_KEPT:
                self._factors.popitem(last=False)
        self._factors.move_to_end(key)
        return self._factors[key]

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
        pose = back_substitute(first, soft_linear, hard_rhs, pin_positions, current)
        total, arap, rotations, energy = measure(pose)
        energies, araps = [total], [arap]
        factor, done = first, 0
        if rigidity > 0:
            factor = factor_for(rigidity)
            for _ in range(int(iterations)):
                # Global step for the local step's rotations (row 3 s + a of flat: R_s[:, a]).
                flat = rotations.transpose(0, 2, 1).reshape(-1, 3)
                linear = soft_linear + (rigidity / n_samples) * (self.gradients @ flat)
                pose = back_substitute(factor, linear, hard_rhs, pin_positions, current)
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
