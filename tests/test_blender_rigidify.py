# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Rigidify and fit to shape under the bpy module: the operators, handles, the API, bad input."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import (  # noqa: E402
    add_camera,
    add_shape_key,
    evaluated_positions,
    image_pixels,
    mesh_object,
    own_positions,
    set_vertices,
    workbench_render,
)

from mvc_cage_addon import api  # noqa: E402
from mvc_cage_addon.blender import binding, state  # noqa: E402
from mvc_cage_addon.blender import rigidify as glue  # noqa: E402
from mvc_cage_addon.core.mvc import mean_value_coordinates  # noqa: E402

from cages import character, icosphere  # noqa: E402
from points import interior_points, spread_pins  # noqa: E402

# Cage positions are float32 in Blender: 1e-6 of the cage size covers their rounding.
FLOAT32_TOLERANCE = 1e-6


def size_of(points):
    return float(np.linalg.norm(np.ptp(points, axis=0)))


def bound_character(rng, name="Target", count=300, location=(0.0, 0.0, 0.0)):
    vertices, triangles = character()
    cage = mesh_object("Cage", vertices, triangles)
    cage.location = location
    points = interior_points(vertices, triangles, count, rng)
    target = mesh_object(name, points + np.array(location), [])
    api.bind(target, cage)
    bpy.context.view_layer.update()
    return cage, target


def pin(cage, indices):
    group = cage.vertex_groups.get(glue.PIN_GROUP) or cage.vertex_groups.new(name=glue.PIN_GROUP)
    group.add([int(i) for i in indices], 1.0, "REPLACE")


def live_handle(cage, start, end):
    """A handle of cage keyed at start on frame 1 and at end on frame 11, with the cage solved
    live (Live on)."""
    handle = api.add_handle(cage, start)
    handle.location = start
    handle.keyframe_insert("location", frame=1)
    handle.location = end
    handle.keyframe_insert("location", frame=11)
    cage.mvc_rigidify.live = True
    return handle


def run(operator, obj, **properties):
    """The operator's result set on obj, or "ERROR: message" for an error it reported (Blender
    turns those into a RuntimeError when called from Python)."""
    bpy.context.view_layer.objects.active = obj
    with bpy.context.temp_override(active_object=obj, object=obj):
        try:
            return operator(**properties)
        except RuntimeError as error:
            return f"ERROR: {error}"


def test_operators_are_undoable(addon):
    from mvc_cage_addon import blender

    operators = [cls for cls in blender.classes if issubclass(cls, bpy.types.Operator)]
    assert len(operators) == 10  # Add Cage, Select Targets and Generate Cage included
    for operator in operators:
        assert {"REGISTER", "UNDO"} <= operator.bl_options, operator.bl_idname


def test_rigidify_operator_reproduces_an_affine_map(scene, rng):
    cage, target = bound_character(rng)
    rest = own_positions(cage).astype(float)
    points = own_positions(target).astype(float)
    linear = np.eye(3) + 0.25 * rng.normal(size=(3, 3))
    shift = rng.normal(size=3)
    pins = spread_pins(rest, 5)
    pin(cage, pins)
    posed = rest.copy()
    posed[pins] = rest[pins] @ linear.T + shift
    set_vertices(cage, posed)
    pinned_before = own_positions(cage)[pins].copy()
    assert run(bpy.ops.mvc_cage.rigidify, cage) == {"FINISHED"}
    after = own_positions(cage).astype(float)
    assert np.abs(after - (rest @ linear.T + shift)).max() <= FLOAT32_TOLERANCE * size_of(rest)
    # Only the free vertices were written.
    assert np.array_equal(own_positions(cage)[pins], pinned_before)
    settings = cage.mvc_rigidify
    assert settings.energy_after <= 1e-9 < settings.energy_before
    assert "solved 55 free vertices (5 pinned" in settings.message
    bpy.context.view_layer.update()
    expected = points @ linear.T + shift
    assert np.abs(evaluated_positions(target) - expected).max() <= 1e-5 * size_of(points)


def test_rigidify_changes_only_the_free_vertices_and_reports(scene, rng):
    cage, _ = bound_character(rng)
    rest = own_positions(cage).astype(float)
    pins = spread_pins(rest, 8)
    pin(cage, pins)
    posed = rest.copy()
    posed[pins] += 0.3 * rng.normal(size=(len(pins), 3))
    set_vertices(cage, posed)
    before = own_positions(cage).copy()
    result = api.rigidify(cage, rigidity=1.0, iterations=5)
    after = own_positions(cage)
    assert np.array_equal(after[pins], before[pins])
    free = np.setdiff1d(np.arange(len(rest)), pins)
    assert np.abs(after[free] - before[free]).max() > 1e-3
    assert np.allclose(after, result["vertices"], atol=1e-6)
    for key in ("energy_before", "energy", "rigidity_energy", "energies", "rigidity_energies",
                "constraint_residual", "message", "pins", "point_handles", "frame_handles"):
        assert key in result
    assert result["pins"] == 8 and result["iterations"] == len(result["energies"]) - 1
    assert result["energy"] < result["energy_before"]
    assert result["constraint_residual"] == 0.0


def test_handles_drive_the_cage(scene, rng):
    cage, target = bound_character(rng, location=(1.0, -2.0, 0.5))
    rest = own_positions(cage).astype(float)
    feet = np.flatnonzero(rest[:, 2] < 0.2)
    pin(cage, feet)
    world = np.array(cage.matrix_world)
    head = np.array([1.5, 0.5, 4.5])
    bpy.context.scene.cursor.location = (world[:3, :3] @ head + world[:3, 3]).tolist()
    assert run(bpy.ops.mvc_cage.add_handle, cage) == {"FINISHED"}
    handle = glue.handles(cage)[0]
    assert handle.mvc_handle.cage == cage
    assert np.allclose(handle.mvc_handle.rest_location, head)
    # Adding a handle changes nothing: solving now keeps the cage.
    result = api.rigidify(cage, write=False)
    assert np.abs(result["vertices"] - rest).max() <= FLOAT32_TOLERANCE * size_of(rest)
    # Move and turn the handle; the deformation follows it there.
    handle.location.x += 0.8
    handle.rotation_euler = (0.0, 0.4, 0.0)
    handle.mvc_handle.use_frame = True
    bpy.context.view_layer.update()
    assert run(bpy.ops.mvc_cage.rigidify, cage) == {"FINISHED"}
    after = own_positions(cage).astype(float)
    coordinates = mean_value_coordinates(rest, cage_triangles(cage), head[None], order=1)
    reached = coordinates.weights[0] @ after + world[:3, 3]
    assert np.abs(reached - np.array(handle.matrix_world.translation)).max() <= 1e-5
    jacobian = after.T @ coordinates.gradients[0]
    turn = np.array(handle.matrix_world)[:3, :3]
    assert np.abs(jacobian - turn).max() <= 1e-5
    assert np.array_equal(own_positions(cage)[feet], rest[feet].astype(np.float32))
    assert cage.mvc_rigidify.message.startswith("solved")


def cage_triangles(cage):
    return binding.rest_pose(cage)[1]


def test_bad_input_leaves_the_cage_unchanged(scene, rng):
    cage, target = bound_character(rng)
    rest = own_positions(cage).copy()
    # No pins and no handles.
    assert "no pinned vertices and no handles" in run(bpy.ops.mvc_cage.rigidify, cage)
    assert "no pinned vertices and no handles" in cage.mvc_rigidify.message
    assert np.array_equal(own_positions(cage), rest)
    # All vertices pinned.
    pin(cage, range(len(rest)))
    assert "all 60 cage vertices are pinned" in run(bpy.ops.mvc_cage.rigidify, cage)
    cage.vertex_groups.remove(cage.vertex_groups[glue.PIN_GROUP])
    # A NaN in a handle.
    handle = api.add_handle(cage, (1.5, 0.5, 2.5))
    handle.location.x = float("nan")
    bpy.context.view_layer.update()
    with pytest.raises(api.RigidifyError, match="NaN"):
        api.rigidify(cage)
    assert "NaN" in run(bpy.ops.mvc_cage.rigidify, cage)
    assert np.array_equal(own_positions(cage), rest)
    # A handle outside the cage: allowed, with a warning.
    bpy.data.objects.remove(handle)
    outside = api.add_handle(cage, (8.0, 0.5, 2.5))
    outside.mvc_handle.weight = 1.0
    pin(cage, spread_pins(rest.astype(float), 4))
    result = api.rigidify(cage)
    assert "1 handle(s) lie outside the cage" in result["message"]
    # The operator also runs with a handle active (it stands for its cage).
    assert run(bpy.ops.mvc_cage.rigidify, outside) == {"FINISHED"}
    assert np.abs(own_positions(cage) - rest).max() <= FLOAT32_TOLERANCE * size_of(rest)
    # An unbound cage: the operator does not run, the API says why.
    other = mesh_object("Loose", *character())
    bpy.context.view_layer.objects.active = other
    assert not bpy.ops.mvc_cage.rigidify.poll()
    with pytest.raises(api.RigidifyError, match="not the cage of a bound mesh"):
        api.rigidify(other)
    # Too thin for the margin.
    with pytest.raises(api.RigidifyError, match="too thin for the margin"):
        api.rigidify(cage, margin=0.45)


def test_targets_bound_at_different_rest_poses_are_refused(scene, rng):
    cage, _ = bound_character(rng)
    rest = own_positions(cage).astype(float)
    set_vertices(cage, rest * 1.1)
    second = mesh_object("Second", interior_points(*character(), 50, rng) * 1.1, [])
    api.bind(second, cage)
    pin(cage, spread_pins(rest, 4))
    before = own_positions(cage).copy()
    with pytest.raises(api.RigidifyError, match="different rest poses"):
        api.rigidify(cage)
    assert "different rest poses" in run(bpy.ops.mvc_cage.rigidify, cage)
    assert np.array_equal(own_positions(cage), before)


def test_fit_to_shape_from_a_shape_key_and_positions(scene, rng):
    cage, target = bound_character(rng, location=(0.5, 0.0, -1.0))
    rest = own_positions(cage).astype(float)
    points = own_positions(target).astype(float)
    posed = rest + 0.15 * rng.normal(size=rest.shape)
    triangles = cage_triangles(cage)
    # The target's positions (its object space) deformed by the posed cage.
    offset = np.array(target.matrix_world)[:3, 3] - np.array(cage.matrix_world)[:3, 3]
    weights = mean_value_coordinates(rest - offset, triangles, points, order=0).weights
    shape = weights @ (posed - offset)
    add_shape_key(target, "Pose", shape).value = 0.0
    assert run(bpy.ops.mvc_cage.fit_to_shape, target, shape_key="Pose") == {"FINISHED"}
    fitted = own_positions(cage).astype(float)
    assert np.abs(fitted - posed).max() <= 1e-4 * size_of(rest)
    assert "fitted 60 cage vertices to 300 targets" in cage.mvc_rigidify.message
    bpy.context.view_layer.update()
    assert np.abs(evaluated_positions(target) - shape).max() <= 1e-5 * size_of(points)
    # The same through the API from positions, with a smoothness term: smoother than posed.
    set_vertices(cage, rest)
    result = api.fit_cage(target, positions=shape, smoothness=1.0)
    assert result["energy"] is not None and result["misfit"] > 0
    solver = glue.get_solver(rest, triangles, 2000, 0.01, 0)
    assert solver.energy(result["vertices"]) < solver.energy(posed)
    with pytest.raises(api.RigidifyError, match="one of shape_key, positions or source"):
        api.fit_cage(target)
    with pytest.raises(api.RigidifyError, match="vertices, the binding 300"):
        api.fit_cage(target, positions=shape[:10])
    assert "no shape key 'Missing'" in run(bpy.ops.mvc_cage.fit_to_shape, target,
                                           shape_key="Missing")


def test_rigidify_in_edit_mode_writes_the_edit_mesh(scene, rng):
    cage, _ = bound_character(rng)
    rest = own_positions(cage).astype(float)
    pins = spread_pins(rest, 5)
    linear = np.eye(3) + 0.2 * rng.normal(size=(3, 3))
    posed = rest.copy()
    posed[pins] = rest[pins] @ linear.T
    set_vertices(cage, posed)
    bpy.context.view_layer.objects.active = cage
    cage.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        import bmesh

        mesh = bmesh.from_edit_mesh(cage.data)
        for vertex in mesh.verts:
            vertex.select = vertex.index in set(pins.tolist())
        cage.mvc_rigidify.use_selection = True
        assert run(bpy.ops.mvc_cage.rigidify, cage) == {"FINISHED"}
        assert "5 pinned" in cage.mvc_rigidify.message
        edited = np.array([v.co[:] for v in bmesh.from_edit_mesh(cage.data).verts])
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    expected = rest @ linear.T
    assert np.abs(edited - expected).max() <= FLOAT32_TOLERANCE * size_of(rest)
    assert np.abs(own_positions(cage) - expected).max() <= FLOAT32_TOLERANCE * size_of(rest)


def test_live_mode_follows_an_animated_handle_without_lag(scene, rng):
    cage, target = bound_character(rng)
    rest = own_positions(cage).astype(float)
    points = own_positions(target).astype(float)
    weights = mean_value_coordinates(rest, cage_triangles(cage), points, order=0).weights
    pin(cage, np.flatnonzero(rest[:, 2] < 0.2))
    handle = live_handle(cage, (1.5, 0.5, 4.5), (3.5, 0.5, 4.0))
    previous = None
    for frame in (6, 11, 3):
        bpy.context.scene.frame_set(frame)
        cage_now = own_positions(cage).astype(float)
        solved = api.rigidify(cage, write=False)["vertices"]
        assert np.abs(cage_now - solved).max() <= FLOAT32_TOLERANCE * size_of(rest)
        expected = weights @ cage_now
        assert np.abs(evaluated_positions(target) - expected).max() <= 1e-5 * size_of(points)
        assert previous is None or np.abs(cage_now - previous).max() > 1e-2
        previous = cage_now
    # Moving the handle by hand re-solves too; switched off, nothing follows.
    handle.animation_data_clear()
    handle.location = (2.0, 0.5, 5.0)
    bpy.context.view_layer.update()
    assert np.abs(own_positions(cage) - api.rigidify(cage, write=False)["vertices"]).max() \
        <= FLOAT32_TOLERANCE * size_of(rest)
    cage.mvc_rigidify.live = False
    before = own_positions(cage).copy()
    handle.location = (1.0, 0.5, 4.0)
    bpy.context.view_layer.update()
    assert np.array_equal(own_positions(cage), before)


def test_distortion_maps_of_an_affine_deformation(scene, rng):
    cage, target = bound_character(rng, count=120)
    rest = own_positions(cage).astype(float)
    linear = np.diag([1.5, 0.8, 1.1]) @ random_turn(rng)
    set_vertices(cage, rest @ linear.T + rng.normal(size=3))
    bpy.context.view_layer.update()
    info = api.distortion_maps(target)
    assert info["vertices"] == 120 and info["on_surface"] == 0
    attributes = {}
    for name in ("mvc_stretch", "mvc_volume", "mvc_hessian"):
        values = np.empty(120, dtype=np.float32)
        target.data.attributes[name].data.foreach_get("value", values)
        attributes[name] = values
    # The cage went through float32: 1e-5 relative.
    assert np.allclose(attributes["mvc_stretch"], 1.5 / 0.8, rtol=1e-5)
    assert np.allclose(attributes["mvc_volume"], np.linalg.det(linear), rtol=1e-5)
    assert np.abs(attributes["mvc_hessian"]).max() <= 1e-4
    # They reach the evaluated mesh (for shaders) and follow rigidify when switched on.
    depsgraph = bpy.context.evaluated_depsgraph_get()
    assert "mvc_volume" in target.evaluated_get(depsgraph).data.attributes
    target.mvc_cage.distortion_maps = True
    pins = spread_pins(rest, 6)
    pin(cage, pins)
    posed = own_positions(cage).astype(float)
    posed[pins[:3]] += 0.5
    set_vertices(cage, posed)
    api.rigidify(cage)
    target.data.attributes["mvc_hessian"].data.foreach_get("value", attributes["mvc_hessian"])
    assert attributes["mvc_hessian"].max() > 1e-2


def random_turn(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def ball_in_character(radius, centre):
    """(cage, target): the character cage (hidden from renders) and a ball of radius at centre
    bound to it."""
    vertices, triangles = character()
    cage = mesh_object("Cage", vertices, triangles)
    cage.hide_render = True
    ball, ball_faces = icosphere(2)
    target = mesh_object("Ball", radius * ball + np.array(centre), ball_faces)
    api.bind(target, cage)
    return cage, target


def render_frames_1_and_11(tmp_path):
    """(first, eleventh): the image paths of a still render of frame 1 and of an animation render
    of frame 11 alone (as `blender -b -a`)."""
    scene = bpy.context.scene
    scene.frame_set(1)
    scene.render.filepath = str(tmp_path / "first.png")
    bpy.ops.render.render(write_still=True)
    scene.frame_start = scene.frame_end = 11
    scene.render.filepath = str(tmp_path / "frame_")
    bpy.ops.render.render(animation=True)
    return tmp_path / "first.png", tmp_path / "frame_0011.png"


def test_live_mode_in_an_animation_render(scene, tmp_path):
    """Rendering frame 11 of an animated handle shows that frame's solved cage."""
    vertices, _ = character()
    cage, _ = ball_in_character(0.4, (1.5, 0.5, 4.4))
    pin(cage, np.flatnonzero(vertices[:, 2] < 2.2))
    live_handle(cage, (1.5, 0.5, 4.5), (3.5, 0.5, 4.5))
    add_camera((1.5, -14.0, 2.5))
    workbench_render(160, 120)

    def columns(path):
        pixels = image_pixels(path, 160, 120)
        background = pixels[0, 0, :3]
        found = np.flatnonzero((np.abs(pixels[..., :3] - background).sum(axis=2) > 0.1)
                               .any(axis=0))
        return found.min(), found.max()

    first, eleventh = render_frames_1_and_11(tmp_path)
    left_1, right_1 = columns(first)
    left_11, right_11 = columns(eleventh)
    # The handle moved 2 units right (about 1/7 of the 160-pixel view at this distance).
    assert left_11 - left_1 > 15 and right_11 - right_1 > 15


def test_keyed_results_and_a_fitted_frame_range_play_back(scene, rng):
    cage, target = bound_character(rng, count=200)
    rest = own_positions(cage).astype(float)
    points = own_positions(target).astype(float)
    weights = mean_value_coordinates(rest, cage_triangles(cage), points, order=0).weights
    # An animated mesh with the target's vertex count: its "Pose" key goes 0 -> 1 over 1-5.
    source, posed = animated_sequence(rng, target, weights, rest)
    bpy.context.scene.frame_set(2)
    result = api.fit_cage_frames(target, source, 1, 5)
    assert result["frames"] == [1, 2, 3, 4, 5] and max(result["misfits"]) < 1e-6
    assert bpy.context.scene.frame_current == 2
    # Played back, the keyed cage is the fit of each frame, and the target follows.
    for frame in (1, 3, 5):
        bpy.context.scene.frame_set(frame)
        value = source.data.shape_keys.key_blocks["Pose"].value
        expected = rest + value * (posed - rest)
        assert np.abs(own_positions(cage) - expected).max() <= 1e-5 * size_of(rest)
        assert np.abs(evaluated_positions(target) - weights @ expected).max() \
            <= 1e-5 * size_of(points)
    # Rigidify with Key Result keys the solved pose at the current frame.
    cage.data.animation_data_clear()
    pins = spread_pins(rest, 5)
    pin(cage, pins)
    bpy.context.scene.frame_set(7)
    solved = api.rigidify(cage, keyframe=True)["vertices"]
    assert cage.data.animation_data is not None and cage.data.animation_data.action is not None
    set_vertices(cage, rest)  # the animation puts the keyed pose back on a frame change
    bpy.context.scene.frame_set(8)
    assert np.abs(own_positions(cage) - solved).max() <= 1e-5 * size_of(rest)


def test_panels_draw(scene, rng):
    from sidebar_layout import draw_sidebar, operators, sidebar_messages

    cage, target = bound_character(rng)
    pin(cage, [0, 1, 2])
    api.add_handle(cage, (1.5, 0.5, 2.5))
    api.rigidify(cage)
    shown = {panel.cls.bl_label: panel for panel in draw_sidebar(cage)}
    assert "MVC Rigidify" in shown and "MVC Fit and Distortion" not in shown
    lines = sidebar_messages(cage)
    assert "3 vertices" in lines and "Handles: 1" in lines
    assert any(line.startswith("solved") for line in lines)
    target.shape_key_add(name="Basis")
    target.shape_key_add(name="Pose")
    shown = {panel.cls.bl_label: panel for panel in draw_sidebar(target)}
    assert "MVC Fit and Distortion" in shown and "MVC Rigidify" not in shown
    buttons = operators(shown["MVC Fit and Distortion"].layout)
    assert {"Fit to Pose", "Distortion Maps", "Fit Frames 1-250"} <= set(buttons)


def attribute_values(mesh, name):
    values = np.empty(len(mesh.vertices), dtype=np.float32)
    mesh.attributes[name].data.foreach_get("value", values)
    return values.astype(np.float64)


def evaluated_attribute(obj, name):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        return attribute_values(mesh, name)
    finally:
        evaluated.to_mesh_clear()


def key_cage_pose(cage, vertices, frame):
    set_vertices(cage, vertices)
    for vertex in cage.data.vertices:
        vertex.keyframe_insert("co", frame=frame)


def test_distortion_maps_follow_cage_edits_and_frames(scene, rng, monkeypatch):
    from mvc_cage_addon.blender import distortion

    cage, target = bound_character(rng, count=150)
    _, other = bound_character(rng, name="Other", count=40)
    other_cage = bound_cage_of(other)
    rest = own_positions(cage).astype(float)
    target.mvc_cage.distortion_maps = True
    bpy.context.view_layer.update()
    # Switched on: written at once, for the rest pose (the identity).
    assert np.allclose(attribute_values(target.data, "mvc_volume"), 1.0, rtol=1e-5)
    # An edit of the cage: the maps follow at the next update, in the evaluated mesh too.
    linear = np.diag([1.4, 0.9, 1.0]) @ random_turn(rng)
    set_vertices(cage, rest @ linear.T)
    bpy.context.view_layer.update()
    assert np.allclose(evaluated_attribute(target, "mvc_stretch"), 1.4 / 0.9, rtol=1e-5)
    assert np.allclose(attribute_values(target.data, "mvc_volume"), np.linalg.det(linear),
                       rtol=1e-5)
    # Animated cage: after frame_set(f) the maps are those of frame f's cage.
    cage_scales = {1: 1.2, 11: 0.7}
    for frame, scale in cage_scales.items():
        key_cage_pose(cage, rest * np.array([scale, 1.0, 1.0]), frame)
    for frame in (11, 1, 6):
        bpy.context.scene.frame_set(frame)
        scale = 1.2 + (0.7 - 1.2) * (frame - 1) / 10 if frame == 6 else cage_scales[frame]
        volume = evaluated_attribute(target, "mvc_volume")
        if frame != 6:  # between keys the interpolation is Bezier, not linear
            assert np.allclose(volume, scale, rtol=1e-5), frame
        current = own_positions(cage).astype(float)
        assert np.allclose(volume, np.ptp(current[:, 0]) / np.ptp(rest[:, 0]), rtol=1e-4)
    # A bend (not affine): the followed maps are the evaluated ones (all three).
    cage.data.animation_data_clear()
    bent = rest.copy()
    bent[:, 0] += 0.05 * (bent[:, 2] - rest[:, 2].mean()) ** 2
    set_vertices(cage, bent)
    bpy.context.view_layer.update()
    followed = {name: attribute_values(target.data, name) for name in distortion.NAMES}
    assert followed["mvc_hessian"].max() > 1e-2
    api.distortion_maps(target)
    for name in distortion.NAMES:
        assert np.allclose(followed[name], attribute_values(target.data, name), rtol=1e-5,
                           atol=1e-6), name
    # Off (the default): moving a cage writes no maps and computes nothing.
    calls = []
    monkeypatch.setattr(distortion, "update_maps", lambda *a, **k: calls.append(a))
    set_vertices(other_cage, own_positions(other_cage) * 1.1)
    bpy.context.view_layer.update()
    assert calls == [] and "mvc_volume" not in other.data.attributes
    target.mvc_cage.distortion_maps = False
    set_vertices(cage, rest)
    bpy.context.view_layer.update()
    assert calls == []


def bound_cage_of(target):
    return binding.bound_cage(target)


def test_cached_jacobians_are_stored_and_drive_the_maps(scene, rng, tmp_path, monkeypatch):
    from mvc_cage_addon.blender import distortion, memory, panels, storage

    vertices, triangles = character()
    cage = mesh_object("Cage", vertices, triangles)
    points = interior_points(vertices, triangles, 200, rng)
    target = mesh_object("Target", points, [])
    target.mvc_cage.cage = cage
    # Before binding, the panel shows what the cache would take.
    target.mvc_cage.cache_jacobians = True
    size = memory.jacobian_bytes(200, 60)
    assert size == 200 * 60 * 3 * 4
    assert panels.jacobian_summary(target) == f"Jacobians: {size / 2**20:.1f} MiB at the next bind"
    assert memory.bind_memory(200, 60, 116, 1000, True) > memory.bind_memory(200, 60, 116, 1000)
    api.bind(target, cage)
    assert api.binding_info(target)["jacobian_bytes"] == size
    assert panels.jacobian_summary(target) == f"Jacobians: {size / 2**20:.1f} MiB"
    cached = storage.jacobians_view(target).copy()  # the view dies with the file
    # From the positions as Blender stores them (float32).
    exact = mean_value_coordinates(own_positions(cage).astype(float), triangles,
                                   own_positions(target).astype(float), order=1).gradients
    assert cached.shape == (200, 60, 3) and cached.dtype == np.float32
    assert np.abs(cached - exact).max() <= 1e-6 * np.abs(exact).max()
    # Kept across save and reopen.
    path = str(tmp_path / "cached.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    target, cage = bpy.data.objects["Target"], bpy.data.objects["Cage"]
    assert np.array_equal(storage.jacobians_view(target), cached)
    # With the cache the maps follow the cage with no evaluation of the coordinates.
    monkeypatch.setattr(distortion, "mean_value_coordinates",
                        lambda *a, **k: pytest.fail("derivatives re-evaluated"))
    target.mvc_cage.distortion_maps = True
    linear = np.diag([1.6, 1.0, 0.8]) @ random_turn(rng)
    set_vertices(cage, vertices @ linear.T)
    bpy.context.view_layer.update()
    assert np.allclose(attribute_values(target.data, "mvc_stretch"), 2.0, rtol=1e-5)
    assert np.allclose(attribute_values(target.data, "mvc_volume"), np.linalg.det(linear),
                       rtol=1e-5)
    # mvc_hessian is not cached: flagged (in the panel too) until computed on request.
    assert "mvc_hessian" in distortion.hessian_status(target)
    from sidebar_layout import sidebar_messages

    assert distortion.hessian_status(target) in sidebar_messages(target)
    monkeypatch.undo()
    info = api.distortion_maps(target)
    assert info["hessian_current"] and distortion.hessian_status(target) == ""
    assert np.abs(attribute_values(target.data, "mvc_hessian")).max() <= 1e-4
    # Switched off: the panel says the next bind drops the cache, and it does.
    target.mvc_cage.cache_jacobians = False
    assert panels.jacobian_summary(target).endswith(", dropped at rebind")
    api.bind(target, cage)
    assert storage.jacobians_view(target) is None
    assert api.binding_info(target)["jacobian_bytes"] == 0
    assert panels.jacobian_summary(target) == ""  # off and empty: nothing to say
    # Passed to api.bind, the setting is kept for rebinds from the panel.
    api.bind(target, cage, cache_jacobians=True)
    assert target.mvc_cage.cache_jacobians and storage.jacobians_view(target) is not None


def test_distortion_colour_map_in_the_viewport(scene, rng):
    from mvc_cage_addon.blender import distortion

    # The colour ramp at its stops.
    white, red, blue = (1.0, 1.0, 1.0), (0.85, 0.05, 0.05), (0.05, 0.15, 0.85)
    rgba = distortion.color_map("STRETCH", np.array([1.0, 3.0, 2.0]))
    assert np.allclose(rgba[:, :3], [white, red, np.mean([white, red], axis=0)], atol=1e-6)
    rgba = distortion.color_map("VOLUME", np.array([0.5, 1.0, 2.0, -0.3]))
    assert np.allclose(rgba[:, :3], [blue, white, red, (0, 0, 0)], atol=1e-6)
    assert np.allclose(distortion.color_map("HESSIAN", np.array([0.0, 1.0]), 4.0)[:, :3],
                       [white, red], atol=1e-6)
    cage, target = bound_character(rng, count=100)
    rest = own_positions(cage).astype(float)
    set_vertices(cage, rest * np.array([1.0, 1.0, 2.0 ** 0.5]))
    bpy.context.view_layer.update()
    mesh = target.data
    # The user's own colours were active: the map's become so (for the viewport and renders).
    mesh.color_attributes.active_color = mesh.color_attributes.new("Paint", "BYTE_COLOR",
                                                                   "POINT")
    assert run(bpy.ops.mvc_cage.distortion_maps, target, color_map="VOLUME") == {"FINISHED"}
    assert mesh.color_attributes.render_color_index == mesh.color_attributes.active_color_index
    attribute = mesh.color_attributes[distortion.COLOR_ATTRIBUTE]
    assert (attribute.domain, attribute.data_type) == ("POINT", "FLOAT_COLOR")
    assert mesh.color_attributes.active_color_name == distortion.COLOR_ATTRIBUTE
    colors = np.empty(4 * 100, dtype=np.float32)
    attribute.data.foreach_get("color", colors)
    # Volume sqrt(2): t = 0.75, halfway from white to red.
    assert np.allclose(colors.reshape(-1, 4)[:, :3], np.mean([white, red], axis=0), atol=1e-4)
    views = [space for screen in bpy.data.screens for area in screen.areas
             for space in area.spaces if space.type == "VIEW_3D"]
    assert views and all(view.shading.color_type == "VERTEX" for view in views)
    # The evaluated mesh carries the colours (what the viewport draws).
    depsgraph = bpy.context.evaluated_depsgraph_get()
    assert distortion.COLOR_ATTRIBUTE in target.evaluated_get(depsgraph).data.color_attributes
    # Kept as the mesh's setting: with Keep Updated the colours follow the cage.
    assert target.mvc_cage.distortion_color == "VOLUME"
    target.mvc_cage.distortion_maps = True
    set_vertices(cage, rest * np.array([1.0, 1.0, 0.5]))
    bpy.context.view_layer.update()
    attribute = target.data.color_attributes[distortion.COLOR_ATTRIBUTE]
    attribute.data.foreach_get("color", colors)
    assert np.allclose(colors.reshape(-1, 4)[:, :3], blue, atol=1e-4)
    # Switched off: the colour attribute goes (no colours of an older pose left).
    target.mvc_cage.distortion_color = "NONE"
    assert distortion.COLOR_ATTRIBUTE not in target.data.color_attributes


def animated_sequence(rng, target, weights, rest, name="Sequence"):
    """A mesh with the target's vertices whose "Pose" key goes 0 -> 1 over frames 1-5, and the
    cage pose it is the deformation of."""
    points = own_positions(target).astype(float)
    posed = rest + 0.2 * rng.normal(size=rest.shape)
    source = mesh_object(name, points, [])
    add_shape_key(source, "Pose", weights @ posed, keys=((1, 0.0), (5, 1.0)))
    return source, posed


def played_back(cage, frames):
    poses = {}
    for frame in frames:
        bpy.context.scene.frame_set(frame)
        poses[frame] = own_positions(cage).copy()
    return poses


def test_fit_frames_operator_keys_every_frame_or_nothing(scene, rng, monkeypatch, capsys):
    cage, target = bound_character(rng, count=150)
    rest = own_positions(cage).astype(float)
    weights = mean_value_coordinates(rest, cage_triangles(cage),
                                     own_positions(target).astype(float), order=0).weights
    source, posed = animated_sequence(rng, target, weights, rest)
    scene_ = bpy.context.scene
    scene_.frame_set(3)
    # Refused before any frame: nothing chosen, a source of another vertex count, Live on.
    assert "choose the Sequence" in run(bpy.ops.mvc_cage.fit_frames, target)
    short = mesh_object("Short", own_positions(target)[:20], [])
    line = run(bpy.ops.mvc_cage.fit_frames, target, source="Short", use_scene_range=False,
               frame_start=1, frame_end=5)
    assert "frame 1: the shape has 20 vertices, the binding 150; nothing was keyed" in line
    assert cage.data.animation_data is None and scene_.frame_current == 3
    bpy.data.objects.remove(short)
    cage.mvc_rigidify.live = True
    assert "switch Live off" in run(bpy.ops.mvc_cage.fit_frames, target, source="Sequence")
    cage.mvc_rigidify.live = False
    # Cancelled through the API's progress: nothing keyed.
    with pytest.raises(api.RigidifyError, match="cancelled after 2 of 5 frames"):
        api.fit_cage_frames(target, source, 1, 5, progress=lambda done, total: done < 2)
    assert cage.data.animation_data is None and scene_.frame_current == 3
    # An existing animation, and a failure while keying: it is restored, nothing half-keyed.
    for frame, pose in ((2, rest * 1.05), (9, rest * 0.95)):
        key_cage_pose(cage, pose, frame)
    actions = len(bpy.data.actions)
    before = played_back(cage, (1, 2, 4, 9))
    scene_.frame_set(3)
    calls = []
    real_key = glue.key_cage

    def failing_key(cage_, frame=None):
        calls.append(frame)
        if len(calls) == 3:
            raise RuntimeError("disk full")
        real_key(cage_, frame)

    monkeypatch.setattr(glue, "key_cage", failing_key)
    line = run(bpy.ops.mvc_cage.fit_frames, target, source="Sequence", use_scene_range=False,
               frame_start=1, frame_end=5)
    assert line.startswith("ERROR") and "disk full" in line and calls == [1, 2, 3]
    assert len(bpy.data.actions) == actions and scene_.frame_current == 3
    after = played_back(cage, (1, 2, 4, 9))
    for frame in before:
        assert np.array_equal(after[frame], before[frame]), frame
    monkeypatch.undo()
    # Done: every frame keyed, progress printed headless, the scene back at its frame.
    cage.data.animation_data_clear()
    scene_.frame_set(3)
    capsys.readouterr()
    assert run(bpy.ops.mvc_cage.fit_frames, target, source="Sequence", use_scene_range=False,
               frame_start=1, frame_end=5) == {"FINISHED"}
    printed = capsys.readouterr().out
    assert "MVC fit frames: 1/5 frames" in printed and "MVC fit frames: 5/5 frames" in printed
    assert scene_.frame_current == 3
    assert "fitted and keyed 5 frames (1-5)" in cage.mvc_rigidify.message
    for frame in (1, 2, 5):
        scene_.frame_set(frame)
        value = source.data.shape_keys.key_blocks["Pose"].value
        expected = rest + value * (posed - rest)
        # float32 sequence positions, least squares of 150 points for 60 cage vertices.
        assert np.abs(own_positions(cage) - expected).max() <= 1e-4 * size_of(rest)


def test_building_the_solver_shows_progress(scene, rng, capsys):
    cage, _ = bound_character(rng)
    pin(cage, spread_pins(own_positions(cage).astype(float), 5))
    state.clear_on_load()  # as after reopening the file
    capsys.readouterr()
    assert run(bpy.ops.mvc_cage.rigidify, cage) == {"FINISHED"}
    printed = capsys.readouterr().out
    assert "MVC rigidify: building the solver of 'Cage' (" in printed
    assert "samples): 100%" in printed
    # Kept for the session: the next solve builds nothing.
    assert run(bpy.ops.mvc_cage.rigidify, cage) == {"FINISHED"}
    assert "building the solver" not in capsys.readouterr().out


def test_followed_maps_wait_for_edit_mode_to_end_and_say_so(scene, rng):
    cage, target = bound_character(rng, count=60)
    rest = own_positions(cage).astype(float)
    target.mvc_cage.distortion_maps = True
    bpy.context.view_layer.update()
    bpy.context.view_layer.objects.active = target
    target.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        set_vertices(cage, rest * np.array([1.0, 1.0, 1.5]))
        bpy.context.view_layer.update()
        assert "distortion maps not updated" in api.binding_info(target)["status"]
        assert "edit mode" in api.binding_info(target)["status"]
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    bpy.context.view_layer.update()
    assert api.binding_info(target)["status"] == ""
    assert np.allclose(attribute_values(target.data, "mvc_volume"), 1.5, rtol=1e-5)


def test_followed_colour_map_in_an_animation_render(scene, tmp_path):
    """Rendering frame 11 of an animated cage shows that frame's volume colours."""
    vertices, _ = character()
    cage, target = ball_in_character(0.6, (1.5, 0.5, 2.5))
    target.mvc_cage.distortion_maps = True
    target.mvc_cage.distortion_color = "VOLUME"
    for frame, stretch in ((1, 1.0), (11, 2.0)):  # volume 1 (white) to 2 (red)
        key_cage_pose(cage, vertices * np.array([1.0, 1.0, stretch]), frame)
    add_camera((1.5, -14.0, 3.5))
    workbench_render(80, 60)
    shading = bpy.context.scene.display.shading
    shading.light = "FLAT"
    shading.color_type = "VERTEX"

    def ball_colour(path):
        pixels = image_pixels(path, 80, 60)[..., :3]
        inside = np.abs(pixels - pixels[0, 0]).sum(axis=2) > 0.1
        assert inside.sum() > 50
        return pixels[inside].mean(axis=0)

    first, eleventh = (ball_colour(path) for path in render_frames_1_and_11(tmp_path))
    assert abs(first[0] - first[1]) < 0.1  # white-grey: volume 1
    assert eleventh[0] - eleventh[1] > 0.3  # red: volume 2
