# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The Generate Cage benchmarks of scripts/benchmark.py (--only generate): the Ju models at
their hand-made cages' vertex counts, then a million-vertex sculpt made from the armadillo."""

import os
import time
import tracemalloc

import numpy as np

from cages import DATA, read_obj


def generation_benchmarks(quick: bool) -> None:
    """Generate Cage (core.cage_generation) on the Ju models at their hand-made cages' vertex
    counts: time (wall and this process's CPU: on a loaded machine the CPU time is what an idle
    one would take, the generator being single-threaded), cage-to-mesh volume ratio against the
    hand-made cage's, vertices inside (the bind's inside test), the smallest distance to the
    cage against the margin."""
    from mvc_cage_addon.core.cage_generation import generate_cage
    from mvc_cage_addon.core.inside import points_inside
    from mvc_cage_addon.core.triangle_tests import enclosed_volume, surface_distances

    load = ", ".join(f"{value:.2f}" for value in os.getloadavg())
    print(f"\nGenerate Cage (default margin: 0.5% of the bounding-box diagonal; load average "
          f"{load})")
    print(f"{'model':10} {'vertices':>8} {'cage V':>6} {'seconds':>8} {'CPU s':>6} {'ratio':>6} "
          f"{'hand':>5} {'vs hand':>7} {'inside':>13} {'min dist/margin':>15}")
    models = [("armadillo", "armadilloman.obj", "bounding_mesh.obj"),
              ("horse", "horse.obj", "bounding_meshb.obj")]
    for name, mesh_file, cage_file in models:
        points, triangles = read_obj(DATA / name / mesh_file)
        hand_v, hand_f = read_obj(DATA / name / cage_file)
        if quick:
            points, triangles = points, triangles[:0]  # vertices only: a smoke run
        start, cpu = time.perf_counter(), time.process_time()
        result = generate_cage(points, triangles, vertex_count=len(hand_v))
        seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
        mesh_volume = abs(enclosed_volume(*read_obj(DATA / name / mesh_file)))
        ratio = enclosed_volume(result.vertices, result.triangles) / mesh_volume
        hand = abs(enclosed_volume(hand_v, hand_f)) / mesh_volume
        inside = points_inside(result.vertices, result.triangles, points)
        nearest = surface_distances(result.vertices, result.triangles, points).min()
        print(f"{name:10} {len(points):8d} {len(result.vertices):6d} {seconds:8.2f} {cpu:6.2f} "
              f"{ratio:6.2f} {hand:5.2f} {ratio / hand:7.2f} "
              f"{f'{inside.sum()}/{len(points)}':>13} {nearest / result.margin:15.2f}")
        stages = ", ".join(f"{stage} {value:.2f}" for stage, value in result.stages.items())
        print(f"{'':10} stages (s): {stages}")
    sculpt_benchmark(quick)


def subdivided(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One midpoint subdivision: each triangle (F,3) into four, a vertex at each edge's middle."""
    edges = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]],
                                    triangles[:, [2, 0]]]), axis=1)
    unique, inverse = np.unique(edges, axis=0, return_inverse=True)
    middle = len(vertices) + inverse.reshape(3, -1).T  # (F,3): edges 01, 12, 20
    vertices = np.concatenate([vertices, 0.5 * (vertices[unique[:, 0]]
                                                + vertices[unique[:, 1]])])
    a, b, c = triangles.T
    m01, m12, m20 = middle.T
    return vertices, np.concatenate([np.stack(corners, axis=1) for corners in
                                     ((a, m01, m20), (m01, b, m12), (m20, m12, c),
                                      (m01, m12, m20))])


def sculpt_benchmark(quick: bool) -> None:
    """A million-vertex sculpt: the Ju armadillo subdivided three times (960,002 vertices; once
    with --quick) and every vertex moved by noise of 0.1% of the diagonal, caged at 110
    vertices: time, peak memory of the generation (tracemalloc: numpy's buffers included; the
    input's own arrays, made before, are not), progress reports, vertices inside."""
    from mvc_cage_addon.core.cage_generation import generate_cage
    from mvc_cage_addon.core.inside import points_inside
    from mvc_cage_addon.core.triangle_tests import surface_distances

    points, triangles = read_obj(DATA / "armadillo" / "armadilloman.obj")
    for _ in range(1 if quick else 3):
        points, triangles = subdivided(points, triangles)
    noise = np.random.default_rng(2005).normal(size=points.shape)
    points = points + 0.001 * float(np.linalg.norm(np.ptp(points, axis=0))) * noise
    reports = []
    tracemalloc.start()
    start, cpu = time.perf_counter(), time.process_time()
    result = generate_cage(points, triangles, vertex_count=110,
                           progress=lambda fraction, stage: reports.append((fraction, stage)))
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    inside = points_inside(result.vertices, result.triangles, points)
    # Distances known only up to twice the margin (the exact minimum over a million points
    # against every triangle would take longer than the generation).
    nearest = surface_distances(result.vertices, result.triangles, points,
                                below=2 * result.margin).min()
    stages = []
    for _, stage in reports:
        if stage not in stages:
            stages.append(stage)
    print(f"\nGenerate Cage on a sculpt: armadillo subdivided {1 if quick else 3}x, noise 0.1% "
          "of the diagonal, 110 cage vertices")
    print(f"{'vertices':>9} {'triangles':>9} {'cage V':>6} {'seconds':>8} {'CPU s':>6} "
          f"{'peak MiB':>8} {'progress':>8} {'inside':>17} {'min dist/margin':>15}")
    nearest_text = f"{nearest / result.margin:.2f}" if nearest < 2 * result.margin else ">= 2"
    print(f"{len(points):9d} {len(triangles):9d} {len(result.vertices):6d} {seconds:8.2f} "
          f"{cpu:6.2f} {peak / 2 ** 20:8.0f} {len(reports):8d} "
          f"{f'{inside.sum()}/{len(points)}':>17} {nearest_text:>15}")
    print(f"{'':9} progress: {len(reports)} reports through {', '.join(stages)}, last "
          f"{reports[-1][0]:.2f}; stages (s): "
          + ", ".join(f"{stage} {value:.2f}" for stage, value in result.stages.items()))
