# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Binding under the bpy module: live deformation, unbind, strength, mask, sharing a cage."""


import numpy as np
import pytest

bpy = pytest.importorskip("bpy")


from blender_helpers import (  # noqa: E402
    POSITION_TOLERANCE,
    box_cage,
    drive_strength,
    evaluated_positions,
    key_setting,
    mesh_object,
    move_control,
    own_positions,
    set_vertices,
    sphere_target,
)

from mvc_cage_addon import (  # noqa: E402
    api,
)
from mvc_cage_addon.blender import (  # noqa: E402
    live_update,
    state,
    storage,
)
from mvc_cage_addon.core.mvc import (  # noqa: E402
    mean_value_coordinates,
)

from cages import (  # noqa: E402
    DATA,
    character,
    read_obj,
)


def size_of(points):
    return float(np.linalg.norm(np.ptp(points, axis=0)))


def test_bind_leaves_the_mesh_in_place_and_reports(scene):
    target, cage = sphere_target(), box_cage()
    info = api.bind(target, cage)
    assert info["target_vertices"] == len(target.data.vertices)
    assert info["cage_vertices"] == 8 and info["cage_triangles"] == 12
    assert info["inside"] == len(target.data.vertices) and info["outside"] == 0
    assert info["residual"] < 1e-12
    assert info["memory_bytes"] == len(target.data.vertices) * 8 * 4
    bpy.context.view_layer.update()
    rest = own_positions(target)
    np.testing.assert_allclose(evaluated_positions(target), rest, atol=1e-6)
    assert target.modifiers["MVC Cage"].type == "NODES"


def test_affine_cage_motion_moves_the_target_affinely(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    rest = own_positions(target).astype(float)
    rng = np.random.default_rng(1)
    linear = np.eye(3) + 0.3 * rng.normal(size=(3, 3))
    shift = np.array([0.5, -1.0, 2.0])
    cage_rest = own_positions(cage).astype(float)
    set_vertices(cage, cage_rest @ linear.T + shift)
    bpy.context.view_layer.update()
    expected = rest @ linear.T + shift
    error = np.abs(evaluated_positions(target) - expected).max()
    assert error < POSITION_TOLERANCE * size_of(rest)
    # The mesh's own positions never change.
    np.testing.assert_array_equal(own_positions(target), rest.astype(np.float32))


def test_object_transforms_and_parenting(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    rest = own_positions(target).astype(float)
    cage.location = (1.0, 0.0, 0.0)
    bpy.context.view_layer.update()
    moved = evaluated_positions(target)
    np.testing.assert_allclose(moved, rest + [1.0, 0.0, 0.0], atol=POSITION_TOLERANCE)
    # Cage parented to the target: moving and rotating the target moves both rigidly.
    cage.location = (0.0, 0.0, 0.0)
    cage.parent = target
    target.location = (3.0, 2.0, 1.0)
    target.rotation_euler = (0.3, 0.2, 0.1)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(target), rest, atol=POSITION_TOLERANCE)


def test_unbind_restores_exactly(scene):
    target, cage = sphere_target(), box_cage()
    before = own_positions(target).copy()
    attributes_before = sorted(a.name for a in target.data.attributes)
    ids_before = (len(bpy.data.objects), len(bpy.data.meshes))
    api.bind(target, cage)
    cage.scale = (1.5, 1.0, 0.7)
    bpy.context.view_layer.update()
    assert np.abs(evaluated_positions(target) - before).max() > 0.05
    assert api.unbind(target)
    bpy.context.view_layer.update()
    assert api.binding_info(target) is None
    assert len(target.modifiers) == 0
    assert sorted(a.name for a in target.data.attributes) == attributes_before
    assert (len(bpy.data.objects), len(bpy.data.meshes)) == ids_before  # no carrier left
    np.testing.assert_array_equal(evaluated_positions(target).astype(np.float32), before)
    np.testing.assert_array_equal(own_positions(target), before)


def test_animated_cage_deforms_at_every_frame(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    rest = own_positions(target).astype(float)
    for frame, x in ((1, 0.0), (10, 2.0), (20, -1.0)):
        cage.location = (x, 0.0, 0.0)
        cage.keyframe_insert("location", frame=frame)
    scene_ = bpy.context.scene
    for frame, x in ((20, -1.0), (1, 0.0), (10, 2.0)):
        scene_.frame_set(frame)
        np.testing.assert_allclose(evaluated_positions(target), rest + [x, 0.0, 0.0],
                                   atol=POSITION_TOLERANCE)


def test_edit_of_cage_mesh_and_shape_keys(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    rest = own_positions(target).astype(float)
    cage.shape_key_add(name="Basis")
    key = cage.shape_key_add(name="Stretch")
    for point in key.data:
        point.co.z *= 2.0
    key.value = 1.0
    bpy.context.view_layer.update()
    expected = rest * [1.0, 1.0, 2.0]
    np.testing.assert_allclose(evaluated_positions(target), expected, atol=POSITION_TOLERANCE)


def rig_cage(cage):
    """An armature "Rig" with one bone along z; every cage vertex follows the bone fully."""
    rig = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
    bpy.context.scene.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    bone = rig.data.edit_bones.new("Bone")
    bone.head, bone.tail = (0.0, 0.0, -1.0), (0.0, 0.0, 1.0)
    bpy.ops.object.mode_set(mode="OBJECT")
    group = cage.vertex_groups.new(name="Bone")
    group.add(range(len(cage.data.vertices)), 1.0, "REPLACE")
    cage.modifiers.new("Armature", "ARMATURE").object = rig
    return rig


def test_armature_on_the_cage_posed_and_animated(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    rest = own_positions(target).astype(float)
    rig = rig_cage(cage)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(target), rest, atol=POSITION_TOLERANCE)
    pose_bone = rig.pose.bones["Bone"]
    pose_bone.location = (0.0, 0.3, 0.0)  # bone-local y runs along the bone: world +z
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(target), rest + [0.0, 0.0, 0.3],
                               atol=POSITION_TOLERANCE)
    # A keyframed bone scale: the cage scales about the bone's head (then moves by the pose
    # location), and so does the target.
    for frame, scale in ((1, 1.0), (10, 1.5)):
        pose_bone.scale = (scale, scale, scale)
        pose_bone.keyframe_insert("scale", frame=frame)
    bpy.context.scene.frame_set(10)
    head = np.array([0.0, 0.0, -1.0])
    expected = head + 1.5 * (rest - head) + [0.0, 0.0, 0.3]
    np.testing.assert_allclose(evaluated_positions(target), expected, atol=POSITION_TOLERANCE)


def test_edit_mode_edits_of_the_cage(scene):
    import bmesh

    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    rest = own_positions(target).astype(float)
    bpy.context.view_layer.objects.active = cage
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        edit = bmesh.from_edit_mesh(cage.data)
        for vertex in edit.verts:
            vertex.co.x *= 2.0
        bmesh.update_edit_mesh(cage.data)
        bpy.context.view_layer.update()
        np.testing.assert_allclose(evaluated_positions(target), rest * [2.0, 1.0, 1.0],
                                   atol=POSITION_TOLERANCE)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")


def test_strength_and_mask(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    rest = own_positions(target).astype(float)
    cage.location = (1.0, 0.0, 0.0)
    target.mvc_cage.strength = 0.25
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(target), rest + [0.25, 0, 0],
                               atol=POSITION_TOLERANCE)
    target.mvc_cage.strength = 1.0
    group = target.vertex_groups.new(name="Top")
    top = [i for i, p in enumerate(rest) if p[2] > 0]
    group.add(top, 1.0, "REPLACE")
    target.mvc_cage.vertex_group = "Top"
    bpy.context.view_layer.update()
    moved = evaluated_positions(target) - rest
    is_top = rest[:, 2] > 0
    np.testing.assert_allclose(moved[is_top], [[1.0, 0, 0]] * is_top.sum(), atol=1e-5)
    np.testing.assert_allclose(moved[~is_top], 0.0, atol=1e-6)
    target.mvc_cage.invert_mask = True
    bpy.context.view_layer.update()
    moved = evaluated_positions(target) - rest
    np.testing.assert_allclose(moved[is_top], 0.0, atol=1e-6)
    np.testing.assert_allclose(moved[~is_top], [[1.0, 0, 0]] * (~is_top).sum(), atol=1e-5)


def test_keyed_strength_and_toggles_reach_the_mesh_at_every_frame(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    rest = own_positions(target).astype(float)
    cage.location = (1.0, 0.0, 0.0)
    # What I over the panel's fields keys: Strength 0 at frame 1 to 1 at frame 5, and the
    # Viewport toggle off until frame 3.
    key_setting(target, "strength", ((1, 0.0), (5, 1.0)))
    key_setting(target, "show_viewport", ((1, False), (3, True)))
    scene_ = bpy.context.scene
    for frame, strength, shown in ((1, 0.0, False), (3, 0.5, True), (4, 0.75, True),
                                   (2, 0.25, False), (5, 1.0, True)):
        scene_.frame_set(frame)
        assert target.mvc_cage.strength == pytest.approx(strength), frame
        moved = strength if shown else 0.0
        np.testing.assert_allclose(evaluated_positions(target), rest + [moved, 0, 0],
                                   atol=POSITION_TOLERANCE, err_msg=f"frame {frame}")


def driven_target():
    """A target bound to a box cage moved by +1 in x, its Strength driven by a control (at 0),
    on frame 1: (target, its rest positions (N,3), the control)."""
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    rest = own_positions(target).astype(float)
    cage.location = (1.0, 0.0, 0.0)
    control = drive_strength(target)
    bpy.context.scene.frame_set(1)
    return target, rest, control


def test_a_driven_strength_follows_its_control(scene):
    target, rest, control = driven_target()
    for amount in (0.3, 0.8):  # the control changes with no frame change (a rig posed)
        move_control(control, amount)
        np.testing.assert_allclose(evaluated_positions(target), rest + [amount, 0, 0],
                                   atol=POSITION_TOLERANCE, err_msg=f"amount {amount}")


def test_several_targets_share_a_cage_and_several_cages(scene):
    cage_a, cage_b = box_cage("CageA"), box_cage("CageB", size=3.0)
    first, second = sphere_target("First"), sphere_target("Second", radius=0.4)
    third = sphere_target("Third", radius=0.5, subdivisions=1)
    for target, cage in ((first, cage_a), (second, cage_a), (third, cage_b)):
        api.bind(target, cage)
    rests = {t.name: own_positions(t).astype(float) for t in (first, second, third)}
    cage_a.location = (0.0, 1.0, 0.0)
    cage_b.location = (0.0, 0.0, -2.0)
    bpy.context.view_layer.update()
    for target, shift in ((first, [0, 1, 0]), (second, [0, 1, 0]), (third, [0, 0, -2])):
        np.testing.assert_allclose(evaluated_positions(target), rests[target.name] + shift,
                                   atol=POSITION_TOLERANCE)


def test_quad_cage_with_nonconvex_shape_matches_the_core(scene):
    vertices, triangles = character()
    cage = mesh_object("Character", vertices, triangles)
    rng = np.random.default_rng(3)
    points = rng.uniform(vertices.min(0), vertices.max(0), (300, 3))
    target = mesh_object("Cloud", points)
    api.bind(target, cage)
    posed = vertices + rng.normal(scale=0.1, size=vertices.shape)
    set_vertices(cage, posed)
    bpy.context.view_layer.update()
    expected = mean_value_coordinates(vertices, triangles, points, order=0).weights @ posed
    error = np.abs(evaluated_positions(target) - expected).max()
    assert error < POSITION_TOLERANCE * size_of(posed)


def test_single_vertex_edits_update_incrementally_and_exactly(scene):
    from mvc_cage_addon.blender import live_update, state, storage

    vertices, triangles = character()
    cage = mesh_object("Character", vertices, triangles)
    rng = np.random.default_rng(5)
    target = mesh_object("Cloud", rng.uniform(vertices.min(0), vertices.max(0), (400, 3)))
    api.bind(target, cage)
    weights = storage.weights_view(target).T.astype(np.float64)
    posed = vertices.copy()
    increments = []
    for step in range(40):  # past INCREMENTAL_LIMIT, so a full update comes in between
        k = rng.integers(len(vertices))
        posed[k] += rng.normal(scale=0.05, size=3)
        set_vertices(cage, posed)
        bpy.context.view_layer.update()
        increments.append(state.targets[target.session_uid].increments)
        error = np.abs(evaluated_positions(target) - weights @ posed).max()
        assert error < POSITION_TOLERANCE * size_of(posed), (step, error)
    assert max(increments) == live_update.INCREMENTAL_LIMIT and 0 in increments[1:]


def test_unregister_and_register_again(scene):
    import mvc_cage_addon
    from mvc_cage_addon.blender import threads

    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    cage.location = (0.2, 0.0, 0.0)
    bpy.context.view_layer.update()
    mvc_cage_addon.unregister()
    assert not threads.pool_running() and not hasattr(bpy.types.Object, "mvc_cage")
    mvc_cage_addon.register()
    rest = own_positions(target).astype(float)
    cage.location = (0.7, 0.0, 0.0)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(target), rest + [0.7, 0, 0],
                               atol=POSITION_TOLERANCE)


def test_a_failing_target_update_is_flagged_and_the_others_still_update(scene, monkeypatch):
    cage = box_cage()
    first, second = sphere_target(subdivisions=2), sphere_target(subdivisions=2)
    api.bind(first, cage)
    api.bind(second, cage)
    bpy.context.view_layer.update()
    real = live_update.update_target

    def failing(target, depsgraph):
        if target == first:
            raise ValueError("broken on purpose")
        return real(target, depsgraph)

    monkeypatch.setattr(live_update, "update_target", failing)
    set_vertices(cage, own_positions(cage) * 1.5)
    bpy.context.view_layer.update()  # no exception escapes the handler
    assert np.allclose(evaluated_positions(second), own_positions(second) * 1.5, atol=1e-5)
    status = api.binding_info(first)["status"]
    assert "update failed (ValueError: broken on purpose)" in status


def test_session_state_of_deleted_targets_is_dropped(scene):
    cage = box_cage()
    target = sphere_target(subdivisions=2)
    api.bind(target, cage)
    bpy.context.view_layer.update()
    uid = target.session_uid
    assert uid in state.targets
    bpy.data.objects.remove(target)
    set_vertices(cage, own_positions(cage) * 1.1)
    bpy.context.view_layer.update()
    assert uid not in state.targets


def test_cage_deleted_renamed_or_edited_freezes_without_errors(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    cage.location = (0.5, 0, 0)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target) + [0.5, 0, 0],
                               atol=1e-5)
    cage.name = "Renamed"
    cage.location = (0.25, 0, 0)
    bpy.context.view_layer.update()
    assert api.binding_info(target)["cage"] == "Renamed"
    good = evaluated_positions(target)
    np.testing.assert_allclose(good, own_positions(target) + [0.25, 0, 0], atol=1e-5)
    # Cage topology changed: frozen at the last good shape, status says so.
    bpy.context.view_layer.objects.active = cage
    import bmesh

    mesh = bmesh.new()
    mesh.from_mesh(cage.data)
    bmesh.ops.subdivide_edges(mesh, edges=mesh.edges[:1], cuts=1)
    mesh.to_mesh(cage.data)
    mesh.free()
    cage.data.update()
    bpy.context.view_layer.update()
    assert "rebind" in api.binding_info(target)["status"]
    np.testing.assert_allclose(evaluated_positions(target), good, atol=1e-6)
    # Rebinding clears the status.
    api.bind(target, cage)
    assert api.binding_info(target)["status"] == ""
    # Cage deleted: frozen, status says so.
    bpy.data.objects.remove(cage)
    bpy.context.view_layer.update()
    assert "deleted" in api.binding_info(target)["status"]


@pytest.mark.parametrize("bad_value", [np.nan, np.inf])
def test_a_cage_vertex_turning_non_finite_freezes_the_target_and_names_it(scene, capfd,
                                                                          bad_value):
    """A rig or driver glitch making a bound cage vertex NaN or infinite: the target stays at
    its last good shape (never NaN), the panel status and the console name the vertex; once
    the vertex is finite again the target follows the cage."""
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    cage_rest = own_positions(cage).astype(float)
    set_vertices(cage, cage_rest + [0.25, 0.0, 0.0])
    bpy.context.view_layer.update()
    good = evaluated_positions(target).copy()
    glitch = cage_rest.copy()
    glitch[3] = bad_value
    set_vertices(cage, glitch)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(target), good, atol=1e-6)
    status = api.binding_info(target)["status"]
    assert "'Cage' has NaN or infinite coordinates at vertex 3" in status, status
    assert "NaN or infinite coordinates at vertex 3" in capfd.readouterr().out
    set_vertices(cage, cage_rest + [0.0, 0.5, 0.0])
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target) + [0, 0.5, 0],
                               atol=1e-5)
    assert api.binding_info(target)["status"] == ""


def test_target_vertex_count_change_freezes(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    target.data.vertices.add(1)
    target.data.update()
    bpy.context.view_layer.update()
    info = api.binding_info(target)
    assert "vertices" in info["status"] and "rebind" in info["status"]
    positions = evaluated_positions(target)
    assert np.isfinite(positions).all()
    np.testing.assert_allclose(positions[:-1], own_positions(target)[:-1], atol=1e-5)


def test_unknown_format_version_is_reported(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    target[storage.PROPERTY]["version"] = 999
    state.clear_on_load()
    cage.location = (1, 0, 0)
    bpy.context.view_layer.update()
    assert "unknown format version 999" in api.binding_info(target)["status"]


def test_binding_holds_one_float32_copy_of_the_weights(scene):
    target, cage = sphere_target(), box_cage()
    info = api.bind(target, cage)
    stored = storage.arrays(target[storage.PROPERTY])["weights"]
    assert stored.typecode == "f" and len(stored) == info["target_vertices"] * 8
    view = storage.weights_view(target)  # cage-major: one row per cage vertex
    assert view.dtype == np.float32 and view.shape == (8, info["target_vertices"])
    assert np.shares_memory(view, np.frombuffer(memoryview(stored), dtype=np.float32))
    assert all(not hasattr(entry, "weights") for entry in state.targets.values())
    # The session cache holds the last cage and deformed positions only: (V + N) x 3 floats.
    entry = state.targets[target.session_uid]
    assert entry.cage_moved.shape == (8, 3)
    assert entry.offsets.shape == (len(target.data.vertices), 3)


def test_editing_the_bound_mesh_is_reported(scene, tmp_path):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    bpy.context.view_layer.update()
    assert api.binding_info(target)["status"] == ""
    edited = own_positions(target) * 1.1
    set_vertices(target, edited)
    bpy.context.view_layer.update()
    assert "edited since binding" in api.binding_info(target)["status"]
    # Reopened with a matching mesh: no warning; the check runs on first use after loading.
    set_vertices(target, edited / 1.1)
    path = str(tmp_path / "checked.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    assert api.binding_info(bpy.data.objects["Target"])["status"] == ""
    api.bind(bpy.data.objects["Target"], bpy.data.objects["Cage"])
    assert api.binding_info(bpy.data.objects["Target"])["status"] == ""


@pytest.mark.parametrize("model, rest, poses", [
    ("horse", "horse/bounding_meshb.obj",
     ["horse/deformed_bounding_mesh1b.obj", "horse/deformed_bounding_mesh3b.obj"]),
    ("armadillo", "armadillo/bounding_mesh.obj",
     ["armadillo/deformed_fixed_1.obj", "armadillo/deformed_bounding_mesh4.obj"]),
])
def test_ju_models_match_the_core(scene, model, rest, poses):
    mesh_file = {"horse": "horse/horse.obj", "armadillo": "armadillo/armadilloman.obj"}[model]
    points, faces = read_obj(DATA / mesh_file)
    cage_vertices, cage_faces = read_obj(DATA / rest)
    target = mesh_object(model, points, faces)
    cage = mesh_object(model + "_cage", cage_vertices, cage_faces)
    api.bind(target, cage)
    weights = mean_value_coordinates(cage_vertices, cage_faces, own_positions(target),
                                     order=0).weights
    size = float(np.linalg.norm(np.ptp(points, axis=0)))
    for pose in poses:
        posed, _ = read_obj(DATA / pose)
        set_vertices(cage, posed)
        bpy.context.view_layer.update()
        error = np.abs(evaluated_positions(target) - weights @ posed).max()
        assert error < POSITION_TOLERANCE * size, (pose, error)


def test_an_idle_update_reads_no_cage_and_a_moved_cage_only_its_own(scene, monkeypatch):
    """An update that moves nothing a binding follows (another object moved) reads no cage and
    takes no fingerprint; moving one of three cages reads that cage alone, and its target
    follows; moving a target reads its cage (the cage in the target's space changed)."""
    pairs = []
    for k in range(3):
        cage = box_cage(f"Cage {k}")
        cage.location = (4.0 * k, 0.0, 0.0)
        target = sphere_target(f"Target {k}")
        target.location = cage.location
        api.bind(target, cage)
        pairs.append((target, cage))
    other = mesh_object("Unrelated", [[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    bpy.context.view_layer.update()
    reads, fingerprints = [], []
    real_read, real_fingerprint = live_update.read_cage, live_update.fingerprint

    def counted_read(cage, *args, **kwargs):
        reads.append(cage.name)
        return real_read(cage, *args, **kwargs)

    monkeypatch.setattr(live_update, "read_cage", counted_read)
    monkeypatch.setattr(live_update, "fingerprint",
                        lambda *a: (fingerprints.append(1), real_fingerprint(*a))[1])
    other.location.z += 1.0
    bpy.context.view_layer.update()
    assert reads == [] and fingerprints == []
    target, cage = pairs[1]
    cage.scale = (1.5, 1.5, 1.5)
    bpy.context.view_layer.update()
    assert set(reads) == {"Cage 1"}
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target) * 1.5,
                               atol=POSITION_TOLERANCE)
    reads.clear()
    pairs[2][0].location.y += 0.5  # the target moved away from its cage
    bpy.context.view_layer.update()
    assert set(reads) == {"Cage 2"}


def test_writing_distortion_maps_is_not_taken_for_an_edit_of_the_mesh(scene, monkeypatch):
    """The maps a cage move writes on the target's mesh are the add-on's own write: the update
    they cause takes no fingerprint of the target's vertices (an edit would, and is reported)."""
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    target.mvc_cage.distortion_maps = True
    bpy.context.view_layer.update()
    checked = []
    real = live_update.check_target
    monkeypatch.setattr(live_update, "check_target",
                        lambda obj: (checked.append(obj.name), real(obj))[1])
    cage.scale = (1.2, 1.2, 1.2)  # the update writes the maps
    bpy.context.view_layer.update()
    bpy.context.view_layer.update()
    assert target.data.attributes.get("mvc_stretch") is not None and checked == []
    api.distortion_maps(target)  # written outside an update: the next one sees the write
    bpy.context.view_layer.update()
    assert checked == []
    set_vertices(target, own_positions(target) * 1.01)  # a real edit is still checked
    bpy.context.view_layer.update()
    assert checked == ["Target"]
    assert "the mesh was edited since binding" in api.binding_info(target)["status"]
