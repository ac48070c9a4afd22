# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Bakes that play back exactly, from what a pipeline sees: the baked file played without the
add-on's deformation equals the live result (modifiers above MVC Cage included once), a second
bake of a baked file equals the first, the modifier is found whatever its name, Alembic holds
what the render shows, and bad outputs and bind warnings are said before and as the panel does."""

import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import add_shape_key, own_positions, positions_per_frame  # noqa: E402
from test_scripts_batch import (  # noqa: E402
    MODES,
    SCRIPTS,
    TOLERANCE,
    bake_npz,
    bind_shot,
    expected_at,
    leftovers,
    make_scene,
    run,
)

from mvc_cage_addon import api  # noqa: E402


@pytest.fixture
def bound_file(scene, tmp_path, capfd):
    """A .blend with Ball and Pebble bound to Cage by bind.py."""
    return bind_shot(tmp_path, capfd, "blender")


def bake_script():
    sys.path.insert(0, str(SCRIPTS))
    import bake

    return bake


def cage_modifiers(obj) -> list:
    """The MVC Cage modifiers as a user tells them: Geometry Nodes with the add-on's group."""
    return [m for m in obj.modifiers
            if m.type == "NODES" and m.node_group and m.node_group.name.startswith("MVC Cage")]


def playback(path, name: str, frames) -> dict:
    """The positions a baked file plays, with the MVC Cage modifiers removed from the stack (as
    if the add-on were absent: nothing of the binding can take part)."""
    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj = bpy.data.objects[name]
    for modifier in cage_modifiers(obj):
        obj.modifiers.remove(modifier)
    return positions_per_frame(obj, frames)


def add_displace_above(obj, strength: float = 0.2):
    """A Displace (no texture: every vertex along its normal by strength * 0.5) at the top."""
    displace = obj.modifiers.new("Displace", "DISPLACE")
    displace.strength = strength
    obj.modifiers.move(len(obj.modifiers) - 1, 0)
    return displace


@pytest.mark.parametrize("mode", MODES)
def test_shape_keys_over_a_displace_above_play_back_once(bound_file, tmp_path, capfd, mode):
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    ball = bpy.data.objects["Ball"]
    add_displace_above(ball)
    bpy.ops.wm.save_mainfile()
    live = positions_per_frame(ball, (2, 4))
    # The Displace does move the mesh (0.1 along the normals) on top of the cage.
    assert np.abs(np.linalg.norm(live[4] - expected_at("Ball", 4), axis=1) - 0.1).max() < 1e-4
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    output = tmp_path / "keys.blend"
    code, out = run(mode, "bake.py", bound_file, ["--targets", "Ball", "--frames", "2", "4",
                                                   "--shape-keys", "--output", str(output)], capfd)
    assert code == 0, out
    assert "baking 1 target(s) over frames 2 to 4" in out, out
    assert "turned off for playback (the keys hold them): Displace, MVC Cage" in out, out
    played = playback(output, "Ball", (2, 4))
    for frame in (2, 4):
        assert np.abs(played[frame] - live[frame]).max() < TOLERANCE, frame
    ball = bpy.data.objects["Ball"]
    assert not ball.modifiers["Displace"].show_viewport
    assert not ball.modifiers["Displace"].show_render


def test_a_modifier_below_stays_on_and_plays_on_the_bake(bound_file, tmp_path, capfd):
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    ball = bpy.data.objects["Ball"]
    ball.modifiers.new("Below", "DISPLACE").strength = 0.1
    bpy.ops.wm.save_mainfile()
    live = positions_per_frame(ball, (3,))
    code, out = run("blender", "bake.py", bound_file,
                    ["--targets", "Ball", "--frames", "3", "3", "--shape-keys"], capfd)
    assert code == 0, out
    played = playback(bound_file, "Ball", (3,))
    assert bpy.data.objects["Ball"].modifiers["Below"].show_viewport
    assert np.abs(played[3] - live[3]).max() < TOLERANCE


def test_a_rebake_of_a_baked_file_equals_the_first_bake(bound_file, tmp_path, capfd):
    """The corrective key the first bake muted for playback takes part in every later bake."""
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    ball = bpy.data.objects["Ball"]
    add_shape_key(ball, "Bulge", own_positions(ball) * [1.3, 1.0, 1.0]).value = 1.0
    ball.shape_key_add(name="Muted by the user").mute = True
    ball.active_shape_key_index = 1
    add_displace_above(ball, 0.1)
    bpy.ops.wm.save_mainfile()
    live = positions_per_frame(ball, (2, 3, 4))
    code, out = run("blender", "bake.py", bound_file,
                    ["--targets", "Ball", "--frames", "2", "4", "--shape-keys"], capfd)
    assert code == 0, out
    first = playback(bound_file, "Ball", (2, 3, 4))
    for frame in (2, 3, 4):
        assert np.abs(first[frame] - live[frame]).max() < TOLERANCE

    # To npz from the baked file: the live result with the corrective, not without (0.15 off).
    baked = bake_npz(bound_file, ["Ball"], (2, 4), capfd)[0]["Ball"]
    for index, frame in enumerate((2, 3, 4)):
        assert np.abs(baked[index] - live[frame]).max() < TOLERANCE, frame
    # The npz bake leaves the file's playback as it was.
    ball = bpy.data.objects["Ball"]
    assert ball.data.shape_keys.key_blocks["Bulge"].mute
    assert not ball.modifiers["Displace"].show_viewport

    # To shape keys again, over the same file: the same playback as the first bake.
    code, out = run("blender", "bake.py", bound_file,
                    ["--targets", "Ball", "--frames", "2", "4", "--shape-keys"], capfd)
    assert code == 0, out
    second = playback(bound_file, "Ball", (2, 3, 4))
    for frame in (2, 3, 4):
        assert np.abs(second[frame] - first[frame]).max() < 1e-6, frame
    # The user's own state is what the record gives back: Bulge on, the other key muted by
    # the user, the active key kept.
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    ball = bpy.data.objects["Ball"]
    keys = ball.data.shape_keys.key_blocks
    assert [k.name for k in keys] == ["Basis", "Bulge", "Muted by the user", "MVC bake 2",
                                      "MVC bake 3", "MVC bake 4"]
    assert ball.active_shape_key.name == "Bulge"
    restored = {(getattr(owner, "name", ""), attribute): value
                for owner, attribute, value in bake_script().user_state(ball)}
    assert restored[("Bulge", "mute")] is False
    assert ("Muted by the user", "mute") not in restored  # muted before: left muted
    assert restored[("Displace", "show_viewport")] is True
    assert restored[("MVC Cage", "show_render")] is True


def test_the_modifier_is_found_by_type_whatever_its_name(bound_file, tmp_path, capfd):
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    ball = bpy.data.objects["Ball"]
    (modifier,) = cage_modifiers(ball)
    modifier.name = "Body cage"
    ball.modifiers.new("Subdivision", "SUBSURF")
    bpy.ops.wm.save_mainfile()
    baked = bake_npz(bound_file, ["Ball"], (5, 5), capfd)[0]["Ball"]
    assert baked.shape == (1, 162, 3)
    assert np.abs(baked[0] - expected_at("Ball", 5)).max() < TOLERANCE
    output = tmp_path / "keys.blend"
    code, out = run("blender", "bake.py", bound_file, ["--targets", "Ball", "--frames", "5", "5",
                                                        "--shape-keys", "--output", str(output)],
                    capfd)
    assert code == 0, out
    bpy.ops.wm.open_mainfile(filepath=str(output))
    ball = bpy.data.objects["Ball"]
    assert not ball.modifiers["Body cage"].show_viewport
    assert ball.modifiers["Subdivision"].show_viewport  # below: it plays on the bake
    assert api.cage_modifiers(ball) == [ball.modifiers["Body cage"]]


def test_alembic_holds_what_the_render_shows(bound_file, tmp_path, capfd):
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    ball = bpy.data.objects["Ball"]
    subdivision = ball.modifiers.new("Subdivision", "SUBSURF")
    subdivision.levels = subdivision.render_levels = 1
    bpy.ops.wm.save_mainfile()
    rendered = positions_per_frame(ball, (6,))[6]
    assert len(rendered) > 162
    abc = tmp_path / "shot.abc"
    code, out = run("blender", "bake.py", bound_file,
                    ["--targets", "Ball", "--frames", "6", "6", "--alembic", str(abc)], capfd)
    assert code == 0, out
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    before = set(bpy.data.objects)
    bpy.ops.wm.alembic_import(filepath=str(abc))
    (imported,) = [obj for obj in bpy.data.objects if obj not in before]
    positions = positions_per_frame(imported, (6,))[6]
    assert positions.shape == rendered.shape
    # The importer may turn the axes; match by sorted coordinates of the same point set.
    matrix = np.array(imported.matrix_world)[:3, :3]
    world = positions @ matrix.T
    assert np.abs(np.sort(world, axis=0) - np.sort(rendered, axis=0)).max() < TOLERANCE


@pytest.mark.parametrize("mode", MODES)
def test_an_unwritable_output_folder_is_refused_before_any_work(bound_file, tmp_path, capfd,
                                                                 mode):
    # /proc takes no new files, for root too (a chmod'ed folder would not stop root).
    for option, path in (("--npz", "/proc/cache.npz"), ("--alembic", "/proc/shot.abc")):
        code, out = run(mode, "bake.py", bound_file,
                        ["--targets", "Ball", "--frames", "1", "3", option, path], capfd)
        assert code == 2, out
        errors = [line for line in out.splitlines() if "error" in line]
        assert errors == [f"bake.py: error: {option}: cannot write to the folder /proc: "
                          "Permission denied"] or (len(errors) == 1 and "cannot write to the "
                                                   "folder /proc" in errors[0]), out
        assert "baking" not in out and "frame 1" not in out
    code, out = run(mode, "bake.py", bound_file,
                    ["--targets", "Ball", "--frames", "1", "3", "--shape-keys", "--output",
                     "/proc/keys.blend"], capfd)
    assert code == 2 and "cannot write to the folder /proc" in out and "baking" not in out, out


@pytest.mark.parametrize("mode", MODES)
def test_bind_prints_the_warnings_the_panel_shows(scene, tmp_path, capfd, mode):
    shot = tmp_path / "open.blend"
    make_scene(shot, open_cage=True)
    code, out = run(mode, "bind.py", shot, ["--cage", "Cage", "--targets", "Ball", "--allow-open",
                                            "--output", str(tmp_path / "bound.blend")], capfd)
    assert code == 0, out
    warning = [line for line in out.splitlines() if "warning: 'Ball': the cage is open" in line]
    assert len(warning) == 1 and "its weights miss the mesh by up to" in warning[0], out

    # Far away from the cage: no vertex inside.
    make_scene(shot)
    bpy.ops.wm.open_mainfile(filepath=str(shot))
    bpy.data.objects["Pebble"].location = (10.0, 0.0, 0.0)
    bpy.ops.wm.save_mainfile()
    code, out = run(mode, "bind.py", shot, ["--cage", "Cage", "--targets", "Pebble", "--output",
                                            str(tmp_path / "far.blend")], capfd)
    assert code == 0, out
    assert "warning: 'Pebble': no vertex lies inside the cage (162 of 162 outside)" in out, out
    assert leftovers(tmp_path) == []


def test_a_wrong_object_type_is_named_with_its_article(scene, tmp_path, capfd):
    shot = tmp_path / "shot.blend"
    make_scene(shot)
    bpy.ops.wm.open_mainfile(filepath=str(shot))
    rig = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
    bpy.context.scene.collection.objects.link(rig)
    bpy.ops.wm.save_mainfile()
    code, out = run("blender", "bind.py", shot, ["--cage", "Rig", "--targets", "Ball"], capfd)
    assert code == 2 and "the cage 'Rig' is an armature, not a mesh" in out, out


def test_a_toggle_changed_after_a_bake_is_left_as_the_user_set_it(bound_file, tmp_path, capfd):
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    add_displace_above(bpy.data.objects["Ball"])
    bpy.ops.wm.save_mainfile()
    code, out = run("blender", "bake.py", bound_file,
                    ["--targets", "Ball", "--frames", "2", "2", "--shape-keys"], capfd)
    assert code == 0, out
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    ball = bpy.data.objects["Ball"]
    ball.modifiers["Displace"].show_render = True  # the user's own change since the bake
    bpy.ops.wm.save_mainfile()
    restored = {(owner.name, attribute) for owner, attribute, _ in
                bake_script().user_state(ball) if hasattr(owner, "name")}
    assert ("Displace", "show_viewport") in restored
    assert ("Displace", "show_render") not in restored  # not as the bake left it: the user's


def add_keyed_shape_key(obj, name: str, positions: np.ndarray, keys) -> None:
    """A shape key holding `positions` (object space), its value keyed at (frame, value)."""
    if obj.data.shape_keys is None:
        obj.shape_key_add(name="Basis")
    key = obj.shape_key_add(name=name)
    key.data.foreach_set("co", positions.astype(np.float32).ravel())
    for frame, value in keys:
        key.value = value
        key.keyframe_insert("value", frame=frame)


@pytest.mark.parametrize("option", ["--npz", "--shape-keys"])
def test_a_frame_with_a_nan_cage_vertex_stops_the_bake_before_writing(bound_file, tmp_path,
                                                                      capfd, option):
    """A cage shape key with a NaN vertex (a broken corrective) keyed on at frame 3: exit 1
    naming the frame and the vertex, and no output."""
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    cage = bpy.data.objects["Cage"]
    broken = own_positions(cage).astype(float)
    broken[3] = np.nan
    add_keyed_shape_key(cage, "Broken", broken, ((1, 0.0), (2, 0.0), (3, 1.0)))
    bpy.context.scene.frame_set(1)
    path = tmp_path / "broken.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    output = tmp_path / ("cache.npz" if option == "--npz" else "keys.blend")
    extra = [str(output)] if option == "--npz" else ["--output", str(output)]
    code, out = run("blender", "bake.py", path,
                    ["--targets", "Ball", "--frames", "1", "3", option, *extra], capfd)
    assert code == 1, out
    assert ("error: frame 3: 'Ball': the cage 'Cage' has NaN or infinite coordinates at "
            "vertex 3") in out, out
    assert not output.exists()


def test_non_finite_positions_stop_the_bake_whatever_made_them(bound_file, tmp_path, capfd):
    """A modifier above MVC Cage making the mesh NaN at frame 2: the binding is fine, the
    positions are not; exit 1 naming the frame, nothing written."""
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    ball = bpy.data.objects["Ball"]
    displace = add_displace_above(ball, 0.0)
    for frame, strength in ((1, 0.0), (2, float("nan"))):
        displace.strength = strength
        displace.keyframe_insert("strength", frame=frame)
    path = tmp_path / "nan_above.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    output = tmp_path / "cache.npz"
    code, out = run("blender", "bake.py", path,
                    ["--targets", "Ball", "--frames", "1", "3", "--npz", str(output)], capfd)
    assert code == 1, out
    assert "error: frame 2: 'Ball': " in out and "are NaN or infinite" in out, out
    assert not output.exists()
