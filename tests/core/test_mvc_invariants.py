# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Identities MVC satisfy exactly, checked to round-off at interior and exterior points."""

import numpy as np
import pytest

from mvc_cage_addon.core.mvc import mean_value_coordinates

from cages import character, icosphere, l_shape, tiny_top_frustum
from conftest import cage_params
from points import far_outside, interior_points, winding_number

# Round-off bounds relative to max |value| at a point (float64 reaches 1e-13 .. 1e-10, errata).
WEIGHT_TOLERANCE = 1e-11
GRADIENT_TOLERANCE = 1e-8
HESSIAN_TOLERANCE = 1e-7

IDENTITY_CAGES = ("cube", "l_shape", "jittered_sphere", "character", "horse", "armadillo")
# The frustum's top triangles are 1/15000 of its diagonal, beyond both scalar paths' size ratios
# (tolerances.SCALAR_WEIGHT_SIZE_RATIO, SCALAR_GRADIENT_SIZE_RATIO): the vector formulas serve it.
SCALAR_CAGES = IDENTITY_CAGES + ("tiny_top_frustum",)
# Of the other cages' test points, at least this fraction must be served by the scalar path
# (the others are near a vertex or an edge's line, or outside the cage).
SCALAR_SHARE = 0.5


def check_scalar_rows(served, make_cage):
    """The rows the comparison covers were served by the scalar path (none on the frustum)."""
    if make_cage is tiny_top_frustum:
        assert not served.any(), "the frustum's tiny triangles must take the vector formulas"
    else:
        assert served.mean() >= SCALAR_SHARE, f"scalar path served {served.mean():.0%} only"


def sample_points(vertices, triangles, rng):
    size = np.linalg.norm(np.ptp(vertices, axis=0))
    exterior = far_outside(vertices, 10, rng, factor=0.8)
    exterior = exterior[np.linalg.norm(exterior - vertices.mean(0), axis=1) > 0.3 * size]
    return np.vstack([interior_points(vertices, triangles, 40, rng), exterior])


def relative(error, scale):
    return np.max(np.abs(error)) / np.max(np.abs(scale))


@pytest.mark.parametrize("make_cage", cage_params(*IDENTITY_CAGES))
def test_reproduction_identities(make_cage, rng):
    vertices, triangles = make_cage()
    points = sample_points(vertices, triangles, rng)
    c = mean_value_coordinates(vertices, triangles, points, order=2)
    assert not c.on_surface.any()
    for n in range(len(points)):
        lam, grad, hess = c.weights[n], c.gradients[n], c.hessians[n]
        assert relative(lam.sum() - 1, lam) < WEIGHT_TOLERANCE
        assert relative(lam @ vertices - points[n], vertices) < WEIGHT_TOLERANCE
        assert relative(grad.sum(axis=0), grad) < GRADIENT_TOLERANCE
        assert relative(vertices.T @ grad - np.eye(3), grad * np.abs(vertices).max()) \
            < GRADIENT_TOLERANCE
        assert relative(hess.sum(axis=0), hess) < HESSIAN_TOLERANCE
        assert relative(np.einsum("vc,vab->cab", vertices, hess),
                        hess * np.abs(vertices).max()) < HESSIAN_TOLERANCE
        assert relative(hess - hess.transpose(0, 2, 1), hess) < HESSIAN_TOLERANCE


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@pytest.mark.parametrize("make_cage", cage_params("l_shape", "jittered_sphere"))
def test_similarity_invariance(make_cage, rng):
    vertices, triangles = make_cage()
    points = sample_points(vertices, triangles, rng)
    base = mean_value_coordinates(vertices, triangles, points, order=2)
    rotation, scale, shift = random_rotation(rng), 2.5, np.array([10.0, -3.0, 7.0])
    moved = mean_value_coordinates(scale * vertices @ rotation.T + shift, triangles,
                                   scale * points @ rotation.T + shift, order=2)
    np.testing.assert_allclose(moved.weights, base.weights, atol=1e-11 * np.abs(base.weights).max())
    # Gradients transform as R grad / s, Hessians as R H R^t / s^2.
    expected_grad = base.gradients @ rotation.T / scale
    np.testing.assert_allclose(moved.gradients, expected_grad,
                               atol=1e-8 * np.abs(expected_grad).max())
    expected_hess = np.einsum("ia,nvab,jb->nvij", rotation, base.hessians, rotation) / scale**2
    np.testing.assert_allclose(moved.hessians, expected_hess,
                               atol=1e-7 * np.abs(expected_hess).max())


def test_renumbering_and_inward_orientation(rng):
    vertices, triangles = character()
    points = sample_points(vertices, triangles, rng)
    base = mean_value_coordinates(vertices, triangles, points, order=2)
    permutation = rng.permutation(len(vertices))
    inverse = np.argsort(permutation)
    # New vertex k is old vertex permutation[k]; triangles shuffled and rotated in their corners.
    renumbered = inverse[triangles][rng.permutation(len(triangles))]
    renumbered = np.roll(renumbered, 1, axis=1)
    moved = mean_value_coordinates(vertices[permutation], renumbered, points, order=2)
    np.testing.assert_allclose(moved.weights, base.weights[:, permutation], atol=1e-12)
    np.testing.assert_allclose(moved.gradients, base.gradients[:, permutation], atol=1e-9)
    np.testing.assert_allclose(moved.hessians, base.hessians[:, permutation],
                               atol=1e-8 * np.abs(base.hessians).max())
    inward = mean_value_coordinates(vertices, triangles[:, ::-1], points, order=2)
    np.testing.assert_allclose(inward.weights, base.weights, atol=1e-12)
    np.testing.assert_allclose(inward.hessians, base.hessians,
                               atol=1e-9 * np.abs(base.hessians).max())


@pytest.mark.parametrize("order", [1, 2])  # order 1: the scalar path's raw sums
def test_unnormalised_weights_give_the_coordinates(order, rng):
    vertices, triangles = l_shape()
    points = sample_points(vertices, triangles, rng)
    c = mean_value_coordinates(vertices, triangles, points, order=order, unnormalised=True)
    total = c.raw_weights.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(c.raw_weights / total, c.weights, atol=1e-13)
    grad_total = c.raw_gradients.sum(axis=1, keepdims=True)
    expected = (c.raw_gradients - c.weights[..., None] * grad_total) / total[..., None]
    np.testing.assert_allclose(c.gradients, expected, atol=1e-10 * np.abs(expected).max())
    reference = mean_value_coordinates(vertices, triangles, points, order=2, unnormalised=True)
    scale = np.abs(reference.raw_gradients).max()
    np.testing.assert_allclose(c.raw_gradients, reference.raw_gradients, atol=1e-10 * scale)



def test_unnormalised_weights_follow_the_integral_convention():
    # W = integral of 1/|p - x| over the unit sphere: 4 pi / R at the centre of a sphere of radius
    # R (Ju et al.'s pseudo-code would give twice that).  A flat-faced icosphere is slightly inside
    # its sphere, so W is slightly larger: within 1% at 1280 triangles.
    vertices, triangles = icosphere(3)
    c = mean_value_coordinates(2.0 * vertices, triangles, np.zeros((1, 3)), order=0,
                               unnormalised=True)
    total = c.raw_weights.sum()
    assert 4 * np.pi / 2.0 < total < 1.01 * 4 * np.pi / 2.0


@pytest.mark.parametrize("make_cage", cage_params(*SCALAR_CAGES))
def test_scalar_order_zero_path_matches_the_vector_path(make_cage, rng, scalar_rows):
    # Order 0 uses dot-product identities for points away from vertices, edges and the outside;
    # order 2 computes the same weights from the vector formulas.  The frustum (top triangles
    # 1/15000 of the diagonal, beyond tolerances.SCALAR_WEIGHT_SIZE_RATIO) takes them too.
    vertices, triangles = make_cage()
    points = np.vstack([interior_points(vertices, triangles, 300, rng),
                        rng.uniform(vertices.min(0), vertices.max(0), (300, 3))])
    if make_cage is tiny_top_frustum:
        points = rng.uniform([-0.5, -0.5, 0.05], [0.5, 0.5, 0.5], (300, 3))
    scalar = mean_value_coordinates(vertices, triangles, points, order=0)
    vector = mean_value_coordinates(vertices, triangles, points, order=2)
    check_scalar_rows(scalar_rows(0, len(points)), make_cage)
    error = np.abs(scalar.weights - vector.weights).max(axis=1) / np.abs(vector.weights).max(1)
    assert error.max() < 1e-11
    np.testing.assert_array_equal(scalar.inside, vector.inside)


@pytest.mark.parametrize("make_cage", cage_params(*SCALAR_CAGES))
def test_scalar_order_one_path_matches_the_vector_path(make_cage, rng, scalar_rows):
    # Order 1 uses the dot-product path with gradients in each triangle's u_k basis; order 2
    # computes the same gradients from the vector formulas (eq1 with its own series switch).
    # The frustum's top triangles are 1/15000 of its diagonal: order 1 takes the vector
    # formulas for it (tolerances.SCALAR_GRADIENT_SIZE_RATIO), and must still agree.
    vertices, triangles = make_cage()
    low, high = vertices.min(0), vertices.max(0)
    points = np.vstack([interior_points(vertices, triangles, 200, rng),
                        rng.uniform(low, high, (200, 3))])
    if make_cage is tiny_top_frustum:  # the lower half, where the top's edges look tiny
        points = rng.uniform([-0.5, -0.5, 0.05], [0.5, 0.5, 0.5], (200, 3))
    first = mean_value_coordinates(vertices, triangles, points, order=1)
    second = mean_value_coordinates(vertices, triangles, points, order=2)
    check_scalar_rows(scalar_rows(1, len(points)), make_cage)
    for name, tolerance in (("weights", WEIGHT_TOLERANCE), ("gradients", GRADIENT_TOLERANCE)):
        a, b = getattr(first, name), getattr(second, name)
        scale = np.abs(b).max(axis=tuple(range(1, b.ndim)))
        error = np.abs(a - b).max(axis=tuple(range(1, b.ndim))) / scale
        assert error.max() < tolerance, (name, error.max())
    np.testing.assert_array_equal(first.inside, second.inside)


@pytest.mark.parametrize("inward", [False, True])
def test_inside_flag_matches_the_winding_number(inward, rng):
    vertices, triangles = character()
    triangles = triangles[:, ::-1] if inward else triangles
    points = rng.uniform(vertices.min(0) - 0.5, vertices.max(0) + 0.5, (500, 3))
    c = mean_value_coordinates(vertices, triangles, points, order=0)
    winding = winding_number(vertices, triangles, points)
    expected = winding > 0.5 if not inward else winding < -0.5
    np.testing.assert_array_equal(c.inside, expected)
    assert 50 < c.inside.sum() < 450
