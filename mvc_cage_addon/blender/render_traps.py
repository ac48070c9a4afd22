# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Modifiers above MVC Cage whose render result has another vertex count than the viewport's.

A binding holds weights for the vertices reaching the MVC Cage modifier in the viewport.  When a
render evaluates another number of vertices there (a Subdivision with render level 2 over
viewport level 1, a Mirror shown in renders only), the modifier passes the mesh through
undeformed in every render.  This module finds those modifiers from their settings, so that the
panel and the bind report warn before the first render:

- a modifier that can change the vertex count (any type but COUNT_KEEPING's) shown in the
  viewport or in renders but not in both;
- the level settings that exist twice: Subdivision and Multires levels (through the scene's
  Simplify limits when Simplify is on), Screw steps, Ocean resolution (Generate mode);
- a Geometry Nodes modifier whose node tree (nested groups included) reads Is Viewport.

tests/test_render_traps.py renders each case and compares the counts Blender evaluates.
"""

from dataclasses import dataclass

import bpy

from . import nodes

# Modifier types that keep the vertex count whatever their settings: they move vertices, write
# data on them, or (Triangulate) split faces only.  Any other type may change the count.
COUNT_KEEPING = frozenset({
    "ARMATURE", "CAST", "CLOTH", "COLLISION", "CORRECTIVE_SMOOTH", "CURVE", "DATA_TRANSFER",
    "DISPLACE", "DYNAMIC_PAINT", "HOOK", "LAPLACIANDEFORM", "LAPLACIANSMOOTH", "LATTICE",
    "MESH_CACHE", "MESH_DEFORM", "NORMAL_EDIT", "PARTICLE_SYSTEM", "SHRINKWRAP", "SIMPLE_DEFORM",
    "SMOOTH", "SOFT_BODY", "SURFACE", "SURFACE_DEFORM", "TRIANGULATE", "UV_PROJECT", "UV_WARP",
    "VERTEX_WEIGHT_EDIT", "VERTEX_WEIGHT_MIX", "VERTEX_WEIGHT_PROXIMITY", "VOLUME_DISPLACE",
    "WARP", "WAVE", "WEIGHTED_NORMAL",
})

# Per type: (the viewport setting, the render setting, what one of them is called).
TWO_SETTINGS = {
    "SUBSURF": ("levels", "render_levels", "level"),
    "MULTIRES": ("levels", "render_levels", "level"),
    "SCREW": ("steps", "render_steps", "steps"),
    "OCEAN": ("viewport_resolution", "resolution", "resolution"),
}
SIMPLIFIED = {"SUBSURF", "MULTIRES"}  # the types whose levels Simplify limits


@dataclass(frozen=True)
class Trap:
    """One modifier above MVC Cage whose render vertex count differs from the viewport's."""

    modifier: str  # its name in the stack
    viewport: str  # what the viewport evaluates: "level 1", "off"
    render: str
    same: str  # the other fix: "give it the same level in both", "show it in both"
    certain: bool = True  # False: it may differ (a node tree reading Is Viewport)

    def message(self) -> str:
        """One line for the panel, the bind report and the console."""
        name = self.modifier
        if not self.certain:
            return (f"'{name}' above MVC Cage reads Is Viewport: renders may pass the mesh "
                    f"through undeformed; move '{name}' below MVC Cage")
        return (f"'{name}' above MVC Cage: {self.viewport} in the viewport, {self.render} in "
                f"renders, so renders pass the mesh through undeformed; move '{name}' below MVC "
                f"Cage, or {self.same}")


def modifiers_above(target, modifier=None) -> list:
    """The target's modifiers evaluated before the MVC Cage modifier given (default: its
    first one); when it has none yet, those above where Bind adds it (the end of the stack,
    above the Subdivision modifiers that end it: nodes.trailing_subdivision)."""
    ours = modifier if modifier is not None else nodes.find_modifier(target)
    if ours is None:
        ours = nodes.trailing_subdivision(target)
    above = []
    for each in target.modifiers:
        if each == ours:
            break
        above.append(each)
    return above


def _reads_is_viewport(tree, seen=None) -> bool:
    seen = set() if seen is None else seen
    if tree is None or tree.name in seen:
        return False
    seen.add(tree.name)
    for node in tree.nodes:
        if node.bl_idname == "GeometryNodeIsViewport":
            return True
        if getattr(node, "node_tree", None) is not None and _reads_is_viewport(node.node_tree,
                                                                               seen):
            return True
    return False


def _simplified(scene, value: int, render: bool) -> tuple[int, str]:
    """A Subdivision or Multires level as evaluated: Simplify caps it when on."""
    settings = scene.render if scene is not None else None
    if settings is None or not settings.use_simplify:
        return value, ""
    limit = settings.simplify_subdivision_render if render else settings.simplify_subdivision
    return (limit, " (Simplify)") if limit < value else (value, "")


def _trap(modifier, scene) -> Trap | None:
    kind = modifier.type
    if kind in COUNT_KEEPING:
        return None
    if modifier.show_viewport != modifier.show_render:
        on, off = "on", "off"
        return Trap(modifier.name, on if modifier.show_viewport else off,
                    on if modifier.show_render else off, "show it in both")
    if not modifier.show_viewport:
        return None  # off in both: nothing changes
    if kind == "NODES":
        if _reads_is_viewport(modifier.node_group):
            return Trap(modifier.name, "", "", "", certain=False)
        return None
    if kind not in TWO_SETTINGS or (kind == "OCEAN" and modifier.geometry_mode != "GENERATE"):
        return None
    viewport_name, render_name, what = TWO_SETTINGS[kind]
    viewport, render = getattr(modifier, viewport_name), getattr(modifier, render_name)
    viewport_note = render_note = ""
    if kind in SIMPLIFIED:
        viewport, viewport_note = _simplified(scene, viewport, render=False)
        render, render_note = _simplified(scene, render, render=True)
    if viewport == render:
        return None
    return Trap(modifier.name, f"{what} {viewport}{viewport_note}",
                f"{what} {render}{render_note}", f"give it the same {what} in both")


def render_traps(target, modifier=None, scene=None) -> list[Trap]:
    """The modifiers above target's MVC Cage modifier (modifier_above's) whose render vertex
    count differs, or may differ, from the viewport's; scene (default: the context's) for its
    Simplify limits.  An MVC Cage modifier above it is no trap (it keeps the count)."""
    if target is None or target.type != "MESH":
        return []
    if scene is None:
        scene = getattr(bpy.context, "scene", None)
    traps = [_trap(each, scene) for each in modifiers_above(target, modifier)
             if not (each.type == "NODES" and nodes.is_ours(each.node_group))]
    return [trap for trap in traps if trap is not None]


def render_trap_messages(target, modifier=None, scene=None) -> list[str]:
    """render_traps' one-line messages."""
    return [trap.message() for trap in render_traps(target, modifier, scene)]
