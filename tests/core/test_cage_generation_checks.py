# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The checks Generate Cage's stages rely on, against brute force: the triangle pairs that
cross (intersecting_pairs' grid of cells must not lose a pair), the representatives that fail
the clearance (the grouped check must not pass a failing one), and the tightener's sweep test
(in_tetrahedra)."""

import numpy as np
import pytest

from mvc_cage_addon.core.cage_generation import _clearance_failures
from mvc_cage_addon.core.cage_tightening import in_tetrahedra
from mvc_cage_addon.core.inside import points_inside
from mvc_cage_addon.core.triangle_tests import (
    _pairs_intersect,
    intersecting_pairs,
    surface_distances,
)

from cages import icosphere


def triangle_soup(seed: int):
    """Random triangles (F,3) over random vertices (V,3), of mixed sizes: most small, a few
    spanning the whole soup, some stretched along x (they fill many cells of a grid)."""
    rng = np.random.default_rng(seed)
    vertices = rng.random((400, 3))
    vertices[rng.random(400) < 0.05] *= 4.0
    vertices[:, 0] *= 1 + 9 * (seed % 2)
    triangles = []
    while len(triangles) < 300:
        first = int(rng.integers(400))
        if rng.random() < 0.9:  # a small triangle: the other corners among the nearest
            near = np.argsort(np.linalg.norm(vertices - vertices[first], axis=1))[1:12]
            other = rng.choice(near, 2, replace=False)
        else:
            other = rng.choice(400, 2, replace=False)
        if first not in other:
            triangles.append([first, *other])
    return vertices, np.array(triangles)


def brute_force_pairs(vertices, triangles):
    i, j = np.triu_indices(len(triangles), 1)
    hit = _pairs_intersect(vertices, triangles[i], triangles[j])
    return np.stack([i[hit], j[hit]], axis=1)


@pytest.mark.parametrize("seed", range(6))
def test_intersecting_pairs_finds_every_crossing_pair(seed):
    vertices, triangles = triangle_soup(seed)
    expected = brute_force_pairs(vertices, triangles)
    assert len(expected) > 50  # the soup does cross itself
    assert np.array_equal(intersecting_pairs(vertices, triangles), expected)
    candidates = np.random.default_rng(seed + 100).random(len(triangles)) < 0.2
    wanted = expected[candidates[expected[:, 0]] | candidates[expected[:, 1]]]
    assert np.array_equal(intersecting_pairs(vertices, triangles, candidates), wanted)


def test_intersecting_pairs_of_a_sphere_and_a_vertex_pulled_through_it():
    vertices, triangles = icosphere(3)
    assert len(intersecting_pairs(vertices, triangles)) == 0
    dented = vertices.copy()
    dented[0] = -1.05 * vertices[0]  # pulled through to beyond the opposite side
    found = intersecting_pairs(dented, triangles)
    assert np.array_equal(found, brute_force_pairs(dented, triangles))
    assert len(found) > 0


@pytest.mark.parametrize("margin", [0.01, 0.05, 0.3])
def test_clearance_failures_are_the_brute_force_ones(margin):
    vertices, triangles = icosphere(2)
    rng = np.random.default_rng(7)
    directions = rng.normal(size=(30000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    points = directions * rng.uniform(0.0, 1.3, size=(30000, 1))
    expected = np.flatnonzero(~points_inside(vertices, triangles, points)
                              | (surface_distances(vertices, triangles, points) < margin))
    assert 0 < len(expected) < len(points)
    found = _clearance_failures(vertices, triangles, points, margin)
    assert np.array_equal(np.sort(found), expected)


def test_in_tetrahedra_strictly_inside_only():
    tetrahedron = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    points = np.array([[0.1, 0.1, 0.1], [0.4, 0.4, 0.4], [0, 0, 0], [1, 0, 0], [0.5, 0.5, 0],
                       [0.2, 0.2, -1e-6], [0.25, 0.25, 0.49]])
    inside = in_tetrahedra(points, np.broadcast_to(tetrahedron, (len(points), 4, 3)))
    assert inside.tolist() == [True, False, False, False, False, False, True]
    flat = tetrahedron.copy()
    flat[3] = [0.5, 0.5, 0.0]  # no volume: holds nothing
    assert not in_tetrahedra(np.array([[0.3, 0.3, 0.0]]), flat[None]).any()
