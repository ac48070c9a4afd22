# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""A file saved before the bound mesh's settings moved (tests/data/settings_v0) opens with every
setting it was saved with, each in its group now; saved again, it keeps them in one place."""

from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import evaluated_positions, own_positions  # noqa: E402

from mvc_cage_addon import api  # noqa: E402
from mvc_cage_addon.blender import compat, versioning  # noqa: E402

SAVED = Path(__file__).resolve().parents[1] / "data" / "settings_v0" / "settings_v0.blend"
# The saved file comes from Blender 5.0, whose .blend header Blender reads from 4.5 on.
needs_5_files = pytest.mark.skipif(not compat.READS_BLEND_FILES_OF_5,
                                   reason="settings_v0.blend was saved by Blender 5.0, which "
                                          "Blender before 4.5 cannot read")


def _open(path) -> None:
    bpy.ops.wm.open_mainfile(filepath=str(path))


def _expect_every_setting() -> None:
    objects = bpy.data.objects
    target, cage, sequence = objects["Target"], objects["Cage"], objects["Sequence"]
    settings = target.mvc_cage
    assert settings.cage == cage and settings.allow_open
    assert settings.strength == pytest.approx(0.75)
    assert settings.vertex_group == "Mask" and settings.invert_mask
    assert settings.show_viewport and not settings.show_render
    # The four settings that sat in mvc_rigidify:
    assert settings.cache_jacobians
    assert settings.distortion_maps
    assert settings.distortion_color == "VOLUME"
    assert settings.fit_source == sequence
    rig = cage.mvc_rigidify
    assert (rig.sample_count, rig.seed, rig.iterations) == (321, 7, 12)
    assert rig.margin == pytest.approx(0.02) and rig.smoothness == pytest.approx(2.5)
    assert rig.rigidity == pytest.approx(0.5)
    assert rig.use_selection and rig.keyframe and not rig.live
    assert (rig.energy_before, rig.energy_after) == (pytest.approx(3.0), pytest.approx(1.5))
    assert rig.message == "saved before the settings moved"
    handle = objects["Handle"].mvc_handle
    assert handle.cage == cage and not handle.use_point and handle.use_frame
    assert handle.weight == pytest.approx(0.25)
    assert tuple(handle.rest_location) == pytest.approx((0.1, 0.2, 0.3))
    # The old places hold nothing any more.
    for obj in objects:
        assert not any(obj.mvc_rigidify.is_property_set(name)
                       for name in versioning.MOVED_TO_MESH_SETTINGS), obj.name


@needs_5_files
def test_a_file_saved_before_the_settings_moved_opens_with_every_setting(scene, tmp_path):
    _open(SAVED)
    _expect_every_setting()
    target, cage = bpy.data.objects["Target"], bpy.data.objects["Cage"]
    info = api.binding_info(target)
    assert info["status"] == "" and info["jacobian_bytes"] == 7 * 8 * 3 * 4
    # The binding deforms, and its distortion maps (switched on in that file) follow the cage.
    cage.scale = (1.5, 1.5, 1.5)
    bpy.context.view_layer.update()
    # Strength 0.75: three quarters of the way from the mesh's own shape to the cage's scale.
    np.testing.assert_allclose(evaluated_positions(target),
                               own_positions(target) * (1 + 0.75 * 0.5), atol=1e-5)
    stretch = np.empty(7, np.float32)
    target.data.attributes["mvc_stretch"].data.foreach_get("value", stretch)
    np.testing.assert_allclose(stretch, 1.0, atol=1e-5)  # a uniform scale stretches nothing
    assert target.data.attributes.get("mvc_distortion_color") is not None  # VOLUME kept
    # Saved again and reopened: the same settings, versioning has nothing left to move.
    cage.scale = (1.0, 1.0, 1.0)
    again = tmp_path / "again.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(again))
    _open(again)
    _expect_every_setting()
    assert versioning.update_settings() == 0


@needs_5_files
def test_a_binding_saved_with_its_weights_in_the_object_deforms_unchanged(scene, tmp_path):
    """Files saved before the weights had a datablock of their own keep them in the object's
    group: read there, they deform as they did; a rebind moves them out."""
    from mvc_cage_addon.blender import storage

    _open(SAVED)
    target, cage = bpy.data.objects["Target"], bpy.data.objects["Cage"]
    data = target[storage.PROPERTY]
    assert "weights" in data and storage.ARRAYS_POINTER not in data  # as saved then
    settings = target.mvc_cage
    settings.strength, settings.vertex_group, settings.invert_mask = 1.0, "", False
    bpy.context.view_layer.update()
    info = api.binding_info(target)
    assert info["status"] == "" and info["jacobian_bytes"] == 4 * 3 * info["memory_bytes"] // 4
    before = evaluated_positions(target)
    cage.location.x += 0.3  # a translation of a closed cage moves every vertex with it
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(target) - before,
                               np.tile([0.3, 0.0, 0.0], (len(before), 1)), atol=1e-5)
    api.bind(target, cage)
    data = target[storage.PROPERTY]
    assert "weights" not in data and data[storage.ARRAYS_POINTER] is not None
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target), atol=1e-5)
