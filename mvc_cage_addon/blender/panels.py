# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The N-panel: the "MVC Cage" tab of the 3D view's sidebar (binding, rigidify, fit and maps).

Every text fits the sidebar at its factory width, as in Blender's own panels: short labels with
use_property_split, the explanations in the properties' and operators' descriptions (tooltips),
details in sub-panels, and messages wrapped to the sidebar's width (sidebar_text.draw_message).
tests/test_sidebar_text.py checks every panel in each state it can be in.
"""

import bpy

from . import (
    binding,
    binding_status,
    cage_pose,
    diagnostics,
    distortion,
    generate_cage,
    handles,
    memory,
    messages,
    nodes,
    render_traps,
    state,
    storage,
)
from .operators import bind as bind_operators
from .operators import common
from .operators import distortion as distortion_operators
from .operators import fit as fit_operators
from .operators import generate_cage as generate_operators
from .operators import rigidify as rigidify_operators
from .sidebar_text import SPLIT_FACTOR, draw_message


class SidebarPanel:
    """Mixin of the add-on's panels: the "MVC Cage" tab of the 3D view's sidebar (N-panel)."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "MVC Cage"

    # Whether the active object is one the panel is for (a function of the context).
    shown_for = staticmethod(common.active_mesh)

    @classmethod
    def poll(cls, context):
        return bool(cls.shown_for(context))


class SplitPanel(SidebarPanel):
    """Mixin of the panels drawn in property-split columns (names right-aligned in a label
    column, values beside them), as Blender's property editors draw theirs; subclasses define
    draw_split(layout, context)."""

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        self.draw_split(layout, context)


def _mib(size: int) -> str:
    return f"{size / 2**20:.1f} MiB"


def _is_target(obj) -> bool:
    """Whether the panel shows obj's controls as a mesh to bind: it is bound, or is no cage of
    bound meshes (a cage that also has a cage of its own is both)."""
    return (storage.stored(obj) is not None or obj.mvc_cage.cage is not None
            or not binding.bound_targets(obj))


def _active_target(context):
    """The active mesh when the panel shows it as a mesh to bind with its first binding (not a
    stacked cage's modifier: that one is drawn by the panel itself)."""
    obj = context.active_object
    if not common.active_mesh(context) or not _is_target(obj):
        return None
    layer = common.active_layer(obj)
    if layer is not None and not layer.primary and layer.modifier is not None:
        return None
    return obj


def jacobian_summary(target) -> str:
    """One line about the Jacobian cache: what it holds, or takes at the next bind ("" when it
    is off and empty)."""
    info = binding_status.binding_info(target)
    cached = info["jacobian_bytes"] if info is not None else 0
    wanted = target.mvc_cage.cache_jacobians
    if cached:
        return f"Jacobians: {_mib(cached)}" + ("" if wanted else ", dropped at rebind")
    cage = target.mvc_cage.cage
    if not wanted or cage is None or cage.type != "MESH":
        return ""
    vertices = info["target_vertices"] if info else len(target.data.vertices)
    size = memory.jacobian_bytes(vertices, len(cage.data.vertices))
    return f"Jacobians: {_mib(size)} at the next bind"


def _info_row(layout, name: str, value: str) -> None:
    """name: value in the property-split columns (name right-aligned in the label column)."""
    split = layout.split(factor=SPLIT_FACTOR)
    left = split.row()
    left.alignment = "RIGHT"
    left.label(text=name)
    split.label(text=value)


def _draw_counts(layout, info: dict):
    """The binding's vertex counts by side of the cage, its bind time and weights' size; returns
    the last column, for rows that belong with them."""
    column = layout.column(align=True)
    _info_row(column, "Inside", f"{info['inside']}")
    _info_row(column, "On Surface", f"{info['on_surface']}")
    _info_row(column, "Outside", f"{info['outside']}")
    column = layout.column(align=True)
    _info_row(column, "Bind Time", f"{info['bind_seconds']:.2f} s")
    _info_row(column, "Weights", _mib(info["memory_bytes"]))
    return column


def _draw_job(layout, context, obj, label: str) -> bool:
    """The progress of a job running on obj, or the last failure of that job; True while it
    runs."""
    running = state.jobs.get(obj.session_uid)
    if running is not None and running.label == label:
        draw_message(layout, context, f"{label}: {running.percent}% (Esc cancels)", icon="TIME")
        return True
    error = state.job_errors.get((obj.session_uid, label))
    if error:
        draw_message(layout, context, f"{label} failed: {error}", icon="ERROR")
    return False


def _draw_cage_of(layout, context, cage, targets) -> None:
    """The active object is the cage of bound meshes: say so, with a button to select them."""
    box = layout.box()
    if len(targets) == 1:
        draw_message(box, context, f"Cage of: {targets[0].name}", icon="MOD_MESHDEFORM",
                     in_box=True)
    else:
        draw_message(box, context, f"Cage of {len(targets)} meshes:", icon="MOD_MESHDEFORM",
                     in_box=True)
        for target in targets:
            draw_message(box, context, target.name, icon="BLANK1", in_box=True)
    box.operator(bind_operators.MVC_CAGE_OT_select_targets.bl_idname,
                 icon="RESTRICT_SELECT_OFF")


def _draw_stack(layout, context, target, active) -> None:
    """With several MVC Cage modifiers: each one's cage, the active one's (the panel's)
    marked."""
    modifiers = nodes.find_modifiers(target)
    if len(modifiers) < 2:
        return
    box = layout.box()
    box.label(text="Cages in the stack:")
    for modifier in modifiers:
        info = binding_status.binding_info(target, modifier)
        cage = info["cage"] if info is not None else None
        mark = " (active)" if active is not None and active.modifier == modifier else ""
        draw_message(box, context, f"{modifier.name}: {cage if cage else 'not bound'}{mark}",
                     icon="MODIFIER" if info is not None else "ERROR", in_box=True)


def _draw_stacked_layer(layout, context, target, layer) -> None:
    """A stacked cage's binding: its cage and settings are its modifier's (modifier panel)."""
    modifier = layer.modifier
    info = binding_status.binding_info(target, modifier)
    draw_message(layout, context, f"'{modifier.name}': its Cage, Strength, Mask and toggles "
                                  "are in its modifier panel", icon="INFO")
    running = _draw_job(layout, context, target, bind_operators.MVC_CAGE_OT_bind.bl_label)
    if info is None:
        unbound = binding_status.unbound_modifier_status(target, modifier)
        messages = ([unbound] if unbound else []) + render_traps.render_trap_messages(
            target, modifier, context.scene)
    else:
        messages = ([info["status"]] if info["status"] else []) + info["warnings"] + info[
            "render_warnings"]
    for message in messages:
        draw_message(layout, context, message, icon="ERROR")
    row = layout.row(align=True)
    row.enabled = not running
    row.operator(bind_operators.MVC_CAGE_OT_bind.bl_idname, text="Rebind" if info else "Bind")
    row.operator(bind_operators.MVC_CAGE_OT_unbind.bl_idname)
    if info is None:
        return
    column = layout.column(align=True)
    _info_row(column, "Cage", f"{info['cage']}")
    _info_row(column, "Vertices", f"{info['cage_vertices']}")
    _draw_counts(layout, info)


class MVC_CAGE_PT_panel(SplitPanel, bpy.types.Panel):
    bl_label = "MVC Cage"

    def draw_split(self, layout, context):
        obj = context.active_object
        targets = binding.bound_targets(obj)
        if targets:
            _draw_cage_of(layout, context, obj, targets)
        if _is_target(obj):
            _draw_target(layout, context, obj)


def _draw_target(layout, context, target) -> None:
    """The controls of a mesh to bind: messages, cage, bind options, Bind, and once bound what
    the deformation does (for its first binding; a stacked cage's modifier has its own)."""
    layer = common.active_layer(target)
    _draw_stack(layout, context, target, layer)
    if layer is not None and not layer.primary and layer.modifier is not None:
        _draw_stacked_layer(layout, context, target, layer)
        return
    settings = target.mvc_cage
    info = binding_status.binding_info(target)
    running = _draw_job(layout, context, target, bind_operators.MVC_CAGE_OT_bind.bl_label)
    if info is not None:
        messages = ([info["status"]] if info["status"] else []) + info["warnings"] + info[
            "render_warnings"]
    else:
        unbound = binding_status.unbound_modifier_status(target)
        # Before a bind too: Bind adds MVC Cage at the end of the stack, below them all.
        messages = ([unbound] if unbound else []) + render_traps.render_trap_messages(
            target, None, context.scene)
    for message in messages:
        draw_message(layout, context, message, icon="ERROR")
    layout.prop(settings, "cage")
    layout.prop(settings, "allow_open")
    layout.prop(settings, "cache_jacobians")
    summary = jacobian_summary(target)
    if summary:
        draw_message(layout, context, summary)
    row = layout.row(align=True)
    row.enabled = not running
    row.operator(bind_operators.MVC_CAGE_OT_bind.bl_idname, text="Rebind" if info else "Bind")
    if info is None:
        return
    row.operator(bind_operators.MVC_CAGE_OT_unbind.bl_idname)
    row = layout.row(align=True)
    row.use_property_split = False
    row.prop(settings, "show_viewport", toggle=True, icon="RESTRICT_VIEW_OFF")
    row.prop(settings, "show_render", toggle=True, icon="RESTRICT_RENDER_OFF")
    layout.prop(settings, "strength", slider=True)
    row = layout.row(align=True)
    row.prop_search(settings, "vertex_group", target, "vertex_groups")
    row.prop(settings, "invert_mask", text="", icon="ARROW_LEFTRIGHT")
    layout.operator(bind_operators.MVC_CAGE_OT_add_cage.bl_idname, icon="ADD")


class MVC_CAGE_PT_cage_check(SplitPanel, bpy.types.Panel):
    """Before the bind: whether the chosen cage is closed, oriented and free of zero-area
    faces."""

    bl_label = "Cage Check"
    bl_parent_id = "MVC_CAGE_PT_panel"

    @staticmethod
    def shown_for(context):
        target = _active_target(context)
        cage = target.mvc_cage.cage if target is not None else None
        return (cage is not None and cage.type == "MESH"
                and binding_status.binding_info(target) is None)

    def draw_split(self, layout, context):
        target = context.active_object
        cage = target.mvc_cage.cage
        depsgraph = context.evaluated_depsgraph_get()
        d = diagnostics.cage_diagnostics(cage, target, depsgraph)
        if d.get("own"):
            found = messages.topology_modifiers(cage)
            names = ", ".join(f"'{name}'" for name in found) or "its modifiers"
            verb, them = ("changes", "it") if len(found) == 1 else ("change", "them")
            draw_message(layout, context, f"Checked as its own mesh: {names} {verb} its "
                                          f"topology (apply {them} to bind what you see)",
                         icon="ERROR")
        _info_row(layout, "Triangles", str(d["faces"]))
        if "non_finite" in d:
            bad = d["non_finite"]
            draw_message(layout, context, f"NaN or infinite coordinates at {len(bad)} "
                                          f"{'vertex' if len(bad) == 1 else 'vertices'}: "
                                          f"{diagnostics.index_list(bad, 4)}", icon="ERROR")
            return
        if d["faces"] < 4:
            draw_message(layout, context, "Too few faces to enclose a mesh", icon="ERROR")
            return
        if d["closed"]:
            layout.label(text="Closed", icon="CHECKMARK")
        else:
            counts = [f"{d['boundary_edges']} boundary edges" if d["boundary_edges"] else "",
                      f"{d['nonmanifold_edges']} non-manifold" if d["nonmanifold_edges"] else ""]
            draw_message(layout, context, "Open: " + ", ".join(c for c in counts if c),
                         icon="ERROR")
            if d.get("coincident_vertices"):
                draw_message(layout, context, f"{d['coincident_vertices']} vertices lie on "
                                              "others: Merge by Distance", icon="ERROR")
        if d["consistently_oriented"]:
            layout.label(text="Consistent normals", icon="CHECKMARK")
        else:
            draw_message(layout, context, f"{d['misoriented_edges']} misoriented edges",
                         icon="ERROR")
        if d["degenerate_triangles"]:
            faces = diagnostics.zero_area_faces(cage, target, depsgraph)
            draw_message(layout, context, f"{len(faces)} zero-area faces: "
                                          f"{diagnostics.index_list(faces, 4)}", icon="ERROR")


class MVC_CAGE_PT_binding(SidebarPanel, bpy.types.Panel):
    """What the bind stored: sizes, where the vertices lie, time, memory and precision."""

    bl_label = "Binding"
    bl_parent_id = "MVC_CAGE_PT_panel"
    bl_options = {"DEFAULT_CLOSED"}

    @staticmethod
    def shown_for(context):
        target = _active_target(context)
        return target is not None and binding_status.binding_info(target) is not None

    def draw(self, context):
        layout = self.layout
        info = binding_status.binding_info(context.active_object)
        column = layout.column(align=True)
        _info_row(column, "Target", f"{info['target_vertices']} vertices")
        _info_row(column, "Cage", f"{info['cage_vertices']} vertices")
        _info_row(column, "Triangles", f"{info['cage_triangles']}")
        column = _draw_counts(layout, info)
        if info["jacobian_bytes"]:
            _info_row(column, "Jacobians", _mib(info["jacobian_bytes"]))
        _info_row(column, "Residual", f"{info['residual']:.1e}")


class MVC_CAGE_PT_rigidify(SplitPanel, bpy.types.Panel):
    bl_label = "MVC Rigidify"
    shown_for = staticmethod(common.active_cage)

    def draw_split(self, layout, context):
        cage = common.active_cage(context)
        settings = cage.mvc_rigidify
        if context.active_object != cage:  # a handle: which cage it drives
            draw_message(layout, context, f"Cage: {cage.name}", icon="MESH_CUBE")
        pins = cage_pose.pinned_vertices(cage, settings.use_selection)
        _info_row(layout, "Pins", f"{len(pins)} vertices")
        layout.prop(settings, "use_selection")
        cage_handles = handles.handles(cage)
        box = layout.box()
        box.label(text=f"Handles: {len(cage_handles)}")
        for handle in cage_handles:
            row = box.row(align=True)
            row.use_property_split = False
            row.label(text=handle.name)
            row.prop(handle.mvc_handle, "use_point", text="", icon="EMPTY_AXIS")
            row.prop(handle.mvc_handle, "use_frame", text="", icon="ORIENTATION_GIMBAL")
        box.operator(rigidify_operators.MVC_CAGE_OT_add_handle.bl_idname, icon="ADD")
        layout.prop(settings, "smoothness")
        layout.prop(settings, "rigidity")
        layout.prop(settings, "keyframe")
        row = layout.row(align=True)
        row.use_property_split = False
        row.operator(rigidify_operators.MVC_CAGE_OT_rigidify.bl_idname, text="Solve")
        row.prop(settings, "live", toggle=True)
        if settings.message:
            box = layout.box()
            box.label(text=f"Energy {settings.energy_before:.3g} -> "
                           f"{settings.energy_after:.3g}")
            for part in settings.message.split("; "):
                draw_message(box, context, part, in_box=True)


class MVC_CAGE_PT_rigidify_solver(SplitPanel, bpy.types.Panel):
    """The solver's samples and iterations."""

    bl_label = "Solver"
    bl_parent_id = "MVC_CAGE_PT_rigidify"
    bl_options = {"DEFAULT_CLOSED"}
    shown_for = staticmethod(common.active_cage)

    def draw_split(self, layout, context):
        settings = common.active_cage(context).mvc_rigidify
        column = layout.column(align=True)
        column.prop(settings, "sample_count")
        column.prop(settings, "margin")
        column.prop(settings, "seed")
        layout.prop(settings, "iterations")


class MVC_CAGE_PT_handle(SplitPanel, bpy.types.Panel):
    """The active handle's constraint."""

    bl_label = "Active Handle"
    bl_parent_id = "MVC_CAGE_PT_rigidify"

    @staticmethod
    def shown_for(context):
        obj = context.active_object
        return obj is not None and obj.type == "EMPTY" and obj.mvc_handle.cage is not None

    def draw_split(self, layout, context):
        settings = context.active_object.mvc_handle
        layout.prop(settings, "use_point")
        layout.prop(settings, "use_frame")
        layout.prop(settings, "weight")


class MVC_CAGE_PT_fit(SplitPanel, bpy.types.Panel):
    bl_label = "MVC Fit and Distortion"
    shown_for = staticmethod(common.active_bound_mesh)

    def draw_split(self, layout, context):
        target = context.active_object
        settings = target.mvc_cage
        row = layout.row(align=True)
        row.use_property_split = False
        row.operator(distortion_operators.MVC_CAGE_OT_distortion_maps.bl_idname)
        row.prop(settings, "distortion_maps", text="Keep Updated", toggle=True)
        layout.prop(settings, "distortion_color")
        stale = distortion.hessian_status(target)
        if stale:
            draw_message(layout, context, stale, icon="ERROR")
        box = layout.box()
        box.prop(settings, "fit_source")
        running = _draw_job(box, context, target, fit_operators.MVC_CAGE_OT_fit_frames.bl_label)
        scene = context.scene
        row = box.row()
        row.enabled = not running
        row.operator(fit_operators.MVC_CAGE_OT_fit_frames.bl_idname,
                     text=f"Fit Frames {scene.frame_start}-{scene.frame_end}")
        keys = target.data.shape_keys
        if keys is None or len(keys.key_blocks) < 2:
            layout.label(text="No shape keys to fit to", icon="INFO")
            return
        column = layout.column(align=True)
        for block in keys.key_blocks[1:]:
            operator = column.operator(fit_operators.MVC_CAGE_OT_fit_to_shape.bl_idname,
                                       text=f"Fit to {block.name}", icon="SHAPEKEY_DATA")
            operator.shape_key = block.name


def _length_text(scene, length: float) -> str:
    """length (Blender units) as the scene's unit settings show lengths, 4 digits."""
    units = scene.unit_settings
    if units.system == "NONE":
        return f"{length:.4g}"
    return bpy.utils.units.to_string(units.system, "LENGTH", length * units.scale_length,
                                     precision=4)


class MVC_CAGE_PT_generate(SidebarPanel, bpy.types.Panel):
    """Generate Cage, inside the MVC Cage panel: for the selected meshes."""

    bl_label = "Generate Cage"
    bl_parent_id = "MVC_CAGE_PT_panel"

    def draw(self, context):
        settings = context.scene.mvc_generate
        layout = self.layout
        row = layout.row(align=True)
        row.prop(settings, "vertex_count")
        row.prop(settings, "margin")
        objects = generate_cage.selected_meshes(context)
        if settings.margin == 0.0 and objects:
            # 0 in the field means the default: say what it comes to for these meshes.
            margin, exact = generate_cage.automatic_margin(objects)
            layout.label(text=f"Automatic margin: {'' if exact else 'at most '}"
                              f"{_length_text(context.scene, margin)}")
        layout.row(align=True).prop(settings, "symmetry", expand=True)
        layout.prop(settings, "bind")
        operator = layout.operator(generate_operators.MVC_CAGE_OT_generate_cage.bl_idname,
                                   icon="MESH_ICOSPHERE")
        operator.vertex_count = settings.vertex_count
        operator.margin = settings.margin
        operator.symmetry = settings.symmetry
        operator.bind = settings.bind
