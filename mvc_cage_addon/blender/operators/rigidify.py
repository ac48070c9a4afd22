# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Rigidify a cage, and add the handles that drive it."""

import bpy
from mathutils import Vector

from ...core.rigidify import RigidifyError
from .. import binding, rigidify
from . import common


class MVC_CAGE_OT_rigidify(bpy.types.Operator):
    """Solve the active cage's free vertices from its pins (group 'mvc_pin') and handles, as
    smooth (and rigid) as possible"""

    bl_idname = "mvc_cage.rigidify"
    bl_label = "Rigidify"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return common.active_cage(context) is not None

    def execute(self, context):
        cage = common.active_cage(context)
        try:
            # A first solve in the session builds the solver, with progress (get_solver).
            result = rigidify.rigidify(cage)
        except RigidifyError as error:
            cage.mvc_rigidify.message = str(error)
            return common.refuse(self, str(error))
        except Exception as error:
            return common.failed(self, "rigidify", error)
        self.report({"WARNING" if result["warnings"] else "INFO"}, result["message"])
        return {"FINISHED"}


class MVC_CAGE_OT_add_handle(bpy.types.Operator):
    """Add a handle Empty for the active cage at the 3D cursor (or the selected cage
    vertices' centre); move, rotate or scale it, then Rigidify"""

    bl_idname = "mvc_cage.add_handle"
    bl_label = "Add Handle"
    bl_options = {"REGISTER", "UNDO"}

    at_selection: bpy.props.BoolProperty(name="At Selection", default=False,
                                         description="At the selected cage vertices' centre")

    @classmethod
    def poll(cls, context):
        return common.active_cage(context) is not None

    def execute(self, context):
        cage = common.active_cage(context)
        location = context.scene.cursor.location.copy()
        try:
            if self.at_selection:
                chosen = rigidify.pinned_vertices(cage, use_selection=True)
                if len(chosen) == 0:
                    return common.refuse(self, "no cage vertex is selected")
                centre = binding.followed_cage_local(cage)[chosen].mean(axis=0)
                location = cage.matrix_world @ Vector(centre.tolist())
            empty = rigidify.add_handle(cage, location)
        except RigidifyError as error:
            return common.refuse(self, str(error))
        except Exception as error:
            return common.failed(self, "add handle", error)
        self.report({"INFO"}, f"added handle '{empty.name}' for '{cage.name}'")
        return {"FINISHED"}
