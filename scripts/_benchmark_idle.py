# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The idle-update benchmarks of scripts/benchmark.py (--only idle): the add-on's handlers on
a depsgraph update that moves nothing they follow, with the cage reads and fingerprints counted."""

import time

import numpy as np

from cages import icosphere


class _HandlerClock:
    """Times the add-on's depsgraph_update_post handlers (total seconds in `spent`) and counts
    the cage reads and fingerprints of the live update while it is entered."""

    COUNTED = ("read_cage", "fingerprint")

    def __init__(self):
        import bpy

        from mvc_cage_addon.blender import live_update, mesh_data

        self.handlers = bpy.app.handlers.depsgraph_update_post
        self.modules = (live_update, mesh_data)
        self.spent = 0.0
        self.calls = dict.fromkeys(self.COUNTED, 0)
        self.saved_handlers, self.saved_functions = list(self.handlers), []

    def _timed(self, function):
        from bpy.app.handlers import persistent

        @persistent
        def timed(*args):
            start = time.perf_counter()
            try:
                function(*args)
            finally:
                self.spent += time.perf_counter() - start

        return timed

    def _counted(self, name, function):
        def counted(*args, **kwargs):
            self.calls[name] += 1
            return function(*args, **kwargs)

        return counted

    def __enter__(self):
        for index, function in enumerate(self.handlers):
            if getattr(function, "__module__", "").startswith("mvc_cage_addon"):
                self.handlers[index] = self._timed(function)
        for module in self.modules:
            for name in self.COUNTED:
                if hasattr(module, name):
                    function = getattr(module, name)
                    self.saved_functions.append((module, name, function))
                    setattr(module, name, self._counted(name, function))
        return self

    def __exit__(self, *_):
        self.handlers.clear()
        self.handlers.extend(self.saved_handlers)
        for module, name, function in self.saved_functions:
            setattr(module, name, function)

    def reset(self) -> None:
        self.spent = 0.0
        self.calls = dict.fromkeys(self.COUNTED, 0)


def idle_benchmarks(quick: bool) -> None:
    import bpy

    import mvc_cage_addon

    if not hasattr(bpy.types.Object, "mvc_cage"):
        mvc_cage_addon.register()
    from blender_helpers import mesh_object, reset_scene

    from mvc_cage_addon import api

    rounds = 5 if quick else 30
    cage_vertices, cage_triangles = icosphere(2)  # 162 vertices
    target_vertices, target_faces = icosphere(3)  # 642 vertices

    def bound_pair(name, offset):
        cage = mesh_object(f"{name} cage", 1.2 * cage_vertices + offset, cage_triangles)
        target = mesh_object(name, 0.8 * target_vertices + offset, target_faces)
        api.bind(target, cage)
        return target, cage

    def median_update(move) -> tuple[float, float, dict]:
        """(add-on's handlers, whole update) median seconds and the counts of the last round."""
        with _HandlerClock() as clock:
            ours, whole = [], []
            for step in range(rounds):
                move(step)
                clock.reset()
                start = time.perf_counter()
                bpy.context.view_layer.update()
                whole.append(time.perf_counter() - start)
                ours.append(clock.spent)
            return float(np.median(ours)), float(np.median(whole)), dict(clock.calls)

    def report(label, figures) -> None:
        ours, whole, calls = figures
        counts = ", ".join(f"{count} {name}" for name, count in calls.items())
        print(f"  {label}: add-on {ours * 1e3:7.3f} ms of the update's {whole * 1e3:7.3f} ms "
              f"({counts} per update)")

    print(f"\nIdle update: the add-on's handlers when nothing they follow moved (median of "
          f"{rounds} updates; a {len(target_vertices)}-vertex target in a "
          f"{len(cage_vertices)}-vertex cage)")
    reset_scene()
    unrelated_count = 300 if quick else 3000
    shared = bpy.data.meshes.new("unrelated")
    shared.from_pydata([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [], [[0, 1, 2]])
    unrelated = []
    for index in range(unrelated_count):
        obj = bpy.data.objects.new(f"unrelated {index}", shared)
        obj.location = (index % 60, index // 60, -5.0)
        bpy.context.scene.collection.objects.link(obj)
        unrelated.append(obj)
    bound_pair("Target", np.zeros(3))
    bpy.context.view_layer.update()

    def move_unrelated(step):
        unrelated[step % len(unrelated)].location.z += 0.01

    report(f"{unrelated_count} unrelated objects, 1 bound target", median_update(move_unrelated))

    reset_scene()
    pairs = [bound_pair(f"Target {index}", np.array([3.0 * index, 0.0, 0.0]))
             for index in range(20)]
    empty = bpy.data.objects.new("unrelated", None)
    bpy.context.scene.collection.objects.link(empty)
    bpy.context.view_layer.update()

    def move_empty(step):
        empty.location.z += 0.01

    def move_one_cage(step):
        pairs[0][1].location.z += 0.01

    report("20 bound targets, an unrelated object moved", median_update(move_empty))
    report("20 bound targets, one of their cages moved", median_update(move_one_cage))
