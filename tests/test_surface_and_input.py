# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Points on the cage surface, and bad input rejected with a message naming the problem."""

import subprocess
import sys

import numpy as np
import pytest

from mvc_cage_addon.core.errors import CageError, ComputationCancelled
from mvc_cage_addon.core.mvc import mean_value_coordinates

from cages import character, cube, jittered_sphere


@pytest.mark.parametrize("order", [0, 2])
def test_points_on_faces_edges_and_vertices_interpolate_linearly(order, rng):
    vertices, triangles = jittered_sphere()
    expected, points = [], []
    for f in rng.choice(len(triangles), 6, replace=False):
        for bary in (rng.dirichlet([2, 2, 2]), np.array([0.3, 0.7, 0.0]), np.eye(3)[1]):
            points.append(bary @ vertices[triangles[f]])
            row = np.zeros(len(vertices))
            np.add.at(row, triangles[f], bary)
            expected.append(row)
    interior = np.zeros((1, 3))
    c = mean_value_coordinates(vertices, triangles, np.vstack([points, interior]), order=order)
    assert c.on_surface[:-1].all() and not c.on_surface[-1]
    np.testing.assert_allclose(c.weights[:-1], np.array(expected), atol=1e-12)
    if order:
        assert np.isnan(c.gradients[:-1]).all() and np.isnan(c.hessians[:-1]).all()
        assert np.isfinite(c.gradients[-1]).all() and np.isfinite(c.hessians[-1]).all()


def _collapsed_edge_cube():
    """A closed cube whose first edge has length zero: the two triangles on it have no area."""
    vertices, triangles = cube()
    vertices = vertices.copy()
    vertices[triangles[0, 1]] = vertices[triangles[0, 0]]
    return vertices


BAD_CAGES = {
    "2-D vertices": (np.zeros((8, 2)), cube()[1], "shape"),
    "float triangles": (cube()[0], cube()[1].astype(float), "integer"),
    "NaN vertex": (np.where(np.arange(24).reshape(8, 3) == 4, np.nan, cube()[0]), cube()[1],
                   "NaN"),
    "index out of range": (cube()[0], np.where(cube()[1] == 7, 8, cube()[1]), "outside 0..7"),
    "three vertices": (np.eye(3), np.array([[0, 1, 2]] * 4), "at least 4 vertices"),
    "open": (cube()[0], cube()[1][:-1], "open"),
    "flipped triangle": (cube()[0], np.vstack([cube()[1][:-1], cube()[1][-1:, ::-1]]),
                         "inconsistently oriented"),
    "zero-area": (_collapsed_edge_cube(), cube()[1], r"zero area: \(?0"),
    "non-manifold": (cube()[0], np.vstack([cube()[1], cube()[1][:2]]), "non-manifold"),
    # Input the prepared-cage cache cannot hash reaches the same checks.
    "object vertices": (cube()[0].astype(object), cube()[1], "real float array, got dtype object"),
    "object triangles": (cube()[0], cube()[1].astype(object), "integer array, got dtype object"),
    "ragged vertices": ([[0.0, 0.0], [1.0, 1.0, 1.0]], cube()[1], "cage_vertices must be an"),
    "ragged triangles": (cube()[0], [[0, 1], [1, 2, 3]], "cage_triangles must be an"),
    "no vertices": (None, cube()[1], "cage_vertices must be a real float array"),
}


@pytest.mark.parametrize("case", list(BAD_CAGES), ids=list(BAD_CAGES))
def test_bad_cages_are_rejected_with_a_clear_message(case):
    vertices, triangles, words = BAD_CAGES[case]
    with pytest.raises(CageError, match=words):
        mean_value_coordinates(vertices, triangles, np.full((1, 3), 0.5))


def test_bad_points_and_order():
    vertices, triangles = cube()
    with pytest.raises(CageError, match="rows 1"):
        mean_value_coordinates(vertices, triangles, [[0.5, 0.5, 0.5], [np.inf, 0, 0]])
    with pytest.raises(CageError, match="shape"):
        mean_value_coordinates(vertices, triangles, np.zeros(3))
    with pytest.raises(CageError, match="points must be an"):
        mean_value_coordinates(vertices, triangles, [[0.5, 0.5], [0.5, 0.5, 0.5]])
    with pytest.raises(ValueError, match="order"):
        mean_value_coordinates(vertices, triangles, np.zeros((1, 3)), order=3)


def test_open_cage_accepted_when_allowed():
    vertices, triangles = cube()
    c = mean_value_coordinates(vertices, triangles[:-2], np.full((1, 3), 0.5), order=1,
                               allow_open=True)
    assert np.isfinite(c.gradients).all()


def test_threads_chunks_and_progress_give_the_same_result(rng):
    vertices, triangles = jittered_sphere()
    points = rng.uniform(-0.5, 0.5, (300, 3))
    base = mean_value_coordinates(vertices, triangles, points, order=2, threads=1)
    calls = []
    other = mean_value_coordinates(vertices, triangles, points, order=2, threads=2,
                                   max_memory=300_000, progress=lambda d, t: calls.append((d, t)))
    # Chunk shapes change the summation order only: equal to round-off.
    np.testing.assert_allclose(other.weights, base.weights, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(other.hessians, base.hessians, rtol=1e-12,
                               atol=1e-13 * np.abs(base.hessians).max())
    assert len(calls) > 2 and calls[-1] == (300, 300)
    assert all(a[0] < b[0] for a, b in zip(calls, calls[1:]))


@pytest.mark.parametrize("threads", [1, 2])
def test_progress_returning_false_cancels(threads, rng):
    vertices, triangles = jittered_sphere()
    points = rng.uniform(-0.5, 0.5, (400, 3))
    calls = []

    def stop_at_second(done, total):
        calls.append(done)
        return len(calls) < 2

    with pytest.raises(ComputationCancelled):
        mean_value_coordinates(vertices, triangles, points, order=1, threads=threads,
                               max_memory=200_000, progress=stop_at_second)
    assert len(calls) == 2


def test_core_imports_without_bpy():
    code = ("import sys; sys.modules['bpy'] = None; sys.modules['mathutils'] = None\n"
            "import mvc_cage_addon.core.mvc as m\n"
            "import numpy as np\n"
            "print(m.mean_value_coordinates(np.eye(4)[:, :3] + 0.0, [[0,2,1],[0,1,3],[0,3,2],"
            "[1,2,3]], [[0.1, 0.1, 0.1]], order=0).weights.sum())")
    from conftest import ROOT

    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert abs(float(out.stdout) - 1.0) < 1e-12


def test_no_scratch_memory_is_kept_after_a_call(rng):
    from mvc_cage_addon.core.workspace import workspace

    vertices, triangles = jittered_sphere()
    points = rng.uniform(-0.5, 0.5, (200, 3))
    mean_value_coordinates(vertices, triangles, points, order=0, threads=1)
    assert workspace.arrays == {}


def test_loose_cage_vertices_change_nothing(rng):
    """A vertex no triangle uses (a loose vertex in Blender) gets zero weight and derivatives,
    and, even far away, changes neither the other coordinates nor the tolerances."""
    vertices, triangles = character()
    size = np.linalg.norm(np.ptp(vertices, axis=0))
    loose = vertices.mean(axis=0) + 100.0 * size
    with_loose = np.vstack([vertices[:3], [loose], vertices[3:]])
    shifted = np.where(triangles >= 3, triangles + 1, triangles)
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    points = np.vstack([rng.uniform(low, high, (40, 3)),  # inside and outside
                        vertices.mean(axis=0) + 3.0 * size * rng.standard_normal((6, 3))])
    others = np.r_[0:3, 4:len(with_loose)]
    for order in (0, 1, 2):
        plain = mean_value_coordinates(vertices, triangles, points, order=order)
        loose_result = mean_value_coordinates(with_loose, shifted, points, order=order)
        for name in ("weights", "gradients", "hessians")[:order + 1]:
            a, b = getattr(plain, name), getattr(loose_result, name)
            assert np.all(b[:, 3] == 0.0), name
            scale = np.abs(a).max(axis=tuple(range(1, a.ndim)), keepdims=True)
            assert (np.abs(b[:, others] - a) / scale).max() < 1e-12, name
