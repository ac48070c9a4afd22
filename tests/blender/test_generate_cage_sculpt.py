# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Generate Cage on a million-vertex sculpt (the Ju armadillo split three times and carved with
fine detail: 960,002 vertices), checked from the outside: the cage is valid and encloses every
vertex at the margin (the core's inside test and mathutils' BVH distances, not the generator's
own verdict), progress never goes back, and memory stays bounded (tracemalloc's peak: numpy's
arrays and Python's objects; Blender's own mesh storage is not counted).  Slow: the generation
alone takes minutes on 2 shared cores; no assertion depends on a time."""

import tracemalloc

import bpy
import numpy as np
import pytest
from test_cage_generation import assert_valid_cage

from mvc_cage_addon import api

from cages import DATA, read_obj

pytestmark = pytest.mark.slow

MiB = 1 << 20


def subdivided(vertices: np.ndarray, triangles: np.ndarray, levels: int):
    """Each triangle split into four at its edges' midpoints, levels times: vertices (V,3),
    triangles (F,3) -> about 4**levels times as many of each."""
    for _ in range(levels):
        edges = np.sort(triangles[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
        keys = edges[:, 0] * len(vertices) + edges[:, 1]
        unique, inverse = np.unique(keys, return_inverse=True)
        low, high = np.divmod(unique, len(vertices))
        middle = len(vertices) + inverse.reshape(-1, 3)  # midpoints of edges 01, 12, 20
        vertices = np.concatenate([vertices, 0.5 * (vertices[low] + vertices[high])])
        a, b, c = triangles.T
        ab, bc, ca = middle.T
        triangles = np.concatenate([np.stack(corners, axis=1) for corners in
                                    ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    return vertices, triangles


def carved(vertices: np.ndarray, triangles: np.ndarray, depth: float, waves: float):
    """vertices moved along their normals by depth * a product of sines of `waves` periods
    across the mesh's size: a sculpt's fine surface detail."""
    corners = vertices[triangles]
    face_normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, triangles[:, k], face_normals)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    size = np.ptp(vertices, axis=0).max()
    phase = 2 * np.pi * waves * (vertices - vertices.min(axis=0)) / size
    return vertices + depth * size * np.prod(np.sin(phase), axis=1)[:, None] * normals


def mesh_from_arrays(name: str, vertices: np.ndarray, triangles: np.ndarray):
    """A mesh object of these triangles (foreach_set: from_pydata's lists are slow at 1e6)."""
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", vertices.astype(np.float32).ravel())
    mesh.loops.add(3 * len(triangles))
    mesh.loops.foreach_set("vertex_index", triangles.astype(np.int32).ravel())
    mesh.polygons.add(len(triangles))
    mesh.polygons.foreach_set("loop_start", np.arange(0, 3 * len(triangles), 3, dtype=np.int32))
    mesh.update(calc_edges=True)
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def test_a_million_vertex_sculpt_is_enclosed_with_bounded_memory(scene):
    vertices, triangles = subdivided(*read_obj(DATA / "armadillo" / "armadilloman.obj"), 3)
    vertices = carved(vertices, triangles, depth=0.002, waves=40)
    sculpt = mesh_from_arrays("Sculpt", vertices, triangles)
    sculpt.location = (0.5, -1.0, 2.0)
    bpy.context.view_layer.update()
    count = len(sculpt.data.vertices)
    assert count == 960_002
    # The mesh's arrays as the generator must read them, float64 positions and int64
    # triangles: 66 MiB.
    mesh_bytes = 24 * count + 24 * len(triangles)

    calls = []  # (fraction, stage, tracemalloc's peak since the call before, and now)

    def progress(fraction, stage):
        now, peak = tracemalloc.get_traced_memory()
        calls.append((fraction, stage, peak, now))
        tracemalloc.reset_peak()
        return True

    tracemalloc.start()
    try:
        report = api.generate_cage([sculpt], vertex_count=120, progress=progress)
        retained, after_last_call = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()

    # Progress: from 0 to 1, never back, through every stage in order, in small steps.
    fractions = [call[0] for call in calls]
    assert fractions[0] == 0.0 and fractions[-1] == 1.0
    assert fractions == sorted(fractions)
    assert max(np.diff(fractions)) <= 0.25 and len(set(fractions)) >= 20, fractions
    stages = list(dict.fromkeys(call[1] for call in calls))
    assert stages == ["sample", "voxels", "decimate", "check", "tighten"]

    # Memory, against the mesh's arrays.  Reading the meshes (until the first progress call)
    # holds them with a float32 read buffer and a transform temporary beside them: under 2x.
    # The report (after the last call) adds the distances and a batch of points at a time to
    # what is held then: under 0.5x more (a Python list of every point would be 2x more).  The
    # generation as a whole stays under 8x: the core samples every triangle's corners at once
    # (72 bytes per triangle: 2x the arrays) and sorts every point's lattice key, while an array
    # of mesh vertices times cage vertices (120 float64 each: 13x the arrays) would not fit.
    # Nothing is kept afterwards.
    reading = calls[0][2]
    report_growth = after_last_call - calls[-1][3]
    peak = max(after_last_call, *(call[2] for call in calls))
    stage_peaks = {}  # the peak between two calls belongs to the stage of the first
    for before, after in zip(calls, calls[1:]):
        stage_peaks[before[1]] = max(stage_peaks.get(before[1], 0), after[2])
    figures = (f"peak {peak / MiB:.0f} MiB ("
               + ", ".join(f"{stage} {value / MiB:.0f}" for stage, value in stage_peaks.items())
               + f"), reading {reading / MiB:.0f} MiB, report +"
               f"{report_growth / MiB:.0f} MiB, retained {retained / MiB:.1f} MiB, mesh arrays "
               f"{mesh_bytes / MiB:.0f} MiB; {report['message']}")
    print(f"\n1M sculpt: {figures}")
    assert reading < 2.0 * mesh_bytes, figures
    assert report_growth < 0.5 * mesh_bytes, figures
    assert peak < 8 * mesh_bytes, figures
    assert retained < 16 * MiB, figures

    # The cage from the outside, in world space, against every one of the 960,002 vertices.
    cage = report["cage"]
    matrix = np.array(cage.matrix_world)
    cage_local = np.array([v.co[:] for v in cage.data.vertices])
    cage_world = cage_local @ matrix[:3, :3].T + matrix[:3, 3]
    cage_triangles = np.array([list(p.vertices) for p in cage.data.polygons])
    stored = np.empty(3 * count, dtype=np.float32)  # the float32 positions Blender keeps
    sculpt.data.vertices.foreach_get("co", stored)
    sculpt_world = stored.reshape(-1, 3) + np.array(sculpt.location)
    diagonal = np.linalg.norm(np.ptp(sculpt_world, axis=0))
    assert report["margin"] == pytest.approx(0.005 * diagonal, rel=1e-6)  # the default
    distances = assert_valid_cage(cage_world, cage_triangles, sculpt_world,
                                  report["margin"] * (1 - 1e-6), 120)
    assert report["min_distance"] == pytest.approx(distances.min(), rel=1e-4)
