# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The rotations closest to 3x3 matrices (the local step of as-rigid-as-possible).

    >>> import numpy as np
    >>> from mvc_cage_addon.core.rotations import closest_rotations
    >>> scaled_turn = np.array([[[0., -2, 0], [2, 0, 0], [0, 0, 2]]])
    >>> closest_rotations(scaled_turn).round(12).tolist()
    [[[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]]
"""

import numpy as np


def _svd_rotations(matrices: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(matrices)
    flip = np.linalg.det(u @ vt) < 0
    u[flip, :, 2] *= -1
    return u @ vt


# Index tables of the 3x3 cofactors: C[i, j] = x[i1, j1] x[i2, j2] - x[i1, j2] x[i2, j1].
_NEXT = np.array([1, 2, 0])
_AFTER = np.array([2, 0, 1])
_I1, _J1 = np.meshgrid(_NEXT, _NEXT, indexing="ij")
_I2, _J2 = np.meshgrid(_AFTER, _AFTER, indexing="ij")


def _cofactors(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cofactor matrices and determinants of matrices stored component-major, x (3,3,S)."""
    c = x[_I1, _J1] * x[_I2, _J2] - x[_I1, _J2] * x[_I2, _J1]
    return c, (x[0] * c[0]).sum(axis=0)


def closest_rotations(jacobians: np.ndarray) -> np.ndarray:
    """(S,3,3) rotations (det +1) closest in Frobenius norm to the (S,3,3) matrices.

    Matrices with a clearly positive determinant take the scaled Newton iteration for the polar
    factor, X <- (g X + X^-t / g) / 2 with g = |det X|^(-1/3) (Higham), about six steps of a few
    vector operations instead of one LAPACK call per matrix (5-10x faster at S = 2000); the
    others (the closest rotation is then not the polar factor), near-singular ones and any that
    do not converge take the SVD.
    """
    jacobians = np.asarray(jacobians, dtype=np.float64)
    rotations = np.empty_like(jacobians)
    x = np.ascontiguousarray(jacobians.transpose(1, 2, 0))  # (3,3,S): whole-array operations
    cofactor, det = _cofactors(x)
    scale = np.sqrt((x**2).sum(axis=(0, 1)) / 3)
    newton = det > 1e-6 * scale**3
    x, cofactor, det = x[:, :, newton], cofactor[:, :, newton], det[newton]
    converged = np.zeros(x.shape[2], dtype=bool)
    for _ in range(30):
        gamma = np.abs(det) ** (-1 / 3)
        step = 0.5 * (gamma * x + cofactor / (gamma * det))
        converged = np.abs(step - x).max(axis=(0, 1)) <= 1e-14
        x = step
        if converged.all():
            break
        cofactor, det = _cofactors(x)
    rotations[newton] = x.transpose(2, 0, 1)
    fallback = ~newton
    fallback[np.flatnonzero(newton)[~converged]] = True
    if fallback.any():
        rotations[fallback] = _svd_rotations(jacobians[fallback])
    return rotations
