# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Bind (a job: progress, Esc cancels) and Unbind."""

import time

import bpy

from .. import bind_job, layers, messages, nodes
from . import common
from .job import BackgroundProgress, JobOperator


class MVC_CAGE_OT_bind(JobOperator, bpy.types.Operator):
    """Bind the active mesh to its cage with mean value coordinates (Esc cancels)"""

    bl_idname = "mvc_cage.bind"
    bl_label = "Bind"
    bl_options = {"REGISTER", "UNDO"}

    CANCELLED_LINE = "bind cancelled"
    # Seconds of work between two looks at the event queue in the interactive bind.
    STEP_SECONDS = 0.1

    @classmethod
    def poll(cls, context):
        return common.active_mesh(context)

    def start_job(self, context):
        target = context.active_object
        settings = target.mvc_cage
        # The active MVC Cage modifier's binding: a stacked one binds the cage set on its
        # modifier (its Cage input), the first binding the panel's Cage field.
        layer = common.active_layer(target)
        cage, modifier = settings.cage, None
        if layer is not None and layer.modifier is not None:
            modifier = layer.modifier
            if not layer.primary:
                cage = nodes.get_input(modifier, "Cage")
                if cage is None:
                    raise bind_job.BindError(f"set the Cage of the modifier '{modifier.name}' "
                                             "(in its modifier panel), then bind it")
        # No memory_limit: the job takes the add-on preference and names it when it refuses.
        job = bind_job.BindJob(target, cage, allow_open=settings.allow_open, modifier=modifier)
        self._points_per_step = 256
        self._console = BackgroundProgress("MVC bind")
        self._console(0, f"0/{job.total} vertices")
        return job

    def step_job(self, context, interactive: bool) -> bool:
        job = self._job
        if not interactive:
            finished = job.step()
            percent = self.progress(context)
            if not finished:
                self._console(percent, f"{job.done}/{job.total} vertices")
            return finished
        start = time.perf_counter()
        finished = job.step(self._points_per_step)
        elapsed = time.perf_counter() - start
        # Aim each step at STEP_SECONDS so Esc stays responsive.
        scale = self.STEP_SECONDS / max(elapsed, 1e-4)
        self._points_per_step = int(min(max(self._points_per_step * scale, 64), 1 << 20))
        self.progress(context)
        return finished

    def failure_line(self, error: BaseException) -> str:
        if isinstance(error, bind_job.BindError):
            return messages.in_panel_words(str(error))
        return common.failure_line("bind", error)

    def finish_job(self, context) -> set:
        notes = self._job.notes
        info = self._job.finish()
        for note in notes:
            self.report({"WARNING"}, note)
        if info["status"] and info["status"] not in notes:
            self.report({"WARNING"}, info["status"])
        for warning in info["warnings"] + info["render_warnings"]:
            self.report({"WARNING"}, warning)
        if info["outside"] and info["inside"]:  # none inside: info["warnings"] said it
            outside = info["outside"]
            self.report({"WARNING"}, f"{messages.count(outside, 'vertex', 'vertices')} "
                                     f"{'lies' if outside == 1 else 'lie'} outside the cage")
        self.report({"INFO"}, f"bound {info['target_vertices']} vertices to "
                              f"{info['cage_vertices']} cage vertices in "
                              f"{info['bind_seconds']:.2f} s")
        return {"FINISHED"}


class OnBoundMesh:
    """Mixin of the operators on a bound mesh (Unbind, Add Cage): shown when the active mesh
    has a binding."""

    @classmethod
    def poll(cls, context):
        return common.active_mesh(context) and layers.has_binding(context.active_object)


class MVC_CAGE_OT_unbind(OnBoundMesh, bpy.types.Operator):
    """Remove the binding and return the mesh to its own shape"""

    bl_idname = "mvc_cage.unbind"
    bl_label = "Unbind"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        target = context.active_object
        layer = common.active_layer(target)
        try:
            # The active MVC Cage modifier's binding only; the others stay bound.
            bind_job.unbind(target, layer.modifier if layer is not None else None)
        except bind_job.BindError as error:  # a linked target
            return common.refuse(self, common.one_line(str(error)))
        except Exception as error:
            return common.refuse(self, common.one_line(common.failure_line("unbind", error)))
        return {"FINISHED"}


class MVC_CAGE_OT_add_cage(OnBoundMesh, bpy.types.Operator):
    """Add an MVC Cage modifier at the end of the stack for another cage (set its Cage in the
    modifier panel, then Bind): it deforms the mesh as the modifiers above leave it"""

    bl_idname = "mvc_cage.add_cage"
    bl_label = "Add Cage"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        target = context.active_object
        modifier = nodes.add_modifier(target, before=nodes.trailing_subdivision(target))
        target.modifiers.active = modifier
        self.report({"INFO"}, f"added '{modifier.name}': set its Cage, then Bind")
        return {"FINISHED"}


class MVC_CAGE_OT_select_targets(bpy.types.Operator):
    """Select the meshes bound to the active cage and make the first one active"""

    bl_idname = "mvc_cage.select_targets"
    bl_label = "Select Targets"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return bool(common.targets_of_active(context))

    def execute(self, context):
        targets = common.targets_of_active(context)
        view_layer = context.view_layer
        selectable = [t for t in targets if t.name in view_layer.objects and t.visible_get()]
        if not selectable:
            return common.refuse(self, "the meshes bound to this cage are hidden or in another "
                                       "view layer")
        for obj in context.selected_objects:
            obj.select_set(False)
        for target in selectable:
            target.select_set(True)
        view_layer.objects.active = selectable[0]
        return {"FINISHED"}
