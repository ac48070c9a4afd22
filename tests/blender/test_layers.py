# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Several cages on one mesh, as Mesh Deform is used: one MVC Cage modifier per cage, each with
its own binding, strength, mask and toggles, each deforming the mesh as it reaches it.

The acceptance case is the Ju armadillo with its body cage and a head cage over it (masked to
the head): the mesh is the sum of the two deformations in stack order, after saving and
reopening, and in its bakes."""

from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import (  # noqa: E402
    box_cage,
    evaluated_positions,
    mesh_object,
    own_positions,
    positions_per_frame,
)
from test_scripts_batch import bake_npz, run  # noqa: E402

from mvc_cage_addon import api  # noqa: E402
from mvc_cage_addon.core.mvc import mean_value_coordinates  # noqa: E402

from cages import DATA, icosphere, read_obj  # noqa: E402

ARMADILLO = DATA / "armadillo"


def weights(cage_rest: np.ndarray, triangles: np.ndarray, points: np.ndarray) -> np.ndarray:
    return mean_value_coordinates(cage_rest, triangles, points, order=0).weights


def armadillo_scene():
    """The armadillo, its body cage (a shape key "Pose": pose 1 of the paper) and a sphere cage
    around its head; the head's vertices in the vertex group "Head"."""
    vertices, faces = read_obj(ARMADILLO / "armadilloman.obj")
    body_rest, body_triangles = read_obj(ARMADILLO / "bounding_mesh.obj")
    body_pose, _ = read_obj(ARMADILLO / "deformed_fixed_1.obj")
    target = mesh_object("Armadillo", vertices, faces)
    body = mesh_object("Body", body_rest, body_triangles)
    body.shape_key_add(name="Basis")
    pose = body.shape_key_add(name="Pose")
    pose.data.foreach_set("co", body_pose.astype(np.float32).ravel())
    pose.value = 0.0  # bound at rest
    height = vertices[:, 1]
    head = np.flatnonzero(height > height.max() - 0.2 * np.ptp(height))
    centre = vertices[head].mean(axis=0)
    radius = 1.15 * np.linalg.norm(vertices[head] - centre, axis=1).max()
    sphere_vertices, sphere_faces = icosphere(2)
    head_cage = mesh_object("Head", centre + radius * sphere_vertices, sphere_faces)
    group = target.vertex_groups.new(name="Head")
    group.add([int(i) for i in head], 1.0, "REPLACE")
    return target, body, head_cage, head


def animate_cages(body, head_cage) -> None:
    """Frame 1: both cages at rest; frame 3: the body in pose 1, the head cage moved and turned
    (linear in between)."""
    key = body.data.shape_keys.key_blocks["Pose"]
    for frame, value in ((1, 0.0), (3, 1.0)):
        key.value = value
        key.keyframe_insert("value", frame=frame)
        head_cage.location = (0.0, 4.0 * value, 3.0 * value)
        head_cage.rotation_euler = (0.0, 0.0, 0.3 * value)
        head_cage.keyframe_insert("location", frame=frame)
        head_cage.keyframe_insert("rotation_euler", frame=frame)
    for fcurve in _fcurves(body.data.shape_keys) + _fcurves(head_cage):
        for point in fcurve.keyframe_points:
            point.interpolation = "LINEAR"


def _fcurves(owner) -> list:
    from mvc_cage_addon.blender.compat import animation_fcurves

    return list(animation_fcurves(owner.animation_data))


def pose_cages(frame: int) -> None:
    bpy.context.scene.frame_set(frame)


def expected_stack(target, body, head_cage, head, body_weights, head_weights) -> np.ndarray:
    """The sum of the two deformations in stack order: the body cage's offsets, then the head
    cage's (masked to the head) on top."""
    own = own_positions(target).astype(float)
    body_rest, _ = read_obj(ARMADILLO / "bounding_mesh.obj")
    body_now = evaluated_positions(body).astype(float)
    head_rest = own_positions(head_cage).astype(float)
    matrix = np.array(head_cage.matrix_world)
    head_now = head_rest @ matrix[:3, :3].T + matrix[:3, 3]
    mask = np.zeros(len(own))
    mask[head] = 1.0
    return (own + body_weights @ (body_now - body_rest)
            + mask[:, None] * (head_weights @ (head_now - head_rest)))


@pytest.fixture
def stacked(scene):
    """The armadillo bound to its body cage, then to the head cage (stacked, masked)."""
    target, body, head_cage, head = armadillo_scene()
    body_info = api.bind(target, body)
    head_info = api.bind(target, head_cage)  # a second cage: a modifier of its own
    (first, second) = api.cage_modifiers(target)
    api.set_cage_settings(target, second, vertex_group="Head")
    assert (body_info["modifier"], head_info["modifier"]) == (first.name, second.name)
    own = own_positions(target).astype(float)
    body_rest, body_triangles = read_obj(ARMADILLO / "bounding_mesh.obj")
    head_triangles = np.array([list(t.vertices) for t in _triangles(head_cage)])
    body_weights = weights(body_rest, body_triangles, own)
    # The head cage binds the mesh as it reaches it: the body cage was at rest then.
    head_weights = weights(own_positions(head_cage).astype(float), head_triangles, own)
    return target, body, head_cage, head, body_weights, head_weights


def _triangles(obj):
    obj.data.calc_loop_triangles()
    return obj.data.loop_triangles


def size_of(target) -> float:
    return float(np.linalg.norm(np.ptp(own_positions(target), axis=0)))


def test_two_stacked_cages_deform_as_their_sum_in_stack_order(stacked, tmp_path):
    target, body, head_cage, head, body_weights, head_weights = stacked
    tolerance = 2e-5 * size_of(target)
    assert [info["cage"] for info in (api.binding_info(target, m)
                                      for m in api.cage_modifiers(target))] == ["Body", "Head"]
    animate_cages(body, head_cage)
    pose_cages(3)
    expected = expected_stack(target, body, head_cage, head, *stacked[4:])
    shown = evaluated_positions(target)
    assert np.abs(shown - expected).max() < tolerance
    # Both cages take part: the head moved further than the body cage alone takes it.
    body_only = own_positions(target) + body_weights @ (
        evaluated_positions(body) - read_obj(ARMADILLO / "bounding_mesh.obj")[0])
    assert np.abs(shown[head] - body_only[head]).max() > 1.0
    others = np.setdiff1d(np.arange(len(shown)), head)
    assert np.abs(shown[others] - body_only[others]).max() < tolerance  # masked

    # Saved and reopened: the same deformation, recomputed from both stored bindings.
    path = tmp_path / "stacked.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    target = bpy.data.objects["Armadillo"]
    body, head_cage = bpy.data.objects["Body"], bpy.data.objects["Head"]
    assert np.abs(evaluated_positions(target) - expected).max() < tolerance
    pose_cages(2)
    expected_half = expected_stack(target, body, head_cage, head, *stacked[4:])
    assert np.abs(evaluated_positions(target) - expected_half).max() < tolerance
    assert all(api.binding_info(target, m)["status"] == "" for m in api.cage_modifiers(target))


def test_stacked_cages_bake_exactly(stacked, tmp_path, capfd):
    target, body, head_cage, head, body_weights, head_weights = stacked
    animate_cages(body, head_cage)
    path = tmp_path / "stacked.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    live = positions_per_frame(target, (1, 2, 3))
    tolerance = 2e-5 * size_of(target)
    assert np.abs(live[3] - expected_stack(target, body, head_cage, head,
                                           body_weights, head_weights)).max() < tolerance
    baked = bake_npz(path, ["Armadillo"], (1, 3), capfd)[0]["Armadillo"]
    for index, frame in enumerate((1, 2, 3)):
        assert np.abs(baked[index] - live[frame]).max() < 1e-6 * size_of(
            bpy.data.objects["Armadillo"]), frame
    output = tmp_path / "keys.blend"
    code, out = run("blender", "bake.py", path, ["--targets", "Armadillo", "--frames", "1", "3",
                                                  "--shape-keys", "--output", str(output)], capfd)
    assert code == 0, out
    assert "MVC Cage, MVC Cage.001" in out, out  # both turned off for playback
    bpy.ops.wm.open_mainfile(filepath=str(output))
    target = bpy.data.objects["Armadillo"]
    for modifier in api.cage_modifiers(target):
        target.modifiers.remove(modifier)  # as if the add-on were absent
    for frame in (1, 2, 3):
        bpy.context.scene.frame_set(frame)
        assert np.abs(evaluated_positions(target) - live[frame]).max() < tolerance, frame


# -- each cage on its own: toggles, strength, unbind, apply, copies ----------------------------

def two_boxes(scene_fixture=None):
    """A sphere in a box cage "Big" and a smaller box cage "Small", bound in that order."""
    vertices, faces = icosphere(2)
    target = mesh_object("Ball", 0.5 * vertices, faces)
    big, small = box_cage("Big", 2.0), box_cage("Small", 1.5)
    api.bind(target, big)
    api.bind(target, small)
    return target, big, small


def moved(target) -> np.ndarray:
    bpy.context.view_layer.update()
    return evaluated_positions(target) - own_positions(target)


def saved_and_baked(tmp_path: Path, capfd) -> tuple[object, str]:
    """The open scene saved, baked by bake.py (--npz, Ball, frames 1 to 2, exit 0 asserted) and
    reopened: (its Ball, the bake's output)."""
    path = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    out = bake_npz(path, ["Ball"], (1, 2), capfd)[1]
    bpy.ops.wm.open_mainfile(filepath=str(path))
    return bpy.data.objects["Ball"], out


def test_each_cage_has_its_own_strength_toggles_and_binding(scene):
    target, big, small = two_boxes()
    first, second = api.cage_modifiers(target)
    big.location.x, small.location.y = 0.5, 0.25
    np.testing.assert_allclose(moved(target), np.tile([0.5, 0.25, 0.0], (162, 1)), atol=1e-5)
    api.set_cage_settings(target, second, strength=0.5)
    np.testing.assert_allclose(moved(target), np.tile([0.5, 0.125, 0.0], (162, 1)), atol=1e-5)
    api.set_cage_settings(target, first, show_viewport=False)
    np.testing.assert_allclose(moved(target), np.tile([0.0, 0.125, 0.0], (162, 1)), atol=1e-5)
    api.set_cage_settings(target, first, show_viewport=True)
    # Unbinding one leaves the other bound and deforming.
    assert api.unbind(target, second)
    assert api.cage_modifiers(target) == [first]
    np.testing.assert_allclose(moved(target), np.tile([0.5, 0.0, 0.0], (162, 1)), atol=1e-5)
    assert api.binding_info(target)["cage"] == "Big"


def test_binding_a_second_cage_never_replaces_the_first(scene):
    target, big, small = two_boxes()
    assert len(api.cage_modifiers(target)) == 2
    # Binding the same cage again rebinds its own modifier (no third one).
    api.bind(target, small)
    assert [api.binding_info(target, m)["cage"] for m in api.cage_modifiers(target)] == [
        "Big", "Small"]


def test_a_duplicated_modifier_is_inactive_until_bound_never_a_double(scene, capfd):
    target, big, small = two_boxes()
    api.unbind(target, api.cage_modifiers(target)[1])
    (first,) = api.cage_modifiers(target)
    with bpy.context.temp_override(object=target, active_object=target):
        bpy.ops.object.modifier_copy(modifier=first.name)
    copy = api.cage_modifiers(target)[1]
    big.location.x = 0.5
    np.testing.assert_allclose(moved(target), np.tile([0.5, 0.0, 0.0], (162, 1)), atol=1e-5)
    assert api.binding_info(target, copy) is None
    from mvc_cage_addon.blender import binding_status

    assert "has no binding" in binding_status.unbound_modifier_status(target, copy)
    assert "bind it" in capfd.readouterr().out
    # Bound, it is a binding of its own: of the mesh as it reaches it, the cage's pose now.
    api.bind(target, big, modifier=copy)
    big.location.x = 0.75
    np.testing.assert_allclose(moved(target), np.tile([1.0, 0.0, 0.0], (162, 1)), atol=1e-5)


def test_applying_one_cage_keeps_the_other(scene, capfd):
    target, big, small = two_boxes()
    small.location.y = 0.25
    bpy.context.view_layer.update()
    second = api.cage_modifiers(target)[1]
    with bpy.context.temp_override(object=target, active_object=target):
        bpy.ops.object.modifier_apply(modifier=second.name)
    bpy.context.view_layer.update()
    assert "binding removed" in capfd.readouterr().out
    assert [m.name for m in api.cage_modifiers(target)] == ["MVC Cage"]
    # The applied shape is the mesh's own now; the first cage still deforms it.
    np.testing.assert_allclose(own_positions(target)[:, 1] - 0.5 * icosphere(2)[0][:, 1], 0.25,
                               atol=1e-5)
    big.location.x = 0.5
    np.testing.assert_allclose(moved(target), np.tile([0.5, 0.0, 0.0], (162, 1)), atol=1e-5)


def test_applying_the_first_of_two_posed_cages_is_no_edit_for_the_other(scene, tmp_path, capfd):
    """Apply writes the posed shape into the mesh; the cage below keeps deforming it with no
    "edited since binding", the saved file bakes, and a real edit afterwards is still flagged."""
    target, big, small = two_boxes()
    big.location.x = 0.25  # posed
    small.location.y = 0.125
    bpy.context.view_layer.update()
    shown_before = evaluated_positions(target).copy()
    first, second = api.cage_modifiers(target)
    with bpy.context.temp_override(object=target, active_object=target):
        bpy.ops.object.modifier_apply(modifier=first.name)
    bpy.context.view_layer.update()
    out = capfd.readouterr().out
    assert "binding removed" in out and "edited" not in out, out
    np.testing.assert_allclose(evaluated_positions(target), shown_before, atol=1e-5)
    assert api.binding_info(target, second)["status"] == ""
    small.location.y = 0.25  # the remaining cage still deforms the applied shape (0.25 in all)
    np.testing.assert_allclose(moved(target), np.tile([0.0, 0.25, 0.0], (162, 1)), atol=1e-5)
    target, out = saved_and_baked(tmp_path, capfd)
    assert "edited" not in out, out
    second = api.cage_modifiers(target)[0]
    assert api.binding_info(target, second)["status"] == ""  # reopened: no edit either
    target.data.vertices[0].co.x += 0.01  # an edit is still one
    target.data.update()
    bpy.context.view_layer.update()
    assert "edited since binding" in api.binding_info(target, second)["status"]


OVERLAP = "the deformations add up, so motion shared by the cages, or of the target object, "


def test_stacked_cages_without_masks_are_told_their_motions_add_up(scene):
    """Unmasked stacked cages add up (as Mesh Deform's do): a target moved by +1 puts the mesh
    at -1 in world with two still cages.  The bind report, binding_info and the panel say so for
    each cage without a mask, and stop once the masks are set."""
    vertices, faces = icosphere(2)
    target = mesh_object("Ball", 0.5 * vertices, faces)
    big, small = box_cage("Big", 2.0), box_cage("Small", 1.5)
    assert not any(OVERLAP in w for w in api.bind(target, big)["warnings"])  # alone: fine
    report = api.bind(target, small)["warnings"]
    assert any(w.startswith("no mask, stacked with 'MVC Cage': ") and OVERLAP in w
               for w in report), report
    first, second = api.cage_modifiers(target)
    assert any(OVERLAP in w for w in api.binding_info(target, first)["warnings"])
    world_before = evaluated_positions(target) + target.location  # (identity rotation, scale)
    target.location.x = 1.0
    bpy.context.view_layer.update()
    shift = evaluated_positions(target) + np.array(target.location) - world_before
    np.testing.assert_allclose(shift, np.tile([-1.0, 0.0, 0.0], (162, 1)), atol=1e-5)
    upper = [v.index for v in target.data.vertices if v.co.z > 0.0]
    target.vertex_groups.new(name="Upper").add(upper, 1.0, "REPLACE")
    api.set_cage_settings(target, second, vertex_group="Upper")
    assert not any(OVERLAP in w for w in api.binding_info(target, second)["warnings"])
    assert any(OVERLAP in w for w in api.binding_info(target, first)["warnings"])  # still none
    target.vertex_groups.new(name="Lower").add(
        [i for i in range(162) if i not in upper], 1.0, "REPLACE")
    api.set_cage_settings(target, first, vertex_group="Lower")
    bpy.context.view_layer.update()
    assert not any(OVERLAP in w for m in (first, second)
                   for w in api.binding_info(target, m)["warnings"])


def test_add_cage_before_its_bind_leaves_the_first_binding_alone(scene, tmp_path, capfd):
    """Add Cage puts an unbound MVC Cage modifier below: it passes the mesh through (marking it),
    which is no word about the first binding: that keeps deforming with no "no longer has the N
    vertices" and the file bakes; a real vertex count change is still told."""
    vertices, faces = icosphere(2)
    target = mesh_object("Ball", 0.5 * vertices, faces)
    big = box_cage("Big", 2.0)
    api.bind(target, big)
    big.location.x = 0.25
    bpy.context.view_layer.update()
    bpy.context.view_layer.objects.active = target
    with bpy.context.temp_override(object=target, active_object=target):
        assert bpy.ops.mvc_cage.add_cage() == {"FINISHED"}
    bpy.context.view_layer.update()
    first, added = api.cage_modifiers(target)
    assert api.binding_info(target, first)["status"] == ""
    assert "no longer has" not in capfd.readouterr().out
    np.testing.assert_allclose(moved(target), np.tile([0.25, 0.0, 0.0], (162, 1)), atol=1e-5)
    target, out = saved_and_baked(tmp_path, capfd)
    assert "no longer has" not in out, out
    target.data.vertices.add(1)
    target.data.update()
    bpy.context.view_layer.update()
    status = api.binding_info(target, api.cage_modifiers(target)[0])["status"]
    assert "no longer has the 162 vertices" in status, status


def test_a_duplicated_object_has_both_cages_of_its_own(scene):
    target, big, small = two_boxes()
    with bpy.context.temp_override(active_object=target, object=target,
                                   selected_objects=[target], selected_editable_objects=[target]):
        bpy.ops.object.duplicate()
    copy = bpy.data.objects["Ball.001"]
    big.location.x, small.location.y = 0.5, 0.25
    for obj in (target, copy):
        np.testing.assert_allclose(moved(obj), np.tile([0.5, 0.25, 0.0], (162, 1)), atol=1e-5)
    api.set_cage_settings(copy, api.cage_modifiers(copy)[1], strength=0.0)
    np.testing.assert_allclose(moved(copy), np.tile([0.5, 0.0, 0.0], (162, 1)), atol=1e-5)
    np.testing.assert_allclose(moved(target), np.tile([0.5, 0.25, 0.0], (162, 1)), atol=1e-5)
    carriers = {api.binding_info(obj, m)["modifier"]: None for obj in (target, copy)
                for m in api.cage_modifiers(obj)}
    assert len(carriers) == 2


def test_bind_script_stacks_a_second_cage(scene, tmp_path, capfd):
    vertices, faces = icosphere(2)
    mesh_object("Ball", 0.5 * vertices, faces)
    box_cage("Big", 2.0)
    box_cage("Small", 1.5)
    path = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    for cage in ("Big", "Small"):
        code, out = run("blender", "bind.py", path, ["--cage", cage, "--targets", "Ball"], capfd)
        assert code == 0, out
        # The second, unmasked like the first, is told its deformation adds to the first's.
        assert ("no mask, stacked with 'MVC Cage'" in out) == (cage == "Small"), out
    bpy.ops.wm.open_mainfile(filepath=str(path))
    target = bpy.data.objects["Ball"]
    assert [api.binding_info(target, m)["cage"] for m in api.cage_modifiers(target)] == [
        "Big", "Small"]
    bpy.data.objects["Small"].location.z = 0.25
    np.testing.assert_allclose(moved(target), np.tile([0.0, 0.0, 0.25], (162, 1)), atol=1e-5)


assert Path(ARMADILLO).is_dir()


def test_the_panel_and_its_buttons_work_on_the_active_modifier(scene, monkeypatch, capfd):
    from test_bind_job import OperatorRun, draw_panel

    from mvc_cage_addon.blender import nodes

    target, big, small = two_boxes()
    first, second = api.cage_modifiers(target)
    target.modifiers.active = second
    labels = draw_panel(target)
    assert "MVC Cage: Big" in labels and "MVC Cage.001: Small (active)" in labels, labels
    assert "no mask, stacked with 'MVC Cage'" in " ".join(labels), labels  # both unmasked
    # The active modifier's binding, in the label and value columns.
    assert labels[labels.index("Cage", labels.index("MVC Cage.001: Small (active)")) + 1] == \
        "Small", labels
    with bpy.context.temp_override(object=target, active_object=target):
        assert bpy.ops.mvc_cage.unbind() == {"FINISHED"}  # the active one only
    assert api.cage_modifiers(target) == [first] and api.binding_info(target)["cage"] == "Big"
    with bpy.context.temp_override(object=target, active_object=target):
        assert bpy.ops.mvc_cage.add_cage() == {"FINISHED"}
    added = target.modifiers.active
    assert api.cage_modifiers(target) == [first, added]
    assert "has no binding" in " ".join(draw_panel(target))
    result, error, _ = OperatorRun(monkeypatch, capfd)(target)
    assert result is None and len(error.strip().splitlines()) == 1
    assert f"set the Cage of the modifier '{added.name}'" in error, error
    assert api.binding_info(target, added) is None and api.binding_info(target)["cage"] == "Big"
    nodes.set_objects(added, small, None)  # what the modifier panel's Cage field does
    result, error, _ = OperatorRun(monkeypatch, capfd)(target)
    assert result == {"FINISHED"}, error
    assert api.binding_info(target, added)["cage"] == "Small"
    big.location.x, small.location.y = 0.5, 0.25
    np.testing.assert_allclose(moved(target), np.tile([0.5, 0.25, 0.0], (162, 1)), atol=1e-5)


def test_rigidify_knows_a_stacked_cage_and_its_binding(scene):
    target, big, small = two_boxes()
    group = small.vertex_groups.new(name="mvc_pin")
    bottom = [i for i, v in enumerate(small.data.vertices) if v.co.z < 0]
    group.add(bottom, 1.0, "REPLACE")
    from mvc_cage_addon.blender import binding

    assert binding.bound_targets(small) == [target] and binding.bound_targets(big) == [target]
    result = api.rigidify(small, smoothness=1.0, rigidity=0.0)
    assert result["pins"] == len(bottom)
    # Nothing moved the pins: the solved cage is the rest cage, and so is the mesh.
    np.testing.assert_allclose(moved(target), 0.0, atol=1e-5)


@pytest.mark.parametrize("write", [True, False])
def test_fit_under_a_posed_stacked_cage_makes_the_mesh_show_the_shape(scene, write):
    target, big, small = two_boxes()
    small.location.y = 0.25  # the stacked cage below, posed: it adds 0.25 along y
    own = own_positions(target).astype(float)
    shape = own * [1.0, 1.0, 1.1]
    result = api.fit_cage(target, positions=shape, write=write)
    size = np.linalg.norm(np.ptp(own_positions(big), axis=0))
    if write:
        bpy.context.view_layer.update()
        shown = evaluated_positions(target)
        assert np.abs(shown - shape).max() < 1e-5  # what the viewport shows is the shape
    assert result["misfit"] < 1e-5 / size  # and so says the reported misfit
    assert "'MVC Cage.001'" in result["message"] and "add their deformation" in result["message"]
    # An unbound MVC Cage modifier below adds nothing: not named.
    with bpy.context.temp_override(object=target, active_object=target):
        bpy.ops.mvc_cage.add_cage()
    assert api.cage_modifiers(target)[-1].name == "MVC Cage.002"
    assert "'MVC Cage.002'" not in api.fit_cage(target, positions=shape, write=False)["message"]


def test_a_linked_and_overridden_character_with_two_cages_deforms(scene, tmp_path):
    from test_production_files import link_and_override

    library = tmp_path / "character.blend"
    collection = bpy.data.collections.new("Character")
    bpy.context.scene.collection.children.link(collection)
    target, big, small = two_boxes()
    for obj in (target, big, small):
        bpy.context.scene.collection.objects.unlink(obj)
        collection.objects.link(obj)
    bpy.ops.wm.save_as_mainfile(filepath=str(library))
    bpy.ops.wm.read_homefile(app_template="")
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    override = link_and_override(library)
    objects = {obj.name.split(".")[0]: obj for obj in override.objects}
    target, big, small = objects["Ball"], objects["Big"], objects["Small"]
    for cage in (big, small):
        cage.override_library.is_system_override = False  # "Make Editable"
    big.location.x, small.location.y = 0.5, 0.25
    np.testing.assert_allclose(moved(target), np.tile([0.5, 0.25, 0.0], (162, 1)), atol=1e-5)
    path = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    target = next(obj for obj in bpy.data.objects
                  if obj.name.startswith("Ball") and obj.override_library is not None)
    np.testing.assert_allclose(moved(target), np.tile([0.5, 0.25, 0.0], (162, 1)), atol=1e-5)
    assert all(api.binding_info(target, m)["status"] == "" for m in api.cage_modifiers(target))


def test_a_frozen_stacked_cage_stops_the_bake_naming_the_frame(scene, tmp_path, capfd):
    target, big, small = two_boxes()
    small.data.vertices.add(1)  # its topology is not the bound one any more
    path = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    code, out = run("blender", "bake.py", path, ["--targets", "Ball", "--frames", "1", "2",
                                                  "--npz", str(tmp_path / "x.npz")], capfd)
    assert code == 1, out
    assert "frame 1: 'Ball': the cage 'Small' has other vertices or faces" in out, out


def test_distortion_maps_describe_the_first_binding_under_a_stacked_cage(scene):
    target, big, small = two_boxes()
    big.scale = (2.0, 2.0, 2.0)
    small.location.y = 0.25
    bpy.context.view_layer.update()
    result = api.distortion_maps(target)
    assert result["vertices"] == 162
    volume = np.empty(162, np.float32)
    target.data.attributes["mvc_volume"].data.foreach_get("value", volume)
    np.testing.assert_allclose(volume, 8.0, rtol=1e-4)  # the body cage's scaling, once


def test_a_stacked_cage_whose_mask_group_is_gone_says_so(scene, capfd):
    target, big, small = two_boxes()
    second = api.cage_modifiers(target)[1]
    target.vertex_groups.new(name="Face").add(list(range(162)), 1.0, "REPLACE")
    api.set_cage_settings(target, second, vertex_group="Face")
    small.location.y = 0.25
    np.testing.assert_allclose(moved(target), np.tile([0.0, 0.25, 0.0], (162, 1)), atol=1e-5)
    target.vertex_groups.remove(target.vertex_groups["Face"])
    small.location.y = 0.5
    moved(target)
    status = api.binding_info(target, second)["status"]
    assert "vertex group 'Face' not found" in status and "deforms nothing" in status, status
    assert "vertex group 'Face' not found" in capfd.readouterr().out
