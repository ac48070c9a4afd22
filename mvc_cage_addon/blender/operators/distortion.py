# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Write the distortion maps of a bound mesh for its cage's current pose."""

import bpy

from ...core.rigidify import RigidifyError
from .. import distortion
from ..props import DISTORTION_COLORS
from . import common

# The colour maps of the mesh's setting, or that setting as it is.
_COLOR_ITEMS = (("CURRENT", "As Set", "The mesh's Colour Map setting"),) + DISTORTION_COLORS


class MVC_CAGE_OT_distortion_maps(bpy.types.Operator):
    """Write the point attributes mvc_stretch, mvc_volume and mvc_hessian of the active bound
    mesh for its cage's current pose (for shaders: Attribute node), and optionally a colour
    attribute of one of them shown in the viewport"""

    bl_idname = "mvc_cage.distortion_maps"
    bl_label = "Distortion Maps"
    bl_options = {"REGISTER", "UNDO"}

    color_map: bpy.props.EnumProperty(
        name="Colour Map", items=_COLOR_ITEMS, default="CURRENT",
        description="Write the colour attribute mvc_distortion_color from this map (kept as "
                    "the mesh's Colour Map setting, so that it follows the cage with Keep "
                    "Updated)")
    show_in_viewport: bpy.props.BoolProperty(
        name="Show in Viewport", default=True,
        description="Set the 3D views' solid shading to show the colour attribute")

    @classmethod
    def poll(cls, context):
        return common.active_bound_mesh(context)

    def execute(self, context):
        target = context.active_object
        if self.color_map != "CURRENT":
            target.mvc_cage.distortion_color = self.color_map
        window_manager = context.window_manager
        window_manager.progress_begin(0, 100)
        try:
            info = distortion.write_distortion_maps(
                target,
                progress=lambda done, total: window_manager.progress_update(
                    int(100 * done / max(total, 1))))
        except RigidifyError as error:
            return common.refuse(self, str(error))
        except Exception as error:  # a bug: still one line
            return common.failed(self, "distortion maps", error)
        finally:
            window_manager.progress_end()
        line = (f"distortion maps of {info['vertices']} vertices in {info['seconds']:.2f} s: "
                f"stretch up to {info['stretch_max']:.3g}, volume down to "
                + (f"{info['volume_min']:.3g}" if info["volume_min"] is not None else "-")
                + f", Hessian up to {info['hessian_max']:.3g}")
        if info["on_surface"]:
            line += f"; {info['on_surface']} vertices on the cage surface got 0"
        kind = target.mvc_cage.distortion_color
        if kind != "NONE":
            line += f"; colours of {kind.lower()} in '{distortion.COLOR_ATTRIBUTE}'"
            if self.show_in_viewport:
                views = distortion.show_colors_in_viewports()
                line += f", shown in {views} 3D view{'s' if views != 1 else ''}"
        self.report({"WARNING" if info["on_surface"] else "INFO"}, line)
        return {"FINISHED"}
