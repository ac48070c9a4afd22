# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""points_inside against hand cases and the solid-angle winding number (tests/points.py)."""

import numpy as np
import pytest

from mvc_cage_addon.core.inside import _DIRECTIONS, points_inside, winding_numbers

from cages import CATALOGUE, character, cube, icosphere, jittered_sphere, l_shape
from points import winding_number

CAGES = {name: CATALOGUE[name] for name in ("cube", "l_shape", "character", "jittered_sphere")}
CAGES["icosphere"] = lambda: icosphere(2)


def _reference(vertices, triangles, points):
    return np.abs(winding_number(vertices, triangles, points)) > 0.5


def test_unit_cube_hand_cases():
    vertices, triangles = cube()
    points = np.array([
        [0.5, 0.5, 0.5], [0.01, 0.99, 0.5], [1e-9, 1e-9, 1e-9], [0.999999, 0.5, 0.000001],
        [1.5, 0.5, 0.5], [0.5, -1e-9, 0.5], [-0.5, -0.5, -0.5], [0.5, 0.5, 1.0 + 1e-9],
        [2.0, 2.0, 2.0], [1e12, 0.5, 0.5],
    ])
    expected = [True] * 4 + [False] * 6
    for triangles_ in (triangles, triangles[:, ::-1]):  # either orientation
        assert points_inside(vertices, triangles_, points).tolist() == expected


def test_l_shape_notch_is_outside():
    """Non-convex: the missing voxel of the L lies inside the bounding box but outside."""
    vertices, triangles = l_shape()
    points = np.array([[1.5, 1.5, 0.5], [1.01, 1.01, 0.99], [1.99, 1.99, 0.01],
                       [0.5, 0.5, 0.5], [1.5, 0.5, 0.5], [0.5, 1.5, 0.5], [0.99, 0.99, 0.5]])
    assert points_inside(vertices, triangles, points).tolist() == [False] * 3 + [True] * 4


@pytest.mark.parametrize("name", sorted(CAGES))
def test_matches_winding_number(name):
    vertices, triangles = CAGES[name]()
    rng = np.random.default_rng(11)
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    points = rng.uniform(low - 0.2 * (high - low), high + 0.2 * (high - low), (3000, 3))
    expected = _reference(vertices, triangles, points)
    assert 0 < expected.sum() < len(points)
    np.testing.assert_array_equal(points_inside(vertices, triangles, points), expected)


@pytest.mark.parametrize("name", ["cube", "l_shape", "character", "jittered_sphere"])
def test_rays_through_vertices_and_edges(name):
    """Points whose rays pass exactly (to round-off) through a vertex or an edge midpoint."""
    vertices, triangles = CAGES[name]()
    centre = vertices.mean(axis=0)
    targets = np.concatenate([vertices, 0.5 * (vertices[triangles[:, 0]]
                                               + vertices[triangles[:, 1]])])
    points = []
    for d in _DIRECTIONS:
        for t in (0.05, 0.3):  # back along the ray from the target, towards and away from centre
            points.append(targets - t * d)
            points.append(targets + t * (centre - targets))
    points = np.concatenate(points)
    # Drop the points that are within 1e-9 of the surface (either answer is right there).
    reference = winding_number(vertices, triangles, points)
    clear = np.abs(np.abs(reference) - 0.5) > 0.49
    assert clear.sum() > len(points) // 2
    got = points_inside(vertices, triangles, points[clear])
    np.testing.assert_array_equal(got, np.abs(reference[clear]) > 0.5)


def test_far_and_translated():
    vertices, triangles = jittered_sphere()
    rng = np.random.default_rng(5)
    directions = rng.normal(size=(200, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    far = directions * np.logspace(0.5, 12, 200)[:, None]
    assert not points_inside(vertices, triangles, far).any()
    offset = np.array([3e6, -2e6, 1e6])  # the tests run about the box centre
    near = rng.uniform(-1.2, 1.2, (2000, 3))
    np.testing.assert_array_equal(points_inside(vertices + offset, triangles, near + offset),
                                  _reference(vertices, triangles, near))


def test_chunking_and_empty():
    vertices, triangles = character()
    rng = np.random.default_rng(2)
    points = rng.uniform(vertices.min(axis=0), vertices.max(axis=0), (500, 3))
    whole = points_inside(vertices, triangles, points)
    np.testing.assert_array_equal(points_inside(vertices, triangles, points, max_memory=1), whole)
    assert points_inside(vertices, triangles, np.zeros((0, 3))).shape == (0,)


def test_winding_numbers_match_reference():
    vertices, triangles = l_shape()
    rng = np.random.default_rng(3)
    points = rng.uniform(-0.5, 2.5, (400, 3))
    np.testing.assert_allclose(winding_numbers(vertices, triangles, points, chunk=7),
                               winding_number(vertices, triangles, points), atol=1e-12)


def test_near_faces_far_from_the_origin():
    """Heights are taken about the box centre: points 1.5e-6 from the faces of a rotated unit
    cube placed 1e10 from the origin (about one float64 step there) are still told apart, where
    the plane equations about the origin would lose a few steps."""
    vertices, triangles = cube()
    rng = np.random.default_rng(8)
    rotation = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    offset = np.array([1e10, -1e10, 1e10])
    base = rng.uniform(0.1, 0.9, (600, 3))
    axis = rng.integers(0, 3, 600)
    rows = np.arange(600)
    shift = rng.choice([-1.5e-6, 1.5e-6], 600)
    base[rows, axis] = np.where(rng.integers(0, 2, 600), 1.0, 0.0) + shift
    moved_vertices = vertices @ rotation.T + offset
    points = base @ rotation.T + offset
    # The reference sees the same floats, shifted back exactly (Sterbenz).
    reference = winding_number(moved_vertices - offset, triangles, points - offset)
    clear = np.abs(np.abs(reference) - 0.5) > 0.45  # not on a face after rounding
    expected = np.abs(reference[clear]) > 0.5
    assert clear.sum() > 500 and 200 < expected.sum() < 400
    np.testing.assert_array_equal(points_inside(moved_vertices, triangles, points[clear]),
                                  expected)


def test_winding_number_decides_when_rays_disagree(monkeypatch):
    """With two of the three directions degenerate (zero), the votes split and the winding
    number must decide."""
    import mvc_cage_addon.core.inside as module

    vertices, triangles = l_shape()
    broken = np.zeros_like(module._DIRECTIONS)
    broken[0] = module._DIRECTIONS[0]
    monkeypatch.setattr(module, "_DIRECTIONS", broken)
    rng = np.random.default_rng(4)
    points = rng.uniform(0.0, 2.0, (1000, 3))
    points[:, 2] = rng.uniform(0.0, 1.0, 1000)
    np.testing.assert_array_equal(points_inside(vertices, triangles, points),
                                  _reference(vertices, triangles, points))


def test_beside_a_sliver_within_round_off():
    """A rotated cube whose top face is split about a point 1e-7 from one of its edges: points
    on the face's plane over the sliver, 1e-13 to 1e-10 off it on either side, are within
    round-off of the sliver's float64 plane; the exact ray parity decides."""
    from test_mvc_fuzz import random_rotation, ray_parity

    vertices, triangles = cube()
    rng = np.random.default_rng(9)
    top = np.flatnonzero((vertices[triangles][:, :, 2] == 1.0).all(axis=1))[0]
    a, b, c = triangles[top]
    split = 0.5 * (1 - 1e-7) * (vertices[a] + vertices[b]) + 1e-7 * vertices[c]
    vertices = np.vstack([vertices, split])
    k = len(vertices) - 1
    triangles = np.vstack([np.delete(triangles, top, axis=0), [(a, b, k), (b, c, k), (c, a, k)]])
    rotation = random_rotation(rng)
    moved = vertices @ rotation.T + np.array([0.3, -0.2, 0.1])
    t = rng.uniform(0.1, 0.9, 400)[:, None]
    base = vertices[a] + t * (vertices[b] - vertices[a]) + 3e-8 * (vertices[c] - vertices[a])
    base[:, 2] += rng.choice([-1, 1], 400) * 10 ** rng.uniform(-13, -10, 400)
    points = base @ rotation.T + np.array([0.3, -0.2, 0.1])
    expected = ray_parity(moved, triangles, points, rng)
    assert 50 < expected.sum() < 350
    np.testing.assert_array_equal(points_inside(moved, triangles, points), expected)
