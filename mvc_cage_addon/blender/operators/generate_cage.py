# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Generate Cage: a cage around the selected meshes, in a worker thread (numpy releases the
interpreter lock) with a progress bar and Esc to cancel, then the optional bind."""

import threading

import bpy

from ...core.errors import ComputationCancelled
from .. import generate_cage
from ..binding_status import binding_info
from ..props import SYMMETRY_ITEMS
from . import common
from .job import TIMER_SECONDS


def _selected_meshes(context) -> list:
    """The selected mesh objects, the active one first (it names and places the cage)."""
    selected = [obj for obj in context.selected_objects if obj.type == "MESH"]
    active = context.active_object
    if active is not None and active.type == "MESH":
        selected = [active] + [obj for obj in selected if obj != active]
    return selected


class MVC_CAGE_OT_generate_cage(bpy.types.Operator):
    """Generate a closed cage around the selected meshes, every vertex inside it at the margin
    (Esc cancels)"""

    bl_idname = "mvc_cage.generate_cage"
    bl_label = "Generate Cage"
    bl_options = {"REGISTER", "UNDO"}

    vertex_count: bpy.props.IntProperty(name="Vertices", default=150, min=4)
    margin: bpy.props.FloatProperty(name="Margin", default=0.0, min=0.0, subtype="DISTANCE",
                                    description="0: half a percent of the meshes' size")
    symmetry: bpy.props.EnumProperty(name="Symmetry", items=SYMMETRY_ITEMS, default="NONE")
    bind: bpy.props.BoolProperty(name="Bind after Generating", default=True)

    _job = None
    _thread = None
    _timer = None
    _progress_open = False

    @classmethod
    def poll(cls, context):
        return any(obj.type == "MESH" for obj in context.selected_objects) or (
            context.active_object is not None and context.active_object.type == "MESH")

    def _start(self, context):
        objects = _selected_meshes(context)
        for obj in objects:
            if obj.mode == "EDIT":
                obj.update_from_editmode()
        self._job = generate_cage.GenerationJob(
            objects, vertex_count=self.vertex_count, margin=self.margin or None,
            symmetry=None if self.symmetry == "NONE" else self.symmetry)
        context.window_manager.progress_begin(0, 100)
        self._progress_open = True

    def _end(self, context):
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None
        if self._progress_open:
            self._progress_open = False
            context.window_manager.progress_end()

    def _fail(self, context, error: BaseException):
        self._end(context)
        self._job = None
        if isinstance(error, ComputationCancelled):
            self.report({"WARNING"}, "cage generation cancelled")
        elif isinstance(error, generate_cage.CageGenerationError):
            self.report({"ERROR"}, common.one_line(str(error)))
        else:  # a bug: still one line in the report (the traceback with --debug-python)
            self.report({"ERROR"}, common.one_line(
                common.failure_line("cage generation", error)))
        return {"CANCELLED"}

    def _finish(self, context):
        self._end(context)
        job, self._job = self._job, None
        report = job.finish()
        cage = report["cage"]
        # The Cage field of the meshes not bound yet (a bound mesh's field is its binding's
        # cage: changing it would freeze that binding; Bind stacks the new cage over it).
        fields = {obj: obj.mvc_cage.cage for obj in job.objects if binding_info(obj) is None}
        for obj in fields:
            obj.mvc_cage.cage = cage
        if self.bind:
            try:
                generate_cage.bind_to_cage(job.objects, cage)
            except generate_cage.CageGenerationError as error:
                for obj, field in fields.items():
                    obj.mvc_cage.cage = field
                generate_cage.remove_cage(cage)
                raise error
        self.report({"INFO"}, report["message"] + (", bound" if self.bind else ""))
        return {"FINISHED"}

    def execute(self, context):
        try:
            self._start(context)
            job = self._job
            last = [-1]

            def progress(fraction, stage):
                context.window_manager.progress_update(int(100 * fraction))
                if bpy.app.background and int(10 * fraction) != last[0]:
                    last[0] = int(10 * fraction)
                    print(f"MVC generate cage: {int(100 * fraction)}% ({stage})", flush=True)
                return True

            job._progress = progress
            job.run()
            return self._finish(context)
        except Exception as error:
            return self._fail(context, error)

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            self._start(context)
            # numpy releases the interpreter lock in its loops: the UI stays responsive.
            self._thread = threading.Thread(target=self._job.run, name="mvc-generate-cage",
                                            daemon=True)
            self._thread.start()
            window_manager = context.window_manager
            self._timer = window_manager.event_timer_add(TIMER_SECONDS, window=context.window)
            window_manager.modal_handler_add(self)
            return {"RUNNING_MODAL"}
        except Exception as error:
            return self._fail(context, error)

    def modal(self, context, event):
        if event.type == "ESC":
            self._job.cancel()
            self._thread.join()
            self._end(context)
            self._job = None  # nothing was created: the file is as it was
            self.report({"WARNING"}, "cage generation cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        context.window_manager.progress_update(int(100 * self._job.fraction))
        if self._thread.is_alive():
            return {"RUNNING_MODAL"}
        try:
            return self._finish(context)
        except Exception as error:
            return self._fail(context, error)
