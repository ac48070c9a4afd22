# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The Generate Cage benchmarks of scripts/benchmark.py (--only generate) on the Ju models."""

import time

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

    print("\nGenerate Cage (default margin: 0.5% of the bounding-box diagonal)")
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
