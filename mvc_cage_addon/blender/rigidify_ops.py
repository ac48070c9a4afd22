# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Rigidify and fit to shape in the UI: settings, handle settings, operators and the N-panel."""

import bpy
from bpy.app.handlers import persistent
from mathutils import Vector

from . import binding, live_update, rigidify, ui
from .rigidify import RigidifyError


def _distortion_switched(settings, context):
    # Switched on (or another colour map): the next update writes the maps at once.
    from . import distortion

    obj = settings.id_data
    distortion.forget(obj)
    if settings.distortion_color == "NONE" and obj.type == "MESH":
        distortion.remove_colors(obj.data)  # no colours left over from an earlier pose
    obj.update_tag()


class MVCRigidifySettings(bpy.types.PropertyGroup):
    """Object.mvc_rigidify, on a cage: solver options and the last solve's outcome."""

    sample_count: bpy.props.IntProperty(
        name="Samples", default=2000, min=50, max=50_000,
        description="Points inside the rest cage where smoothness and rigidity are measured")
    margin: bpy.props.FloatProperty(
        name="Margin", default=0.01, min=1e-4, max=0.45, precision=3,
        description="Samples keep at least this distance from the cage surface, in cage sizes")
    seed: bpy.props.IntProperty(name="Seed", default=0, min=0,
                                description="Random seed of the sample placement")
    smoothness: bpy.props.FloatProperty(
        name="Smoothness", default=1.0, min=0.0, soft_max=10.0,
        description="Weight of the Hessian energy: how affine the deformation stays")
    rigidity: bpy.props.FloatProperty(
        name="Rigidity", default=0.0, min=0.0, soft_max=10.0,
        description="Weight of the as-rigid-as-possible term: rotate parts instead of shearing")
    iterations: bpy.props.IntProperty(name="Iterations", default=10, min=1, max=500,
                                      description="Local/global steps of the rigidity term")
    use_selection: bpy.props.BoolProperty(
        name="Pin Selection", default=False,
        description="Pin the selected vertices instead of the vertex group 'mvc_pin'")
    keyframe: bpy.props.BoolProperty(
        name="Key Result", default=False,
        description="Keyframe the solved cage at the current frame, for animation")
    live: bpy.props.BoolProperty(
        name="Live", default=False,
        description="Re-solve whenever a handle or a pinned vertex moves, and on every frame "
                    "change (animated handles)")
    distortion_maps: bpy.props.BoolProperty(
        name="Distortion Maps", default=False, update=_distortion_switched,
        description="On a bound mesh: rewrite its attributes mvc_stretch, mvc_volume and "
                    "mvc_hessian whenever its cage changes (edits, frames, Rigidify, Fit)")
    distortion_color: bpy.props.EnumProperty(
        name="Colour Map", default="NONE", update=_distortion_switched,
        items=(("NONE", "None", "No colour attribute"),
               ("STRETCH", "Stretch", "mvc_stretch: white at 1 (a similarity), red at 3"),
               ("VOLUME", "Volume", "mvc_volume: blue at half the volume, white at 1, red at "
                                    "double, black where inverted"),
               ("HESSIAN", "Hessian", "mvc_hessian times the cage size: white at 0 (affine), "
                                      "red at 4")),
        description="On a bound mesh: write the colour attribute mvc_distortion_color from "
                    "this map with the distortion maps, for the viewport (Solid shading, "
                    "Attribute colour)")
    fit_source: bpy.props.PointerProperty(
        name="Sequence", type=bpy.types.Object, poll=lambda _s, obj: obj.type == "MESH",
        description="On a bound mesh: the mesh sequence (or animated mesh with the same vertex "
                    "count) that Fit Frames fits the cage to, frame by frame")
    cache_jacobians: bpy.props.BoolProperty(
        name="Cache Jacobians", default=False,
        description="On a mesh to bind: store the coordinates' gradients at its vertices with "
                    "the binding (N x V x 3 float32), so that distortion maps follow the cage "
                    "without re-evaluating them")
    energy_before: bpy.props.FloatProperty(name="Energy Before")
    energy_after: bpy.props.FloatProperty(name="Energy After")
    message: bpy.props.StringProperty(name="Message")


class MVCHandleSettings(bpy.types.PropertyGroup):
    """Object.mvc_handle, on a handle Empty: its cage, rest frame and constraint kind."""

    cage: bpy.props.PointerProperty(name="Cage", type=bpy.types.Object,
                                    description="The cage this handle drives")
    use_point: bpy.props.BoolProperty(name="Position", default=True,
                                      description="The deformation takes the handle's rest "
                                                  "point to the handle's location")
    use_frame: bpy.props.BoolProperty(name="Rotation/Scale", default=False,
                                      description="The deformation's Jacobian at the handle "
                                                  "follows the handle's rotation and scale")
    weight: bpy.props.FloatProperty(name="Weight", default=0.0, min=0.0,
                                    description="0: a hard constraint; otherwise a soft one "
                                                "with this weight")
    # What was captured when the handle was added (or re-based): its point in the rest space,
    # the Jacobian there, and its frame (rest_frame: in the cage's local space then; handles of
    # earlier versions hold only rest_matrix, in world space).
    rest_location: bpy.props.FloatVectorProperty(name="Rest Location", size=3,
                                                 subtype="XYZ")
    rest_jacobian: bpy.props.FloatVectorProperty(size=9)
    rest_matrix: bpy.props.FloatVectorProperty(size=16)
    rest_frame: bpy.props.FloatVectorProperty(size=16)
    # binding.rest_key of the rest pose it was captured against ("" for earlier versions), and
    # the handle's name then (a copy has another name and the same rest point).
    rest_key: bpy.props.StringProperty()
    rest_owner: bpy.props.StringProperty()


def _mib(size: int) -> str:
    return f"{size / 2**20:.1f} MiB"


def jacobian_lines(target) -> list[str]:
    """The bind panel's lines about "Cache Jacobians": what the cache takes, or would take at
    the next bind (target's vertices x the chosen cage's), and that Hessians are not cached."""
    from . import memory

    info = live_update.binding_info(target)
    cage = target.mvc_cage.cage
    lines = []
    cached = info is not None and info["jacobian_bytes"] > 0
    wanted = target.mvc_rigidify.cache_jacobians
    if cached:
        lines.append(f"Jacobians cached: {_mib(info['jacobian_bytes'])}"
                     + ("" if wanted else " (dropped at the next bind)"))
    if cage is not None and cage.type == "MESH":
        n = info["target_vertices"] if info else len(target.data.vertices)
        v = len(cage.data.vertices)
        size = memory.jacobian_bytes(n, v)
        if not (cached and wanted):
            verb = "will take" if wanted else "would take"
            lines.append(f"Cache: {n} x {v} x 3 float32 {verb} {_mib(size)}"
                         + (" at the next bind" if info else ""))
        lines.append(f"(Hessians not cached: {_mib(3 * size)}; mvc_hessian on request)")
    return lines


def draw_jacobian_setting(layout, target) -> None:
    """The "Cache Jacobians" bind setting and its memory, for the binding panel."""
    layout.prop(target.mvc_rigidify, "cache_jacobians")
    for line in jacobian_lines(target):
        layout.label(text=line)


def _active_cage(context):
    return binding.cage_of(context.active_object)


def _active_bound_mesh(context) -> bool:
    obj = context.active_object
    return obj is not None and obj.type == "MESH" and binding.bound_cage(obj) is not None


def _say(operator, level: str, line: str) -> None:
    # Headless, Blender prints reports itself ("Info: ...", "Error: ..."): once is enough.
    operator.report({level}, line)


def _refuse(operator, line: str) -> set:
    """Report line as the operator's error; the result set of a refused operator."""
    _say(operator, "ERROR", line)
    return {"CANCELLED"}


def _failed(operator, what: str, error: Exception) -> set:
    """An unexpected error (a bug) still ends in one report line, never a traceback."""
    message = " ".join(f"{what} failed: {type(error).__name__}: {error}".split())
    return _refuse(operator, message)


class MVC_CAGE_OT_rigidify(bpy.types.Operator):
    """Solve the active cage's free vertices from its pins (group 'mvc_pin') and handles, as
    smooth (and rigid) as possible"""

    bl_idname = "mvc_cage.rigidify"
    bl_label = "Rigidify"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _active_cage(context) is not None

    def execute(self, context):
        cage = _active_cage(context)
        try:
            # A first solve in the session builds the solver, with progress (get_solver).
            result = rigidify.rigidify(cage)
        except RigidifyError as error:
            cage.mvc_rigidify.message = str(error)
            return _refuse(self, str(error))
        except Exception as error:
            return _failed(self, "rigidify", error)
        level = "WARNING" if result["warnings"] else "INFO"
        _say(self, level, result["message"])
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
        return _active_cage(context) is not None

    def execute(self, context):
        cage = _active_cage(context)
        location = context.scene.cursor.location.copy()
        try:
            if self.at_selection:
                chosen = rigidify.pinned_vertices(cage, use_selection=True)
                if len(chosen) == 0:
                    return _refuse(self, "no cage vertex is selected")
                centre = binding.followed_cage_local(cage)[chosen].mean(axis=0)
                location = cage.matrix_world @ Vector(centre.tolist())
            empty = rigidify.add_handle(cage, location)
        except RigidifyError as error:
            return _refuse(self, str(error))
        except Exception as error:
            return _failed(self, "add handle", error)
        _say(self, "INFO", f"added handle '{empty.name}' for '{cage.name}'")
        return {"FINISHED"}


class MVC_CAGE_OT_fit_to_shape(bpy.types.Operator):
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
    smoothness: bpy.props.FloatProperty(name="Smoothness", default=0.0, min=0.0,
                                        description="Weight of the Hessian energy (0: the "
                                                    "closest fit)")

    @classmethod
    def poll(cls, context):
        return _active_bound_mesh(context)

    def execute(self, context):
        target = context.active_object
        try:
            if self.shape_key:
                result = rigidify.fit_to_shape(target, shape_key=self.shape_key,
                                               smoothness=self.smoothness)
            elif self.source:
                source = bpy.data.objects.get(self.source)
                if source is None:
                    raise RigidifyError(f"no object '{self.source}'")
                result = rigidify.fit_to_shape(target, source=source,
                                               smoothness=self.smoothness)
            else:
                raise RigidifyError("choose a shape key or a mesh object to fit")
        except RigidifyError as error:
            return _refuse(self, str(error))
        except Exception as error:
            return _failed(self, "fit to shape", error)
        _say(self, "WARNING" if result["warnings"] else "INFO", result["message"])
        return {"FINISHED"}


_COLOR_ITEMS = (("CURRENT", "As Set", "The mesh's Colour Map setting"),
                ("NONE", "None", "No colour attribute"),
                ("STRETCH", "Stretch", "mvc_stretch: white at 1, red at 3"),
                ("VOLUME", "Volume", "mvc_volume: blue at 1/2, white at 1, red at 2, black "
                                     "where inverted"),
                ("HESSIAN", "Hessian", "mvc_hessian times the cage size: white at 0, red at 4"))


class MVC_CAGE_OT_fit_frames(bpy.types.Operator):
    """Fit the cage of the active bound mesh to a mesh sequence on every frame of a range and
    keyframe it there (Esc cancels; nothing is keyed unless every frame fits)"""

    bl_idname = "mvc_cage.fit_frames"
    bl_label = "Fit Frames"
    bl_options = {"REGISTER", "UNDO"}

    source: bpy.props.StringProperty(
        name="Sequence", description="The mesh object to fit (default: the mesh's Sequence "
                                     "setting)")
    use_scene_range: bpy.props.BoolProperty(name="Scene Range", default=True,
                                            description="The scene's frame range")
    frame_start: bpy.props.IntProperty(name="Start", default=1)
    frame_end: bpy.props.IntProperty(name="End", default=250)
    smoothness: bpy.props.FloatProperty(name="Smoothness", default=0.0, min=0.0,
                                        description="Weight of the Hessian energy (0: the "
                                                    "closest fit)")

    _job = None
    _timer = None

    @classmethod
    def poll(cls, context):
        return _active_bound_mesh(context)

    def _start(self, context):
        target = context.active_object
        source = (bpy.data.objects.get(self.source) if self.source else
                  target.mvc_rigidify.fit_source)
        if source is None:
            raise RigidifyError(f"no object '{self.source}'" if self.source else
                                "choose the Sequence to fit")
        scene = context.scene
        start, end = ((scene.frame_start, scene.frame_end) if self.use_scene_range else
                      (self.frame_start, self.frame_end))
        self._job = rigidify.FitFramesJob(target, source, start, end, self.smoothness)
        context.window_manager.progress_begin(0, self._job.total)

    def _end(self, context):
        ui.remove_timer(self, context)
        context.window_manager.progress_end()

    def _step(self, context) -> bool:
        finished = self._job.step()
        context.window_manager.progress_update(self._job.done)
        if bpy.app.background:
            print(f"MVC fit frames: {self._job.done}/{self._job.total} frames", flush=True)
        return finished

    def _finish(self, context):
        try:
            result = self._job.finish()
        finally:
            self._end(context)
        self._job = None
        _say(self, "INFO", result["message"])
        return {"FINISHED"}

    def _fail(self, context, error):
        self._end(context)
        if self._job is not None:
            self._job.cancel()
        self._job = None
        message = str(error) if isinstance(error, RigidifyError) else (
            f"fit frames failed: {type(error).__name__}: {error}; nothing was keyed")
        return _refuse(self, message)

    def execute(self, context):
        try:
            self._start(context)
        except RigidifyError as error:
            return _refuse(self, str(error))
        try:
            while not self._step(context):
                pass
            return self._finish(context)
        except Exception as error:
            return self._fail(context, error)

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            self._start(context)
        except RigidifyError as error:
            return _refuse(self, str(error))
        return ui.run_modal(self, context)

    def modal(self, context, event):
        if event.type == "ESC":
            self._end(context)
            self._job.cancel()
            self._job = None
            _say(self, "WARNING", "fit frames cancelled: nothing was keyed")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            if self._step(context):
                return self._finish(context)
        except Exception as error:
            return self._fail(context, error)
        return {"RUNNING_MODAL"}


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
        return _active_bound_mesh(context)

    def execute(self, context):
        from .distortion import COLOR_ATTRIBUTE, write_distortion_maps

        target = context.active_object
        if self.color_map != "CURRENT":
            target.mvc_rigidify.distortion_color = self.color_map
        window_manager = context.window_manager
        window_manager.progress_begin(0, 100)
        try:
            info = write_distortion_maps(
                target,
                progress=lambda done, total: window_manager.progress_update(
                    int(100 * done / max(total, 1))))
        except RigidifyError as error:
            return _refuse(self, str(error))
        except Exception as error:  # a bug: still one line
            return _failed(self, "distortion maps", error)
        finally:
            window_manager.progress_end()
        line = (f"distortion maps of {info['vertices']} vertices in {info['seconds']:.2f} s: "
                f"stretch up to {info['stretch_max']:.3g}, volume down to "
                + (f"{info['volume_min']:.3g}" if info["volume_min"] is not None else "-")
                + f", Hessian up to {info['hessian_max']:.3g}")
        if info["on_surface"]:
            line += f"; {info['on_surface']} vertices on the cage surface got 0"
        kind = target.mvc_rigidify.distortion_color
        if kind != "NONE":
            line += f"; colours of {kind.lower()} in '{COLOR_ATTRIBUTE}'"
            if self.show_in_viewport:
                from .distortion import show_colors_in_viewports

                views = show_colors_in_viewports()
                line += f", shown in {views} 3D view{'s' if views != 1 else ''}"
        _say(self, "WARNING" if info["on_surface"] else "INFO", line)
        return {"FINISHED"}


class MVC_CAGE_PT_rigidify(ui.SidebarPanel, bpy.types.Panel):
    bl_label = "MVC Rigidify"

    @classmethod
    def poll(cls, context):
        return _active_cage(context) is not None

    def draw(self, context):
        layout = self.layout
        cage = _active_cage(context)
        settings = cage.mvc_rigidify
        handles = rigidify.handles(cage)
        pins = rigidify.pinned_vertices(cage, settings.use_selection)
        layout.label(text=f"Cage '{cage.name}': {len(pins)} pinned vertices")
        layout.prop(settings, "use_selection")
        box = layout.box()
        box.label(text=f"Handles: {len(handles)}")
        for handle in handles:
            row = box.row(align=True)
            row.label(text=handle.name)
            row.prop(handle.mvc_handle, "use_point", text="", icon="EMPTY_AXIS")
            row.prop(handle.mvc_handle, "use_frame", text="", icon="ORIENTATION_GIMBAL")
            row.prop(handle.mvc_handle, "weight", text="")
        box.operator(MVC_CAGE_OT_add_handle.bl_idname)
        column = layout.column(align=True)
        column.prop(settings, "sample_count")
        column.prop(settings, "margin")
        column.prop(settings, "smoothness")
        column.prop(settings, "rigidity")
        column.prop(settings, "iterations")
        column.prop(settings, "keyframe")
        row = layout.row(align=True)
        row.operator(MVC_CAGE_OT_rigidify.bl_idname, text="Solve")
        row.prop(settings, "live", toggle=True)
        box = layout.box()
        box.label(text=f"Energy {settings.energy_before:.3g} -> {settings.energy_after:.3g}")
        if settings.message:
            for part in settings.message.split("; "):
                box.label(text=part)


class MVC_CAGE_PT_fit(ui.SidebarPanel, bpy.types.Panel):
    bl_label = "MVC Fit and Distortion"

    @classmethod
    def poll(cls, context):
        return _active_bound_mesh(context)

    def draw(self, context):
        target = context.active_object
        row = self.layout.row(align=True)
        row.operator(MVC_CAGE_OT_distortion_maps.bl_idname)
        row.prop(target.mvc_rigidify, "distortion_maps", text="Keep Updated")
        self.layout.prop(target.mvc_rigidify, "distortion_color")
        from .distortion import hessian_status

        stale = hessian_status(target)
        if stale:
            self.layout.label(text=stale, icon="ERROR")
        box = self.layout.box()
        box.prop(target.mvc_rigidify, "fit_source")
        scene = context.scene
        box.operator(MVC_CAGE_OT_fit_frames.bl_idname,
                     text=f"Fit Frames {scene.frame_start}-{scene.frame_end}")
        keys = target.data.shape_keys
        if keys is None:
            self.layout.label(text="No shape keys: fit from a script (api.fit_cage)")
            return
        for block in keys.key_blocks[1:]:
            operator = self.layout.operator(MVC_CAGE_OT_fit_to_shape.bl_idname,
                                            text=f"Fit to '{block.name}'")
            operator.shape_key = block.name


_updating = False


def _live(depsgraph) -> None:
    """Solve the live cages; the cage writes are evaluated before returning, so that the bound
    targets show this frame's solved cage (no one-frame lag)."""
    global _updating
    if _updating:
        return
    _updating = True
    try:
        if rigidify.update_live(depsgraph):
            depsgraph.update()
    finally:
        _updating = False


@persistent
def _on_frame_change(_scene, depsgraph):
    _live(depsgraph)


@persistent
def _on_depsgraph_update(_scene, depsgraph):
    _live(depsgraph)


@persistent
def _on_load(*_):
    rigidify.clear_cache()


@persistent
def _on_undo(*_):
    # The solvers are keyed by the rest cage's content: an undo need not rebuild them.
    rigidify.clear_object_state()


# Live solves run before the binding's own handlers, so those deform the targets by the cage
# just solved, in the same update.
_HANDLERS = (
    (bpy.app.handlers.frame_change_post, _on_frame_change),
    (bpy.app.handlers.depsgraph_update_post, _on_depsgraph_update),
    (bpy.app.handlers.load_post, _on_load),
    (bpy.app.handlers.undo_post, _on_undo),
    (bpy.app.handlers.redo_post, _on_undo),
)


classes = (
    MVCRigidifySettings,
    MVCHandleSettings,
    MVC_CAGE_OT_rigidify,
    MVC_CAGE_OT_add_handle,
    MVC_CAGE_OT_fit_to_shape,
    MVC_CAGE_OT_fit_frames,
    MVC_CAGE_OT_distortion_maps,
    MVC_CAGE_PT_rigidify,
    MVC_CAGE_PT_fit,
)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Object.mvc_rigidify = bpy.props.PointerProperty(type=MVCRigidifySettings)
    bpy.types.Object.mvc_handle = bpy.props.PointerProperty(type=MVCHandleSettings)
    for handlers, function in _HANDLERS:
        if function not in handlers:
            handlers.insert(0, function)


def unregister():
    for handlers, function in _HANDLERS:
        if function in handlers:
            handlers.remove(function)
    del bpy.types.Object.mvc_handle
    del bpy.types.Object.mvc_rigidify
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
    rigidify.clear_cache()
