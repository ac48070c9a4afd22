# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Seeded fuzz test of mean_value_coordinates over random closed cages and points of every kind.

Cages: radially perturbed icospheres (non-convex), random voxel blobs (coplanar faces, support
planes through the cage), and perturbed spheres with sliver triangles split into their faces;
scales 1e-4 to 1e4, random rotations and translations.  Points: random in and around the
bounding box, near vertices, beside edges and near faces (both sides, down to twice the surface
tolerance), on support planes, on the surface, and far away (within and beyond
tolerances.EXTRAPOLATION_RANGE).

Off the surface, at orders 0-2: everything finite, rows summing to 1 within 1e-9 and linear
precision within 1e-9 of the cage size (1e-6 of the distance for points beyond
tolerances.FAR_FIELD, within the range);
`inside` equal to a ray-parity test written here (one random ray per point, exact arithmetic
where float64 cannot decide; independent of core/inside.py).  Set MVC_FUZZ_LONG=1 for many more
cages and points.
"""

import os
from fractions import Fraction

import numpy as np
import pytest

from mvc_cage_addon.core import far_points
from mvc_cage_addon.core.cage import diagnose_cage
from mvc_cage_addon.core.geometry import closest_point_on_triangle
from mvc_cage_addon.core.mvc import mean_value_coordinates
from mvc_cage_addon.core.tolerances import (
    EXTRAPOLATE_BEYOND,
    EXTRAPOLATION_RANGE,
    FAR_FIELD,
    SURFACE_DISTANCE,
)

from cages import cube, icosphere, voxel_cage

LONG = os.environ.get("MVC_FUZZ_LONG") == "1"
SEEDS = range(60) if LONG else range(6)
POINTS_PER_KIND = 60 if LONG else 12
# Slivers: split points at 10^-4 .. 10^-2 (barycentric) from an edge or corner of the face, so
# aspect ratios (longest edge^2 / twice the area) up to about 1e4.  Thinner slivers lose linear
# precision near their support planes (the per-triangle sums cancel by the aspect ratio): at
# 10^-6 .. 10^-5, 16 of 20 long-mode sliver cages missed 1e-9 of the size (worst 6e-7).
SLIVER_EXPONENTS = (-4, -2)


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def perturbed_sphere(rng):
    vertices, triangles = icosphere(int(rng.integers(1, 3)))
    amplitude = rng.uniform(0.05, 0.45)
    return vertices * rng.uniform(1 - amplitude, 1 + amplitude, (len(vertices), 1)), triangles


def voxel_blob(rng):
    """Face-connected voxels; sets where two voxels touch along an edge only (non-manifold) are
    drawn again."""
    while True:
        cells = {(0, 0, 0)}
        for _ in range(int(rng.integers(2, 9))):
            base = list(sorted(cells))[int(rng.integers(len(cells)))]
            axis, step = int(rng.integers(3)), int(rng.choice([-1, 1]))
            cell = list(base)
            cell[axis] += step
            cells.add(tuple(cell))
        vertices, triangles = voxel_cage(cells)
        if diagnose_cage(vertices, triangles).closed:
            if rng.random() < 0.5:  # jittered, or exactly coplanar faces
                vertices = vertices + rng.uniform(-0.02, 0.02, vertices.shape)
            return vertices, triangles


def sliver_sphere(rng):
    """A perturbed sphere with some faces split 1-to-3 about a point near one edge or corner:
    slivers (SLIVER_EXPONENTS) lying in the face's plane."""
    vertices, triangles = perturbed_sphere(rng)
    vertices, triangles = list(vertices), list(map(tuple, triangles))
    for f in rng.choice(len(triangles), size=int(rng.integers(3, 10)), replace=False):
        a, b, c = triangles[f]
        eps = 10 ** rng.uniform(*SLIVER_EXPONENTS)
        bary = [0.5 - eps, 0.5 - eps, 2 * eps] if rng.random() < 0.5 else [1 - 2 * eps, eps, eps]
        vertices.append(bary[0] * vertices[a] + bary[1] * vertices[b] + bary[2] * vertices[c])
        k = len(vertices) - 1
        triangles[f] = (a, b, k)
        triangles += [(b, c, k), (c, a, k)]
    return np.array(vertices), np.array(triangles)


KINDS = (perturbed_sphere, voxel_blob, sliver_sphere)


def _exact_crossing(x, d, v0, v1, v2):
    """The ray x + t d (t > 0) crosses triangle (v0, v1, v2): +1, 0 (no), or None (through an
    edge or vertex: try another direction).  Exact rational arithmetic on the float inputs."""
    x, d, v0, v1, v2 = ([Fraction(float(c)) for c in p] for p in (x, d, v0, v1, v2))

    def sub(a, b):
        return [a[k] - b[k] for k in range(3)]

    def cross(a, b):
        return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]

    def dot(a, b):
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

    u = [sub(v, x) for v in (v0, v1, v2)]
    sides = [dot(cross(u[k], u[(k + 1) % 3]), d) for k in range(3)]
    normal = cross(sub(v1, v0), sub(v2, v0))
    ahead, facing = dot(normal, u[0]), dot(normal, d)
    if facing == 0 or ahead == 0 or (ahead > 0) != (facing > 0):
        return 0  # parallel to the plane, or the plane not ahead (or through x: on the surface)
    if (min(sides) < 0 < max(sides)):
        return 0
    return None if 0 in sides else 1


def ray_parity(vertices, triangles, points, rng):
    """Inside by the parity of ray crossings, one random direction per point: the crossing tests
    (a triple product per edge, the plane ahead) in float64, recomputed exactly (fractions) for
    the pairs where a value is within 1e-10 of its magnitude bound; a new direction while a ray
    passes exactly through an edge or vertex."""
    v0, v1, v2 = (vertices[triangles[:, k]] for k in range(3))
    normals = np.cross(v1 - v0, v2 - v0)
    size_v = np.linalg.norm(vertices, axis=1)[triangles]  # (F,3)
    size_n = np.linalg.norm(normals, axis=1)
    result = np.zeros(len(points), dtype=bool)
    pending = list(range(len(points)))
    for _ in range(20):
        if not pending:
            return result
        retry = []
        for i in pending:
            x = points[i]
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            u = [v - x for v in (v0, v1, v2)]
            sides = np.stack([(np.cross(u[k], u[(k + 1) % 3]) * d).sum(axis=1)
                              for k in range(3)], axis=1)  # (F,3)
            ahead = (normals * u[0]).sum(axis=1)
            facing = normals @ d
            scale_x = np.linalg.norm(x)
            bound = (size_v + scale_x) * (np.roll(size_v, -1, axis=1) + scale_x)
            unsure = (np.abs(sides) < 1e-10 * bound).any(axis=1)
            unsure |= np.abs(ahead) < 1e-10 * size_n * (size_v[:, 0] + scale_x)
            unsure |= np.abs(facing) < 1e-10 * size_n
            crossed = ((sides > 0).all(axis=1) | (sides < 0).all(axis=1)) & (ahead * facing > 0)
            count = int(crossed[~unsure].sum())
            through_edge = False
            for f in np.flatnonzero(unsure):
                exact = _exact_crossing(x, d, v0[f], v1[f], v2[f])
                if exact is None:
                    through_edge = True
                    break
                count += exact
            if through_edge:
                retry.append(i)
            else:
                result[i] = count % 2 == 1
        pending = retry
    raise AssertionError("ray parity: every ray passed through an edge")


def unit_vectors(rng, count):
    d = rng.normal(size=(count, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def near_distances(rng, count, diagonal):
    """Distances from 2x the surface tolerance to 1e-3 of the diagonal, log-uniform."""
    return diagonal * 10 ** rng.uniform(np.log10(2 * SURFACE_DISTANCE), -3, count)


def sample_points(vertices, triangles, rng, n):
    """Points of every kind: (points (M,3), kind (M,) str, reference distance (M,))."""
    diagonal = np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0))
    centre = vertices.mean(axis=0)
    corners = vertices[triangles]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    groups = []

    low, high = vertices.min(axis=0), vertices.max(axis=0)
    groups.append(("box", rng.uniform(low - 0.2 * (high - low), high + 0.2 * (high - low),
                                      (4 * n, 3))))
    groups.append(("vertex", vertices[rng.integers(len(vertices), size=n)]
                   + near_distances(rng, n, diagonal)[:, None] * unit_vectors(rng, n)))
    faces = rng.integers(len(triangles), size=n)
    j = rng.integers(3, size=n)
    a, b = corners[faces, j], corners[faces, (j + 1) % 3]
    along = b - a
    along /= np.linalg.norm(along, axis=1, keepdims=True)
    side = unit_vectors(rng, n)
    side -= (side * along).sum(axis=1, keepdims=True) * along
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    groups.append(("edge", a + rng.uniform(0.02, 0.98, (n, 1)) * (b - a)
                   + near_distances(rng, n, diagonal)[:, None] * side))
    # Beside edges along a face's normal (the recipe of the issue), both sides.
    groups.append(("edge", a + 0.5 * (b - a) + (rng.choice([-1.0, 1.0], n)
                                               * near_distances(rng, n, diagonal))[:, None]
                   * normals[faces]))
    faces = rng.integers(len(triangles), size=n)
    bary = rng.dirichlet([2, 2, 2], n)
    on_face = np.einsum("nk,nki->ni", bary, corners[faces])
    groups.append(("face", on_face + (rng.choice([-1.0, 1.0], n)
                                      * near_distances(rng, n, diagonal))[:, None]
                   * normals[faces]))
    groups.append(("surface", on_face))
    # In or beside a triangle's support plane, away from the triangle (an affine combination
    # with one weight below -0.2).
    faces = rng.integers(len(triangles), size=n)
    bary = rng.uniform(-1.0, 1.5, (n, 3))
    bary[np.arange(n), rng.integers(3, size=n)] = -rng.uniform(0.2, 1.0, n)
    bary /= bary.sum(axis=1, keepdims=True)
    offsets = np.where(rng.random(n) < 0.3, 0.0, rng.choice([-1.0, 1.0], n)
                       * diagonal * 10 ** rng.uniform(-12, -5, n))
    groups.append(("plane", np.einsum("nk,nki->ni", bary, corners[faces])
                   + offsets[:, None] * normals[faces]))
    ranges = 10 ** rng.uniform(np.log10(2.0), np.log10(EXTRAPOLATION_RANGE), n)
    groups.append(("far", centre + (ranges * diagonal)[:, None] * unit_vectors(rng, n)))
    beyond = 10 ** rng.uniform(np.log10(EXTRAPOLATION_RANGE) + 0.3, 300, n // 2)
    groups.append(("beyond", centre + (beyond * diagonal)[:, None] * unit_vectors(rng, n // 2)))
    points = np.concatenate([g for _, g in groups])
    kinds = np.concatenate([[k] * len(g) for k, g in groups])
    return points, kinds


def random_case(seed):
    rng = np.random.default_rng([20261216, seed])
    vertices, triangles = KINDS[seed % len(KINDS)](rng)
    if rng.random() < 0.5:
        triangles = triangles[:, ::-1]  # inward orientation
    points, kinds = sample_points(vertices, triangles, rng, POINTS_PER_KIND)
    scale = 10 ** rng.uniform(-4, 4)
    rotation = random_rotation(rng)
    shift = scale * rng.uniform(-5, 5, 3)
    return (scale * vertices @ rotation.T + shift, triangles, scale * points @ rotation.T + shift,
            kinds, rng)


def scaled_norm(vectors):
    """Norms (N,) of vectors (N,3) without overflow (the squares of 1e300 overflow)."""
    scale = np.abs(vectors).max(axis=1)
    unit = vectors / np.where(scale > 0, scale, 1.0)[:, None]
    return scale * np.sqrt((unit**2).sum(axis=1))


def surface_distances(vertices, triangles, points):
    """Distance (N,) of each point to the cage."""
    corners = vertices[triangles]
    result = np.empty(len(points))
    for k, x in enumerate(points):
        dist, _ = closest_point_on_triangle(np.broadcast_to(x, (len(triangles), 3)),
                                            corners[:, 0], corners[:, 1], corners[:, 2])
        result[k] = dist.min()
    return result


@pytest.mark.parametrize("seed", SEEDS)
def test_fuzz(seed):
    vertices, triangles, points, kinds, rng = random_case(seed)
    diagonal = np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0))
    centre = vertices.mean(axis=0)
    distance = scaled_norm(points - centre)
    # Far: the linear precision target is relative to the distance (tolerances.FAR_FIELD).
    far = distance > FAR_FIELD * diagonal
    in_range = distance <= EXTRAPOLATION_RANGE * diagonal
    assert (~in_range).sum() >= len(points) // 40 and (far & in_range).sum() >= len(points) // 20
    # Which points must be on the surface and which off it, from their measured distances (the
    # constructions round: a point put on a sliver can lie 1e-11 of the diagonal off its plane).
    # The helpers here overflow at 1e300: beyond the range, points are far outside the box.
    gap = np.full(len(points), np.inf)
    gap[in_range] = surface_distances(vertices, triangles, points[in_range]) / diagonal
    must_touch, must_not = gap <= 0.5 * SURFACE_DISTANCE, gap >= 2 * SURFACE_DISTANCE
    assert must_touch.sum() >= POINTS_PER_KIND // 2
    assert (must_not & (gap < 1e-9)).sum() >= POINTS_PER_KIND // 2  # the tight bands are there
    expected_inside = np.zeros(len(points), dtype=bool)
    expected_inside[in_range] = ray_parity(vertices, triangles, points[in_range], rng)
    surface = None
    for order in (0, 1, 2):
        result = mean_value_coordinates(vertices, triangles, points, order=order)
        if surface is None:
            surface = result.on_surface
            assert surface[must_touch].all() and not surface[must_not].any()
        np.testing.assert_array_equal(result.on_surface, surface)
        off = ~surface
        arrays = [result.weights, result.gradients, result.hessians][:order + 1]
        for array in arrays:
            finite = np.isfinite(array.reshape(len(points), -1)).all(axis=1)
            assert finite[off].all(), (order, kinds[off & ~finite][:5],
                                       gap[off & ~finite][:5])
        lam = result.weights
        sums = np.abs(lam.sum(axis=1) - 1.0)
        assert sums[off & in_range].max() < 1e-9, order
        size = np.abs(lam).max(axis=1)
        assert (sums[~in_range] <= 1e-12 * size[~in_range]).all(), order  # 2e-14 measured
        assert sums[surface].max(initial=0.0) < 1e-12
        reproduced = scaled_norm(lam @ vertices - points)
        near = ~far
        worst = np.argmax(np.where(near, reproduced, 0.0))
        assert reproduced[worst] < 1e-9 * diagonal, (order, kinds[worst], gap[worst])
        ratio = reproduced[far] / distance[far]  # beyond the range too (extrapolated rows)
        assert ratio.max() < 1e-6, (order, ratio.max())
        np.testing.assert_array_equal(result.inside[off], expected_inside[off])
        assert not result.inside[surface].any()


FAR_RANGES = (10.0, 1e2, 1e3, EXTRAPOLATION_RANGE, 1e5, 1e6, 1e9, 1e12, 1e16, 1e18, 1e20, 1e25,
              1e50, 1e100, 1e150, 1e200, 1e300)


def far_recipe():
    """The issue's recipe: a perturbed icosphere and 50 random directions."""
    rng = np.random.default_rng(3)
    vertices, triangles = icosphere(2)
    vertices = vertices * rng.uniform(0.7, 1.3, (len(vertices), 1))
    diagonal = np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0))
    return vertices, triangles, diagonal, vertices.mean(axis=0), unit_vectors(rng, 50)


@pytest.mark.slow  # 1e2 to 1e300 diagonals against the reference: seconds per order
@pytest.mark.parametrize("order", [0, 1, 2])
def test_far_points(order):
    """The issue's recipe at 10 to 1e300 diagonals.  Never inside (the raw total's sign was
    wrong for about half of them from 1e5 on), finite (NaN from about 1e14 on before the rows
    beyond tolerances.EXTRAPOLATE_BEYOND were extrapolated), rows summing to 1 relative to their
    largest coordinate (which grows like the distance), linear precision within 1e-6 of the
    distance (it was 5e-3 at 1e4 before the far-field form, O(1) from 1e7 before the
    extrapolation), and sum_i grad lambda_i p_i^t = I, sum_i H lambda_i = 0."""
    vertices, triangles, diagonal, centre, directions = far_recipe()
    for r in FAR_RANGES:
        points = centre + r * diagonal * directions
        result = mean_value_coordinates(vertices, triangles, points, order=order)
        assert not result.inside.any() and not result.on_surface.any()
        for array in (result.weights, result.gradients, result.hessians)[:order + 1]:
            assert np.isfinite(array).all(), r
        lam = result.weights
        size = np.abs(lam).max(axis=1)
        assert (np.abs(lam.sum(axis=1) - 1.0) <= 1e-13 * size).all(), r
        error = np.linalg.norm((lam @ vertices - points) / (r * diagonal), axis=1)
        assert error.max() < 1e-6, (r, error.max())
        if order >= 1:
            identity = np.einsum("nvi,vj->nij", result.gradients, vertices)
            assert np.abs(identity - np.eye(3)).max() < 1e-6, r
        if order == 2:
            hessian_sum = np.abs(result.hessians.sum(axis=1)).max(axis=(1, 2))
            scale = np.abs(result.hessians).max(axis=(1, 2, 3))
            assert (hessian_sum <= 1e-9 * scale).all(), r  # 1e-10 measured


def test_rows_within_the_cut_off_are_unchanged(monkeypatch):
    """Rows at and just inside tolerances.EXTRAPOLATE_BEYOND, evaluated beside far rows, are
    bit-identical to the direct evaluation (the extrapolation switched off); rows just beyond it
    are extrapolated, continuous with the direct rows at the cut-off."""
    vertices, triangles, diagonal, centre, directions = far_recipe()
    cut = EXTRAPOLATE_BEYOND * diagonal
    inner = centre + cut * (1 - 1e-9) * directions[:10]
    outer = centre + cut * (1 + 1e-9) * directions[10:20]
    points = np.concatenate([inner, outer, centre + 1e30 * diagonal * directions[20:],
                             vertices.mean(axis=0) + 0.1 * directions[:5]])
    results = {}
    for extrapolate in (True, False):
        if not extrapolate:
            monkeypatch.setattr(far_points, "EXTRAPOLATE_BEYOND", np.inf)
        results[extrapolate] = [mean_value_coordinates(vertices, triangles, points, order=order,
                                                       unnormalised=True) for order in (0, 1, 2)]
    near = np.r_[0:10, 50:55]
    for order, (new, old) in enumerate(zip(results[True], results[False])):
        names = ["weights", "gradients", "hessians"][:order + 1]
        for name in names + ["raw_" + n for n in names]:
            a, b = getattr(new, name), getattr(old, name)
            assert np.array_equal(a[near], b[near]), (order, name)
            assert not np.array_equal(a[10:20], b[10:20]), (order, name)
            scale = np.abs(b[10:20]).reshape(10, -1).max(axis=1)
            gap = np.abs(a[10:20] - b[10:20]).reshape(10, -1).max(axis=1)
            # The direct rows' own round-off there (measured: 5e-7, 1e-5 and 7e-4 at most).
            tolerance = {"weights": 1e-5, "gradients": 1e-4, "hessians": 1e-2}[name[4:]
                                                                               if "raw" in name
                                                                               else name]
            assert (gap <= tolerance * scale).all(), (order, name, (gap / scale).max())
        assert np.array_equal(new.inside, old.inside) and np.array_equal(new.on_surface,
                                                                         old.on_surface)


def test_far_points_of_an_open_cage(monkeypatch):
    """Open cages (allow_open): the raw sums are fitted and then normalised (lambda ~ s does
    not hold without a closed cage's cancelling total).  Finite and rows summing to 1 at 1e2 to
    1e300 diagonals, raw and normalised, every order, and close to the direct evaluation at 80
    and 200 diagonals (measured: 6e-7, 2e-6 and 5e-6 for weights, gradients, Hessians)."""
    vertices, triangles = cube()
    triangles = triangles[2:]  # one face missing
    diagonal = np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0))
    centre = vertices.mean(axis=0)
    directions = unit_vectors(np.random.default_rng(4), 10)
    for r in (1e2, 1e5, 1e20, 1e100, 1e300):
        points = centre + r * diagonal * directions
        for order in (0, 1, 2):
            result = mean_value_coordinates(vertices, triangles, points, order=order,
                                            unnormalised=True, allow_open=True)
            for array in result.sums[:order + 1] + result.raw_sums[:order + 1]:
                assert np.isfinite(array).all(), (r, order)
            assert np.abs(result.weights.sum(axis=1) - 1.0).max() < 1e-12, (r, order)
            assert not result.inside.any()
    points = centre + np.array([80.0, 200.0]).repeat(5)[:, None] * diagonal * directions
    fitted = mean_value_coordinates(vertices, triangles, points, order=2, allow_open=True)
    monkeypatch.setattr(far_points, "EXTRAPOLATE_BEYOND", np.inf)
    direct = mean_value_coordinates(vertices, triangles, points, order=2, allow_open=True)
    for name, tolerance in (("weights", 1e-5), ("gradients", 3e-5), ("hessians", 1e-4)):
        a, b = getattr(fitted, name), getattr(direct, name)
        error = np.abs(a - b).reshape(10, -1).max(axis=1) / np.abs(b).reshape(10, -1).max(axis=1)
        assert error.max() < tolerance, (name, error.max())
