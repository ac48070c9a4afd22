# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Writes tests/data/settings_v0/settings_v0.blend with the add-on at commit daae0f1."""
import sys
from pathlib import Path

ROOT = Path(sys.argv[1])
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import bpy  # noqa: E402
from blender_helpers import box_cage, mesh_object, reset_scene  # noqa: E402

import mvc_cage_addon  # noqa: E402
from mvc_cage_addon import api  # noqa: E402

mvc_cage_addon.register()
reset_scene()
cage = box_cage("Cage", size=2.0)
target = mesh_object("Target", [[0.1 * i - 0.3, 0.05 * i, -0.1 * i + 0.2] for i in range(7)],
                     ())
target.vertex_groups.new(name="Mask")
sequence = mesh_object("Sequence", [[0.0, 0.0, 0.0]] * 7, ())
empty = bpy.data.objects.new("Handle", None)
bpy.context.scene.collection.objects.link(empty)

settings = target.mvc_cage
settings.cage = cage
settings.allow_open = True
settings.strength = 0.75
settings.vertex_group = "Mask"
settings.invert_mask = True
settings.show_viewport = True
settings.show_render = False
moved = target.mvc_rigidify        # the bound mesh's settings that sat on mvc_rigidify
moved.cache_jacobians = True
moved.distortion_maps = True
moved.distortion_color = "VOLUME"
moved.fit_source = sequence
rig = cage.mvc_rigidify             # the cage's own solver settings
rig.sample_count = 321
rig.margin = 0.02
rig.seed = 7
rig.smoothness = 2.5
rig.rigidity = 0.5
rig.iterations = 12
rig.use_selection = True
rig.keyframe = True
rig.live = False
rig.energy_before = 3.0
rig.energy_after = 1.5
rig.message = "saved before the settings moved"
handle = empty.mvc_handle
handle.cage = cage
handle.use_point = False
handle.use_frame = True
handle.weight = 0.25
handle.rest_location = (0.1, 0.2, 0.3)
api.bind(target, cage, allow_open=True)
bpy.context.view_layer.update()
out = ROOT / "tests/data/settings_v0/settings_v0.blend"
bpy.ops.wm.save_as_mainfile(filepath=str(out), compress=True)
print("saved", out)
