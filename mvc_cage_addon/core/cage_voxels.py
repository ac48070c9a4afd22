# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The voxel stage of cage generation: a watertight solid around sample points, and its
boundary as a closed, 2-manifold, outward triangle mesh (numpy only).

The solid is every voxel whose centre lies within a radius of a sample point (so that each
point's ball of radius ``radius - half voxel diagonal`` is covered), closed morphologically
(holes and gaps narrower than the closing disappear), with every voxel unreachable from outside
added (cavities, the inside of open shells).  Critical configurations (two voxels meeting only
along an edge or at a corner) are filled, so the set is well-composed and its boundary faces
(the cuberille) form a 2-manifold.
"""

from __future__ import annotations

import numpy as np

__all__ = ["VoxelGrid", "occupancy", "closing", "fill_outside", "make_well_composed",
           "boundary_mesh"]

# Points splatted per step: bounds the temporaries of occupancy() to a few tens of MiB.
_POINTS_PER_STEP = 262_144


class VoxelGrid:
    """An axis-aligned grid: voxel (i, j, k) spans origin + spacing * ([i, j, k] + [0, 1])."""

    def __init__(self, origin: np.ndarray, spacing: float, shape: tuple[int, int, int]):
        self.origin = np.asarray(origin, dtype=np.float64)
        self.spacing = float(spacing)
        self.shape = tuple(int(n) for n in shape)


def occupancy(grid: VoxelGrid, points: np.ndarray, radius: float, progress=None) -> np.ndarray:
    """(nx, ny, nz) bool: voxels whose centre is within radius of one of points (N,3)."""
    solid = np.zeros(grid.shape, dtype=bool)
    reach = int(np.ceil(radius / grid.spacing)) + 1
    steps = np.arange(-reach, reach + 1)
    offsets = np.stack(np.meshgrid(steps, steps, steps, indexing="ij"), axis=-1).reshape(-1, 3)
    # Along an axis, a point of a voxel is between |o| - 0.5 and |o| + 0.5 voxels from the
    # centre of the voxel o further: offsets no point reaches are dropped, and those every point
    # reaches need no test.
    unit_radius = radius / grid.spacing
    nearest = (np.maximum(np.abs(offsets) - 0.5, 0.0) ** 2).sum(axis=1)
    farthest = ((np.abs(offsets) + 0.5) ** 2).sum(axis=1)
    keep = nearest <= unit_radius ** 2
    offsets, always = offsets[keep], farthest[keep] <= unit_radius ** 2
    shape = np.array(grid.shape)
    flat = solid.reshape(-1)
    for start in range(0, len(points), _POINTS_PER_STEP):
        local = (points[start:start + _POINTS_PER_STEP] - grid.origin) / grid.spacing
        cell = np.floor(local).astype(np.int64)
        fraction = local - cell  # the point within its own voxel, in voxel units
        for offset, certain in zip(offsets, always):
            if certain:
                index = cell + offset
            else:
                # Distance from the point to the centre of voxel cell + offset, in voxel units.
                delta = offset + 0.5 - fraction
                index = cell[(delta * delta).sum(axis=1) <= unit_radius ** 2] + offset
            inside = ((index >= 0) & (index < shape)).all(axis=1)
            index = index[inside]
            flat[(index[:, 0] * shape[1] + index[:, 1]) * shape[2] + index[:, 2]] = True
        if progress is not None:
            progress(min(start + _POINTS_PER_STEP, len(points)), len(points))
    return solid


def _shifted_or(mask: np.ndarray) -> np.ndarray:
    """mask grown by one voxel across faces (6-neighbourhood)."""
    grown = mask.copy()
    for axis in range(3):
        grown[(slice(None),) * axis + (slice(1, None),)] |= mask[(slice(None),) * axis
                                                                 + (slice(None, -1),)]
        grown[(slice(None),) * axis + (slice(None, -1),)] |= mask[(slice(None),) * axis
                                                                  + (slice(1, None),)]
    return grown


def _dilate(mask: np.ndarray, steps: int) -> np.ndarray:
    # Alternating face and full (26) neighbourhoods: a fairly round structuring element.
    for step in range(steps):
        mask = _shifted_or(mask)
        if step % 2:
            for axis in range(3):
                mask = mask | np.roll(mask, 1, axis) | np.roll(mask, -1, axis)
    return mask


def closing(solid: np.ndarray, steps: int, mirror_axis: int | None = None) -> np.ndarray:
    """Morphological closing by about `steps` voxels (dilate, fill, erode), never smaller than
    solid.  mirror_axis: the grid's low side on that axis is a mirror plane (not outside)."""
    if steps <= 0:
        return solid
    pad = [(steps + 1, steps + 1)] * 3
    if mirror_axis is not None:
        pad[mirror_axis] = (0, steps + 1)
    padded = np.pad(solid, pad)
    if mirror_axis is not None:  # mirror the low layers in so the dilation crosses the plane
        padded = np.concatenate([np.flip(padded, mirror_axis), padded], axis=mirror_axis)
    dilated = fill_outside(_dilate(padded, steps))
    eroded = ~_dilate(~dilated, steps)
    if mirror_axis is not None:
        half = padded.shape[mirror_axis] // 2
        eroded = eroded[(slice(None),) * mirror_axis + (slice(half, None),)]
    inner = tuple(slice(p[0], p[0] + n) for p, n in zip(pad, solid.shape))
    return eroded[inner] | solid


def fill_outside(solid: np.ndarray, mirror_axis: int | None = None) -> np.ndarray:
    """solid with every empty voxel not connected (across faces) to the grid's border added.

    mirror_axis : the low border on that axis is a mirror plane, not a way out.  Runs of empty
    voxels are propagated along one axis at a time, so a few sweeps fill a whole grid.
    """
    empty = ~solid
    outside = np.zeros_like(solid)
    for axis in range(3):
        low = (slice(None),) * axis + (0,)
        high = (slice(None),) * axis + (-1,)
        if axis != mirror_axis:
            outside[low] |= empty[low]
        outside[high] |= empty[high]
    while True:
        before = int(outside.sum())
        for axis in range(3):
            outside = _propagate_runs(outside, empty, axis)
        if int(outside.sum()) == before:
            break
    return ~outside


def _propagate_runs(outside: np.ndarray, empty: np.ndarray, axis: int) -> np.ndarray:
    """Mark whole runs (along axis) of empty voxels that contain an outside voxel."""
    e = np.moveaxis(empty, axis, -1)
    o = np.moveaxis(outside, axis, -1)
    length = e.shape[-1]
    lines = e.reshape(-1, length)
    run = np.cumsum(~lines, axis=1)  # a solid voxel starts the next run
    identity = run + (np.arange(len(lines)) * (length + 1))[:, None]
    flagged = np.zeros(len(lines) * (length + 1), dtype=bool)
    flagged[identity[o.reshape(-1, length)]] = True
    result = flagged[identity] & lines
    return np.moveaxis(result.reshape(e.shape), -1, axis)


def make_well_composed(solid: np.ndarray) -> np.ndarray:
    """Add voxels until no 2x2 square holds a diagonal pair alone and no 2x2x2 block holds
    only an antipodal pair (or misses only one): the boundary is then a 2-manifold."""
    solid = np.pad(solid, 1)
    while True:
        changed = False
        for axis in range(3):  # 2x2 squares in the planes across axis
            u, v = [k for k in range(3) if k != axis]

            def corner(du, dv, u=u, v=v):
                index = [slice(None)] * 3
                index[u] = slice(du, solid.shape[u] - 1 + du)
                index[v] = slice(dv, solid.shape[v] - 1 + dv)
                return tuple(index)

            a, b, c, d = (solid[corner(*k)] for k in ((0, 0), (1, 0), (0, 1), (1, 1)))
            critical = (a & d & ~b & ~c) | (b & c & ~a & ~d)
            if critical.any():
                changed = True
                for k in ((0, 0), (1, 0), (0, 1), (1, 1)):
                    solid[corner(*k)] |= critical
        cells = {}
        for dx in (0, 1):
            for dy in (0, 1):
                for dz in (0, 1):
                    cells[dx, dy, dz] = (slice(dx, solid.shape[0] - 1 + dx),
                                         slice(dy, solid.shape[1] - 1 + dy),
                                         slice(dz, solid.shape[2] - 1 + dz))
        values = {k: solid[s] for k, s in cells.items()}
        count = sum(v.astype(np.int8) for v in values.values())
        critical = np.zeros_like(count, dtype=bool)
        for k, value in values.items():
            if k[0] == 0:  # each antipodal pair once
                opposite = values[(1 - k[0], 1 - k[1], 1 - k[2])]
                critical |= (count == 2) & value & opposite
                critical |= (count == 6) & ~value & ~opposite
        if critical.any():
            changed = True
            for s in cells.values():
                solid[s] |= critical
        if not changed:
            return solid[1:-1, 1:-1, 1:-1]


def boundary_mesh(grid: VoxelGrid, solid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The boundary of a well-composed solid: vertices (V,3) at voxel corners, triangles (F,3)
    outward (two per boundary voxel face).  Voxels beyond the grid count as empty."""
    padded = np.pad(solid, 1)
    corner_shape = np.array(padded.shape) + 1
    quads = []
    for axis in range(3):
        u, v = (axis + 1) % 3, (axis + 2) % 3  # u x v = +axis
        low = padded[(slice(None),) * axis + (slice(None, -1),)]
        high = padded[(slice(None),) * axis + (slice(1, None),)]
        for outward, mask in ((True, low & ~high), (False, high & ~low)):
            cells = np.argwhere(mask)  # the face lies at corner plane cells[axis] + 1
            base = cells.copy()
            base[:, axis] += 1
            steps = [(0, 0), (1, 0), (1, 1), (0, 1)]
            if not outward:
                steps = steps[::-1]
            corners = []
            for du, dv in steps:
                corner = base.copy()
                corner[:, u] += du
                corner[:, v] += dv
                corners.append((corner[:, 0] * corner_shape[1] + corner[:, 1]) * corner_shape[2]
                               + corner[:, 2])
            quads.append(np.stack(corners, axis=1))
    quads = np.concatenate(quads) if quads else np.zeros((0, 4), dtype=np.int64)
    used, compact = np.unique(quads, return_inverse=True)
    compact = compact.reshape(-1, 4)
    index = np.stack(np.unravel_index(used, tuple(corner_shape)), axis=1)
    vertices = grid.origin + grid.spacing * (index - 1).astype(np.float64)
    triangles = np.concatenate([compact[:, [0, 1, 2]], compact[:, [0, 2, 3]]])
    return vertices, triangles
