# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Every input of rigidify, handles, fit and distortion maps read in the space it was captured
in (issue 18), checked from what the user sees: the cage's and the target's positions, the
message.  A pose that should not change moves the cage by less than 1e-6 of its size; a fit
reproduces the intended shape on the evaluated mesh to 1e-6 of its size; distortion maps agree
between the cached and uncached paths to 1e-5."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import (  # noqa: E402
    add_shape_key,
    box_cage,
    evaluated_positions,
    mesh_object,
    own_positions,
    set_vertices,
    sphere_target,
)
from mathutils import Vector  # noqa: E402
from test_rigidify_objects import bound_character, pin, run, size_of  # noqa: E402

from mvc_cage_addon import api  # noqa: E402
from mvc_cage_addon.core.mvc import mean_value_coordinates  # noqa: E402

from cages import character  # noqa: E402
from points import spread_pins  # noqa: E402

# A pose that should not change: less than this fraction of the cage size.
UNCHANGED = 1e-6
# A fit reproduces its shape on the evaluated mesh to this fraction of the size.
FIT = 1e-6


def feet(rest):
    return np.flatnonzero(rest[:, 2] < 0.2)


def character_on_its_feet(rng, count):
    """The bound character (test_rigidify_objects.bound_character, count target vertices) with
    its feet pinned: (cage, target, rest (V,3) float64 cage local, rest size)."""
    cage, target = bound_character(rng, count=count)
    rest = own_positions(cage).astype(float)
    pin(cage, feet(rest))
    return cage, target, rest, size_of(rest)


def posed_character(rest, rng):
    """(V,3) a smooth non-affine pose of the character cage (cage local): arms raised, a bend."""
    posed = rest.copy()
    posed[:, 0] += 0.08 * posed[:, 2] ** 2
    arms = np.abs(posed[:, 0] - 1.5) > 2.0
    posed[arms, 2] += 0.3 * (np.abs(rest[arms, 0] - 1.5) - 2.0)
    return posed + 0.02 * rng.normal(size=rest.shape)


def displacement(after, before):
    return float(np.abs(np.asarray(after, float) - np.asarray(before, float)).max())


# ---------------------------------------------------------------------------------------------
# 1. A frame handle parented to its cage


def test_turning_the_cage_object_with_its_parented_frame_handle_changes_nothing(scene, rng):
    cage, target = bound_character(rng, count=100, location=(1.0, -2.0, 0.5))
    rest = own_positions(cage).astype(float)
    size = size_of(rest)
    pin(cage, feet(rest))
    handle = api.add_handle(cage, cage.matrix_world @ Vector((1.5, 0.5, 4.5)))
    handle.mvc_handle.use_frame = True
    handle.parent = cage
    handle.matrix_parent_inverse = cage.matrix_world.inverted()
    cage.rotation_euler = (0.0, 0.0, np.pi / 2)
    bpy.context.view_layer.update()
    result = api.rigidify(cage)
    assert displacement(own_positions(cage), rest) <= UNCHANGED * size, result["message"]
    # With Live, root motion (the cage object keyed turning) keeps the cage as it is.
    cage.mvc_rigidify.live = True
    for frame, angle in ((1, 0.0), (11, np.pi)):
        cage.rotation_euler = (0.0, 0.0, angle)
        cage.keyframe_insert("rotation_euler", frame=frame)
    for frame in (4, 11):
        bpy.context.scene.frame_set(frame)
        assert displacement(own_positions(cage), rest) <= UNCHANGED * size, \
            cage.mvc_rigidify.message


def test_a_handle_of_an_earlier_version_gets_its_frame_relative_to_the_cage_on_loading(scene, rng):
    from mvc_cage_addon.blender import versioning

    cage, target = bound_character(rng, count=80, location=(1.0, -2.0, 0.5))
    rest = own_positions(cage).astype(float)
    pin(cage, feet(rest))
    handle = api.add_handle(cage, cage.matrix_world @ Vector((1.5, 0.5, 4.5)))
    handle.mvc_handle.use_frame = True
    for name in ("rest_frame", "rest_key", "rest_owner"):  # as an earlier version saved it
        handle.mvc_handle.property_unset(name)
    assert versioning.update_settings() == 1
    handle.parent = cage
    handle.matrix_parent_inverse = cage.matrix_world.inverted()
    cage.rotation_euler = (0.0, 0.0, np.pi / 2)
    bpy.context.view_layer.update()
    result = api.rigidify(cage)
    assert displacement(own_positions(cage), rest) <= UNCHANGED * size_of(rest), \
        result["message"]


# ---------------------------------------------------------------------------------------------
# 2. A rebind at a solved pose


def test_a_solve_with_nothing_moved_after_a_rebind_keeps_the_cage(scene, rng):
    cage, target, rest, size = character_on_its_feet(rng, 100)
    handle = api.add_handle(cage, (1.5, 0.5, 4.5))
    handle.mvc_handle.use_frame = True
    handle.location.x += 0.8
    handle.rotation_euler = (0.0, 0.3, 0.0)
    bpy.context.view_layer.update()
    api.rigidify(cage)
    posed = own_positions(cage).astype(float)
    assert displacement(posed, rest) > 0.05 * size
    api.bind(target, cage)  # the solved pose is the new rest
    result = api.rigidify(cage)
    assert displacement(own_positions(cage), posed) <= UNCHANGED * size, result["message"]
    assert "outside the cage" not in result["message"]
    # The handle still drags the point under it.
    handle.location.z += 0.3
    bpy.context.view_layer.update()
    api.rigidify(cage)
    point = np.array(handle.location) - np.array((0.0, 0.0, 0.3))
    weights = mean_value_coordinates(posed, cage_triangles(target), point[None]).weights
    reached = weights[0] @ own_positions(cage).astype(float)
    assert displacement(reached, handle.location) <= 1e-5 * size


def test_a_handle_captured_against_another_rest_is_refused_by_name(scene, rng):
    cage, target = bound_character(rng, count=60)
    rest = own_positions(cage).astype(float)
    other = mesh_object("Other Cage", rest * 1.2 + 3.0, cage_triangles(target))
    api.bind(mesh_object("Other Target", own_positions(target) * 1.2 + 3.0), other)
    pin(other, feet(rest))
    handle = api.add_handle(cage, (1.5, 0.5, 4.5))
    handle.mvc_handle.cage = other  # pointed at another cage by hand
    bpy.context.view_layer.update()
    before = own_positions(other).copy()
    with pytest.raises(api.RigidifyError, match=f"handle '{handle.name}' was added at another "
                                                "rest pose of 'Other Cage'"):
        api.rigidify(other)
    assert np.array_equal(own_positions(other), before)


def cage_triangles(target):
    from mvc_cage_addon.blender import storage

    return storage.cage_triangles(target).astype(np.int64)


# ---------------------------------------------------------------------------------------------
# 3. and 4. Fit to what the mesh will show; sources read evaluated


def fitted_shape(cage, target, rng):
    """(shape (N,3) target local, posed (V,3) cage local): the target deformed by a posed cage
    (cage and target at the origin, so both spaces agree)."""
    rest = own_positions(cage).astype(float)
    posed = posed_character(rest, rng)
    weights = mean_value_coordinates(rest, cage_triangles(target),
                                     own_positions(target).astype(float)).weights
    return weights @ posed, posed


def test_fit_to_a_showing_shape_key_shows_the_shape(scene, rng):
    cage, target = bound_character(rng, count=200)
    shape, posed = fitted_shape(cage, target, rng)
    size = size_of(own_positions(target))
    add_shape_key(target, "Pose", shape).value = 1.0  # the artist previews it
    bpy.context.view_layer.update()
    assert run(bpy.ops.mvc_cage.fit_to_shape, target, shape_key="Pose") == {"FINISHED"}
    bpy.context.view_layer.update()
    shown = evaluated_positions(target)
    assert displacement(shown, shape) <= FIT * size, cage.mvc_rigidify.message
    # The reported misfit is the one the mesh shows.
    result = api.fit_cage(target, shape_key="Pose")
    bpy.context.view_layer.update()
    measured = displacement(evaluated_positions(target), shape) / size_of(own_positions(cage))
    assert result["misfit"] <= FIT and abs(result["misfit"] - measured) <= FIT


def test_fit_with_another_shape_key_showing_targets_what_the_mesh_shows(scene, rng):
    cage, target = bound_character(rng, count=200)
    shape, _ = fitted_shape(cage, target, rng)
    size = size_of(own_positions(target))
    points = own_positions(target).astype(float)
    add_shape_key(target, "Bump", points + np.array([0.0, 0.0, 0.2])).value = 1.0
    bpy.context.view_layer.update()
    result = api.fit_cage(target, positions=shape)
    bpy.context.view_layer.update()
    assert displacement(evaluated_positions(target), shape) <= FIT * size, result["message"]


def shaped_source(points, shape):
    """A mesh object with points as its own vertices, a shape key at value 1 holding shape, and
    a Displace modifier moving it 0.1 along x (its evaluated mesh is shape + 0.1 x)."""
    source = mesh_object("Source", points)
    add_shape_key(source, "Shape", shape).value = 1.0
    displace = source.modifiers.new("Displace", "DISPLACE")
    displace.direction = "X"
    displace.strength = 0.2  # no texture: (1 - mid level 0.5) x strength
    bpy.context.view_layer.update()
    return source


def test_fit_from_a_mesh_object_reads_its_evaluated_mesh(scene, rng):
    cage, target = bound_character(rng, count=200)
    rest = own_positions(cage).copy()
    shape, _ = fitted_shape(cage, target, rng)
    size = size_of(own_positions(target))
    source = shaped_source(own_positions(target), shape)
    wanted = evaluated_positions(source)
    assert displacement(wanted, shape + np.array([0.1, 0.0, 0.0])) <= 1e-6
    result = api.fit_cage(target, source=source)
    bpy.context.view_layer.update()
    assert displacement(evaluated_positions(target), wanted) <= FIT * size, result["message"]
    # The operator's Mesh Object too.
    set_vertices(cage, rest)
    bpy.context.view_layer.update()
    assert run(bpy.ops.mvc_cage.fit_to_shape, target, source=source.name) == {"FINISHED"}
    bpy.context.view_layer.update()
    assert displacement(evaluated_positions(target), wanted) <= FIT * size


# ---------------------------------------------------------------------------------------------
# 5. Distortion maps with a modifier above MVC Cage


def read_map(target, name):
    values = np.empty(len(target.data.vertices), dtype=np.float32)
    target.data.attributes[name].data.foreach_get("value", values)
    return values.astype(float)


@pytest.mark.parametrize("above", ["displace", "shape key"])
def test_distortion_maps_agree_cached_and_uncached_with_a_modifier_above(scene, rng, above):
    vertices, triangles = character()
    cage = mesh_object("Cage", vertices, triangles)
    from points import interior_points

    points = interior_points(vertices, triangles, 150, rng)
    target = mesh_object("Target", points)
    if above == "displace":
        displace = target.modifiers.new("Displace", "DISPLACE")
        displace.direction = "X"
        displace.strength = 1.6  # 0.8 along x: the bound positions are not the own vertices
    else:
        add_shape_key(target, "Lift", points + np.array([0.8, 0.0, 0.3])).value = 1.0
    api.bind(target, cage, cache_jacobians=True)
    uncached = mesh_object("Uncached", points)
    if above == "displace":
        uncached.modifiers.new("Displace", "DISPLACE").direction = "X"
        uncached.modifiers["Displace"].strength = 1.6
    else:
        add_shape_key(uncached, "Lift", points + np.array([0.8, 0.0, 0.3])).value = 1.0
    api.bind(uncached, cage, cache_jacobians=False)
    set_vertices(cage, posed_character(vertices, rng))
    bpy.context.view_layer.update()
    for obj in (target, uncached):
        obj.mvc_cage.distortion_maps = True  # Keep Updated
    bpy.context.view_layer.update()
    cached_stretch = read_map(target, "mvc_stretch")
    cached_volume = read_map(target, "mvc_volume")
    # Keep Updated without the cache, and the Distortion Maps button: the same maps.
    for stretch, volume in ((read_map(uncached, "mvc_stretch"), read_map(uncached, "mvc_volume")),
                            (None, None)):
        if stretch is None:
            api.distortion_maps(target)
            stretch, volume = read_map(target, "mvc_stretch"), read_map(target, "mvc_volume")
        assert np.abs(stretch - cached_stretch).max() <= 1e-5 * np.abs(cached_stretch).max()
        assert np.abs(volume - cached_volume).max() <= 1e-5 * np.abs(cached_volume).max()
    assert cached_stretch.max() > 1.05  # the pose distorts


@pytest.mark.parametrize("cache_jacobians", [False, True])
def test_distortion_maps_are_measured_in_world_units_under_a_non_uniform_target_scale(
        scene, cache_jacobians):
    """A target scaled (1, 1.3, 0.8): rotating its cage object moves the mesh rigidly in world,
    which reads stretch 1 and volume 1 (not the local space's 1.3^2); the cage scaled x2 in
    world reads stretch 1 and volume 8 (every direction doubled)."""
    target = sphere_target("Body", radius=0.6)
    target.scale = (1.0, 1.3, 0.8)
    cage = box_cage("Cage", size=2.0)
    bpy.context.view_layer.update()
    api.bind(target, cage, cache_jacobians=cache_jacobians)
    if cache_jacobians:
        target.mvc_cage.distortion_maps = True  # Keep Updated: the maps from the cached J

    def measure():
        """The maps of the cage's current pose: stretch, volume (N,)."""
        bpy.context.view_layer.update()
        if not cache_jacobians:
            assert api.distortion_maps(target)["on_surface"] == 0
        return read_map(target, "mvc_stretch"), read_map(target, "mvc_volume")

    cage.rotation_euler = (0.0, 0.0, np.pi / 2)
    stretch, volume = measure()
    assert np.abs(stretch - 1.0).max() <= 1e-5
    assert np.abs(volume - 1.0).max() <= 1e-5
    cage.rotation_euler = (0.0, 0.0, 0.0)
    cage.scale = (2.0, 2.0, 2.0)
    stretch, volume = measure()
    assert np.abs(stretch - 1.0).max() <= 1e-5
    assert np.abs(volume - 8.0).max() <= 1e-4
    # Stretched x2 along one world direction (the cage's x, turned 30 degrees): stretch 2.
    cage.scale = (2.0, 1.0, 1.0)
    cage.rotation_euler = (0.0, 0.0, np.pi / 6)
    stretch, volume = measure()
    assert np.abs(stretch - 2.0).max() <= 1e-4
    assert np.abs(volume - 2.0).max() <= 1e-4


def test_distortion_maps_of_a_binding_saved_without_its_bound_positions(scene, rng):
    """A binding stored before the bound positions were (an earlier file): the maps are
    evaluated at lambda @ rest cage, the same points for a closed cage."""
    cage, target = bound_character(rng, count=120)
    displace = target.modifiers.new("Displace", "DISPLACE")
    displace.direction, displace.strength = "X", 1.6
    target.modifiers.move(len(target.modifiers) - 1, 0)  # above MVC Cage
    api.bind(target, cage, cache_jacobians=True)
    set_vertices(cage, posed_character(own_positions(cage).astype(float), rng))
    bpy.context.view_layer.update()
    target.mvc_cage.distortion_maps = True
    bpy.context.view_layer.update()
    cached = read_map(target, "mvc_stretch")
    del target["mvc_cage_binding"]["bound_positions"]
    api.distortion_maps(target)
    assert np.abs(read_map(target, "mvc_stretch") - cached).max() <= 1e-5 * cached.max()


# ---------------------------------------------------------------------------------------------
# 6. Add Handle on a posed cage


def test_add_handle_on_a_posed_cage_puts_the_empty_at_the_cursor(scene, rng):
    cage, target = bound_character(rng, count=100, location=(0.5, 1.0, 0.0))
    rest = own_positions(cage).astype(float)
    size = size_of(rest)
    set_vertices(cage, posed_character(rest, rng))
    bpy.context.view_layer.update()
    # The cursor on a vertex of the posed mesh (its chest).
    points = own_positions(target).astype(float)
    chest = int(np.argmin(np.linalg.norm(points - np.array([1.5, 0.5, 2.8]), axis=1)))
    cursor = target.matrix_world @ Vector(evaluated_positions(target)[chest].tolist())
    bpy.context.scene.cursor.location = cursor
    assert run(bpy.ops.mvc_cage.add_handle, cage) == {"FINISHED"}
    handle = [o for o in bpy.data.objects if o.type == "EMPTY"][0]
    assert displacement(handle.matrix_world.translation, cursor) <= UNCHANGED * size
    # It holds that vertex: dragged, the vertex follows it exactly.
    pin(cage, feet(rest))
    handle.location += Vector((0.3, 0.0, 0.2))
    bpy.context.view_layer.update()
    api.rigidify(cage)
    bpy.context.view_layer.update()
    shown = target.matrix_world @ Vector(evaluated_positions(target)[chest].tolist())
    assert displacement(shown, handle.matrix_world.translation) <= 1e-5 * size


@pytest.mark.parametrize("location", [(np.nan, 0.5, 4.5), (1.5, np.inf, 4.5)])
def test_add_handle_at_a_location_that_is_not_finite_is_refused_by_name(scene, rng, location):
    cage, target = bound_character(rng, count=100)
    with pytest.raises(api.RigidifyError, match=r"must be finite"):
        api.add_handle(cage, location)
    assert [o for o in bpy.data.objects if o.type == "EMPTY"] == []


# ---------------------------------------------------------------------------------------------
# 7. Handles the solving view layer does not evaluate


@pytest.mark.parametrize("how", ["excluded collection", "disabled in viewports",
                                 "another scene"])
def test_handles_outside_the_view_layer_are_ignored_and_listed(scene, rng, how):
    cage, target, rest, size = character_on_its_feet(rng, 100)
    active = api.add_handle(cage, (1.5, 0.5, 4.5))
    active.location.x += 0.5
    stray = api.add_handle(cage, (3.5, 0.5, 3.5))
    stray.name = "Stray"
    stray.location.z -= 1.0
    bpy.context.view_layer.update()
    if how == "excluded collection":
        collection = bpy.data.collections.new("Off")
        bpy.context.scene.collection.children.link(collection)
        for owner in list(stray.users_collection):
            owner.objects.unlink(stray)
        collection.objects.link(stray)
        bpy.context.view_layer.layer_collection.children["Off"].exclude = True
    elif how == "disabled in viewports":
        stray.hide_viewport = True
    else:
        other = bpy.data.scenes.new("Other")
        for owner in list(stray.users_collection):
            owner.objects.unlink(stray)
        other.collection.objects.link(stray)
    bpy.context.view_layer.update()
    result = api.rigidify(cage, write=False)
    assert "Stray" in result["message"] and "ignored" in result["message"]
    bpy.data.objects.remove(stray)
    alone = api.rigidify(cage, write=False)
    assert displacement(result["vertices"], alone["vertices"]) <= UNCHANGED * size


# ---------------------------------------------------------------------------------------------
# 9. Unbind leaves nothing the add-on wrote


def test_unbind_removes_the_distortion_attributes(scene, rng):
    cage, target = bound_character(rng, count=80)
    target.mvc_cage.distortion_color = "STRETCH"
    api.distortion_maps(target)
    names = {"mvc_stretch", "mvc_volume", "mvc_hessian", "mvc_distortion_color"}
    assert names <= set(target.data.attributes.keys())
    api.unbind(target)
    assert not names & set(target.data.attributes.keys())
    assert target.data.color_attributes.active_color is None


# ---------------------------------------------------------------------------------------------
# 10. Smaller cases


def test_a_shape_of_the_wrong_shape_is_named(scene, rng):
    cage, target = bound_character(rng, count=50)
    with pytest.raises(api.RigidifyError, match=r"\(50, 2\).*\(50, 3\)"):
        api.fit_cage(target, positions=np.zeros((50, 2)))


def test_energy_before_is_never_negative(scene, rng):
    cage, target = bound_character(rng, count=50)
    rest = own_positions(cage).astype(float)
    pin(cage, spread_pins(rest, 6))
    # At rest the energy is 0 up to round-off, of either sign before the clamp (seeds 0, 1, 3
    # of 200 samples give -2e-15, -5e-16, -1.6e-15 unclamped).
    for seed in range(4):
        result = api.rigidify(cage, write=False, seed=seed, sample_count=200)
        assert result["energy_before"] >= 0.0 and result["energy"] >= 0.0
        assert result["energy_before"] <= 1e-12


def test_negative_iterations_and_a_nan_weight_are_refused_by_name(scene, rng):
    cage, target, rest, _ = character_on_its_feet(rng, 50)
    handle = api.add_handle(cage, (1.5, 0.5, 4.5))
    handle.location.x += 0.3
    bpy.context.view_layer.update()
    with pytest.raises(api.RigidifyError, match="iterations"):
        api.rigidify(cage, rigidity=1.0, iterations=-3)
    handle.mvc_handle.weight = float("nan")
    before = own_positions(cage).copy()
    with pytest.raises(api.RigidifyError, match=f"'{handle.name}'.*weight"):
        api.rigidify(cage)
    assert np.array_equal(own_positions(cage), before)


def test_a_duplicated_handle_says_so_and_holds_its_own_point(scene, rng):
    cage, target, rest, size = character_on_its_feet(rng, 80)
    original = api.add_handle(cage, (1.5, 0.5, 4.5))
    copy = original.copy()  # what Shift+D makes
    bpy.context.scene.collection.objects.link(copy)
    copy.location = (1.0, 0.5, 3.0)
    original.location.x += 0.5
    bpy.context.view_layer.update()
    result = api.rigidify(cage)
    assert copy.name in result["message"] and original.name in result["message"]
    assert "conflicting" not in result["message"]
    # The original still drags its own point exactly.
    weights = mean_value_coordinates(rest, cage_triangles(target),
                                     np.array([[1.5, 0.5, 4.5]])).weights
    reached = weights[0] @ own_positions(cage).astype(float)
    assert displacement(reached, original.location) <= 1e-5 * size


# ---------------------------------------------------------------------------------------------
# 8. A soft handle with a huge weight


def test_a_huge_soft_weight_is_the_hard_handle_or_refused(scene, rng):
    cage, target, rest, size = character_on_its_feet(rng, 50)
    handle = api.add_handle(cage, (1.5, 0.5, 4.5))
    handle.location.x += 0.8
    bpy.context.view_layer.update()
    hard = api.rigidify(cage, write=False)
    for weight in (1e6, 1e9, 1e12):
        handle.mvc_handle.weight = weight
        before = own_positions(cage).copy()
        try:
            soft = api.rigidify(cage)
        except api.RigidifyError as error:  # refused: by name, with the limit stated
            assert f"'{handle.name}'" in str(error) and "weight" in str(error)
            assert "at most" in str(error)
            assert np.array_equal(own_positions(cage), before)
            continue
        assert "under-determined" not in soft["message"]
        assert displacement(soft["vertices"], hard["vertices"]) <= UNCHANGED * size, weight
        assert soft["energy"] <= 1.01 * hard["energy"] + 1e-12
        set_vertices(cage, rest)
        bpy.context.view_layer.update()
