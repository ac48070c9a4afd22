# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The N-panel: the "MVC Cage" tab of the 3D view's sidebar (binding, rigidify, fit and maps)."""

import bpy

from . import diagnostics, distortion, live_update, memory, nodes, rigidify
from .operators import bind as bind_operators
from .operators import common
from .operators import distortion as distortion_operators
from .operators import fit as fit_operators
from .operators import generate_cage as generate_operators
from .operators import rigidify as rigidify_operators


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


def _mib(size: int) -> str:
    return f"{size / 2**20:.1f} MiB"


def jacobian_lines(target) -> list[str]:
    """The bind panel's lines about "Cache Jacobians": what the cache takes, or would take at
    the next bind (target's vertices x the chosen cage's), and that Hessians are not cached."""
    info = live_update.binding_info(target)
    cage = target.mvc_cage.cage
    lines = []
    cached = info is not None and info["jacobian_bytes"] > 0
    wanted = target.mvc_cage.cache_jacobians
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


def _draw_cage_checks(layout, settings, target, context) -> None:
    """Before the bind: whether the chosen cage is closed, oriented and free of zero-area faces."""
    d = diagnostics.cage_diagnostics(settings.cage, target, context.evaluated_depsgraph_get())
    box = layout.box()
    box.label(text=f"Cage: {d['faces']} triangles")
    if "non_finite" in d:
        bad = d["non_finite"]
        box.label(text=f"NaN or infinite coordinates at {len(bad)} "
                       f"{'vertex' if len(bad) == 1 else 'vertices'}: "
                       f"{diagnostics.index_list(bad, 4)}", icon="ERROR")
        return
    if d["faces"] < 4:
        return
    closed = d["closed"]
    box.label(text="closed" if closed else
              f"open: {d['boundary_edges']} boundary, {d['nonmanifold_edges']} non-manifold edges",
              icon="CHECKMARK" if closed else "ERROR")
    oriented = d["consistently_oriented"]
    box.label(text="orientation consistent" if oriented else
              f"{d['misoriented_edges']} misoriented edges",
              icon="CHECKMARK" if oriented else "ERROR")
    if d["degenerate_triangles"]:
        faces = diagnostics.zero_area_faces(settings.cage, target,
                                            context.evaluated_depsgraph_get())
        box.label(text=f"{len(faces)} zero-area faces: {diagnostics.index_list(faces, 4)}",
                  icon="ERROR")


def _draw_stack(layout, target, active) -> None:
    """With several MVC Cage modifiers: each one's cage, the active one (the panel's) marked."""
    modifiers = nodes.find_modifiers(target)
    if len(modifiers) < 2:
        return
    box = layout.box()
    box.label(text="Cages in the stack (the active modifier's is shown):")
    for modifier in modifiers:
        info = live_update.binding_info(target, modifier)
        cage = info["cage"] if info is not None else None
        mark = " (active)" if active is not None and active.modifier == modifier else ""
        box.label(text=f"'{modifier.name}': " + (f"'{cage}'" if cage else "not bound") + mark,
                  icon="MODIFIER" if info is not None else "ERROR")


def _draw_stacked_layer(layout, target, layer) -> None:
    """A stacked cage's binding: its cage and settings are its modifier's (modifier panel)."""
    modifier = layer.modifier
    info = live_update.binding_info(target, modifier)
    layout.label(text=f"Modifier '{modifier.name}': its Cage, Strength, Mask and toggles are in "
                      "its modifier panel")
    row = layout.row(align=True)
    row.operator(bind_operators.MVC_CAGE_OT_bind.bl_idname, text="Rebind" if info else "Bind")
    row.operator(bind_operators.MVC_CAGE_OT_unbind.bl_idname)
    if info is None:
        unbound = live_update.unbound_modifier_status(target, modifier)
        if unbound:
            layout.label(text=unbound, icon="ERROR")
        return
    box = layout.box()
    if info["status"]:
        box.label(text=info["status"], icon="ERROR")
    for warning in info["warnings"]:
        box.label(text=warning, icon="ERROR")
    box.label(text=f"Cage '{info['cage']}': {info['cage_vertices']} vertices")
    box.label(text=f"Inside {info['inside']}, on {info['on_surface']}, "
                   f"outside {info['outside']}")
    box.label(text=f"Bind {info['bind_seconds']:.2f} s, "
                   f"{info['memory_bytes'] / 2**20:.1f} MiB")


class MVC_CAGE_PT_panel(SidebarPanel, bpy.types.Panel):
    bl_label = "MVC Cage"

    def draw(self, context):
        layout = self.layout
        target = context.active_object
        settings = target.mvc_cage
        layer = common.active_layer(target)
        _draw_stack(layout, target, layer)
        if layer is not None and not layer.primary and layer.modifier is not None:
            _draw_stacked_layer(layout, target, layer)
            return
        info = live_update.binding_info(target)
        layout.prop(settings, "cage")
        layout.prop(settings, "allow_open")
        layout.prop(settings, "cache_jacobians")
        for line in jacobian_lines(target):
            layout.label(text=line)
        row = layout.row(align=True)
        row.operator(bind_operators.MVC_CAGE_OT_bind.bl_idname, text="Rebind" if info else "Bind")
        row.operator(bind_operators.MVC_CAGE_OT_unbind.bl_idname)
        if info is not None:
            row.operator(bind_operators.MVC_CAGE_OT_add_cage.bl_idname)
        if info is None:
            unbound = live_update.unbound_modifier_status(target)
            if unbound:
                layout.label(text=unbound, icon="ERROR")
            if settings.cage is not None and settings.cage.type == "MESH":
                _draw_cage_checks(layout, settings, target, context)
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


class MVC_CAGE_PT_rigidify(SidebarPanel, bpy.types.Panel):
    bl_label = "MVC Rigidify"
    shown_for = staticmethod(common.active_cage)

    def draw(self, context):
        layout = self.layout
        cage = common.active_cage(context)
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
        box.operator(rigidify_operators.MVC_CAGE_OT_add_handle.bl_idname)
        column = layout.column(align=True)
        column.prop(settings, "sample_count")
        column.prop(settings, "margin")
        column.prop(settings, "smoothness")
        column.prop(settings, "rigidity")
        column.prop(settings, "iterations")
        column.prop(settings, "keyframe")
        row = layout.row(align=True)
        row.operator(rigidify_operators.MVC_CAGE_OT_rigidify.bl_idname, text="Solve")
        row.prop(settings, "live", toggle=True)
        box = layout.box()
        box.label(text=f"Energy {settings.energy_before:.3g} -> {settings.energy_after:.3g}")
        if settings.message:
            for part in settings.message.split("; "):
                box.label(text=part)


class MVC_CAGE_PT_fit(SidebarPanel, bpy.types.Panel):
    bl_label = "MVC Fit and Distortion"
    shown_for = staticmethod(common.active_bound_mesh)

    def draw(self, context):
        target = context.active_object
        settings = target.mvc_cage
        row = self.layout.row(align=True)
        row.operator(distortion_operators.MVC_CAGE_OT_distortion_maps.bl_idname)
        row.prop(settings, "distortion_maps", text="Keep Updated")
        self.layout.prop(settings, "distortion_color")
        stale = distortion.hessian_status(target)
        if stale:
            self.layout.label(text=stale, icon="ERROR")
        box = self.layout.box()
        box.prop(settings, "fit_source")
        scene = context.scene
        box.operator(fit_operators.MVC_CAGE_OT_fit_frames.bl_idname,
                     text=f"Fit Frames {scene.frame_start}-{scene.frame_end}")
        keys = target.data.shape_keys
        if keys is None:
            self.layout.label(text="No shape keys: fit from a script (api.fit_cage)")
            return
        for block in keys.key_blocks[1:]:
            operator = self.layout.operator(fit_operators.MVC_CAGE_OT_fit_to_shape.bl_idname,
                                            text=f"Fit to '{block.name}'")
            operator.shape_key = block.name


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
        layout.row(align=True).prop(settings, "symmetry", expand=True)
        layout.prop(settings, "bind")
        operator = layout.operator(generate_operators.MVC_CAGE_OT_generate_cage.bl_idname,
                                   icon="MESH_ICOSPHERE")
        operator.vertex_count = settings.vertex_count
        operator.margin = settings.margin
        operator.symmetry = settings.symmetry
        operator.bind = settings.bind
