# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Generated cages, checked from the outside: closed 2-manifold, outward, no self-intersection
(mathutils' BVH overlap), the bind's own validator, every vertex inside (the core's inside test)
at the margin (mathutils' BVH distances), the vertex budget, exact symmetry, unit sizes, failures
and cancelling (core only: api and operator tests are in test_blender_generate_cage.py)."""

import numpy as np
import pytest

from mvc_cage_addon.core.cage import prepare_cage
from mvc_cage_addon.core.cage_generation import CageGenerationError, generate_cage
from mvc_cage_addon.core.errors import ComputationCancelled
from mvc_cage_addon.core.inside import points_inside

bpy = pytest.importorskip("bpy")  # mathutils needs bpy imported first
from mathutils.bvhtree import BVHTree  # noqa: E402


def uv_sphere(radius=1.0, rings=12, segments=16, centre=(0, 0, 0)):
    """A closed UV sphere: vertices (V,3), triangles (F,3) outward."""
    vertices = [[0, 0, radius]]
    for i in range(1, rings):
        theta = np.pi * i / rings
        for j in range(segments):
            phi = 2 * np.pi * j / segments
            vertices.append([radius * np.sin(theta) * np.cos(phi),
                             radius * np.sin(theta) * np.sin(phi), radius * np.cos(theta)])
    vertices.append([0, 0, -radius])
    triangles = []
    for j in range(segments):
        triangles.append([0, 1 + j, 1 + (j + 1) % segments])
    for i in range(rings - 2):
        for j in range(segments):
            a = 1 + i * segments + j
            b = 1 + i * segments + (j + 1) % segments
            triangles += [[a, a + segments, b], [b, a + segments, b + segments]]
    last = len(vertices) - 1
    for j in range(segments):
        a = 1 + (rings - 2) * segments + j
        b = 1 + (rings - 2) * segments + (j + 1) % segments
        triangles.append([a, last, b])
    return np.array(vertices, float) + centre, np.array(triangles)


def open_bowl():
    """A sphere with its top cap removed: an open mesh with a large hole."""
    vertices, triangles = uv_sphere(rings=12, segments=16)
    keep = ~(vertices[triangles][:, :, 2] > 0.6).any(axis=1)
    return vertices, triangles[keep]


def assert_valid_cage(vertices, triangles, points, margin, vertex_count):
    """Every property of a generated cage, measured independently of the generator."""
    vertices = np.asarray(vertices, float)
    triangles = np.asarray(triangles)
    # Closed and 2-manifold: every directed edge once, and its reverse once.
    directed = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    keys = {tuple(e) for e in directed.tolist()}
    assert len(keys) == len(directed), "an edge is used twice in one direction"
    assert all((b, a) in keys for a, b in keys), "an edge has one triangle only"
    # 2-manifold at the vertices: the triangles around each vertex form one fan.
    for v in range(len(vertices)):
        around = triangles[(triangles == v).any(axis=1)]
        following = {}
        for face in around.tolist():
            k = face.index(v)
            following[face[(k + 1) % 3]] = face[(k + 2) % 3]
        start = next(iter(following))
        walked, current = 1, following[start]
        while current != start:
            current = following[current]
            walked += 1
        assert walked == len(around), f"vertex {v} is pinched"
    # Outward: positive enclosed volume (the orientation is consistent, checked above).
    centre = vertices.mean(axis=0)
    a, b, c = (vertices[triangles[:, k]] - centre for k in range(3))
    assert np.einsum("ij,ij->i", a, np.cross(b, c)).sum() > 0
    # The bind's own validator (closed, oriented, no zero-area triangle).
    prepare_cage(vertices, triangles)
    # No self-intersection: overlapping triangle pairs that share no vertex.
    tree = BVHTree.FromPolygons(vertices.tolist(), triangles.tolist(), all_triangles=True)
    crossing = [(i, j) for i, j in tree.overlap(tree)
                if i != j and not set(triangles[i]) & set(triangles[j])]
    assert not crossing, f"{len(crossing)} triangle pairs cross"
    # Every point inside, at least margin from the surface.
    inside = points_inside(vertices, triangles, points)
    assert inside.all(), f"{(~inside).sum()} of {len(points)} vertices outside"
    distances = np.array([tree.find_nearest(p)[3] for p in np.asarray(points).tolist()])
    assert distances.min() >= margin * (1 - 1e-9), (distances.min(), margin)
    # About the vertex budget.
    assert 0.5 * vertex_count <= len(vertices) <= 1.25 * vertex_count, len(vertices)
    return distances


@pytest.fixture(scope="module")
def sphere_cage():
    points, triangles = uv_sphere()
    return generate_cage(points, triangles, vertex_count=40, margin=0.05, resolution=16)


def test_sphere_cage_has_every_property(sphere_cage):
    points, triangles = uv_sphere()
    result = sphere_cage
    distances = assert_valid_cage(result.vertices, result.triangles, points, 0.05, 40)
    assert result.margin == 0.05
    # Tight: the cage stays near the sphere (not a loose box around it).
    assert distances.max() < 0.35


def test_default_margin_is_half_a_percent_of_the_diagonal():
    points, triangles = uv_sphere()
    result = generate_cage(points, triangles, vertex_count=40, resolution=16)
    diagonal = np.linalg.norm(np.ptp(points, axis=0))
    assert result.margin == pytest.approx(0.005 * diagonal)
    assert_valid_cage(result.vertices, result.triangles, points, result.margin, 40)


def test_open_mesh_loose_parts_and_non_manifold_edges():
    bowl_vertices, bowl_triangles = open_bowl()
    ball_vertices, ball_triangles = uv_sphere(radius=0.4, rings=6, segments=8, centre=(2.5, 0, 0))
    # Three triangles on one edge (a non-manifold fin) and a loose vertex far out.
    fin = np.array([[0, 0, -1.6], [0.5, 0, -1.6], [0.2, 0.5, -1.9], [0.2, -0.5, -1.9],
                    [0.2, 0.0, -1.3]])
    fin_triangles = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    loose = np.array([[1.2, 1.2, 1.2]])
    points = np.concatenate([bowl_vertices, ball_vertices, fin, loose])
    triangles = np.concatenate([bowl_triangles, ball_triangles + len(bowl_vertices),
                                fin_triangles + len(bowl_vertices) + len(ball_vertices)])
    result = generate_cage(points, triangles, vertex_count=80, margin=0.04, resolution=24)
    assert_valid_cage(result.vertices, result.triangles, points, 0.04, 80)


def test_thin_parts_closer_than_the_margin_stay_inside():
    # Two parallel plates 0.02 apart, the margin 0.1: the cage may not pass between them.
    plate = np.array([[x, y, 0.0] for x in np.linspace(-1, 1, 9) for y in np.linspace(-1, 1, 9)])
    points = np.concatenate([plate, plate + [0, 0, 0.02]])
    result = generate_cage(points, vertex_count=40, margin=0.1, resolution=16)
    assert_valid_cage(result.vertices, result.triangles, points, 0.1, 40)


@pytest.mark.parametrize("axis", ["X", "Z"])
def test_symmetry_is_exact(axis):
    points, triangles = open_bowl()
    # Off-centre and unsymmetric: the mirror image is enclosed too.
    points = points + [0.3, -0.2, 0.1]
    result = generate_cage(points, triangles, vertex_count=60, margin=0.05, symmetry=axis,
                           resolution=16)
    k = "XYZ".index(axis)
    mirrored = result.vertices.copy()
    mirrored[:, k] = -mirrored[:, k]
    position = {tuple(v): i for i, v in enumerate(result.vertices.tolist())}
    assert all(tuple(v) in position for v in mirrored.tolist()), "a vertex has no exact mirror"
    mirror_of = np.array([position[tuple(v)] for v in mirrored.tolist()])
    faces = {tuple(sorted(f)) for f in result.triangles.tolist()}
    assert all(tuple(sorted(mirror_of[f])) in faces for f in result.triangles.tolist())
    both = np.concatenate([points, points * np.where(np.arange(3) == k, -1, 1)])
    assert_valid_cage(result.vertices, result.triangles, both, 0.05, 60)


@pytest.mark.parametrize("unit", [1e-3, 1e3])
def test_unit_sizes(unit, sphere_cage):
    points, triangles = uv_sphere()
    reference = sphere_cage
    scaled = generate_cage(points * unit, triangles, vertex_count=40, margin=0.05 * unit,
                           resolution=16)
    assert_valid_cage(scaled.vertices, scaled.triangles, points * unit, 0.05 * unit, 40)
    # The same cage, to scale.
    assert np.array_equal(scaled.triangles, reference.triangles)
    np.testing.assert_allclose(scaled.vertices / unit, reference.vertices, atol=1e-6)


def test_deterministic(sphere_cage):
    points, triangles = uv_sphere()
    first = sphere_cage
    second = generate_cage(points, triangles, vertex_count=40, margin=0.05, resolution=16)
    assert np.array_equal(first.vertices, second.vertices)
    assert np.array_equal(first.triangles, second.triangles)


def test_unmeetable_request_fails_with_one_line():
    # Two balls far apart cannot be enclosed by one 5-vertex cage: each needs a shell.
    a, ta = uv_sphere(radius=0.3)
    b, tb = uv_sphere(radius=0.3, centre=(3, 0, 0))
    points = np.concatenate([a, b])
    with pytest.raises(CageGenerationError) as failure:
        generate_cage(points, np.concatenate([ta, tb + len(a)]), vertex_count=5, margin=0.05,
                      resolution=16)
    message = str(failure.value)
    assert "\n" not in message
    assert "fewest reached was" in message and "5 vertices" in message


def test_bad_input_is_refused():
    with pytest.raises(CageGenerationError, match="NaN"):
        generate_cage(np.array([[0, 0, 0], [1, np.nan, 0], [0, 1, 1]]))
    with pytest.raises(CageGenerationError, match="margin"):
        generate_cage(uv_sphere()[0], margin=-1.0)


def test_cancel_raises_and_returns_nothing():
    points, triangles = uv_sphere()
    stages = []

    def progress(fraction, stage):
        stages.append((fraction, stage))
        return stage != "decimate"

    with pytest.raises(ComputationCancelled):
        generate_cage(points, triangles, vertex_count=40, resolution=16, progress=progress)
    assert stages[-1][1] == "decimate"
    fractions = [f for f, _ in stages]
    assert fractions == sorted(fractions) and 0 < fractions[-1] < 1
