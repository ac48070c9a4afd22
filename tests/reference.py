# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Independent high-precision MVC (eq. 10 in mpmath) and finite-difference derivatives."""

import mpmath
import numpy as np

DIGITS = 60
# Finite-difference step relative to min(cage size, distance to the cage): truncation ~STEP^2
# = 1e-24,
# round-off 10^-DIGITS / STEP^2 = 1e-36, with 17 digits to spare for the cancellation of eq. 10
# at points on a support plane.
STEP = mpmath.mpf("1e-12")


def _sub(p, q):
    return [p[0] - q[0], p[1] - q[1], p[2] - q[2]]


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _triangle_weights(p, eta):
    u = [_sub(pk, eta) for pk in p]
    normals = [_cross(u[(j + 1) % 3], u[(j + 2) % 3]) for j in range(3)]
    m = [mpmath.mpf(0)] * 3
    for j in range(3):
        size = mpmath.sqrt(_dot(normals[j], normals[j]))
        if size == 0:
            continue
        theta = mpmath.atan2(size, _dot(u[(j + 1) % 3], u[(j + 2) % 3]))
        m = [m[k] + theta / 2 * normals[j][k] / size for k in range(3)]
    det = _dot(u[0], normals[0])
    if abs(det) < mpmath.mpf(10) ** (-DIGITS + 10):
        return None, det
    return [_dot(normals[j], m) / det for j in range(3)], det


def raw_weights(vertices, triangles, eta):
    """Unnormalised weights (note's convention) at one point, as mpf list of length V."""
    w = [mpmath.mpf(0)] * len(vertices)
    for tri in triangles:
        p = [vertices[i] for i in tri]
        contribution, det = _triangle_weights(p, eta)
        if contribution is None:
            # Exactly on the support plane: the function is analytic there, average both sides.
            n = _cross(_sub(p[1], p[0]), _sub(p[2], p[0]))
            size = mpmath.sqrt(_dot(n, n))
            delta = mpmath.mpf(10) ** (-DIGITS // 2 + 5) / size
            above, _ = _triangle_weights(p, [eta[k] + delta * n[k] for k in range(3)])
            below, _ = _triangle_weights(p, [eta[k] - delta * n[k] for k in range(3)])
            contribution = [(x + y) / 2 for x, y in zip(above, below)]
        for j, i in enumerate(tri):
            w[i] += contribution[j]
    return w


def coordinates(vertices, triangles, eta):
    w = raw_weights(vertices, triangles, eta)
    total = sum(w)
    return [x / total for x in w]


def distance_to_cage(vertices, triangles, point):
    """Distance (float) from a point (3,) to the cage surface."""
    from mvc_cage_addon.core.geometry import closest_point_on_triangle

    k = len(triangles)
    dist, _ = closest_point_on_triangle(np.tile(np.asarray(point, float), (k, 1)),
                                        *(vertices[triangles[:, j]] for j in range(3)))
    return float(dist.min())


def reference(vertices, triangles, point, order=2):
    """lambda (V,), gradient (V,3), Hessian (V,3,3) at one point, by 60-digit finite differences.

    vertices : (V,3) float; triangles : (F,3) int; point : (3,) float.
    """
    vertices = np.asarray(vertices, float)
    scale = min(float(np.ptp(vertices, axis=0).max()), distance_to_cage(vertices, triangles, point))
    with mpmath.workdps(DIGITS):
        verts = [[mpmath.mpf(float(x)) for x in v] for v in vertices]
        tris = [tuple(int(i) for i in t) for t in triangles]
        h = STEP * mpmath.mpf(scale)
        x = [mpmath.mpf(float(c)) for c in point]

        def f(offsets):
            eta = [x[k] + h * offsets[k] for k in range(3)]
            return np.array(coordinates(verts, tris, eta), dtype=object)

        f0 = f((0, 0, 0))
        lam = f0.astype(float)
        if order == 0:
            return lam, None, None
        unit = np.eye(3, dtype=int)
        plus = [f(unit[a]) for a in range(3)]
        minus = [f(-unit[a]) for a in range(3)]
        grad = np.stack([(plus[a] - minus[a]) / (2 * h) for a in range(3)], axis=1).astype(float)
        if order == 1:
            return lam, grad, None
        hess = np.empty((len(verts), 3, 3))
        for a in range(3):
            hess[:, a, a] = ((plus[a] - 2 * f0 + minus[a]) / h**2).astype(float)
            for b in range(a + 1, 3):
                pp = f(unit[a] + unit[b])
                pm = f(unit[a] - unit[b])
                mp_ = f(-unit[a] + unit[b])
                mm = f(-unit[a] - unit[b])
                value = ((pp - pm - mp_ + mm) / (4 * h**2)).astype(float)
                hess[:, a, b] = value
                hess[:, b, a] = value
        return lam, grad, hess
