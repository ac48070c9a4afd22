# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Unexpected failures stay contained: one target's failing update does not stop the others,
operators report one line instead of a traceback, nothing is written before a refusal, and the
session state of deleted targets is not kept, and an undo keeps the rigidify solvers (bpy
module)."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import box_cage, evaluated_positions, own_positions, set_vertices  # noqa: E402
from test_blender_binding import sphere_target  # noqa: E402
from test_blender_rigidify import bound_character, pin, run  # noqa: E402

from mvc_cage_addon import api  # noqa: E402
from mvc_cage_addon.blender import live_update, state  # noqa: E402
from mvc_cage_addon.blender import rigidify as glue  # noqa: E402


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


def test_unexpected_rigidify_error_is_one_report_line(scene, monkeypatch, capfd):
    rng = np.random.default_rng(3)
    cage, _ = bound_character(rng)
    pin(cage, range(6))

    def broken(cage):
        raise ZeroDivisionError("a bug\nwith two lines")

    monkeypatch.setattr(glue, "rigidify", broken)
    capfd.readouterr()
    result = run(bpy.ops.mvc_cage.rigidify, cage)
    expected = "rigidify failed: ZeroDivisionError: a bug with two lines"
    assert result.strip() == f"ERROR: Error: {expected}"
    assert "Traceback" not in capfd.readouterr().out


def test_keyframing_in_edit_mode_is_refused_before_anything_is_written(scene):
    rng = np.random.default_rng(4)
    cage, _ = bound_character(rng)
    pin(cage, range(8))
    moved = own_positions(cage).copy()
    moved[:4] += 0.3  # a pose the solve changes the free vertices for
    set_vertices(cage, moved)
    before = own_positions(cage).copy()
    bpy.context.view_layer.objects.active = cage
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        with pytest.raises(api.RigidifyError, match="leave edit mode to keyframe the cage"):
            glue.rigidify(cage, keyframe=True)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    assert np.array_equal(own_positions(cage), before)


def test_a_rebind_rewrites_the_distortion_maps(scene):
    from test_blender_rigidify import attribute_values

    rng = np.random.default_rng(5)
    cage, target = bound_character(rng, count=60)
    target.mvc_cage.distortion_maps = True
    set_vertices(cage, own_positions(cage) * np.array([1.5, 1.0, 1.0]))
    bpy.context.view_layer.update()
    assert np.allclose(attribute_values(target.data, "mvc_stretch"), 1.5, rtol=1e-5)
    api.bind(target, cage)  # rebound at this pose: it is the new rest, the identity
    bpy.context.view_layer.update()
    assert np.allclose(attribute_values(target.data, "mvc_stretch"), 1.0, rtol=1e-5)


def test_undo_keeps_the_solvers_and_drops_the_object_state(scene, monkeypatch):
    from mvc_cage_addon.core import rigidify as core_rigidify

    rng = np.random.default_rng(6)
    cage, _ = bound_character(rng)
    pin(cage, range(8))
    glue.rigidify(cage)
    state.live_solved["marker"] = b""
    built = []
    real = core_rigidify.CageSolver.__init__

    def counting(self, *args, **kwargs):
        built.append(1)
        real(self, *args, **kwargs)

    monkeypatch.setattr(core_rigidify.CageSolver, "__init__", counting)
    for handler in list(bpy.app.handlers.undo_post):  # what Blender calls after Ctrl+Z
        handler(bpy.context.scene)
    assert "marker" not in state.live_solved
    glue.rigidify(cage)
    assert built == []  # the content-keyed solver was reused


def test_a_failure_after_storing_leaves_the_target_unbound(scene, monkeypatch):
    from mvc_cage_addon.blender import nodes, storage

    target, cage = sphere_target(subdivisions=2), box_cage()
    before = own_positions(target).copy()

    def broken(modifier, count):
        raise RuntimeError("socket missing")

    monkeypatch.setattr(nodes, "set_bound_count", broken)
    with pytest.raises(api.BindError, match="bind failed while adding the modifier .*left unbound"):
        api.bind(target, cage)
    assert storage.stored(target) is None and nodes.find_modifier(target) is None
    assert np.array_equal(evaluated_positions(target), before)
