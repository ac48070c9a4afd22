# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Live rigidify on frame changes beside an object whose visibility is keyed, from what the
user sees: scene.frame_set(f) over the frames ends (no crash) and the target is where the
cage solved at each frame puts it, with no one-frame lag.  Run in a fresh process: a nested
depsgraph update in a frame change crashed Blender there at the next frame change."""

import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from child_process import ROOT, run_python  # noqa: E402

FRAMES = (1, 2, 3, 4)

SCRIPT = r"""
import json, sys
sys.path[:0] = [{root!r}, {tests!r}, {tests_blender!r}]
import bpy, numpy as np
import mvc_cage_addon
mvc_cage_addon.register()
from blender_helpers import evaluated_positions
from mvc_cage_addon import api
from test_scripts_bake_live import live_shot
live_shot({path!r})
if {transformed!r}:
    # Spaces that differ: the cage rotated, scaled and parented to a moved Empty, the target
    # moved and turned, and a shape key of the cage showing at half its value.
    cage, target = bpy.data.objects["Cage"], bpy.data.objects["Target"]
    rig = bpy.data.objects.new("Rig", None)
    bpy.context.scene.collection.objects.link(rig)
    rig.location = (1.0, 2.0, 0.0)
    cage.parent = rig
    cage.rotation_euler = (0.3, 0.2, 0.5)
    cage.scale = (1.2, 1.0, 0.9)
    target.location = (0.5, -1.0, 0.2)
    target.rotation_euler = (0.0, 0.0, 0.4)
    cage.shape_key_add(name="Basis")
    lift = cage.shape_key_add(name="Lift")
    for point in lift.data:
        point.co.z += 0.2 * max(point.co.z, 0.0)
    lift.value = 0.5
if {blinker!r}:
    # Visibility keyed in the running Blender (not read from a file), as a user keys the eye or
    # camera icon: hidden until frame 3.
    blinker = bpy.data.objects.new("Blinker", None)
    bpy.context.scene.collection.objects.link(blinker)
    for frame, hidden in ((1, True), (3, False)):
        blinker.hide_render = blinker.hide_viewport = hidden
        blinker.keyframe_insert("hide_render", frame=frame)
        blinker.keyframe_insert("hide_viewport", frame=frame)
seen = {{}}
for frame in {frames!r}:
    bpy.context.scene.frame_set(frame)
    seen[frame] = evaluated_positions(bpy.data.objects["Target"]).tolist()
# Each frame's pose solved in a depsgraph update instead (Live turned on at that frame): what
# the target must show there.
cage, target = bpy.data.objects["Cage"], bpy.data.objects["Target"]
cage.mvc_rigidify.live = False
expected = {{}}
for frame in {frames!r}:
    bpy.context.scene.frame_set(frame)
    cage.mvc_rigidify.live = True
    bpy.context.view_layer.update()
    cage.mvc_rigidify.live = False
    expected[frame] = evaluated_positions(target).tolist()
print("RESULT " + json.dumps({{"seen": seen, "expected": expected}}), flush=True)
"""


@pytest.mark.parametrize("blinker, transformed", [(False, False), (True, False), (False, True)])
def test_frame_changes_beside_a_keyed_visibility_solve_each_frame(scene, tmp_path, blinker,
                                                                  transformed):
    script = SCRIPT.format(root=str(ROOT), tests=str(ROOT / "tests"),
                           tests_blender=str(ROOT / "tests" / "blender"),
                           path=str(tmp_path / "live.blend"), blinker=blinker,
                           transformed=transformed, frames=FRAMES)
    done = run_python(script, cwd=tmp_path)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    (line,) = [line for line in done.stdout.splitlines() if line.startswith("RESULT ")]
    result = json.loads(line[len("RESULT "):])
    seen = {int(k): np.array(v) for k, v in result["seen"].items()}
    expected = {int(k): np.array(v) for k, v in result["expected"].items()}
    assert np.abs(seen[1] - seen[4]).max() > 0.05  # the handle moves the target
    for frame in FRAMES:
        assert np.abs(seen[frame] - expected[frame]).max() < 1e-5, frame


def test_a_handle_disabled_in_viewports_stops_the_live_solve_and_says_so(scene, tmp_path,
                                                                         capfd):
    """The viewport does not evaluate a handle disabled in viewports (its matrix is of the last
    frame it was evaluated at): frame changes leave the cage as it is, its message and one
    console line name the handle, and enabling it solves the frame again."""
    from blender_helpers import evaluated_positions, positions_per_frame
    from test_scripts_bake_live import live_shot

    live_shot(tmp_path / "live.blend")
    target, cage = bpy.data.objects["Target"], bpy.data.objects["Cage"]
    handle = bpy.data.objects["MVC Handle"]
    solved = positions_per_frame(target, (1, 4))  # left at frame 4
    handle.hide_viewport = True
    capfd.readouterr()
    bpy.context.scene.frame_set(1)
    assert np.abs(evaluated_positions(target) - solved[4]).max() < 1e-5  # not re-solved
    bpy.context.scene.frame_set(2)
    message = ("live: not re-solved, its handle 'MVC Handle' is not in the viewport (disabled "
               "in viewports, or in a collection that is or is excluded): enable it, or switch "
               "Live off")
    assert cage.mvc_rigidify.message == message
    assert capfd.readouterr().out.count(f"MVC rigidify: 'Cage': {message}") == 1
    handle.hide_viewport = False
    bpy.context.scene.frame_set(1)
    assert np.abs(evaluated_positions(target) - solved[1]).max() < 1e-5
    assert not cage.mvc_rigidify.message.startswith("live: not re-solved")
