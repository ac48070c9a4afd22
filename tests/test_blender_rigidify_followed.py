# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Rigidify, Fit Cage, Add Handle and Distortion Maps on the cage the targets follow (the evaluated
cage: shape keys, deforming modifiers), library data, bad settings and messages (bpy module)."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import add_shape_key, evaluated_positions, own_positions  # noqa: E402
from mathutils import Vector  # noqa: E402
from test_blender_rigidify import bound_character, pin, run, size_of  # noqa: E402

from mvc_cage_addon import api  # noqa: E402
from mvc_cage_addon.blender import binding, storage  # noqa: E402
from mvc_cage_addon.core.mvc import mean_value_coordinates  # noqa: E402

from points import spread_pins  # noqa: E402

# Cage positions are float32: 1e-5 of the cage size covers their rounding through a solve.
TOLERANCE = 1e-5


def rest_of(target):
    return storage.rest_cage_vertices(target), storage.cage_triangles(target).astype(np.int64)


def image(target, point, cage_positions):
    """Where the cage at cage_positions (V,3, cage local) takes a rest-space point (3,)."""
    rest, triangles = rest_of(target)
    weights = mean_value_coordinates(rest, triangles, np.asarray(point)[None], order=0).weights
    return weights[0] @ cage_positions


def interior_point(target):
    """A rest-space point well inside the cage (the centroid of the bound target)."""
    return own_positions(target).astype(float).mean(axis=0)


def moved_handle(cage, target, shown, size):
    """(point, handle): a handle added with the 3D cursor where the cage at shown (V,3, cage
    local) takes interior_point(target), so that it stands for that rest point; checked to
    appear at the cursor, then moved 0.1 size along x."""
    point = interior_point(target)
    cursor = cage.matrix_world @ Vector(image(target, point, shown).tolist())
    handle = api.add_handle(cage, cursor)
    assert np.abs(np.array(handle.matrix_world.translation) - np.array(cursor)).max() \
        <= TOLERANCE * size
    handle.location.x += 0.1 * size
    bpy.context.view_layer.update()
    return point, handle


def assert_solve_refused(cage, match, advice):
    """api.rigidify(cage) raises a RigidifyError matching match (a regular expression), the
    Rigidify operator reports an error line containing advice, and the cage is not written."""
    before = own_positions(cage).copy()
    with pytest.raises(api.RigidifyError, match=match):
        api.rigidify(cage)
    line = run(bpy.ops.mvc_cage.rigidify, cage)
    assert line.startswith("ERROR") and advice in line
    assert np.array_equal(own_positions(cage), before)


def key_positions(block):
    buffer = np.empty(len(block.data) * 3, dtype=np.float32)
    block.data.foreach_get("co", buffer)
    return buffer.reshape(-1, 3).astype(np.float64)


def pinned_character(rng, count, pin_count):
    """(cage, target, rest, size, pins): bound_character(rng, count=count) with pin_count pins
    spread over its cage; rest : (V,3) float64 cage positions, size : the cage's diagonal."""
    cage, target = bound_character(rng, count=count)
    rest = own_positions(cage).astype(float)
    pins = spread_pins(rest, pin_count)
    pin(cage, pins)
    return cage, target, rest, size_of(rest), pins


def add_armature(cage, offset=(0.0, 0.5, 0.0), scale=None):
    """An Armature modifier moving every cage vertex with one bone (posed by offset, in the
    bone's axes, and scale)."""
    bpy.ops.object.armature_add(location=(0.0, 0.0, 0.0))
    armature = bpy.context.active_object
    modifier = cage.modifiers.new("Arm", "ARMATURE")
    modifier.object = armature
    group = cage.vertex_groups.new(name="Bone")
    group.add(list(range(len(cage.data.vertices))), 1.0, "REPLACE")
    bone = armature.pose.bones["Bone"]
    bone.location = offset
    if scale is not None:
        bone.scale = scale
    bpy.context.view_layer.update()
    return armature


def test_armature_cage_handle_on_the_posed_cage_and_solve_refused(scene, rng):
    cage, target = bound_character(rng, count=80)
    size = size_of(own_positions(cage))
    pin(cage, spread_pins(own_positions(cage).astype(float), 5))
    add_armature(cage, offset=(0.0, 0.1 * size, 0.0))
    posed = evaluated_positions(cage)
    assert np.abs(posed - own_positions(cage)).max() > 0.09 * size  # the bone moves the cage
    # The handle is placed where the cage the target follows takes the point, not the unposed
    # mesh.
    point, handle = moved_handle(cage, target, posed, size)
    before = own_positions(cage).copy()
    assert_solve_refused(cage, "deformed by its modifier 'Arm' .Armature.",
                         "apply or disable the modifier")
    # Solving without writing is still possible, in the followed cage's space.
    result = api.rigidify(cage, write=False)
    assert np.abs(image(target, point, result["vertices"]) - np.array(handle.location)).max() \
        <= TOLERANCE * size
    # Fit Cage would write under the armature as well: refused, nothing written.
    goal = own_positions(target).astype(float) * np.array([1.2, 1.0, 0.9])
    with pytest.raises(api.RigidifyError, match="deformed by its modifier 'Arm'"):
        api.fit_cage(target, positions=goal)
    assert np.array_equal(own_positions(cage), before)
    # Switched off, the modifier no longer deforms the cage: the solve is written.
    cage.modifiers["Arm"].show_viewport = False
    bpy.context.view_layer.update()
    assert api.rigidify(cage)["constraint_residual"] < TOLERANCE


def test_shape_keyed_cage_meets_the_handle_and_pins_in_the_followed_mix(scene, rng):
    cage, target, rest, size, pins = pinned_character(rng, 80, 5)
    half = add_shape_key(cage, "Half", rest + np.array([0.0, 0.0, 0.2 * size]))
    half.value = 0.5
    cage.active_shape_key_index = 1  # the key being edited is not the one the target follows
    bpy.context.view_layer.update()
    shown = evaluated_positions(cage)
    point, handle = moved_handle(cage, target, shown, size)
    offset_before = key_positions(half) - key_positions(cage.data.shape_keys.key_blocks[0])
    result = api.rigidify(cage)
    bpy.context.view_layer.update()
    followed = evaluated_positions(cage)
    # The cage the target follows meets the hard handle and keeps its pins where they were.
    assert np.abs(image(target, point, followed) - np.array(handle.location)).max() \
        <= TOLERANCE * size
    assert np.abs(followed[pins] - shown[pins]).max() <= TOLERANCE * size
    assert np.abs(followed - result["vertices"]).max() <= TOLERANCE * size
    # Every key moved by the same displacement: the user's key keeps its offset.
    offset_after = key_positions(half) - key_positions(cage.data.shape_keys.key_blocks[0])
    assert np.abs(offset_after - offset_before).max() <= TOLERANCE * size
    # The solved pose keys every key block, so it plays back.
    api.rigidify(cage, keyframe=True)
    assert cage.data.shape_keys.animation_data is not None


def test_pins_moved_in_a_shape_key_are_the_pins(scene, rng):
    cage, target, rest, size, pins = pinned_character(rng, 80, 6)
    moved = rest.copy()
    moved[pins[:3], 0] += 0.2 * size
    add_shape_key(cage, "Pose", moved).value = 1.0
    cage.active_shape_key_index = 0  # Basis selected, as usual
    bpy.context.view_layer.update()
    shown = evaluated_positions(cage)
    result = api.rigidify(cage)
    bpy.context.view_layer.update()
    followed = evaluated_positions(cage)
    free = np.setdiff1d(np.arange(len(rest)), pins)
    # The pins stay where the key shows them, and the free vertices follow them.
    assert np.abs(followed[pins] - shown[pins]).max() <= TOLERANCE * size
    assert np.abs(followed[free] - shown[free]).max() > 0.01 * size
    assert "solved" in result["message"]


def test_fit_cage_with_shape_keys_matches_the_followed_target(scene, rng):
    cage, target = bound_character(rng, count=150)
    rest = own_positions(cage).astype(float)
    size = size_of(rest)
    add_shape_key(cage, "Lift", rest + np.array([0.0, 0.0, 0.3 * size])).value = 0.5
    bpy.context.view_layer.update()
    wanted_cage = rest * np.array([1.1, 1.0, 0.9])
    weights = storage.weights_view(target).T.astype(np.float64)
    goal = weights @ wanted_cage  # cage and target spaces agree (no transforms)
    fit = api.fit_cage(target, positions=goal)
    bpy.context.view_layer.update()
    assert np.abs(evaluated_positions(target) - goal).max() <= 1e-4 * size
    assert fit["misfit"] <= 1e-4


def test_distortion_maps_of_the_posed_cage(scene, rng):
    cage, target = bound_character(rng, count=80)
    rest = own_positions(cage).astype(float)
    info = api.distortion_maps(target)
    # At rest every inside vertex has det J = 1: the minimum is of those, not 0.
    assert info["volume_min"] == pytest.approx(1.0, abs=1e-6)
    assert info["stretch_max"] == pytest.approx(1.0, abs=1e-6)
    wide = add_shape_key(cage, "Wide", rest * np.array([2.0, 1.0, 1.0]))
    wide.value = 1.0
    cage.active_shape_key_index = 0
    bpy.context.view_layer.update()
    info = api.distortion_maps(target)
    volume = np.empty(len(target.data.vertices))
    target.data.attributes["mvc_volume"].data.foreach_get("value", volume)
    assert info["stretch_max"] == pytest.approx(2.0, abs=1e-4)
    assert info["volume_min"] == pytest.approx(2.0, abs=1e-4)
    assert np.abs(volume - 2.0).max() <= 1e-4
    # An armature scaling the cage: the maps describe what the target follows.
    wide.value = 0.0
    add_armature(cage, offset=(0.0, 0.0, 0.0), scale=(2.0, 1.0, 1.0))
    assert np.ptp(evaluated_positions(cage), axis=0)[0] > 1.9 * np.ptp(rest, axis=0)[0]
    info = api.distortion_maps(target)
    assert info["stretch_max"] == pytest.approx(2.0, abs=1e-4)


def _overridden_character(tmp_path, rng):
    """A file linking a collection "Char" (bound target and cage) from a library file, with a
    library override of it; returns the overridden cage."""
    cage, target = bound_character(rng, count=60)
    collection = bpy.data.collections.new("Char")
    bpy.context.scene.collection.children.link(collection)
    for obj in (cage, target):
        for user in obj.users_collection:
            user.objects.unlink(obj)
        collection.objects.link(obj)
    library = str(tmp_path / "lib.blend")
    bpy.ops.wm.save_as_mainfile(filepath=library)
    bpy.ops.wm.read_homefile(app_template="")
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    with bpy.data.libraries.load(library, link=True) as (_, linked):
        linked.collections = ["Char"]
    instance = bpy.data.objects.new("CharInstance", None)
    instance.instance_type = "COLLECTION"
    instance.instance_collection = linked.collections[0]
    bpy.context.scene.collection.objects.link(instance)
    bpy.context.view_layer.objects.active = instance
    instance.select_set(True)
    assert bpy.ops.object.make_override_library() == {"FINISHED"}
    bpy.context.view_layer.update()
    return next(o for o in bpy.data.objects if o.name.startswith("Cage") and o.override_library)


def test_overridden_cage_handle_in_a_local_collection_and_solve_refused(scene, rng, tmp_path):
    cage = _overridden_character(tmp_path, rng)
    assert cage.data.library is not None
    empties = len([o for o in bpy.data.objects if o.type == "EMPTY"])
    centre = cage.matrix_world @ Vector(
        own_positions(cage).astype(float).mean(axis=0).tolist())
    handle = api.add_handle(cage, centre)
    assert handle.users_collection == (bpy.context.scene.collection,)
    bpy.context.scene.cursor.location = centre
    assert run(bpy.ops.mvc_cage.add_handle, cage) == {"FINISHED"}
    now = [o for o in bpy.data.objects if o.type == "EMPTY"]
    assert len(now) == empties + 2 and all(o.users_collection for o in now)
    # The linked mesh is never written: the pose would be lost with the file.
    pin(cage, [0, 1, 2, 3])
    assert_solve_refused(cage, "linked from .*lib.blend.*would not be saved",
                         "make its mesh local")


@pytest.mark.parametrize("options, words", [
    ({"sample_count": 0}, "sample_count must be a whole number of at least 1, got 0"),
    ({"sample_count": -5}, "sample_count must be a whole number of at least 1, got -5"),
    ({"margin": 0.0}, "margin must be a positive number .in cage sizes., got 0.0"),
    ({"margin": -0.1}, "margin must be a positive number .in cage sizes., got -0.1"),
])
def test_bad_sampling_settings_are_refused(scene, rng, options, words):
    cage, _ = bound_character(rng, count=30)
    pin(cage, spread_pins(own_positions(cage).astype(float), 5))
    before = own_positions(cage).copy()
    with pytest.raises(api.RigidifyError, match=words):
        api.rigidify(cage, **options)
    assert np.array_equal(own_positions(cage), before)


def test_nan_pin_is_named_and_reports_are_printed_once(scene, rng, capfd):
    cage, _ = bound_character(rng, count=30)
    pins = spread_pins(own_positions(cage).astype(float), 5)
    pin(cage, pins)
    capfd.readouterr()
    assert run(bpy.ops.mvc_cage.rigidify, cage) == {"FINISHED"}
    printed = capfd.readouterr().out
    message = cage.mvc_rigidify.message
    assert printed.count(message) == 1, printed
    cage.data.vertices[int(pins[2])].co.x = float("nan")
    cage.data.update()
    with pytest.raises(api.RigidifyError,
                       match=f"the cage 'Cage' has NaN or infinite coordinates at vertex "
                             f"{int(pins[2])}$"):
        api.rigidify(cage)


def test_cage_with_generative_modifier_is_written_where_followed(scene, rng):
    # A Subdivision changes the topology: the target follows the own mesh, which is written.
    cage, target = bound_character(rng, count=40)
    size = size_of(own_positions(cage))
    cage.modifiers.new("Sub", "SUBSURF")
    point = interior_point(target)
    handle = api.add_handle(cage, cage.matrix_world @ Vector(point))
    pin(cage, spread_pins(own_positions(cage).astype(float), 5))
    handle.location.z += 0.05 * size
    bpy.context.view_layer.update()
    api.rigidify(cage)
    assert binding.followed_cage_local(cage).shape == own_positions(cage).shape
    assert np.abs(image(target, point, own_positions(cage).astype(float))
                  - np.array(handle.location)).max() <= TOLERANCE * size


def test_fit_frames_on_a_cage_with_an_animated_shape_key(scene, rng):
    from test_blender_rigidify import animated_sequence

    cage, target = bound_character(rng, count=150)
    rest = own_positions(cage).astype(float)
    size = size_of(rest)
    weights = storage.weights_view(target).T.astype(np.float64)
    source, posed = animated_sequence(rng, target, weights, rest)
    # The cage's own key, keyed 1 -> 0 over the range: each frame is written at its value.
    add_shape_key(cage, "Lift", rest + np.array([0.0, 0.0, 0.2 * size]),
                  keys=((1, 1.0), (5, 0.0)))
    scene_ = bpy.context.scene
    scene_.frame_set(3)
    result = api.fit_cage_frames(target, source, 1, 5)
    assert result["frames"] == [1, 2, 3, 4, 5] and scene_.frame_current == 3
    for frame in (1, 2, 4, 5):
        scene_.frame_set(frame)
        value = source.data.shape_keys.key_blocks["Pose"].value
        expected = weights @ (rest + value * (posed - rest))
        # float32 positions, least squares of 150 points for 60 cage vertices.
        assert np.abs(evaluated_positions(target) - expected).max() <= 1e-4 * size, frame
