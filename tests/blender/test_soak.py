# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Hardening under the bpy module: a 1,000-frame soak of an animated cage, cancelled binds, and a
file saved mid-session that reopens with its binding intact."""

import os
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import (  # noqa: E402
    FRESH_PROCESS_REOPEN,
    evaluated_positions,
    mesh_object,
    own_positions,
)
from child_process import run_python  # noqa: E402

from mvc_cage_addon import api  # noqa: E402
from mvc_cage_addon.blender import state as session  # noqa: E402
from mvc_cage_addon.blender import storage  # noqa: E402
from mvc_cage_addon.core.mvc import mean_value_coordinates  # noqa: E402

from cages import character, icosphere  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
FRAMES = 1000
SAVE_AT = 300  # the mid-session save (the first save takes ~5 MiB that it keeps)
WARM_UP = 400  # the memory baseline: caches and first-use allocations have settled
# Growth allowed over the 1,600 frames after WARM_UP (RSS) and 1,000 more (Python allocations):
# one float32 copy of the target's positions leaked per frame would be 1600 x 2562 x 12 B = 47 MiB.
PYTHON_GROWTH = 1 * 2**20
RSS_GROWTH = 2 * 2**20
TOLERANCE = 1e-5  # of the mesh size, as in test_blender_binding


def rss() -> int:
    """Resident bytes now (Linux), else the peak so far (which grows as well if memory does)."""
    try:
        with open("/proc/self/statm") as handle:
            return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:
        import resource

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return peak if sys.platform == "darwin" else peak * 1024


def animated_character():
    """A 2,562-vertex sphere in the voxel character cage; the cage sways (all its vertices) over
    the first half and only its head vertex is poked over the second (incremental updates), while
    the cage object turns and the target object moves."""
    cage_vertices, cage_triangles = character()
    centre = cage_vertices.mean(axis=0)
    sphere, faces = icosphere(4)
    target = mesh_object("Target", centre + 0.9 * sphere, faces)
    cage = mesh_object("Cage", cage_vertices, cage_triangles)
    cage.shape_key_add(name="Basis")
    sway, poke = cage.shape_key_add(name="Sway"), cage.shape_key_add(name="Poke")
    height = cage_vertices[:, 2]
    for index, point in enumerate(sway.data):
        point.co.x += 0.3 * (height[index] - height.min())
    head = int(np.argmax(height))
    poke.data[head].co.z += 0.8
    rng = np.random.default_rng(11)
    for frame in range(1, FRAMES + 1, 25):
        sway.value = rng.uniform(0, 1) if frame <= FRAMES // 2 else 0.0
        sway.keyframe_insert("value", frame=frame)
        poke.value = rng.uniform(0, 1) if frame > FRAMES // 2 else 0.0
        poke.keyframe_insert("value", frame=frame)
    for frame, angle in ((1, 0.0), (FRAMES, 0.6)):
        cage.rotation_euler = (0.0, 0.0, angle)
        cage.keyframe_insert("rotation_euler", frame=frame)
        target.location = (0.0, 0.0, 0.3 * angle)
        target.keyframe_insert("location", frame=frame)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, FRAMES
    scene.frame_set(1)
    return target, cage, cage_triangles


def fresh_evaluation(target, cage, cage_triangles, rest_cage) -> np.ndarray:
    """lambda(target rest, cage rest) @ cage now, both in the target's object space, recomputed
    from scratch by the core."""
    to_target = np.array(target.matrix_world.inverted() @ cage.matrix_world)
    now = evaluated_positions(cage) @ to_target[:3, :3].T + to_target[:3, 3]
    weights = mean_value_coordinates(rest_cage, cage_triangles,
                                     own_positions(target).astype(float), order=0).weights
    return weights @ now


def test_soak_1000_frames_memory_flat_no_errors_and_exact_at_the_end(scene, tmp_path, capfd):
    target, cage, cage_triangles = animated_character()
    to_target = np.array(target.matrix_world.inverted() @ cage.matrix_world)
    rest_cage = evaluated_positions(cage) @ to_target[:3, :3].T + to_target[:3, 3]
    api.bind(target, cage)
    size = float(np.linalg.norm(np.ptp(own_positions(target), axis=0)))
    scene = bpy.context.scene
    capfd.readouterr()
    saved = tmp_path / "mid.blend"
    statuses, moved = set(), 0.0
    start = time.perf_counter()
    previous = None
    # Forward through the frames (as playback), saving at SAVE_AT; then scrubbing (the frames in
    # a random order), twice: RSS measured from WARM_UP on, then Python's allocations traced
    # (apart: tracemalloc's own records take memory).
    for frame in range(1, FRAMES + 1):
        if frame == WARM_UP:
            rss_base = rss()
        scene.frame_set(frame)
        statuses.add(api.binding_info(target)["status"])
        if frame % 50 == 0:  # the result moves with the cage, frame after frame
            now = evaluated_positions(target)
            if previous is not None:
                moved = max(moved, float(np.abs(now - previous).max()))
            previous = now
        if frame == SAVE_AT:
            expected_saved = evaluated_positions(target)
            bpy.ops.wm.save_as_mainfile(filepath=str(saved), copy=True)
    order = np.random.default_rng(5).permutation(np.arange(1, FRAMES + 1))
    for frame in order:
        scene.frame_set(int(frame))
        statuses.add(api.binding_info(target)["status"])
    rss_growth = rss() - rss_base
    tracemalloc.start()
    python_base = tracemalloc.get_traced_memory()[0]
    for frame in order[::-1]:
        scene.frame_set(int(frame))
        statuses.add(api.binding_info(target)["status"])
    python_growth = tracemalloc.get_traced_memory()[0] - python_base
    tracemalloc.stop()
    scene.frame_set(FRAMES)
    seconds = time.perf_counter() - start
    out = capfd.readouterr()

    assert statuses == {""}
    assert "Traceback" not in out.err + out.out and "Error" not in out.err, out.err[-2000:]
    assert moved > 0.05 * size
    assert python_growth < PYTHON_GROWTH, python_growth
    assert rss_growth < RSS_GROWTH, rss_growth
    expected = fresh_evaluation(target, cage, cage_triangles, rest_cage)
    error = np.abs(evaluated_positions(target) - expected).max()
    assert error < TOLERANCE * size, error
    print(f"soak: 3 x {FRAMES} frames in {seconds:.1f} s, Python memory +{python_growth} B, "
          f"RSS +{rss_growth / 2**20:.1f} MiB, last-frame error {error:.1e}")

    # The file saved at frame SAVE_AT reopens in a fresh process with the binding intact: the same
    # weights, the same result at that frame and then at the last frame, and no recompute.
    weights = state_of(target)["binding"]
    out_path = tmp_path / "reopened.npz"
    script = REOPEN.format(root=str(ROOT), path=str(saved), out=str(out_path), last=FRAMES,
                           saved_at=SAVE_AT)
    done = run_python(script)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "Traceback" not in done.stderr
    with np.load(out_path) as reopened:
        np.testing.assert_allclose(reopened["at_save"], expected_saved, atol=TOLERANCE * size)
        np.testing.assert_allclose(reopened["first_update"], expected_saved, atol=TOLERANCE * size)
        np.testing.assert_allclose(reopened["last"], expected, atol=TOLERANCE * size)
        assert str(reopened["status"]) == ""
        assert reopened["weights"].tobytes() == weights[0]


REOPEN = FRESH_PROCESS_REOPEN + r"""
target = bpy.data.objects["Target"]
at_save = evaluated(target)           # as saved, before any update
bpy.context.scene.frame_set({saved_at})
first_update = evaluated(target)      # recomputed from the stored weights
bpy.context.scene.frame_set({last})
last = evaluated(target)
info = api.binding_info(target)
from mvc_cage_addon.blender import storage
weights = np.array(storage.arrays(target["mvc_cage_binding"])["weights"], dtype=np.float32)
np.savez({out!r}, at_save=at_save, first_update=first_update, last=last, weights=weights,
         status=np.array(info["status"]))
"""


def bound_pair():
    vertices, faces = icosphere(3)
    target = mesh_object("Target", 0.6 * vertices, faces)
    box = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    cage = mesh_object("Cage", box, quads)
    return target, cage


def bind_module():
    """The module whose BindJob api.bind runs (its STEP_BYTES sets the points per step)."""
    return sys.modules[api._bind.__module__]


def data_counts() -> dict:
    return {"objects": len(bpy.data.objects), "meshes": len(bpy.data.meshes),
            "node_groups": len(bpy.data.node_groups)}


def state_of(target) -> dict:
    """Everything a bind writes on the target (weights as bytes)."""
    data = target.get("mvc_cage_binding")
    return {
        "binding": None if data is None else (
            np.array(storage.arrays(data)["weights"], np.float32).tobytes(), list(data["shape"])),
        "modifiers": [(m.name, m.type) for m in target.modifiers],
        "cage": target.mvc_cage.cage.name if target.mvc_cage.cage else None,
        "carrier": target.mvc_cage.carrier.name if target.mvc_cage.carrier else None,
        "info": api.binding_info(target),
    }


def test_cancelled_bind_leaves_no_partial_binding(scene, monkeypatch):
    binding = bind_module()
    monkeypatch.setattr(binding, "STEP_BYTES", 8 * 8 * 64)  # 64 points per step: 11 steps
    target, cage = bound_pair()
    counts, before = data_counts(), state_of(target)
    seen = []

    def cancel_halfway(done, total):
        seen.append(done)
        return done < total // 2

    with pytest.raises(api.BindError, match="cancelled"):
        api.bind(target, cage, progress=cancel_halfway)
    assert 0 < seen[-1] < len(target.data.vertices)
    assert state_of(target) == before and data_counts() == counts

    # Cancelling a rebind keeps the first binding whole, and it still deforms.
    api.bind(target, cage)
    bound, counts = state_of(target), data_counts()
    other = mesh_object("Other cage", 1.2 * own_positions(cage), [list(p.vertices)
                                                                   for p in cage.data.polygons])
    counts["objects"] += 1
    counts["meshes"] += 1
    with pytest.raises(api.BindError, match="cancelled"):
        api.bind(target, other, progress=cancel_halfway)
    assert state_of(target) == bound and data_counts() == counts
    cage.location = (0.5, 0.0, 0.0)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target) + [0.5, 0, 0],
                               atol=1e-5)


class _Event:
    def __init__(self, kind):
        self.type = kind


def test_escape_cancels_the_interactive_bind(scene, monkeypatch):
    """The modal bind, driven as the window manager would (timer events, then Esc)."""
    binding = bind_module()
    monkeypatch.setattr(binding, "STEP_BYTES", 8 * 8 * 64)
    operator_class = bpy.types.MVC_CAGE_OT_bind
    target, cage = bound_pair()
    target.mvc_cage.cage = cage
    bpy.context.view_layer.objects.active = target
    counts, before = data_counts(), state_of(target)

    class Driver:  # the operator's own methods on a stand-in for its instance
        STEP_SECONDS = operator_class.STEP_SECONDS
        CANCELLED_LINE = operator_class.CANCELLED_LINE
        bl_label = operator_class.bl_label
        reports = []

        def report(self, kind, message):
            self.reports.append((set(kind), message))

        _progress_open = False
        _timer = None
        _job = None
        _owner = None

    for name in ("_begin", "progress", "percent", "_end", "_fail", "_finish", "modal",
                 "start_job", "step_job", "cancel_job", "failure_line", "finish_job"):
        setattr(Driver, name, getattr(operator_class, name))
    driver = Driver()
    driver._begin(bpy.context)
    driver._timer = bpy.context.window_manager.event_timer_add(0.01, window=None)
    driver._points_per_step = 64
    for _ in range(3):
        assert driver.modal(bpy.context, _Event("TIMER")) == {"RUNNING_MODAL"}
    assert driver._job.done == 3 * 64
    # What the panel shows while it runs: the bind's progress on this target.
    running = session.jobs[target.session_uid]
    assert running.label == "Bind" and running.percent == int(100 * 192 / driver._job.total)
    assert driver.modal(bpy.context, _Event("ESC")) == {"CANCELLED"}
    assert driver.reports == [({"WARNING"}, "bind cancelled")]
    assert session.jobs == {} and session.job_errors == {}  # Esc is no failure
    assert state_of(target) == before and data_counts() == counts
    # Run to the end the same way, it binds.
    driver = Driver()
    driver.reports = []
    driver._begin(bpy.context)
    driver._timer = bpy.context.window_manager.event_timer_add(0.01, window=None)
    driver._points_per_step = 64
    while (result := driver.modal(bpy.context, _Event("TIMER"))) == {"RUNNING_MODAL"}:
        pass
    assert result == {"FINISHED"} and api.binding_info(target)["target_vertices"] == 642


def test_file_saved_after_a_cancelled_rebind_reopens_with_the_first_binding(scene, tmp_path,
                                                                            monkeypatch):
    binding = bind_module()
    monkeypatch.setattr(binding, "STEP_BYTES", 8 * 8 * 64)
    target, cage = bound_pair()
    api.bind(target, cage)
    cage.location = (0.0, 0.0, 0.25)
    bpy.context.view_layer.update()
    expected = evaluated_positions(target)
    bound = state_of(target)
    with pytest.raises(api.BindError, match="cancelled"):
        api.bind(target, cage, progress=lambda done, total: False)
    path = str(tmp_path / "after_cancel.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    target = bpy.data.objects["Target"]
    reopened = state_of(target)
    assert reopened["binding"] == bound["binding"] and reopened["modifiers"] == bound["modifiers"]
    np.testing.assert_allclose(evaluated_positions(target), expected, atol=1e-6)
    bpy.data.objects["Cage"].location = (0.0, 0.0, 0.5)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target) + [0, 0, 0.5],
                               atol=1e-5)
