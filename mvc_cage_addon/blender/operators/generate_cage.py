# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Generate Cage: a cage around the selected meshes, a job of the shared job operator run in a
worker thread in the UI (numpy releases the interpreter lock) with a progress bar and Esc to
cancel, then the optional bind."""

import threading

import bpy

from .. import generate_cage
from ..binding_status import binding_info
from ..props import SYMMETRY_ITEMS
from . import common
from .job import BackgroundProgress, JobOperator


class MVC_CAGE_OT_generate_cage(JobOperator, bpy.types.Operator):
    """Generate a closed cage around the selected meshes, every vertex inside it at the margin
    (Esc cancels)"""

    bl_idname = "mvc_cage.generate_cage"
    bl_label = "Generate Cage"
    bl_options = {"REGISTER", "UNDO"}

    CANCELLED_LINE = "cage generation cancelled"

    vertex_count: bpy.props.IntProperty(name="Vertices", default=150, min=4)
    margin: bpy.props.FloatProperty(name="Margin", default=0.0, min=0.0, subtype="DISTANCE",
                                    description="0: half a percent of the meshes' size")
    symmetry: bpy.props.EnumProperty(name="Symmetry", items=SYMMETRY_ITEMS, default="NONE")
    bind: bpy.props.BoolProperty(name="Bind after Generating", default=True)

    _thread = None

    @classmethod
    def poll(cls, context):
        return any(obj.type == "MESH" for obj in context.selected_objects) or (
            context.active_object is not None and context.active_object.type == "MESH")

    def start_job(self, context):
        objects = generate_cage.selected_meshes(context)
        for obj in objects:
            if obj.mode == "EDIT":
                obj.update_from_editmode()
        self._thread = None
        return generate_cage.GenerationJob(
            objects, vertex_count=self.vertex_count, margin=self.margin or None,
            symmetry=None if self.symmetry == "NONE" else self.symmetry)

    def step_job(self, context, interactive: bool) -> bool:
        job = self._job
        if not interactive:  # execute(): the whole generation here, a line per tenth headless
            job.run(self._reported_progress(context))
            return True
        self.progress(context)
        return not self._thread.is_alive()

    def start_modal(self, context) -> None:
        # numpy releases the interpreter lock in its loops: the UI stays responsive.
        self._thread = threading.Thread(target=self._job.run, name="mvc-generate-cage",
                                        daemon=True)
        self._thread.start()

    def _reported_progress(self, context):
        """The progress callback of a generation run in execute(): the progress bar, and in
        background runs a line each time a tenth is reached."""
        console = BackgroundProgress("MVC generate cage")

        def progress(fraction, stage):
            context.window_manager.progress_update(int(100 * fraction))
            console(int(100 * fraction), stage)
            return True

        return progress

    def percent(self) -> int:
        return int(100 * self._job.fraction)

    def cancel_job(self, job) -> None:
        job.cancel()
        if self._thread is not None:
            self._thread.join()  # run() has stopped: nothing was created, the file is as it was

    def failure_line(self, error: BaseException) -> str:
        if isinstance(error, generate_cage.CageGenerationError):
            return str(error)
        # A bug: still one line in the report (the traceback with --debug-python).
        return common.failure_line("cage generation", error)

    def finish_job(self, context) -> set:
        job = self._job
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
            except generate_cage.CageGenerationError:
                for obj, field in fields.items():
                    obj.mvc_cage.cage = field
                generate_cage.remove_cage(cage)
                raise
        self.report({"INFO"}, report["message"] + (", bound" if self.bind else ""))
        return {"FINISHED"}
