# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The Blender benchmarks of scripts/benchmark.py (--only blender): bind time against Mesh
Deform on the Ju models, the live update against Mesh Deform's evaluation, the memory a binding
holds."""

import time

import numpy as np

from cages import DATA, icosphere, read_obj

BIND_ROUNDS = 7  # interleaved MVC / Mesh Deform bind rounds (median and spread reported)


def blender_benchmarks(quick: bool) -> None:
    import bpy

    import mvc_cage_addon

    if not hasattr(bpy.types.Object, "mvc_cage"):
        mvc_cage_addon.register()
    from blender_helpers import evaluated_positions, mesh_object, reset_scene, set_vertices

    from mvc_cage_addon import api
    from mvc_cage_addon.blender import state, storage

    def mesh_deform_bind(target, cage, precision):
        modifier = target.modifiers.new("MeshDeform", "MESH_DEFORM")
        modifier.object, modifier.precision = cage, precision
        start = time.perf_counter()
        with bpy.context.temp_override(object=target, active_object=target):
            bpy.ops.object.meshdeform_bind(modifier=modifier.name)
        return time.perf_counter() - start, modifier

    print(f"\nBind time (Ju models): MVC (exact) against Mesh Deform (MD). After a warm-up "
          f"bind of each, {BIND_ROUNDS} rounds of one MVC and one MD p5 bind (interleaved, so "
          "that both see the same machine load)" + ("" if quick else "; MD p6 once"))
    models = [("armadillo", "armadillo/armadilloman.obj", "armadillo/bounding_mesh.obj"),
              ("horse", "horse/horse.obj", "horse/bounding_meshb.obj")]
    for name, mesh_file, cage_file in models:
        reset_scene()
        points, faces = read_obj(DATA / mesh_file)
        cage_v, cage_f = read_obj(DATA / cage_file)
        cage = mesh_object(name + "_cage", cage_v, cage_f)
        target = mesh_object(name, points, faces)

        def mvc_bind(target=target, cage=cage):
            start = time.perf_counter()
            api.bind(target, cage)
            seconds = time.perf_counter() - start
            api.unbind(target)
            return seconds

        def md_bind(precision, target=target, cage=cage):
            seconds, modifier = mesh_deform_bind(target, cage, precision)
            target.modifiers.remove(modifier)
            return seconds

        mvc_bind(), md_bind(5)  # warm-up: thread pools, first allocations
        mvc_times, md5_times = [], []
        for _ in range(BIND_ROUNDS):
            mvc_times.append(mvc_bind())
            md5_times.append(md_bind(5))
        ratios = np.array(md5_times) / np.array(mvc_times)
        mvc_median, md5_median = np.median(mvc_times), np.median(md5_times)
        line = (f"  {name:10s} {len(points):6d} x {len(cage_f):3d} triangles: MVC median "
                f"{mvc_median:5.2f} s (best {min(mvc_times):5.2f}) | MD p5 median "
                f"{md5_median:5.2f} s (best {min(md5_times):5.2f}): "
                f"MVC x{md5_median / mvc_median:4.2f} faster "
                f"(per round x{ratios.min():4.2f} to x{ratios.max():4.2f})")
        if not quick:
            md6 = md_bind(6)
            line += f" | MD p6 {md6:5.2f} s (MVC x{md6 / mvc_median:5.1f} faster)"
        print(line)

    print("\nLive update: cage change -> evaluated target mesh (best of 5)")
    reset_scene()
    rings = 64 if quick else 256
    bpy.ops.mesh.primitive_uv_sphere_add(segments=2 * rings, ring_count=rings, radius=0.8)
    target = bpy.context.active_object
    cage_v, cage_f = icosphere(3)
    cage = mesh_object("Cage", cage_v, cage_f)
    md_target = target.copy()
    md_target.data = target.data.copy()
    bpy.context.scene.collection.objects.link(md_target)
    md_seconds, _ = mesh_deform_bind(md_target, cage, 5)
    start = time.perf_counter()
    info = api.bind(target, cage)
    mvc_bind = time.perf_counter() - start
    rng = np.random.default_rng(0)

    def live(obj, moved_vertices=None):
        times = []
        for _ in range(5):
            posed = cage_v.copy()
            rows = slice(None) if moved_vertices is None else rng.choice(len(cage_v),
                                                                         moved_vertices)
            posed[rows] *= 1 + 0.05 * rng.standard_normal((len(posed[rows]), 1))
            set_vertices(cage, posed)
            start = time.perf_counter()
            bpy.context.view_layer.update()
            evaluated_positions(obj)
            times.append(time.perf_counter() - start)
        return min(times)

    md_target.hide_viewport = True
    mvc_all, mvc_one = live(target), live(target, 1)
    md_target.hide_viewport, target.hide_viewport = False, True
    md_all = live(md_target)
    n, v = info["target_vertices"], info["cage_vertices"]
    print(f"  {n} vertices in a {v}-vertex cage (bind: MVC {mvc_bind:.1f} s, "
          f"MD p5 {md_seconds:.1f} s)")
    print(f"  all cage vertices moved: MVC {mvc_all * 1e3:6.1f} ms | MD {md_all * 1e3:6.1f} ms "
          f"(MVC x{md_all / mvc_all:4.1f} faster)")
    print(f"  one cage vertex moved:   MVC {mvc_one * 1e3:6.1f} ms (incremental update)")

    held = storage.arrays(target[storage.PROPERTY])["weights"]
    weights_bytes = len(held) * 4
    entry = state.targets[target.session_uid]
    cache_bytes = entry.cage_moved.nbytes + entry.offsets.nbytes
    carrier_bytes = len(target.mvc_cage.carrier.data.vertices) * 12
    total = weights_bytes + cache_bytes + carrier_bytes
    print(f"  memory held: weights {weights_bytes / 2**20:.1f} MiB + cache "
          f"{cache_bytes / 2**20:.1f} MiB + carrier {carrier_bytes / 2**20:.1f} MiB = "
          f"{total / (n * v * 4):.3f} x (N x V x 4 bytes)")
