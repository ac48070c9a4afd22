# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Blender glue: settings, operators, the N-panel and the live-update handlers."""

import time
import traceback

import bpy
from bpy.app.handlers import persistent

from . import (
    bind_job,
    diagnostics,
    generate_cage_ops,
    live_update,
    memory,
    nodes,
    rigidify_ops,
    storage,
    ui,
)


def _active_mesh(context) -> bool:
    return context.active_object is not None and context.active_object.type == "MESH"


def _is_cage_candidate(settings, obj):
    return obj.type == "MESH" and obj != getattr(settings, "id_data", None)


def _update_modifier(settings, context):
    target = settings.id_data
    modifier = nodes.find_modifier(target)
    if modifier is None:
        return
    nodes.set_strength(modifier, settings.strength)
    nodes.set_mask(modifier, settings.vertex_group, settings.invert_mask)
    modifier.show_viewport = settings.show_viewport
    modifier.show_render = settings.show_render
    target.update_tag()


# Library overrides of a bound character may change these (a local carrier, a posed cage).
OVERRIDABLE = {"LIBRARY_OVERRIDABLE"}


def _cage_changed(settings, context):
    # The live update compares the field with the bound cage: let it run.
    settings.id_data.update_tag()


class MVCCageSettings(bpy.types.PropertyGroup):
    cage: bpy.props.PointerProperty(name="Cage", type=bpy.types.Object, poll=_is_cage_candidate,
                                    update=_cage_changed, override=OVERRIDABLE,
                                    description="Closed mesh that deforms this one")
    carrier: bpy.props.PointerProperty(
        name="Positions", type=bpy.types.Object, override=OVERRIDABLE,
        description="Faces-free mesh holding the deformed positions (managed by the add-on)")
    allow_open: bpy.props.BoolProperty(name="Allow Open Cage", default=False, override=OVERRIDABLE,
                                       description="Bind to a cage with holes (with a warning)")
    strength: bpy.props.FloatProperty(name="Strength", default=1.0, min=0.0, max=1.0,
                                      update=_update_modifier, override=OVERRIDABLE)
    vertex_group: bpy.props.StringProperty(name="Vertex Group", update=_update_modifier,
                                           override=OVERRIDABLE,
                                           description="Only deform these vertices")
    invert_mask: bpy.props.BoolProperty(name="Invert", update=_update_modifier,
                                        override=OVERRIDABLE)
    show_viewport: bpy.props.BoolProperty(name="Viewport", default=True, update=_update_modifier,
                                          override=OVERRIDABLE)
    show_render: bpy.props.BoolProperty(name="Render", default=True, update=_update_modifier,
                                        override=OVERRIDABLE)


class MVCCagePreferences(bpy.types.AddonPreferences):
    bl_idname = __package__.rsplit(".", 1)[0]

    memory_limit_mib: bpy.props.IntProperty(
        name="Bind Memory Limit (MiB)", default=memory.DEFAULT_LIMIT_MIB, min=16,
        description="Refuse binds whose estimated peak memory (the weights, their copy while "
                    "being stored, and the temporaries) is above this")

    def draw(self, context):
        self.layout.prop(self, "memory_limit_mib")


def _progress_begin(window_manager) -> None:
    window_manager.progress_begin(0, 100)


def _progress_end(window_manager) -> None:
    window_manager.progress_end()


def _one_line(text: str) -> str:
    return "; ".join(line.strip() for line in str(text).strip().splitlines() if line.strip())


class MVC_CAGE_OT_bind(bpy.types.Operator):
    """Bind the active mesh to its cage with mean value coordinates (Esc cancels)"""

    bl_idname = "mvc_cage.bind"
    bl_label = "Bind"
    bl_options = {"REGISTER", "UNDO"}

    # Seconds of work between two looks at the event queue in the interactive bind.
    STEP_SECONDS = 0.1

    _job = None
    _timer = None
    _progress_open = False

    @classmethod
    def poll(cls, context):
        return _active_mesh(context)

    def _start(self, context):
        target = context.active_object
        settings = target.mvc_cage
        # No memory_limit: the job takes the add-on preference and names it when it refuses.
        self._job = bind_job.BindJob(target, settings.cage, allow_open=settings.allow_open)
        self._points_per_step = 256
        _progress_begin(context.window_manager)
        self._progress_open = True

    def _progress(self, context):
        job = self._job
        percent = int(100 * job.done / max(job.total, 1))
        context.window_manager.progress_update(percent)
        return percent

    def _end(self, context):
        """Remove the modal timer and end the progress bar, whichever of them are running."""
        ui.remove_timer(self, context)
        if self._progress_open:
            self._progress_open = False
            _progress_end(context.window_manager)

    def _fail(self, context, error: BaseException):
        """Every failure path: end the progress bar, report one line, store nothing."""
        self._end(context)
        self._job = None  # nothing is stored before finish() succeeds: the target is as it was
        if isinstance(error, bind_job.BindError):
            message = str(error)
        else:  # a bug: still one line in the report (the traceback with --debug-python)
            if bpy.app.debug_python:
                traceback.print_exception(error)
            message = f"bind failed: {type(error).__name__}: {error}"
        self.report({"ERROR"}, _one_line(message))
        return {"CANCELLED"}

    def _finish(self, context):
        self._end(context)
        notes = self._job.notes
        info = self._job.finish()
        self._job = None
        for note in notes:
            self.report({"WARNING"}, note)
        if info["status"] and info["status"] not in notes:
            self.report({"WARNING"}, info["status"])
        for warning in info["warnings"]:
            self.report({"WARNING"}, warning)
        if info["outside"] and info["inside"]:  # none inside: info["warnings"] said it
            self.report({"WARNING"}, f"{info['outside']} vertices lie outside the cage")
        self.report({"INFO"}, f"bound {info['target_vertices']} vertices to "
                              f"{info['cage_vertices']} cage vertices in "
                              f"{info['bind_seconds']:.2f} s")
        return {"FINISHED"}

    def execute(self, context):
        try:
            self._start(context)
            last = -1
            if bpy.app.background:
                print(f"MVC bind: 0% (0/{self._job.total} vertices)", flush=True)
            while not self._job.step():
                percent = self._progress(context)
                if bpy.app.background and percent // 10 != last:
                    last = percent // 10
                    print(f"MVC bind: {percent}% ({self._job.done}/{self._job.total} vertices)",
                          flush=True)
            return self._finish(context)
        except Exception as error:
            return self._fail(context, error)

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            self._start(context)
            return ui.run_modal(self, context)
        except Exception as error:
            return self._fail(context, error)

    def modal(self, context, event):
        if event.type == "ESC":
            self._end(context)
            self._job = None  # nothing was stored yet: the target is as it was
            self.report({"WARNING"}, "bind cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            start = time.perf_counter()
            finished = self._job.step(self._points_per_step)
            elapsed = time.perf_counter() - start
            # Aim each step at STEP_SECONDS so Esc stays responsive.
            scale = self.STEP_SECONDS / max(elapsed, 1e-4)
            self._points_per_step = int(min(max(self._points_per_step * scale, 64), 1 << 20))
            self._progress(context)
            if finished:
                return self._finish(context)
        except Exception as error:
            return self._fail(context, error)
        return {"RUNNING_MODAL"}


class MVC_CAGE_OT_unbind(bpy.types.Operator):
    """Remove the binding and return the mesh to its own shape"""

    bl_idname = "mvc_cage.unbind"
    bl_label = "Unbind"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _active_mesh(context) and storage.stored(context.active_object) is not None

    def execute(self, context):
        try:
            bind_job.unbind(context.active_object)
        except Exception as error:
            # A BindError (a linked target) or a bug: one line either way, no traceback.
            message = str(error) if isinstance(error, bind_job.BindError) else (
                f"unbind failed: {type(error).__name__}: {error}")
            self.report({"ERROR"}, _one_line(message))
            return {"CANCELLED"}
        return {"FINISHED"}


class MVC_CAGE_PT_panel(ui.SidebarPanel, bpy.types.Panel):
    bl_label = "MVC Cage"

    @classmethod
    def poll(cls, context):
        return _active_mesh(context)

    def draw(self, context):
        layout = self.layout
        target = context.active_object
        settings = target.mvc_cage
        info = live_update.binding_info(target)
        layout.prop(settings, "cage")
        layout.prop(settings, "allow_open")
        rigidify_ops.draw_jacobian_setting(layout, target)
        row = layout.row(align=True)
        row.operator(MVC_CAGE_OT_bind.bl_idname, text="Rebind" if info else "Bind")
        row.operator(MVC_CAGE_OT_unbind.bl_idname)
        generate_cage_ops.draw_generate(layout, context)
        if info is None:
            unbound = live_update.unbound_modifier_status(target)
            if unbound:
                layout.label(text=unbound, icon="ERROR")
            if settings.cage is not None and settings.cage.type == "MESH":
                d = diagnostics.cage_diagnostics(settings.cage, target,
                                                 context.evaluated_depsgraph_get())
                box = layout.box()
                box.label(text=f"Cage: {d['faces']} triangles")
                if d["faces"] >= 4:
                    closed = d["closed"]
                    box.label(text="closed" if closed else
                              f"open: {d['boundary_edges']} boundary, "
                              f"{d['nonmanifold_edges']} non-manifold edges",
                              icon="CHECKMARK" if closed else "ERROR")
                    oriented = d["consistently_oriented"]
                    box.label(text="orientation consistent" if oriented else
                              f"{d['misoriented_edges']} misoriented edges",
                              icon="CHECKMARK" if oriented else "ERROR")
                    if d["degenerate_triangles"]:
                        faces = diagnostics.zero_area_faces(
                            settings.cage, target, context.evaluated_depsgraph_get())
                        box.label(text=f"{len(faces)} zero-area faces: "
                                       f"{diagnostics.index_list(faces, 4)}",
                                  icon="ERROR")
            return
        box = layout.box()
        if info["status"]:
            box.label(text=info["status"], icon="ERROR")
        for warning in info["warnings"]:
            box.label(text=warning, icon="ERROR")
        box.label(text=f"Target {info['target_vertices']} vertices")
        box.label(text=f"Cage {info['cage_vertices']} vertices, {info['cage_triangles']} "
                       "triangles")
        box.label(text=f"Inside {info['inside']}, on {info['on_surface']}, "
                       f"outside {info['outside']}")
        box.label(text=f"Bind {info['bind_seconds']:.2f} s, "
                       f"{info['memory_bytes'] / 2**20:.1f} MiB")
        box.label(text=f"Linear precision residual {info['residual']:.1e}")
        row = layout.row(align=True)
        row.prop(settings, "show_viewport", toggle=True)
        row.prop(settings, "show_render", toggle=True)
        layout.prop(settings, "strength")
        row = layout.row(align=True)
        row.prop_search(settings, "vertex_group", target, "vertex_groups")
        row.prop(settings, "invert_mask", text="", icon="ARROW_LEFTRIGHT")


@persistent
def _on_depsgraph_update(scene, depsgraph):
    live_update.update_all(scene, depsgraph, depsgraph.updates)


@persistent
def _on_frame_change(scene, depsgraph):
    live_update.update_all(scene, depsgraph)


@persistent
def _on_load(_):
    live_update.clear_cache()
    live_update.after_load()


@persistent
def _on_undo(_scene, _=None):
    # Undo restores ID data (including the stored binding) but not our cache.
    live_update.clear_cache()


@persistent
def _on_save(_):
    live_update.before_save()


classes = (
    MVCCageSettings,
    MVCCagePreferences,
    MVC_CAGE_OT_bind,
    MVC_CAGE_OT_unbind,
    MVC_CAGE_PT_panel,
)

_HANDLERS = (
    (bpy.app.handlers.depsgraph_update_post, _on_depsgraph_update),
    (bpy.app.handlers.frame_change_post, _on_frame_change),
    (bpy.app.handlers.load_post, _on_load),
    (bpy.app.handlers.undo_post, _on_undo),
    (bpy.app.handlers.redo_post, _on_undo),
    (bpy.app.handlers.save_pre, _on_save),
)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Object.mvc_cage = bpy.props.PointerProperty(type=MVCCageSettings,
                                                          override=OVERRIDABLE)
    for handlers, function in _HANDLERS:
        if function not in handlers:
            handlers.append(function)
    rigidify_ops.register()
    generate_cage_ops.register()


def unregister():
    generate_cage_ops.unregister()
    rigidify_ops.unregister()
    for handlers, function in _HANDLERS:
        if function in handlers:
            handlers.remove(function)
    del bpy.types.Object.mvc_cage
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
    live_update.shutdown()
