# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Generate a cage around points: closed, 2-manifold, outward, without self-intersection, with
every point inside at least a margin from its surface, about a given vertex count, optionally
mirror-symmetric (numpy only).

The pipeline, in units of the points' bounding box:
1. sample points: the mesh's vertices, plus points on its large triangles, merged into
   representatives on a fine lattice (a representative stands for the points within delta of it,
   so clearing margin + delta around it clears margin around each of them: memory is bounded
   for a million-vertex sculpt);
2. a voxel solid holding every representative's ball of radius margin + delta, closed and
   filled (open meshes, loose parts, holes: cage_voxels), and its boundary faces;
3. enclosing decimation to the vertex budget (cage_decimation): the coarse surface stays outside
   the voxel surface;
4. the check of every representative against the result (inside, and the clearance), with a
   repair that pushes the offending triangles out should round-off have let one through;
5. tightening: each vertex moves inwards along its normal as far as the clearance, the swept
   volume (no representative may cross) and the absence of self-intersections allow.
With a symmetry axis, steps 2-3 build the half at coordinate >= 0 with a cap on the plane; the
cap is dropped and the half mirrored (exact: the mirror negates one coordinate), and step 5
moves mirrored vertices together.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .cage_decimation import HullDecimation
from .cage_tightening import Tightener, vertex_normals
from .cage_voxels import (
    VoxelGrid,
    boundary_mesh,
    closing,
    fill_outside,
    make_well_composed,
    occupancy,
)
from .errors import CageError, ComputationCancelled
from .inside import points_inside
from .triangle_tests import enclosed_volume, intersecting_pairs, surface_distances

__all__ = ["CageGenerationError", "GeneratedCage", "generate_cage", "default_margin",
           "AXES"]

AXES = {"X": 0, "Y": 1, "Z": 2}

#: Default margin as a fraction of the points' bounding-box diagonal.
DEFAULT_MARGIN_FRACTION = 0.005


def default_resolution(vertex_count: int) -> int:
    """Voxels along the longest side for a cage of vertex_count vertices: finer grids only
    cost time when the budget cannot follow their detail."""
    return int(np.clip(round(4.2 * np.sqrt(vertex_count)), 24, 48))
#: A representative stands for the points within this fraction of the margin of it.
_REPRESENTATIVE_FRACTION = 0.2
#: Triangles sampled at a time (their corners take 72 bytes each).
_TRIANGLES_PER_CHUNK = 1 << 18
#: Above this many representatives, their cells grow (a dense sculpt's cost stays bounded).
_MOST_REPRESENTATIVES = 200_000
#: The request fails when the decimation stops above this many times the vertex budget.
_BUDGET_TOLERANCE = 1.25


class CageGenerationError(CageError):
    """The cage asked for cannot be made (one line saying what was reached)."""


@dataclass
class GeneratedCage:
    """A generated cage, in the frame of the points given.

    vertices (V,3) float64, triangles (F,3) int64 outward; margin: the clearance guaranteed
    around every point (absolute); seconds: the time taken; stages: seconds per stage.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    margin: float
    seconds: float
    stages: dict


def default_margin(points: np.ndarray) -> float:
    """The default margin: DEFAULT_MARGIN_FRACTION of the bounding-box diagonal of points."""
    points = np.asarray(points, dtype=np.float64)
    return DEFAULT_MARGIN_FRACTION * float(np.linalg.norm(np.ptp(points, axis=0)))


class _Progress:
    """Stages' fractions mapped to one overall fraction; the callback may return False."""

    WEIGHTS = {"sample": 0.05, "voxels": 0.15, "decimate": 0.5, "check": 0.05, "tighten": 0.25}

    def __init__(self, callback):
        self.callback = callback
        self.done = 0.0
        self.stage = None

    def begin(self, stage: str) -> None:
        if self.stage is not None:
            self.done += self.WEIGHTS[self.stage]
        self.stage = stage
        self.report(0, 1)

    def report(self, done, total) -> bool:
        if self.callback is None:
            return True
        fraction = self.done + self.WEIGHTS[self.stage] * min(done / max(total, 1), 1.0)
        if self.callback(min(fraction, 1.0), self.stage) is False:
            raise ComputationCancelled("cage generation cancelled")
        return True


def _surface_samples(points: np.ndarray, triangles: np.ndarray | None, spacing: float,
                     progress=None):
    """Points on the triangles whose longest edge exceeds spacing, at most spacing apart (a
    chunk of triangles at a time: a million-vertex mesh's corners alone take over 100 MB).
    progress(done, total) is called after each chunk."""
    if triangles is None or len(triangles) == 0:
        return np.zeros((0, 3))
    triangles = np.asarray(triangles, dtype=np.int64)
    samples = []
    for chunk_start in range(0, len(triangles), _TRIANGLES_PER_CHUNK):
        corners = points[triangles[chunk_start:chunk_start + _TRIANGLES_PER_CHUNK]]
        longest = np.sqrt(np.max([((corners[:, (j + 1) % 3] - corners[:, j]) ** 2).sum(axis=1)
                                  for j in range(3)], axis=0))
        divisions = np.ceil(longest / spacing).astype(np.int64)
        for n in np.unique(divisions[divisions > 1]):
            if n > 4096:
                raise CageGenerationError(f"a triangle is {n} voxels long: the mesh is too "
                                          "large for its smallest detail")
            i, j = np.nonzero(np.tri(n + 1, dtype=bool))  # i + ... barycentric lattice
            u, v = (i - j) / n, j / n
            w = 1 - u - v
            chosen = corners[divisions == n]
            step = max(1, 1_000_000 // len(u))
            for start in range(0, len(chosen), step):
                c = chosen[start:start + step]
                samples.append((w[None, :, None] * c[:, None, 0] + u[None, :, None] * c[:, None, 1]
                                + v[None, :, None] * c[:, None, 2]).reshape(-1, 3))
        if progress is not None:
            progress(min(chunk_start + _TRIANGLES_PER_CHUNK, len(triangles)), 2 * len(triangles))
    return np.concatenate(samples) if samples else np.zeros((0, 3))


def _representatives(points: np.ndarray, cell: float) -> np.ndarray:
    """The centres of the lattice cells (of side cell) holding points (M,3), in chunks."""
    if len(points) == 0:
        return np.zeros((0, 3))
    # One integer key per cell (sorting keys is much faster than np.unique's rows).
    low = np.floor(points.min(axis=0) / cell).astype(np.int64)
    extent = np.floor(points.max(axis=0) / cell).astype(np.int64) - low + 1
    keys = []
    for start in range(0, len(points), 1 << 20):
        index = np.floor(points[start:start + (1 << 20)] / cell).astype(np.int64) - low
        keys.append(np.unique((index[:, 0] * extent[1] + index[:, 1]) * extent[2]
                              + index[:, 2]))
    keys = np.unique(np.concatenate(keys))
    index = np.stack([keys // (extent[1] * extent[2]), (keys // extent[2]) % extent[1],
                      keys % extent[2]], axis=1)
    return (index + low + 0.5) * cell


def _clearance_failures(vertices, triangles, representatives, margin) -> np.ndarray:
    """Indices of representatives outside the cage or nearer than margin to its surface.

    The representatives are grouped by lattice cells of twice the margin: a group whose centre
    is inside, farther than margin plus the group's radius from the surface, holds no failure
    (no member's segment to the centre crosses the surface); only the others' members are
    tested one by one."""
    cell = 2.0 * margin
    index = np.floor(representatives / cell).astype(np.int64)
    index -= index.min(axis=0)
    extent = index.max(axis=0) + 1
    keys = (index[:, 0] * extent[1] + index[:, 1]) * extent[2] + index[:, 2]
    _, group, sizes = np.unique(keys, return_inverse=True, return_counts=True)
    group = group.ravel()
    centres = np.zeros((len(sizes), 3))
    np.add.at(centres, group, representatives)
    centres /= sizes[:, None]
    radius = np.zeros(len(sizes))
    np.maximum.at(radius, group, np.linalg.norm(representatives - centres[group], axis=1))
    clear = (points_inside(vertices, triangles, centres)
             & (surface_distances(vertices, triangles, centres, below=margin + radius.max())
                - radius >= margin))
    tested = np.flatnonzero(~clear[group])
    inside = points_inside(vertices, triangles, representatives[tested])
    near = surface_distances(vertices, triangles, representatives[tested], below=margin) < margin
    return tested[~inside | near]


def _mirror_half(vertices, triangles, axis):
    """The closed mesh of a half (coordinate >= 0, capped by triangles on the plane) and its
    mirror image, joined along the plane; also each vertex's mirror index."""
    on_plane = vertices[:, axis] == 0.0
    cap = on_plane[triangles].all(axis=1)
    kept = triangles[~cap]
    used = np.unique(kept)
    remap = np.full(len(vertices), -1)
    remap[used] = np.arange(len(used))
    half = vertices[used]
    kept = remap[kept]
    plane = half[:, axis] == 0.0
    off = np.flatnonzero(~plane)
    mirror_index = np.arange(len(half))
    mirror_index[off] = len(half) + np.arange(len(off))
    mirrored = half[off].copy()
    mirrored[:, axis] = -mirrored[:, axis]
    all_vertices = np.concatenate([half, mirrored])
    mirror_of = np.concatenate([mirror_index, off])
    mirrored_faces = mirror_index[kept][:, ::-1]  # a reflection reverses the orientation
    return all_vertices, np.concatenate([kept, mirrored_faces]), mirror_of



def generate_cage(points, triangles=None, *, vertex_count: int = 150, margin: float | None = None,
                  symmetry: str | None = None, resolution: int | None = None,
                  progress=None) -> GeneratedCage:
    """A cage around points (N,3) float (triangles (F,3) int: the mesh's faces, sampled where
    they are large; optional).

    vertex_count : about this many vertices (the decimation stops at or just below it);
    margin : the clearance from every point to the surface (absolute; default
    default_margin(points)); symmetry : None, "X", "Y" or "Z": mirror-symmetric across the plane
    where that coordinate is 0 (the points need not be symmetric: their mirror image is enclosed
    too); resolution : voxels along the longest side (default default_resolution).
    progress(fraction, stage) may return False to cancel (ComputationCancelled).  Raises
    CageGenerationError (a CageError) when the request cannot be met.  Deterministic.
    """
    start = time.perf_counter()
    stages = {}
    tracker = _Progress(progress)
    tracker.begin("sample")
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise CageGenerationError("no vertices to enclose")
    if not np.isfinite(points).all():
        raise CageGenerationError("the mesh has vertices with NaN or infinite coordinates")
    if vertex_count < 4:
        raise CageGenerationError(f"a cage needs at least 4 vertices, {vertex_count} asked for")
    axis = None if symmetry is None else AXES[symmetry.upper()]
    low, high = points.min(axis=0), points.max(axis=0)
    centre = 0.5 * (low + high)
    if axis is not None:  # the mirror plane is coordinate 0 of the frame given: keep it there
        centre[axis] = 0.0
        reach = max(abs(low[axis]), abs(high[axis]))
        low[axis], high[axis] = -reach, reach
    scale = float((high - low).max())
    if not scale > 0:
        raise CageGenerationError("the mesh has no extent (all vertices at one point)")
    margin = default_margin(points) if margin is None else float(margin)
    if not margin > 0 or not np.isfinite(margin):
        raise CageGenerationError(f"the margin must be positive, got {margin}")
    unit_margin = margin / scale
    resolution = default_resolution(vertex_count) if resolution is None else int(resolution)
    spacing = 1.0 / resolution
    local = (points - centre) / scale
    samples = _surface_samples(local, triangles, 0.5 * spacing, progress=tracker.report)
    if axis is not None:
        flipped = np.concatenate([local, samples])
        flipped[:, axis] = -flipped[:, axis]
        samples = np.concatenate([samples, flipped])
    cell = 2 * min(_REPRESENTATIVE_FRACTION * unit_margin, 0.25 * spacing) / np.sqrt(3)
    everything = np.concatenate([local, samples])
    del samples
    representatives = _representatives(everything, cell)
    while len(representatives) > _MOST_REPRESENTATIVES:
        # A dense sculpt: coarser cells (each representative stands for a little more), so
        # that the later stages' time and memory stay bounded.
        cell *= np.sqrt(len(representatives) / _MOST_REPRESENTATIVES)
        representatives = _representatives(everything, cell)
    del everything
    delta = 0.5 * np.sqrt(3) * cell
    clearance = unit_margin + delta  # around a representative: margin around its points
    stages["sample"] = time.perf_counter() - start

    tracker.begin("voxels")
    radius = clearance + 0.5 * np.sqrt(3) * spacing
    grid_low = representatives.min(axis=0) - radius - 4 * spacing
    grid_high = representatives.max(axis=0) + radius + 4 * spacing
    closing_steps = 2
    grid_low -= closing_steps * spacing
    grid_high += closing_steps * spacing
    if axis is not None:
        grid_low[axis] = 0.0
    shape = np.ceil((grid_high - grid_low) / spacing).astype(int)
    grid = VoxelGrid(grid_low, spacing, shape)
    used = representatives if axis is None else representatives[
        representatives[:, axis] >= -radius]
    solid = occupancy(grid, used, radius, progress=tracker.report)
    solid = closing(solid, closing_steps, mirror_axis=axis)
    solid = fill_outside(solid, mirror_axis=axis)
    solid = make_well_composed(solid)
    vertices, faces = boundary_mesh(grid, solid)
    stages["voxels"] = time.perf_counter() - start - sum(stages.values())

    tracker.begin("decimate")
    decimation = HullDecimation(vertices, faces, half_space_axis=axis)
    reached = decimation.collapse_to(vertex_count, progress=tracker.report)
    if reached > _BUDGET_TOLERANCE * vertex_count:
        raise CageGenerationError(
            f"cannot enclose the mesh at a margin of {margin:.4g} with about {vertex_count} "
            f"vertices: the fewest reached was {reached} (ask for more vertices or a smaller "
            "margin)")
    vertices, faces = decimation.mesh()
    mirror_of = np.arange(len(vertices))
    if axis is not None:
        vertices, faces, mirror_of = _mirror_half(vertices, faces, axis)
    stages["decimate"] = time.perf_counter() - start - sum(stages.values())

    tracker.begin("check")
    vertices = _enclose(vertices, faces, representatives, clearance, mirror_of, axis)
    stages["check"] = time.perf_counter() - start - sum(stages.values())

    tracker.begin("tighten")
    tightener = Tightener(vertices, faces, representatives, clearance, mirror_of, axis)
    tightener.run(passes=10, progress=tracker)
    vertices = tightener.vertices
    stages["tighten"] = time.perf_counter() - start - sum(stages.values())
    tracker.report(1, 1)

    if enclosed_volume(vertices, faces) <= 0:
        raise CageGenerationError("the generated cage came out inside out (a bug)")
    return GeneratedCage(vertices=vertices * scale + centre, triangles=faces, margin=margin,
                         seconds=time.perf_counter() - start, stages=stages)


def _enclose(vertices, faces, representatives, clearance, mirror_of, axis, rounds: int = 8):
    """vertices with the triangles near any representative that fails the clearance pushed out
    (rarely needed: the decimation keeps the surface outside).  Raises CageGenerationError when
    a few rounds do not clear every representative or the push makes the surface cross itself."""
    vertices = vertices.copy()
    for _ in range(rounds):
        failing = _clearance_failures(vertices, faces, representatives, clearance)
        if len(failing) == 0:
            return vertices
        normals = vertex_normals(vertices, faces)
        push = np.zeros(len(vertices))
        corners = vertices[faces]
        for rep in representatives[failing]:
            distance = surface_distances(vertices, faces, rep[None, :])[0]
            # The triangles nearest to it: push their corners out by what is missing.
            centroid_distance = np.linalg.norm(corners.mean(axis=1) - rep, axis=1)
            nearest = faces[np.argsort(centroid_distance)[:3]].ravel()
            inside = points_inside(vertices, faces, rep[None, :])[0]
            missing = clearance + (-distance if inside else distance) + 0.1 * clearance
            push[nearest] = np.maximum(push[nearest], missing)
        push = np.maximum(push, push[mirror_of])
        direction = normals.copy()
        if axis is not None:
            mirrored = direction[mirror_of].copy()
            mirrored[:, axis] = -mirrored[:, axis]
            direction = 0.5 * (direction + mirrored)
            direction[mirror_of == np.arange(len(vertices)), axis] = 0.0
        vertices = vertices + push[:, None] * direction
        if len(intersecting_pairs(vertices, faces)):
            break
    count = len(_clearance_failures(vertices, faces, representatives, clearance))
    raise CageGenerationError(f"could not enclose every vertex at the margin: {count} sample "
                              "points stay outside or too near (try a smaller margin or more "
                              "vertices)")
