# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Production workflows under the bpy module: duplicates, library overrides, modifier stacks,
animation renders, cage changes and deletion, masks, Apply, and the registry of bound targets.

Each test checks a result a user would see (evaluated positions, rendered pixels, the panel's
status) and, for the frozen states, the status and the console line that flag them.
"""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import (  # noqa: E402  # noqa: E402
    POSITION_TOLERANCE,
    box_cage,  # noqa: E402
    evaluated_positions,
    mesh_object,
    own_positions,
    set_vertices,
    sphere_target,
)
from test_render import render, silhouette_columns  # noqa: E402

from mvc_cage_addon import api  # noqa: E402
from mvc_cage_addon.blender import nodes  # noqa: E402
from mvc_cage_addon.core.mvc import mean_value_coordinates  # noqa: E402

from cages import icosphere  # noqa: E402

BOX = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
BOX_QUADS = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]


def update():
    bpy.context.view_layer.update()


def status(target):
    info = api.binding_info(target)
    return info["status"] if info else None


def select_only(*objects):
    for obj in bpy.context.view_layer.objects:
        obj.select_set(obj in objects)
    bpy.context.view_layer.objects.active = objects[0]


def stretch_right(cage, amount=0.5):
    """Move the cage's right half (x > 0) by amount along x; returns the posed vertices."""
    posed = own_positions(cage).astype(float)
    posed[posed[:, 0] > 0, 0] += amount
    set_vertices(cage, posed)
    update()
    return posed


def affine(points):
    linear = np.array([[1.1, 0.2, 0.0], [-0.1, 0.9, 0.1], [0.05, 0.0, 1.2]])
    return points @ linear.T + [0.3, -0.2, 0.1]


def weights(cage_vertices, triangles, points):
    return mean_value_coordinates(cage_vertices, triangles, points, order=0).weights


def box_triangles():
    return np.array([t for q in BOX_QUADS for t in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))])


# -- the stored rest pose (read helpers for other tools) ------------------------------------------

def test_rest_pose_helpers(scene):
    from mvc_cage_addon.blender import storage

    target, cage = sphere_target(), box_cage()
    cage.location = (0.5, 0.0, 0.0)
    target.location = (0.0, 0.2, 0.0)
    cage.scale = (1.5, 1.5, 1.5)
    update()
    api.bind(target, cage)
    local = storage.rest_cage_vertices(target)
    assert local.dtype == np.float64 and local.shape == (8, 3)
    np.testing.assert_array_equal(local, own_positions(cage).astype(np.float64))
    in_target = storage.rest_cage_in_target(target)
    expected = local * 1.5 + [0.5, -0.2, 0.0]
    np.testing.assert_allclose(in_target, expected, atol=1e-6)
    triangles = storage.cage_triangles(target)
    assert triangles.dtype == np.int32 and triangles.shape == (12, 3)
    view = storage.weights_view(target)
    assert view.dtype == np.float32 and view.shape == (8, len(target.data.vertices))
    assert not view.flags.owndata  # a view of the stored property, not a copy
    # The weights reproduce the bound points from the stored rest cage (linear precision).
    np.testing.assert_allclose(view.T.astype(float) @ in_target, own_positions(target),
                               atol=1e-5)


def test_format_1_binding_is_flagged_rebind(scene, tmp_path, capfd):
    from mvc_cage_addon.blender import state, storage

    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    data = target[storage.PROPERTY]
    old = {key: data[key] for key in ("shape", "triangles", "target_fingerprint",
                                      "bind_seconds", "residual", "inside", "on_surface",
                                      "outside", "triangle_count")}
    old["weights"] = storage.arrays(data)["weights"]  # format 1 kept them in the group
    target[storage.PROPERTY] = {"version": 1, "cage_fingerprint": "x", **old}
    path = str(tmp_path / "format1.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    target, cage = bpy.data.objects["Target"], bpy.data.objects["Cage"]
    before = evaluated_positions(target)
    cage.location = (0.4, 0.0, 0.0)
    update()
    assert "format version 1" in status(target) and "rebind" in status(target)
    assert "format version 1" in capfd.readouterr().out
    np.testing.assert_allclose(evaluated_positions(target), before, atol=1e-6)
    assert storage.rest_cage_vertices(target) is None and storage.weights_view(target) is None
    state.clear_on_load()
    api.bind(target, cage)  # rebinding gives a working binding of the current format
    assert status(target) == ""
    cage.location = (0.6, 0.0, 0.0)
    update()
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target) + [0.2, 0, 0],
                               atol=POSITION_TOLERANCE)


# -- item 1: duplicates own their state -----------------------------------------------------------

def duplicate(original, how):
    if how == "copy":
        copy = original.copy()
        bpy.context.scene.collection.objects.link(copy)
        return copy
    select_only(original)
    bpy.ops.object.duplicate(linked=how == "linked")
    return bpy.context.view_layer.objects.active


@pytest.mark.parametrize("how", ["copy", "shift_d", "linked"])
def test_duplicates_are_independent_bindings(scene, how):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    rest = own_positions(target).astype(float)
    cage_rest = own_positions(cage).astype(float)
    copy = duplicate(target, how)
    assert copy != target and api.binding_info(copy) is not None
    copy.location = (3.0, 0.0, 0.0)
    update()
    posed = stretch_right(cage)
    expected = weights(cage_rest, box_triangles(), rest) @ posed
    np.testing.assert_allclose(evaluated_positions(target), expected, atol=POSITION_TOLERANCE)
    # The copy is bound to the same cage: it follows it from where it is (3 units off).
    np.testing.assert_allclose(evaluated_positions(copy), expected - [3.0, 0, 0],
                               atol=POSITION_TOLERANCE)
    assert target.mvc_cage.carrier != copy.mvc_cage.carrier
    # Unbinding the copy leaves the original bound and deforming.
    api.unbind(copy)
    posed = stretch_right(cage, 0.25)
    assert status(target) == ""
    expected = weights(cage_rest, box_triangles(), rest) @ posed
    np.testing.assert_allclose(evaluated_positions(target), expected, atol=POSITION_TOLERANCE)
    np.testing.assert_allclose(evaluated_positions(copy), rest, atol=1e-6)


def test_unbinding_a_copy_before_any_update_keeps_the_original(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    copy = target.copy()
    bpy.context.scene.collection.objects.link(copy)
    api.unbind(copy)  # still sharing the original's carrier at this point
    assert target.mvc_cage.carrier is not None and target.mvc_cage.carrier.name in bpy.data.objects
    cage.location = (0.3, 0.0, 0.0)
    update()
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target) + [0.3, 0, 0],
                               atol=POSITION_TOLERANCE)


def test_copied_modifier_does_not_follow_another_binding(scene, capfd):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    other = sphere_target("Other", radius=0.4)
    other.location = (0.0, 3.0, 0.0)
    select_only(target, other)
    bpy.context.view_layer.objects.active = target
    bpy.ops.object.make_links_data(type="MODIFIERS")
    assert any(m.type == "NODES" for m in other.modifiers)
    stretch_right(cage)
    np.testing.assert_allclose(evaluated_positions(other), own_positions(other), atol=1e-6)
    assert "no binding" in capfd.readouterr().out
    from mvc_cage_addon.blender import binding_status

    assert "no binding" in binding_status.unbound_modifier_status(other)


# -- item 4: the incoming mesh is deformed --------------------------------------------------------

def test_shape_keys_and_earlier_modifiers_survive(scene):
    target, cage = sphere_target(), box_cage()
    target.shape_key_add(name="Basis")
    key = target.shape_key_add(name="Bulge")
    bulge = own_positions(target).astype(float) * [1.3, 1.0, 1.0]
    key.data.foreach_set("co", bulge.astype(np.float32).ravel())
    key.value = 1.0
    displace = target.modifiers.new("Displace", "DISPLACE")
    displace.strength = 0.2  # no texture: every vertex 0.1 along its normal
    update()
    incoming = evaluated_positions(target)
    assert np.abs(incoming - bulge).max() > 0.05  # both the key and the modifier act
    api.bind(target, cage)
    np.testing.assert_allclose(evaluated_positions(target), incoming, atol=1e-5)
    set_vertices(cage, affine(own_positions(cage).astype(float)))
    update()
    size = float(np.linalg.norm(np.ptp(incoming, axis=0)))
    error = np.abs(evaluated_positions(target) - affine(incoming)).max()
    assert error < POSITION_TOLERANCE * size
    # Earlier deformers still act live: the offsets bound are added to what reaches the modifier.
    key.value = 0.0
    displace.show_viewport = False
    update()
    rest = own_positions(target).astype(float)
    error = np.abs(evaluated_positions(target) - (rest + affine(incoming) - incoming)).max()
    assert error < POSITION_TOLERANCE * size


def test_subdivision_before_binds_the_subdivided_mesh(scene, capfd):
    target, cage = sphere_target(subdivisions=1), box_cage()
    subdivision = target.modifiers.new("Subdivision", "SUBSURF")
    subdivision.levels = 1
    nodes.add_modifier(target)  # MVC Cage below it, where the user put it (Bind would go above)
    update()
    incoming = evaluated_positions(target)
    info = api.bind(target, cage)
    assert info["target_vertices"] == len(incoming) > len(target.data.vertices)
    set_vertices(cage, affine(own_positions(cage).astype(float)))
    update()
    np.testing.assert_allclose(evaluated_positions(target), affine(incoming),
                               atol=POSITION_TOLERANCE * 2)
    # Another level: the incoming count differs, the mesh passes through unchanged, flagged.
    subdivision.levels = 2
    update()
    passed = evaluated_positions(target)
    target.modifiers[-1].show_viewport = False
    update()
    np.testing.assert_allclose(passed, evaluated_positions(target), atol=1e-6)
    target.modifiers[-1].show_viewport = True
    update()
    assert "passed through" in status(target) and "rebind" in status(target)
    assert "passed through" in capfd.readouterr().out


# -- item 3: animation renders use the render depsgraph's cage ------------------------------------

def camera_on_y():
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    bpy.context.scene.collection.objects.link(camera)
    camera.location = (0.0, -5.0, 0.0)
    camera.rotation_euler = (np.pi / 2, 0.0, 0.0)
    bpy.context.scene.camera = camera


def render_frames(tmp_path, frames):
    scene_ = bpy.context.scene
    scene_.frame_start, scene_.frame_end = frames[0], frames[-1]
    scene_.render.filepath = str(tmp_path / "frame_####")
    bpy.ops.render.render(animation=True)
    images = {}
    for frame in frames:
        image = bpy.data.images.load(str(tmp_path / f"frame_{frame:04d}.png"))
        images[frame] = np.array(image.pixels[:]).reshape(120, 160, 4)
        bpy.data.images.remove(image)
    return images


def test_animation_render_with_a_subdivided_cage(scene, tmp_path):
    target, cage = sphere_target(), box_cage()
    cage.hide_render = True
    subdivision = cage.modifiers.new("Subdivision", "SUBSURF")
    subdivision.levels, subdivision.render_levels = 1, 2  # Blender's defaults differ too
    info = api.bind(target, cage)
    for frame, x in ((1, 0.0), (3, 0.6)):
        cage.location = (x, 0.0, 0.0)
        cage.keyframe_insert("location", frame=frame)
    camera_on_y()
    scene_ = bpy.context.scene
    scene_.render.engine = "BLENDER_WORKBENCH"
    scene_.render.resolution_x, scene_.render.resolution_y = 160, 120
    scene_.render.resolution_percentage = 100
    frames = render_frames(tmp_path, (1, 2, 3))
    first, middle, last = (silhouette_columns(frames[f]) for f in (1, 2, 3))
    assert last[0] - first[0] > 10 and last[1] - first[1] > 10
    assert first[0] < middle[0] < last[0]
    scene_.frame_set(3)
    still = render(tmp_path / "still3.png")
    assert abs(silhouette_columns(still)[0] - last[0]) <= 1
    # The viewport follows the same cage (its own vertices): one unit is 0.6 at frame 3.
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target) + [0.6, 0, 0],
                               atol=POSITION_TOLERANCE)
    # What a generative cage means: its own mesh (8 vertices), said in the status.
    assert info["cage_vertices"] == 8 and info["cage_source"] == "own"
    assert "not followed" in info["status"]


def test_render_frames_that_cannot_be_deformed_are_reported(scene, tmp_path, capfd):
    target, cage = sphere_target(subdivisions=1), box_cage()
    cage.hide_render = True
    subdivision = target.modifiers.new("Subdivision", "SUBSURF")
    subdivision.levels, subdivision.render_levels = 1, 2
    nodes.add_modifier(target)  # MVC Cage below it, where the user put it (Bind would go above)
    api.bind(target, cage)
    capfd.readouterr()
    camera_on_y()
    scene_ = bpy.context.scene
    scene_.render.engine = "BLENDER_WORKBENCH"
    scene_.render.resolution_x, scene_.render.resolution_y = 160, 120
    scene_.render.resolution_percentage = 100
    render_frames(tmp_path, (1, 2))
    out = capfd.readouterr().out
    for frame in (1, 2):
        assert f"render frame {frame}, 'Target'" in out and "passed through" in out
    # After the render the viewport binding is right again.
    cage.location = (0.2, 0.0, 0.0)
    update()
    assert status(target) == ""


# -- item 5: cage vertex order and switching the cage --------------------------------------------

def bound_and_moved(x):
    """A sphere bound to the box cage, then the cage moved by x along X: (target, cage, the
    target's evaluated positions there)."""
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    cage.location = (x, 0.0, 0.0)
    update()
    return target, cage, evaluated_positions(target)


def test_reordered_cage_vertices_freeze_with_a_message(scene, capfd):
    target, cage, good = bound_and_moved(0.2)
    select_only(cage)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.mesh.sort_elements(type="RANDOMIZE", elements={"VERT"}, seed=7)
    bpy.ops.object.mode_set(mode="OBJECT")
    update()
    assert "reordered" in status(target) and "rebind" in status(target)
    assert "reordered" in capfd.readouterr().out
    np.testing.assert_allclose(evaluated_positions(target), good, atol=1e-6)
    api.bind(target, cage)
    stretch_right(cage, 0.3)
    assert status(target) == ""


def test_switching_the_cage_field_does_not_follow_the_new_cage(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    other = box_cage("Other")
    other.location = (1.0, 0.0, 0.0)
    update()
    target.mvc_cage.cage = other
    update()
    assert "Cage field" in status(target) and "rebind" in status(target)
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target), atol=1e-6)
    target.mvc_cage.cage = cage  # back to the bound cage: it follows again
    cage.location = (0.5, 0.0, 0.0)
    update()
    assert status(target) == ""
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target) + [0.5, 0, 0],
                               atol=POSITION_TOLERANCE)


# -- item 6: a deleted cage ----------------------------------------------------------------------

def test_deleted_cage_freezes_and_is_not_kept_alive(scene, tmp_path, capfd):
    target, cage, frozen = bound_and_moved(0.3)
    select_only(cage)
    bpy.ops.object.delete()
    update()
    assert "deleted" in status(target) and "Cage" in status(target)
    assert "deleted" in capfd.readouterr().out
    assert cage.users == 0  # nothing of the add-on keeps it
    cage.location = (1.0, 0.0, 0.0)
    set_vertices(cage, BOX * 2)
    update()
    np.testing.assert_allclose(evaluated_positions(target), frozen, atol=1e-6)
    path = str(tmp_path / "deleted.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    assert "Cage" not in bpy.data.objects
    target = bpy.data.objects["Target"]
    update()
    assert "deleted" in status(target)
    np.testing.assert_allclose(evaluated_positions(target), frozen, atol=1e-6)


# -- item 7: a missing mask vertex group ---------------------------------------------------------

def test_missing_mask_group_means_no_mask(scene, capfd):
    target, cage = sphere_target(), box_cage()
    group = target.vertex_groups.new(name="Top")
    top = [v.index for v in target.data.vertices if v.co.z > 0]
    group.add(top, 1.0, "REPLACE")
    target.mvc_cage.vertex_group = "Top"
    api.bind(target, cage)
    cage.location = (0.4, 0.0, 0.0)
    update()
    moved = evaluated_positions(target) - own_positions(target)
    assert np.allclose(moved[top], [0.4, 0, 0], atol=1e-5)
    bottom = np.setdiff1d(np.arange(len(moved)), top)
    assert np.abs(moved[bottom]).max() < 1e-6
    target.vertex_groups.remove(group)
    cage.location = (0.5, 0.0, 0.0)
    update()
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target) + [0.5, 0, 0],
                               atol=POSITION_TOLERANCE)
    assert "'Top' not found" in status(target)
    assert "'Top' not found" in capfd.readouterr().out


# -- item 8: Apply ends the binding --------------------------------------------------------------

def test_apply_ends_the_binding(scene, capfd):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    carrier = target.mvc_cage.carrier.name
    posed = stretch_right(cage)
    deformed = evaluated_positions(target)
    select_only(target)
    modifier = next(m for m in target.modifiers if m.type == "NODES")
    bpy.ops.object.modifier_apply(modifier=modifier.name)
    update()
    assert api.binding_info(target) is None
    assert carrier not in bpy.data.objects and target.mvc_cage.carrier is None
    assert "applied or removed" in capfd.readouterr().out
    np.testing.assert_allclose(own_positions(target), deformed, atol=1e-6)
    # The cage no longer drives the mesh.
    set_vertices(cage, posed * 1.2)
    update()
    np.testing.assert_allclose(evaluated_positions(target), deformed, atol=1e-6)


def weight_blocks() -> dict[str, int]:
    """The weights the file holds: each arrays datablock's name and its weight count."""
    return {text.name: len(text["mvc_cage_arrays"]["weights"]) for text in bpy.data.texts
            if text.get("mvc_cage_arrays") is not None}


@pytest.mark.parametrize("how", ["unbind", "apply", "remove_modifier", "delete_object"])
def test_the_weights_leave_the_file_when_the_binding_ends(scene, tmp_path, how):
    target, cage = sphere_target(), box_cage()
    other = sphere_target("Other")
    api.bind(target, cage)
    api.bind(other, cage)
    assert weight_blocks() == {".mvc_cage arrays Target": 162 * 8,
                               ".mvc_cage arrays Other": 162 * 8}
    stretch_right(cage)
    kept = evaluated_positions(other)
    modifier = api.cage_modifiers(target)[0]
    if how == "unbind":
        api.unbind(target)
    elif how == "apply":
        select_only(target)
        bpy.ops.object.modifier_apply(modifier=modifier.name)
    elif how == "remove_modifier":
        target.modifiers.remove(modifier)
    else:
        select_only(target)
        bpy.ops.object.delete()
    update()
    path = str(tmp_path / "ended.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    # Only the other binding's weights are in the file, and it still deforms.
    assert weight_blocks() == {".mvc_cage arrays Other": 162 * 8}
    np.testing.assert_allclose(evaluated_positions(bpy.data.objects["Other"]), kept,
                               atol=POSITION_TOLERANCE)


def test_weights_shared_with_a_duplicate_stay_until_its_binding_ends_too(scene, tmp_path):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    copy = duplicate(target, "copy")
    update()
    stretch_right(cage)
    deformed = evaluated_positions(copy)
    api.unbind(target)
    update()
    name = copy.name
    path = str(tmp_path / "shared.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    assert weight_blocks() == {".mvc_cage arrays Target": 162 * 8}  # the copy's, shared
    copy = bpy.data.objects[name]
    np.testing.assert_allclose(evaluated_positions(copy), deformed, atol=POSITION_TOLERANCE)
    api.unbind(copy)
    assert weight_blocks() == {}


# -- item 15: a registry of bound targets --------------------------------------------------------

class NoObjects:
    """A scene stand-in whose object list may not be walked."""

    def __init__(self, scene):
        self.frame_current = scene.frame_current

    @property
    def objects(self):
        raise AssertionError("the update walked the scene's objects")


def test_updates_follow_the_registry_not_the_scene(scene):
    from mvc_cage_addon.blender import live_update, registry, state

    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    for i in range(50):
        mesh_object(f"Unrelated {i}", icosphere(0)[0] + [3 * i, 5, 0], icosphere(0)[1])
    copy = target.copy()
    bpy.context.scene.collection.objects.link(copy)
    update()
    assert set(registry.targets()) == {target, copy}
    cage.location = (0.25, 0.0, 0.0)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    live_update.update_all(NoObjects(bpy.context.scene), depsgraph, depsgraph.updates)
    update()
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target) + [0.25, 0, 0],
                               atol=POSITION_TOLERANCE)
    # Rebuilt on load: a saved file's bindings are found again.
    state.clear_on_load()
    assert set(registry.targets()) == {target, copy}


# -- item 2: a linked, overridden character -----------------------------------------------------

def write_character_library(path):
    """A library file holding collection "Character": a sphere bound to a box cage."""
    collection = bpy.data.collections.new("Character")
    bpy.context.scene.collection.children.link(collection)
    target, cage = sphere_target(), box_cage()
    for obj in (target, cage):
        bpy.context.scene.collection.objects.unlink(obj)
        collection.objects.link(obj)
    api.bind(target, cage)
    bpy.ops.wm.save_as_mainfile(filepath=str(path))


def link_and_override(path):
    with bpy.data.libraries.load(str(path), link=True) as (_, data_to):
        data_to.collections = ["Character"]
    linked = data_to.collections[0]
    instance = bpy.data.objects.new("Character", None)
    instance.instance_type, instance.instance_collection = "COLLECTION", linked
    bpy.context.scene.collection.objects.link(instance)
    update()
    override = linked.override_hierarchy_create(bpy.context.scene, bpy.context.view_layer,
                                                reference=instance)
    update()
    return override


def character(collection):
    objects = {obj.name.split(".")[0]: obj for obj in collection.objects}
    return objects["Target"], objects["Cage"]


def overridden_character(library):
    """(target, cage) of the character in library (written first), linked and overridden in an
    empty file."""
    write_character_library(library)
    bpy.ops.wm.read_homefile(app_template="")
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    return character(link_and_override(library))


def test_linked_and_overridden_character_deforms(scene, tmp_path):
    library = tmp_path / "character.blend"
    target, cage = overridden_character(library)
    assert target.override_library is not None and target.library is None
    cage.override_library.is_system_override = False  # "Make Editable", as an animator does
    rest = own_positions(target).astype(float)
    cage.location = (0.4, 0.0, 0.0)
    update()
    np.testing.assert_allclose(evaluated_positions(target), rest + [0.4, 0, 0],
                               atol=POSITION_TOLERANCE)
    assert status(target) == ""
    assert target.mvc_cage.carrier.library is None  # a local carrier, not the linked one
    # After save and reopen the override still follows its cage.
    path = str(tmp_path / "shot.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    override = bpy.data.collections["Character"]
    if override.library is not None:
        override = next(c for c in bpy.data.collections if c.override_library is not None)
    target, cage = character(override)
    update()
    np.testing.assert_allclose(evaluated_positions(target), rest + [0.4, 0, 0],
                               atol=POSITION_TOLERANCE)
    cage.location = (-0.3, 0.0, 0.0)
    update()
    np.testing.assert_allclose(evaluated_positions(target), rest + [-0.3, 0, 0],
                               atol=POSITION_TOLERANCE)
    assert status(target) == ""


def test_copy_saved_before_any_update_is_fixed_on_reopen(scene, tmp_path):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    copy = target.copy()
    copy.name = "Copy"
    bpy.context.scene.collection.objects.link(copy)
    copy.location = (3.0, 0.0, 0.0)
    path = str(tmp_path / "unfixed.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)  # the copy still shares the carrier in the file
    bpy.ops.wm.open_mainfile(filepath=path)
    target, copy, cage = (bpy.data.objects[name] for name in ("Target", "Copy", "Cage"))
    cage.location = (0.5, 0.0, 0.0)
    update()
    rest = own_positions(target).astype(float)
    np.testing.assert_allclose(evaluated_positions(target), rest + [0.5, 0, 0],
                               atol=POSITION_TOLERANCE)
    np.testing.assert_allclose(evaluated_positions(copy), rest + [0.5 - 3.0, 0, 0],
                               atol=POSITION_TOLERANCE)
    assert target.mvc_cage.carrier != copy.mvc_cage.carrier


def test_cage_deleted_just_before_saving_is_not_saved(scene, tmp_path):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    select_only(cage)
    bpy.ops.object.delete()
    path = str(tmp_path / "deleted_then_saved.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    assert "Cage" not in bpy.data.objects
    assert "deleted" in status(bpy.data.objects["Target"])


def test_modifiers_copied_onto_another_bound_object_use_its_own_binding(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    other = sphere_target("Other", radius=0.4, subdivisions=1)
    api.bind(other, cage)
    select_only(target, other)
    bpy.context.view_layer.objects.active = target
    bpy.ops.object.make_links_data(type="MODIFIERS")  # Other now has a copy of Target's
    cage.location = (0.3, 0.0, 0.0)
    update()
    for obj in (target, other):
        np.testing.assert_allclose(evaluated_positions(obj), own_positions(obj) + [0.3, 0, 0],
                                   atol=POSITION_TOLERANCE)
        assert status(obj) == ""
    assert target.mvc_cage.carrier != other.mvc_cage.carrier


def test_renders_use_the_render_cage_and_the_viewport_gets_its_own_back(scene, tmp_path):
    target, cage = sphere_target(), box_cage()
    cage.hide_render = True
    api.bind(target, cage)
    grow = cage.modifiers.new("Grow", "DISPLACE")  # keeps the topology: part of the cage
    grow.strength, grow.show_render = 0.6, False  # viewport only
    update()
    viewport = evaluated_positions(target)
    assert np.ptp(viewport[:, 0]) > 1.1 * np.ptp(own_positions(target)[:, 0])
    camera_on_y()
    plain = silhouette_columns(render(tmp_path / "render_cage.png"))
    grow.show_render = True
    update()
    grown = silhouette_columns(render(tmp_path / "viewport_cage.png"))
    assert grown[1] - grown[0] > plain[1] - plain[0] + 4  # the render without Grow is narrower
    grow.show_render = False
    update()
    render(tmp_path / "again.png")
    update()  # the render wrote its own cage's offsets: the viewport must not keep them
    np.testing.assert_allclose(evaluated_positions(target), viewport, atol=1e-5)


def panel_labels(obj):
    """(text, icon) of the messages the sidebar shows with obj active."""
    from sidebar_layout import sidebar_messages

    return sidebar_messages(obj, icons=True)


def test_the_panel_shows_frozen_states(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    other = sphere_target("Other")
    select_only(target, other)
    bpy.context.view_layer.objects.active = target
    bpy.ops.object.make_links_data(type="MODIFIERS")
    select_only(cage)
    bpy.ops.object.delete()
    update()
    labels = panel_labels(target)
    assert any("was deleted" in text and icon == "ERROR" for text, icon in labels)
    assert any("no binding" in text and icon == "ERROR" for text, icon in panel_labels(other))


def test_an_overridden_target_is_bound_in_its_library(scene, tmp_path):
    library = tmp_path / "character.blend"
    target, cage = overridden_character(library)
    with pytest.raises(api.BindError, match="library override.*bind or unbind it there"):
        api.bind(target, cage)
    with pytest.raises(api.BindError, match="library override"):
        api.unbind(target)
    assert api.binding_info(target) is not None  # the library's binding, untouched


def test_a_shot_follows_a_rebound_library_on_opening(scene, tmp_path):
    library = tmp_path / "character.blend"
    target, cage = overridden_character(library)
    cage.override_library.is_system_override = False
    rest = own_positions(target).astype(float)
    cage.location = (0.4, 0.0, 0.0)
    update()
    shot = str(tmp_path / "shot.blend")
    bpy.ops.wm.save_as_mainfile(filepath=shot)
    # The library's cage rest moves to x = 0.1 and the character is bound again there.
    bpy.ops.wm.open_mainfile(filepath=str(library))
    bpy.data.objects["Cage"].location = (0.1, 0.0, 0.0)
    update()
    api.bind(bpy.data.objects["Target"], bpy.data.objects["Cage"])
    bpy.ops.wm.save_as_mainfile(filepath=str(library))
    bpy.ops.wm.open_mainfile(filepath=shot)
    override = next(c for c in bpy.data.collections if c.override_library is not None)
    target, cage = character(override)
    assert tuple(cage.location) == pytest.approx((0.4, 0.0, 0.0))
    # Shown right at once, before any edit: 0.4 from the new rest at 0.1.
    np.testing.assert_allclose(evaluated_positions(target), rest + [0.3, 0, 0],
                               atol=POSITION_TOLERANCE)


def test_a_deleted_cage_kept_by_an_older_file_is_released_on_opening(scene, tmp_path,
                                                                     monkeypatch):
    from mvc_cage_addon.blender import live_update

    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    # As the add-on before this check saved it: the cage in no collection, still pointed to.
    monkeypatch.setattr(live_update, "release_deleted_cage", lambda target: None)
    bpy.context.scene.collection.objects.unlink(cage)
    path = str(tmp_path / "kept.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    monkeypatch.undo()
    bpy.ops.wm.open_mainfile(filepath=path)
    assert "Cage" in bpy.data.objects and bpy.data.objects["Cage"].users == 0
    assert "deleted" in status(bpy.data.objects["Target"])
    bpy.ops.outliner.orphans_purge(do_recursive=True)
    assert "Cage" not in bpy.data.objects


def test_duplicating_target_and_cage_together_gives_a_second_character(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    select_only(target, cage)
    bpy.context.view_layer.objects.active = target
    bpy.ops.object.duplicate_move(TRANSFORM_OT_translate={"value": (3.0, 0.0, 0.0)})
    update()
    copy, copied_cage = bpy.data.objects["Target.001"], bpy.data.objects["Cage.001"]
    assert copy.mvc_cage.cage == copied_cage and status(copy) == ""
    np.testing.assert_allclose(evaluated_positions(copy), own_positions(copy), atol=1e-5)
    copied_cage.location.z += 0.5
    update()
    np.testing.assert_allclose(evaluated_positions(copy), own_positions(copy) + [0, 0, 0.5],
                               atol=POSITION_TOLERANCE)
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target), atol=1e-6)
    cage.location.x -= 0.25
    update()
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target) + [-0.25, 0, 0],
                               atol=POSITION_TOLERANCE)
    np.testing.assert_allclose(evaluated_positions(copy), own_positions(copy) + [0, 0, 0.5],
                               atol=POSITION_TOLERANCE)


# -- the cage's topology edited in edit mode ------------------------------------------------------

def _edit_cage(cage):
    """Enter edit mode on the cage; returns its edit mesh (bmesh) with a vertex lookup table."""
    import bmesh

    select_only(cage)
    bpy.ops.object.mode_set(mode="EDIT")
    edit = bmesh.from_edit_mesh(cage.data)
    edit.verts.ensure_lookup_table()
    return edit


def _extrude_vertex(cage, edit, index):
    bpy.ops.mesh.select_all(action="DESELECT")
    edit.verts[index].select = True
    edit.select_flush(True)
    bpy.ops.mesh.extrude_vertices_move(TRANSFORM_OT_translate={"value": (0.0, 0.0, -0.2)})
    update()


@pytest.mark.parametrize("subdivided", [False, True], ids=["plain cage", "subdivided cage"])
def test_cage_extruded_in_edit_mode_freezes_at_the_last_good_shape(scene, subdivided, capfd):
    import bmesh

    target, cage = sphere_target(), box_cage()
    if subdivided:  # bound to its own mesh: the edit mesh is what it follows in edit mode
        cage.modifiers.new("Subdivision", "SUBSURF")
    info = api.bind(target, cage)
    assert info["cage_source"] == ("own" if subdivided else "evaluated")
    edit = _edit_cage(cage)
    try:
        moved = BOX.copy()
        moved[0] = (-1.5, -1.3, -1.2)
        edit.verts[0].co = moved[0]
        bmesh.update_edit_mesh(cage.data)
        update()
        good = evaluated_positions(target)
        expected = weights(BOX, box_triangles(), own_positions(target)) @ moved
        np.testing.assert_allclose(good, expected, atol=POSITION_TOLERANCE)
        assert status(target) == ("" if not subdivided else
                                  "the cage 'Cage' has modifiers that change its topology: it "
                                  "deforms from its own mesh, its modifiers and shape keys are "
                                  "not followed")
        capfd.readouterr()
        _extrude_vertex(cage, edit, 0)
        frozen = status(target)
        assert "other vertices or faces" in frozen and "rebind" in frozen, frozen
        assert "modifiers" not in frozen
        assert "other vertices or faces" in capfd.readouterr().out
        np.testing.assert_allclose(evaluated_positions(target), good, atol=1e-6)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    update()
    assert "other vertices or faces" in status(target)
    np.testing.assert_allclose(evaluated_positions(target), good, atol=1e-6)


# -- the deleted cage is named by its last name ---------------------------------------------------

@pytest.mark.parametrize("how", ["delete operator", "bpy.data.objects.remove"])
def test_a_renamed_then_deleted_cage_is_named_by_its_new_name(scene, how, tmp_path):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    update()
    cage.name = "Cage_Body"
    if how == "delete operator":
        select_only(cage)
        bpy.ops.object.delete()
    else:
        cage.location.x = 0.1  # any update between the rename and the removal
        update()
        bpy.data.objects.remove(cage)
    update()
    assert "the cage 'Cage_Body' was deleted" in status(target), status(target)
    path = str(tmp_path / "renamed_deleted.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    assert "the cage 'Cage_Body' was deleted" in status(bpy.data.objects["Target"])
