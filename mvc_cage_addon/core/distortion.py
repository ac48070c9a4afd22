# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Distortion maps of a cage deformation f(x) = sum_i lambda_i(x) p_i at points (numpy only).

stretch: the ratio of the largest to the smallest singular value of J f (1 for a similarity);
volume: det J f (1 where volume is kept, <= 0 where the deformation inverts); hessian: the
Frobenius norm of H f (0 where the deformation is affine).  Points on the cage surface have no
derivatives: 0 there, flagged in on_surface.  The points and cage may be in a space that is
not the one distances are seen in (an object's local space under a non-uniform scale): pass
linear, the 3x3 matrix A from that space to the seen one, and the maps are of
A f(A^-1 y), J = A J_local A^-1, so a rigid motion in the seen space measures stretch 1.
color_map turns a map into RGBA for display.

    >>> import numpy as np
    >>> from mvc_cage_addon.core.distortion import distortion
    >>> cube = np.array([[x, y, z] for x in (0., 1) for y in (0., 1) for z in (0., 1)])
    >>> quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    >>> triangles = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    >>> stretch, volume, hessian, surface = distortion(cube, triangles, 2 * cube,
    ...                                                 np.array([[0.5, 0.5, 0.5]]))
    >>> stretch.round(9).tolist(), volume.round(9).tolist(), hessian.round(9).tolist()
    ([1.0], [8.0], [0.0])
"""

import numpy as np

from .errors import ComputationCancelled
from .mvc import mean_value_coordinates

# Points per order-2 evaluation: about 2,300 bytes of temporaries per (point, triangle) pair and
# 96 bytes per (point, cage vertex) of outputs, so 1024 points stay near 30 MB for V = 200.
CHUNK = 1024
# Points per chunk from cached gradients: a float64 copy of their (c,V,3) gradients, 24 V bytes
# a point (10 MB for V = 110).
CACHED_CHUNK = 4096


def _to_seen_space(jacobians: np.ndarray, linear: np.ndarray | None) -> np.ndarray:
    """Jacobians (n,3,3) of f in the points' space as those of A f(A^-1 y): A J A^-1."""
    if linear is None:
        return jacobians
    return np.asarray(linear, dtype=np.float64) @ jacobians @ np.linalg.inv(linear)


def _stretch_volume(jacobians: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """stretch, volume (n,) of Jacobians (n,3,3)."""
    values = np.linalg.svd(jacobians, compute_uv=False)
    return values[:, 0] / np.maximum(values[:, 2], 1e-300), np.linalg.det(jacobians)


def distortion(rest_cage: np.ndarray, triangles: np.ndarray, cage: np.ndarray,
               points: np.ndarray, chunk: int = CHUNK, progress=None,
               linear: np.ndarray | None = None) -> tuple:
    """(stretch, volume, hessian, on_surface) (N,) for points (N,3) in the rest cage's space,
    the cage moved from rest_cage (V,3) to cage (V,3), measured after the 3x3 linear map
    (module docstring; None: in the points' space).  progress(done, total) may return False
    to cancel (ComputationCancelled)."""
    n = len(points)
    inverse = None if linear is None else np.linalg.inv(linear)
    stretch, volume, hessian = np.zeros(n), np.zeros(n), np.zeros(n)
    surface = np.zeros(n, dtype=bool)
    for start in range(0, n, chunk):
        piece = slice(start, min(start + chunk, n))
        mvc = mean_value_coordinates(rest_cage, triangles, points[piece], order=2)
        ok = ~mvc.on_surface
        jacobian = _to_seen_space(np.einsum("vc,nva->nca", cage, mvc.gradients[ok]), linear)
        s, v = np.zeros((2, piece.stop - piece.start))
        s[ok], v[ok] = _stretch_volume(jacobian)
        stretch[piece], volume[piece] = s, v
        h = np.zeros_like(s)
        second = np.einsum("vc,nvab->ncab", cage, mvc.hessians[ok])
        if linear is not None:  # H of A f(A^-1 y): A on the value, A^-1 on both derivatives
            second = np.einsum("cd,ndef,ea,fb->ncab", linear, second, inverse, inverse)
        h[ok] = np.sqrt((second ** 2).sum(axis=(1, 2, 3)))
        hessian[piece] = h
        surface[piece] = mvc.on_surface
        if progress is not None and progress(piece.stop, n) is False:
            raise ComputationCancelled("distortion maps cancelled")
    return stretch, volume, hessian, surface


def distortion_from_gradients(gradients: np.ndarray, cage: np.ndarray,
                              chunk: int = CACHED_CHUNK,
                              linear: np.ndarray | None = None) -> tuple:
    """(stretch, volume, on_surface) (N,) from cached gradients (N,V,3) float32 (rows of zeros
    for vertices on the cage surface) and the cage (V,3) in the same space, measured after the
    3x3 linear map (module docstring; None: in that space)."""
    n = len(gradients)
    stretch, volume = np.zeros(n), np.zeros(n)
    surface = np.zeros(n, dtype=bool)
    for start in range(0, n, chunk):
        piece = slice(start, min(start + chunk, n))
        jacobian = np.einsum("vc,nva->nca", cage, gradients[piece].astype(np.float64))
        surface[piece] = ~jacobian.any(axis=(1, 2))
        stretch[piece], volume[piece] = _stretch_volume(_to_seen_space(jacobian, linear))
    stretch[surface] = volume[surface] = 0.0
    return stretch, volume, surface


# Blue (low) - white - red (high), at t = 0, 0.5, 1.
_RAMP = np.array([[0.05, 0.15, 0.85], [1.0, 1.0, 1.0], [0.85, 0.05, 0.05]])


def color_map(kind: str, values: np.ndarray, size: float = 1.0) -> np.ndarray:
    """(n,4) float32 RGBA for a map's values (n,): "STRETCH" 1 white to 3 red; "VOLUME"
    log2(det) from -1 (blue, half the volume) through 0 (white) to 1 (red, double), inverted
    (det <= 0) black; "HESSIAN" ||H f|| times the cage size from 0 (white) to 4 (red)."""
    values = np.asarray(values, dtype=np.float64)
    if kind == "STRETCH":
        t = 0.5 + 0.25 * (values - 1.0)
    elif kind == "VOLUME":
        with np.errstate(divide="ignore", invalid="ignore"):
            t = 0.5 + 0.5 * np.log2(np.where(values > 0, values, 1.0))
    elif kind == "HESSIAN":
        t = 0.5 + values * size / 8.0
    else:
        raise ValueError(f"unknown colour map {kind!r}")
    t = np.clip(t, 0.0, 1.0)
    low = t < 0.5
    u = np.where(low, 2 * t, 2 * t - 1)[:, None]
    rgb = np.where(low[:, None], (1 - u) * _RAMP[0] + u * _RAMP[1],
                   (1 - u) * _RAMP[1] + u * _RAMP[2])
    if kind == "VOLUME":
        rgb[values <= 0] = 0.0
    return np.column_stack([rgb, np.ones(len(values))]).astype(np.float32)
