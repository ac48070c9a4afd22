# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Fit the cage of a bound mesh to a shape, or to a mesh sequence over frames (a job)."""

import bpy

from ...core.errors import RigidifyError
from .. import fit
from . import common
from .job import JobOperator


class FitOperator:
    """Mixin of the fit operators: on the active bound mesh, with a smoothness weight."""

    smoothness: bpy.props.FloatProperty(name="Smoothness", default=0.0, min=0.0,
                                        description="Weight of the Hessian energy (0: the "
                                                    "closest fit)")

    @classmethod
    def poll(cls, context):
        return common.active_bound_mesh(context)


class MVC_CAGE_OT_fit_to_shape(FitOperator, bpy.types.Operator):
    """Pose the cage of the active bound mesh so that the deformed mesh matches a shape key or
    another mesh with the same vertex count"""

    bl_idname = "mvc_cage.fit_to_shape"
    bl_label = "Fit Cage to Shape"
    bl_options = {"REGISTER", "UNDO"}

    shape_key: bpy.props.StringProperty(name="Shape Key",
                                        description="The shape key to match")
    source: bpy.props.StringProperty(name="Mesh Object",
                                     description="A mesh object with the same vertex count "
                                                 "(its local positions), used when no shape "
                                                 "key is given")

    def execute(self, context):
        target = context.active_object
        try:
            if self.shape_key:
                result = fit.write_fit(target, fit.FromShapeKey(self.shape_key),
                                       self.smoothness)
            elif self.source:
                source = bpy.data.objects.get(self.source)
                if source is None:
                    raise RigidifyError(f"no object '{self.source}'")
                result = fit.write_fit(target, fit.FromSource(source), self.smoothness)
            else:
                raise RigidifyError("choose a shape key or a mesh object to fit")
        except RigidifyError as error:
            return common.refuse(self, str(error))
        except Exception as error:
            return common.failed(self, "fit to shape", error)
        self.report({"WARNING" if result["warnings"] else "INFO"}, result["message"])
        return {"FINISHED"}


class MVC_CAGE_OT_fit_frames(FitOperator, JobOperator, bpy.types.Operator):
    """Fit the cage of the active bound mesh to a mesh sequence on every frame of a range and
    keyframe it there (Esc cancels; nothing is keyed unless every frame fits)"""

    bl_idname = "mvc_cage.fit_frames"
    bl_label = "Fit Frames"
    bl_options = {"REGISTER", "UNDO"}

    CANCELLED_LINE = "fit frames cancelled: nothing was keyed"

    source: bpy.props.StringProperty(
        name="Sequence", description="The mesh object to fit (default: the mesh's Sequence "
                                     "setting)")
    use_scene_range: bpy.props.BoolProperty(name="Scene Range", default=True,
                                            description="The scene's frame range")
    frame_start: bpy.props.IntProperty(name="Start", default=1)
    frame_end: bpy.props.IntProperty(name="End", default=250)

    def start_job(self, context):
        target = context.active_object
        source = (bpy.data.objects.get(self.source) if self.source else
                  target.mvc_cage.fit_source)
        if source is None:
            raise RigidifyError(f"no object '{self.source}'" if self.source else
                                "choose the Sequence to fit")
        scene = context.scene
        start, end = ((scene.frame_start, scene.frame_end) if self.use_scene_range else
                      (self.frame_start, self.frame_end))
        return fit.FitFramesJob(target, source, start, end, self.smoothness)

    def step_job(self, context, interactive: bool) -> bool:
        finished = self._job.step()
        self.progress(context)
        if bpy.app.background:
            print(f"MVC fit frames: {self._job.done}/{self._job.total} frames", flush=True)
        return finished

    def failure_line(self, error: BaseException) -> str:
        if isinstance(error, RigidifyError):
            return str(error)
        return common.failure_line("fit frames", error, "; nothing was keyed")

    def finish_job(self, context) -> set:
        result = self._job.finish()
        self.report({"INFO"}, result["message"])
        return {"FINISHED"}
