# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""scripts/bake.py with a Live rigidify cage driven by an animated handle, from what a pipeline
sees: every output mode holds, at each frame, the target as `scene.frame_set(frame)` shows it in
the viewport (the cage re-solved for that frame), and an Alembic bake that cannot re-solve a
frame exits 1 naming the frames, writing nothing."""

from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import (  # noqa: E402
    box_cage,
    own_positions,
    positions_per_frame,
    reset_scene,
    sphere_target,
)
from test_scripts_bake_exact import playback  # noqa: E402
from test_scripts_batch import TOLERANCE, run  # noqa: E402

from mvc_cage_addon import api  # noqa: E402

FRAMES = (1, 2, 3, 4)


def live_shot(path: Path, handle_hidden: str = "") -> Path:
    """A .blend: Target bound to a box Cage with Live on, its bottom pinned and one handle
    moving up and to the side from frame 1 to 4, the viewport left at frame 3.  handle_hidden
    "object": the handle disabled in renders; "collection": it is in a collection that is."""
    reset_scene()
    target, cage = sphere_target(), box_cage(size=2.0)
    api.bind(target, cage)
    rest = own_positions(cage).astype(float)
    cage.vertex_groups.new(name="mvc_pin").add(np.flatnonzero(rest[:, 2] < 0).tolist(), 1.0,
                                               "REPLACE")
    handle = api.add_handle(cage, (0.0, 0.0, 0.6))
    handle.keyframe_insert("location", frame=1)
    handle.location = (0.6, 0.0, 0.8)
    handle.keyframe_insert("location", frame=4)
    if handle_hidden == "object":
        handle.hide_render = True
    elif handle_hidden in ("collection", "excluded"):
        # In Controls, inside Rig: Rig disabled in renders, or excluded from the view layer.
        rig, controls = bpy.data.collections.new("Rig"), bpy.data.collections.new("Controls")
        bpy.context.scene.collection.children.link(rig)
        rig.children.link(controls)
        for owner in list(handle.users_collection):
            owner.objects.unlink(handle)
        controls.objects.link(handle)
        if handle_hidden == "collection":
            rig.hide_render = True
        else:
            bpy.context.view_layer.layer_collection.children["Rig"].exclude = True
    cage.mvc_rigidify.live = True
    bpy.context.scene.frame_set(3)
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def viewport_positions(path: Path) -> dict:
    """{frame: (n,3) Target positions} as scene.frame_set shows them, the file freshly opened."""
    bpy.ops.wm.open_mainfile(filepath=str(path))
    positions = positions_per_frame(bpy.data.objects["Target"], FRAMES)
    # The handle drives the cage: the target's frames differ (a bake of frame 3's pose would not).
    assert np.abs(positions[1] - positions[3]).max() > 0.05
    assert np.abs(positions[4] - positions[3]).max() > 0.05
    return positions


def bake(path: Path, output: list[str], capfd, mode: str = "blender") -> tuple[int, str]:
    return run(mode, "bake.py", path, ["--targets", "Target", "--frames", "1", "4", *output],
               capfd)


@pytest.mark.parametrize("mode", ["subprocess", "blender"])
def test_npz_holds_each_frame_solved_as_the_viewport_does(scene, tmp_path, capfd, mode):
    shot = live_shot(tmp_path / "live.blend", handle_hidden="object")
    expected = viewport_positions(shot)
    code, out = bake(shot, ["--npz", str(tmp_path / "cache.npz")], capfd, mode)
    assert code == 0, out
    assert "MVC rigidify: render frame" not in out
    with np.load(tmp_path / "cache.npz") as cache:
        baked = cache["Target"]
    for index, frame in enumerate(FRAMES):
        assert np.abs(baked[index] - expected[frame]).max() < TOLERANCE, frame


def test_shape_keys_play_back_each_frame_solved_as_the_viewport_does(scene, tmp_path, capfd):
    shot = live_shot(tmp_path / "live.blend")
    expected = viewport_positions(shot)
    code, out = bake(shot, ["--shape-keys", "--output", str(tmp_path / "baked.blend")], capfd)
    assert code == 0, out
    played = playback(tmp_path / "baked.blend", "Target", FRAMES)
    for frame in FRAMES:
        assert np.abs(played[frame] - expected[frame]).max() < TOLERANCE, frame


def alembic_positions(path: Path, abc: Path) -> dict:
    """{frame: (n,3) positions} of the Alembic file imported into path's scene, in the target's
    space (the importer turns the axes: its object matrix turns them back)."""
    bpy.ops.wm.open_mainfile(filepath=str(path))
    bpy.data.objects["Cage"].mvc_rigidify.live = False  # the imported mesh alone plays
    before = set(bpy.data.objects)
    bpy.ops.wm.alembic_import(filepath=str(abc))
    (imported,) = [obj for obj in bpy.data.objects if obj not in before]
    matrix = np.array(imported.matrix_world)[:3, :3]
    return {frame: positions @ matrix.T
            for frame, positions in positions_per_frame(imported, FRAMES).items()}


@pytest.mark.parametrize("handle_hidden", ["", "object", "collection"])
def test_alembic_holds_each_frame_solved_as_the_viewport_does(scene, tmp_path, capfd,
                                                              handle_hidden):
    """Also with the handle, or a collection holding it, disabled in renders (the exporter's
    evaluation would not hold it): the bake enables them in renders meanwhile and gives them
    back disabled."""
    shot = live_shot(tmp_path / "live.blend", handle_hidden)
    expected = viewport_positions(shot)
    abc = tmp_path / "shot.abc"
    code, out = bake(shot, ["--alembic", str(abc)], capfd)
    assert code == 0, out
    assert "MVC rigidify: render frame" not in out
    assert bpy.data.objects["MVC Handle"].hide_render == (handle_hidden == "object")
    rig = bpy.data.collections.get("Rig")
    assert (rig is not None and rig.hide_render) == (handle_hidden == "collection")
    exported = alembic_positions(shot, abc)
    for frame in FRAMES:
        assert np.abs(exported[frame] - expected[frame]).max() < TOLERANCE, frame


def test_alembic_that_cannot_solve_a_frame_exits_1_naming_the_frames(scene, tmp_path, capfd):
    """The handle in a collection excluded from the view layer: the exporter's frames other
    than the last one the bake's check set (4) would hold frame 4's pose; nothing is written,
    and the line says what to do."""
    shot = live_shot(tmp_path / "live.blend", handle_hidden="excluded")
    abc = tmp_path / "shot.abc"
    code, out = bake(shot, ["--alembic", str(abc)], capfd)
    assert code == 1, out
    assert "render frame 2, live cage 'Cage': not re-solved, its handle 'MVC Handle'" in out
    assert ("frames 1, 2, 3 would hold a stale pose of the live cage(s) 'Cage': a handle is not "
            "in the render's evaluation (in a collection excluded from the view layer") in out
    assert "Key Result, or scripts/rigidify.py --frames" in out
    assert not abc.exists() and not [p for p in tmp_path.iterdir() if ".partial" in p.name]

