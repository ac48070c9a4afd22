# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Agreement with 60-digit finite differences at points of every kind (errata's table)."""

import numpy as np
import pytest

from mvc_cage_addon.core import series
from mvc_cage_addon.core.cage import prepare_cage
from mvc_cage_addon.core.geometry import closest_point_on_triangle
from mvc_cage_addon.core.mvc import mean_value_coordinates
from mvc_cage_addon.core.tolerances import SURFACE_DISTANCE

from cages import character, jittered_sphere, ju_cage, l_shape
from conftest import cage_params
from points import (
    beside_edge,
    far_outside,
    interior_points,
    near_edge,
    near_face,
    near_vertex,
    support_plane_points,
    winding_number,
)
from reference import distance_to_cage, reference

EPS = np.finfo(float).eps
# The targets on well-conditioned points (relative to max |reference| at the point).
TARGET = {"weights": 1e-9, "gradients": 1e-7, "hessians": 1e-6}
# Far outside (2-5x the cage size) the signed per-triangle contributions cancel in the sums over
# the cage; the targets hold there since the order-2 band got 10 nodes (tolerances.py:
# worst measured Hessian error 4.7e-7 over 18 far points on the character cage).
FAR_TARGET = TARGET


def near_surface_target(distance):
    """Targets at `distance` (relative to the cage size) from the surface: a small factor (30)
    over the intrinsic float64 loss, eps (L/d) for gradients and eps (L/d)^2 for Hessians."""
    return {"weights": 1e-9, "gradients": max(1e-7, 30 * EPS / distance),
            "hessians": max(1e-6, 30 * EPS / distance**2)}


def check(vertices, triangles, points, targets):
    """Order 2 (vector path), order 1 and order 0 (scalar paths and their fall-backs) against
    the reference."""
    c = mean_value_coordinates(vertices, triangles, points, order=2)
    first = mean_value_coordinates(vertices, triangles, points, order=1)
    weights_only = mean_value_coordinates(vertices, triangles, points, order=0)
    for array in (c.weights, c.gradients, c.hessians, first.weights, first.gradients,
                  weights_only.weights):
        assert np.isfinite(array).all(), "NaN or inf off the surface"
    for n, point in enumerate(points):
        exact = dict(zip(("weights", "gradients", "hessians"),
                         reference(vertices, triangles, point)))
        for name, value in exact.items():
            error = np.abs(getattr(c, name)[n] - value).max() / np.abs(value).max()
            assert error < targets[name], (name, point, error)
        for name, result in (("weights", first), ("gradients", first),
                             ("weights", weights_only)):
            value = exact[name]
            error = np.abs(getattr(result, name)[n] - value).max() / np.abs(value).max()
            assert error < targets[name], (name, "order 1" if result is first else "order 0",
                                           point, error)


@pytest.mark.parametrize("make_cage",
                         cage_params("cube", "l_shape", "jittered_sphere", "character"))
def test_interior_and_far_points(make_cage, rng):
    vertices, triangles = make_cage()
    check(vertices, triangles, interior_points(vertices, triangles, 3, rng), TARGET)
    for factor in (2.0, 3.0, 5.0):
        check(vertices, triangles, far_outside(vertices, 2, rng, factor=factor), FAR_TARGET)


@pytest.mark.parametrize("distance", [1e-4, 1e-5, 1e-6, 1e-7])
@pytest.mark.parametrize("where", [near_face, near_edge, near_vertex],
                         ids=["face", "edge", "vertex"])
@pytest.mark.parametrize("make_cage", cage_params("cube", "jittered_sphere", "character"))
def test_near_the_surface(make_cage, where, distance, rng):
    vertices, triangles = make_cage()
    check(vertices, triangles, where(vertices, triangles, distance, rng),
          near_surface_target(distance))


def around_vertex(vertices, triangles, distance, rng, count=2):
    """Points at `distance` (of the diagonal) from random vertices along their mean face normal,
    inside then outside."""
    inner = near_vertex(vertices, triangles, distance, rng, count)
    size = np.linalg.norm(np.ptp(vertices, axis=0))
    nearest = np.argmin(np.linalg.norm(vertices[None] - inner[:, None], axis=2), axis=1)
    outer = 2 * vertices[nearest] - inner  # the vertex's other side
    return np.concatenate([inner[::2], outer[1::2]]) if size else inner


def around_face(vertices, triangles, distance, rng, count=2):
    """Points at `distance` (of the diagonal) from random faces, either side."""
    return np.concatenate([near_face(vertices, triangles, sign * distance, rng)
                           for sign in (1.0, -1.0)][:count])


# Down to a few times the surface tolerance (tolerances.SURFACE_DISTANCE): no band between
# "on the surface" and "computed stably".  Beside edges the scalar paths used to return NaN
# from about 1e-9 down (Lagrange's |N|^2 rounding below zero); near faces the scalar order-1
# path lost up to 4x the gradient target below 1e-10.
@pytest.mark.parametrize(("where", "distance"),
                         [(beside_edge, d) for d in (1e-9, 1e-10, 1e-11, 3e-12)]
                         + [(around_vertex, d) for d in (1e-10, 3e-12)]
                         + [(around_face, d) for d in (1e-10, 3e-12)],
                         ids=lambda value: (value.__name__ if callable(value)
                                            else f"{value:.0e}"))
@pytest.mark.parametrize("make_cage", [jittered_sphere, l_shape], ids=["sphere", "l_shape"])
def test_down_to_the_surface_tolerance(make_cage, where, distance, rng):
    vertices, triangles = make_cage()
    points = where(vertices, triangles, distance, rng, count=2)
    size = np.linalg.norm(np.ptp(vertices, axis=0))
    gaps = np.array([distance_to_cage(vertices, triangles, p) for p in points]) / size
    assert (gaps <= 1.01 * distance).all() and (gaps > 1.1 * SURFACE_DISTANCE).all()
    assert not mean_value_coordinates(vertices, triangles, points, order=0).on_surface.any()
    for point, gap in zip(points, gaps):  # the target at the point's own distance
        check(vertices, triangles, point[None], near_surface_target(gap))


# (face, barycentric, side) where the scalar order-1 path's gradients were 2-8x the target.
BY_THEIR_EDGES = {
    "sphere": (jittered_sphere, [(1, (0.0748, 0.9226, 0.0026), 1),
                                 (57, (0.3075, 0.0041, 0.6885), 1),
                                 (43, (0.941, 0.0047, 0.0543), -1)]),
    "l_shape": (l_shape, [(19, (0.0018, 0.8939, 0.1043), 1), (22, (0.0013, 0.1229, 0.8758), 1),
                          (19, (0.9615, 0.0357, 0.0027), 1)]),
}


@pytest.mark.parametrize("name", sorted(BY_THEIR_EDGES))
def test_near_faces_by_their_edges(name):
    """3e-12 of the diagonal off a face and a few 1e-3 (barycentric) from one of its edges the
    scalar order-1 path's gradients were up to 8x the target (tolerances.
    SCALAR_GRADIENT_NEAR_SURFACE now hands such points to the vector formulas)."""
    make_cage, cases = BY_THEIR_EDGES[name]
    vertices, triangles = make_cage()
    size = np.linalg.norm(np.ptp(vertices, axis=0))
    for face, bary, side in cases:
        corners = vertices[triangles[face]]
        normal = np.cross(corners[1] - corners[0], corners[2] - corners[0])
        bary = np.array(bary) / sum(bary)
        point = bary @ corners + side * 3e-12 * size * normal / np.linalg.norm(normal)
        gap = distance_to_cage(vertices, triangles, point) / size
        assert 2 * SURFACE_DISTANCE < gap < 4e-12
        check(vertices, triangles, point[None], near_surface_target(gap))


OFFSETS = [0.0, 1e-12, 1e-10, 1e-8, -1e-7, 1e-6]


@pytest.mark.parametrize("make_cage", cage_params("l_shape", "character"))
def test_support_planes_inside_a_nonconvex_cage(make_cage, rng):
    vertices, triangles = make_cage()
    check(vertices, triangles, support_plane_points(vertices, triangles, OFFSETS, rng, True),
          TARGET)


@pytest.mark.parametrize("make_cage", cage_params("cube", "l_shape", "jittered_sphere"))
def test_support_planes_outside(make_cage, rng):
    vertices, triangles = make_cage()
    check(vertices, triangles, support_plane_points(vertices, triangles, OFFSETS, rng, False),
          TARGET)


def test_exactly_on_axis_aligned_support_plane():
    # x = 1 and y = 1 exactly are the planes of the L's two inner faces; these points are inside.
    vertices, triangles = l_shape()
    points = np.array([[1.0, 0.5, 0.5], [0.5, 1.0, 0.25], [1.0, 0.25, 0.75]])
    check(vertices, triangles, points, TARGET)


@pytest.mark.parametrize("name", ["horse", "armadillo"])
def test_ju_cages(name, rng):
    vertices, triangles = ju_cage(name)
    check(vertices, triangles, interior_points(vertices, triangles, 2, rng), TARGET)


def away_from_surface(vertices, triangles, points, distance):
    """The points (N,3) farther than `distance` from every triangle of the cage."""
    corners = vertices[triangles]
    pairs = np.repeat(points, len(triangles), axis=0)
    tiled = np.tile(corners, (len(points), 1, 1))
    to_triangles, _ = closest_point_on_triangle(pairs, tiled[:, 0], tiled[:, 1], tiled[:, 2])
    return points[to_triangles.reshape(len(points), -1).min(axis=1) > distance]


def test_lines_through_cage_edges_inside_a_nonconvex_cage(rng):
    """On the line through an edge, beyond its segment, N = 0 for that edge: |N|^2 is at the
    round-off level there (0/0, or negative, when exactly on the line), where the weights-only
    scalar path must stay accurate or hand the point to the vector path.  The jittered character
    cage has such lines crossing its inside (the L-shape's edge lines all run along its flat
    faces or outside); those points are checked against the 60-digit reference."""
    vertices, triangles = character()
    edges = prepare_cage(vertices, triangles).edges
    t = np.concatenate([np.linspace(-3.0, -0.05, 30), np.linspace(1.05, 4.0, 30)])
    a, b = vertices[edges[:, 0]], vertices[edges[:, 1]]
    points = (a[:, None] + t[None, :, None] * (b - a)[:, None]).reshape(-1, 3)
    points = points[np.abs(winding_number(vertices, triangles, points)) > 0.5]
    size = np.linalg.norm(np.ptp(vertices, axis=0))
    points = away_from_surface(vertices, triangles, points, 1e-3 * size)
    assert len(points) > 20  # the cage is non-convex: such lines do pass through its inside
    weights = mean_value_coordinates(vertices, triangles, points, order=0).weights
    assert np.isfinite(weights).all()
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-12)
    chosen = rng.choice(len(points), 6, replace=False)
    check(vertices, triangles, points[chosen], TARGET)


def test_beside_the_lines_through_cage_edges(rng, monkeypatch):
    """1e-5 of the cage size beside those lines an edge subtends theta ~ 1e-5: the scalar
    order-1 path takes eq1 from its series there (tolerances.SCALAR_EQ1_SWITCH)."""
    vertices, triangles = character()
    edges = prepare_cage(vertices, triangles).edges
    size = np.linalg.norm(np.ptp(vertices, axis=0))
    a, b = vertices[edges[:, 0]], vertices[edges[:, 1]]
    direction = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
    side = np.cross(direction, rng.standard_normal(direction.shape))
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    points = np.concatenate([a + t * (b - a) + 1e-5 * size * side for t in (-1.5, 2.5)])
    points = points[np.abs(winding_number(vertices, triangles, points)) > 0.5]
    points = away_from_surface(vertices, triangles, points, 1e-3 * size)
    series_angles = []
    original = series.eq1_series
    monkeypatch.setattr(series, "eq1_series",
                        lambda theta: series_angles.append(len(theta)) or original(theta))
    mean_value_coordinates(vertices, triangles, points, order=1)
    assert sum(series_angles) > 0, "no pair took the series branch"
    chosen = rng.choice(len(points), min(6, len(points)), replace=False)
    check(vertices, triangles, points[chosen], TARGET)


def test_extrapolated_far_points_against_the_reference():
    """Beyond tolerances.EXTRAPOLATE_BEYOND the outputs are fitted along each point's ray
    (far_points.py).  Against a 150-digit reference (central differences with a step of 1e-30
    of the distance) at 1e4 and 1e12 diagonals, relative to max |reference| at the point:
    measured 1.9e-7 (weights), 8.6e-7 (gradients) and 6.6e-5 (Hessians) on this cage."""
    import mpmath

    import reference as ref

    vertices, triangles = jittered_sphere()
    diagonal = np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0))
    centre = vertices.mean(axis=0)
    rng = np.random.default_rng(5)
    directions = rng.normal(size=(2, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    points = np.concatenate([centre + s * diagonal * directions for s in (1e4, 1e12)])
    results = [mean_value_coordinates(vertices, triangles, points, order=order)
               for order in (0, 1, 2)]
    with mpmath.workdps(150):
        cage = [[mpmath.mpf(float(x)) for x in v] for v in vertices]
        tris = [tuple(int(i) for i in t) for t in triangles]
        for k, point in enumerate(points):
            x = [mpmath.mpf(float(c)) for c in point]
            step = mpmath.mpf(10) ** -30 * mpmath.mpf(float(np.linalg.norm(point - centre)))

            def f(offset, x=x, step=step):
                eta = [x[a] + step * offset[a] for a in range(3)]
                return np.array(ref.coordinates(cage, tris, eta), dtype=object)

            unit = np.eye(3, dtype=int)
            f0 = f((0, 0, 0))
            plus, minus = [f(unit[a]) for a in range(3)], [f(-unit[a]) for a in range(3)]
            grad = np.stack([(plus[a] - minus[a]) / (2 * step) for a in range(3)], axis=1)
            hess_diagonal = np.stack([(plus[a] - 2 * f0 + minus[a]) / step**2
                                      for a in range(3)], axis=1).astype(float)
            expected = (f0.astype(float), grad.astype(float))
            for order, result in enumerate(results):
                for array, want, target in zip((result.weights, result.gradients),
                                               expected, (3e-6, 1e-5)):
                    if array is not None:
                        error = np.abs(array[k] - want).max() / np.abs(want).max()
                        assert error < target, (k, order, error)
            got = np.einsum("vaa->va", results[2].hessians[k])
            error = np.abs(got - hess_diagonal).max() / np.abs(hess_diagonal).max()
            assert error < 1e-3, (k, error)
