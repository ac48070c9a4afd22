# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Vectorised point-triangle closest points (Ericson, Real-Time Collision Detection, 5.1.5).

Example (a point above the unit right triangle in z = 0, and one beyond its hypotenuse):

    >>> import numpy as np
    >>> from mvc_cage_addon.core.geometry import closest_point_on_triangle
    >>> a, b, c = np.zeros((2, 3)), np.array([[1., 0, 0]] * 2), np.array([[0., 1, 0]] * 2)
    >>> dist, bary = closest_point_on_triangle(np.array([[0.2, 0.2, 1.0], [1., 1, 0]]), a, b, c)
    >>> np.round(dist, 12).tolist(), np.round(bary, 12).tolist()
    ([1.0, 0.707106781187], [[0.6, 0.2, 0.2], [0.0, 0.5, 0.5]])
"""

import numpy as np


def closest_point_on_triangle(
    points: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distances and barycentric coordinates of the closest points on triangles.

    points, a, b, c : (K,3) float, one triangle (a, b, c) per point.
    Returns dist : (K,) float64 and bary : (K,3) float64 (closest = bary @ [a, b, c], rows sum
    to 1).
    """
    ab = b - a
    ac = c - a
    ap = points - a
    bp = points - b
    cp = points - c
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2

    k = len(points)
    bary = np.empty((k, 3))
    with np.errstate(divide="ignore", invalid="ignore"):
        denominator = va + vb + vc
        v_face = vb / denominator
        w_face = vc / denominator
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        u_face = 1.0 - v_face - w_face  # inf - inf where a region below applies instead
    regions = [
        (d1 <= 0) & (d2 <= 0),  # vertex a
        (d3 >= 0) & (d4 <= d3),  # vertex b
        (d6 >= 0) & (d5 <= d6),  # vertex c
        (vc <= 0) & (d1 >= 0) & (d3 <= 0),  # edge ab
        (vb <= 0) & (d2 >= 0) & (d6 <= 0),  # edge ac
        (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0),  # edge bc
    ]
    zero = np.zeros(k)
    one = np.ones(k)
    choices_u = [one, zero, zero, 1 - t_ab, 1 - t_ac, zero]
    choices_v = [zero, one, zero, t_ab, zero, 1 - t_bc]
    choices_w = [zero, zero, one, zero, t_ac, t_bc]
    bary[:, 1] = np.select(regions, choices_v, default=v_face)
    bary[:, 2] = np.select(regions, choices_w, default=w_face)
    bary[:, 0] = np.select(regions, choices_u, default=u_face)
    closest = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c
    dist = np.linalg.norm(points - closest, axis=1)
    return dist, bary
