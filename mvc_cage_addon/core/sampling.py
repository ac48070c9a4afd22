# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Sample points inside a rest cage, away from its surface, where rigidify measures energies.

    >>> import numpy as np
    >>> from mvc_cage_addon.core.sampling import sample_interior
    >>> cube = np.array([[x, y, z] for x in (0., 1) for y in (0., 1) for z in (0., 1)])
    >>> quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    >>> triangles = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    >>> samples, warning = sample_interior(cube, triangles, count=100)
    >>> samples.shape, warning, bool((samples > 0).all() and (samples < 1).all())
    ((100, 3), '', True)
"""

from __future__ import annotations

import numpy as np

from .cage import cached_cage
from .errors import RigidifyError
from .geometry import closest_point_on_triangle
from .inside import points_inside

#: Default sample margin from the cage surface, in cage sizes (cage_size).  The Hessians grow like
#: 1/distance near the surface; at 1% the Ju armadillo and horse cages keep most of their volume.
DEFAULT_MARGIN = 0.01

#: Candidate points per round of sampling at most (memory: a few arrays of this many points).
MAX_CANDIDATES = 400_000
# Rounds of refinement before giving up on count.
_SAMPLING_ROUNDS = 4


def cage_size(topology) -> float:
    """L of a prepared cage: twice the largest distance of a vertex from the vertex mean.
    Invariant under rigid motions and linear in scale, so energies and weights are too."""
    return 2.0 * float(topology.radius)


def _far_from_surface(vertices: np.ndarray, triangles: np.ndarray, points: np.ndarray,
                      margin: float) -> np.ndarray:
    """(N,) bool, points at least margin from every triangle.  Bounding spheres of the
    triangles rule out most pairs; the exact distance runs on the rest."""
    corners = vertices[triangles]
    centres = corners.mean(axis=1)
    radii = np.sqrt(((corners - centres[:, None]) ** 2).sum(axis=2)).max(axis=1)
    far = np.ones(len(points), dtype=bool)
    chunk = max(1, 2_000_000 // len(triangles))
    for start in range(0, len(points), chunk):
        x = points[start:start + chunk]
        d2 = ((x * x).sum(1)[:, None] + (centres * centres).sum(1)[None]
              - 2 * x @ centres.T)
        near = np.sqrt(np.maximum(d2, 0)) - radii[None] < margin
        rows, faces = np.nonzero(near)
        if len(rows):
            t = corners[faces]
            dist, _ = closest_point_on_triangle(x[rows], t[:, 0], t[:, 1], t[:, 2])
            close = np.zeros(len(x), dtype=bool)
            close[rows[dist < margin]] = True
            far[start:start + chunk] = ~close
    return far


def sample_interior(vertices, triangles, count: int = 2000, margin: float | None = None,
                    seed: int = 0) -> tuple[np.ndarray, str]:
    """About count points spread through the closed cage, at least margin from its surface.

    vertices : (V,3); triangles : (F,3); margin : absolute length (default DEFAULT_MARGIN times
    cage_size).  A jittered grid (one seeded random point per cell) over the
    bounding box, filtered by an inside test and the margin, refined until count points pass;
    then count of them chosen at random.  Returns samples (S,3) float64, S <= count, and a
    warning ('' if S == count).  Raises RigidifyError when no point can be placed.
    """
    topology = cached_cage(vertices, triangles)
    vertices, triangles = topology.vertices, topology.triangles
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    extent = np.maximum(high - low, 1e-12 * topology.diagonal)
    if margin is None:
        margin = DEFAULT_MARGIN * cage_size(topology)
    rng = np.random.default_rng(seed)
    volume = abs(topology.diagnostics.signed_volume)
    # A ball inside the cage has at most its volume: no point is farther from the surface.
    if margin >= (3 * volume / (4 * np.pi)) ** (1 / 3):
        raise RigidifyError(
            f"no sample point can lie inside the cage at least {margin:.3g} from its surface: "
            "the cage is too thin for the margin (pass a smaller margin, or samples)")
    # The share of the bounding box farther than margin inside, as if the cage were a ball of
    # radius 3 volume / area (exact for a ball, right to first order for a slab): most cages
    # need one round.
    radius = 3 * volume / topology.areas.sum()
    inner = volume * max(1 - margin / radius, 0.0) ** 3
    fraction = min(max(inner / np.prod(extent), 1e-4), 1.0) / 1.1
    found = np.zeros((0, 3))
    for _ in range(_SAMPLING_ROUNDS):
        cells = int(min(MAX_CANDIDATES, 1.3 * count / fraction))
        step = (np.prod(extent) / cells) ** (1 / 3)
        shape = np.maximum(np.ceil(extent / step).astype(int), 1)
        grid = np.indices(shape).reshape(3, -1).T
        candidates = low + (grid + rng.random(grid.shape)) * (extent / shape)
        keep = points_inside(vertices, triangles, candidates)
        kept = candidates[keep]
        kept = kept[_far_from_surface(vertices, triangles, kept, margin)]
        if len(kept) > len(found):
            found = kept
        if len(found) >= count or cells >= MAX_CANDIDATES:
            break
        fraction = max(len(kept) / len(candidates), 1e-4) / 1.2
    if len(found) == 0:
        raise RigidifyError(
            f"no sample point lies inside the cage at least {margin:.3g} from its surface: the "
            "cage is too thin for the margin (pass a smaller margin, or samples)")
    warning = ""
    if len(found) > count:
        found = found[np.sort(rng.choice(len(found), count, replace=False))]
    elif len(found) < count:
        warning = (f"only {len(found)} of {count} samples fit inside the cage at least "
                   f"{margin:.3g} from its surface")
    return found, warning
