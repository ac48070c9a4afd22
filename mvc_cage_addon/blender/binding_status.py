# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""What the panel, the operators and the API say about a binding: binding_info (sizes, counts,
status, warnings) and the line for an unbound MVC Cage modifier."""

from . import layers, live_update, nodes, render_traps, storage
from .messages import bind_warnings


def unbound_modifier_status(target, modifier=None) -> str:
    """The panel's line for an MVC Cage modifier without a binding ("" otherwise): the given
    one, or by default any of the target's when the target has no binding at all."""
    if target is None or target.type != "MESH":
        return ""
    if modifier is None:
        if layers.has_binding(target) or nodes.find_modifier(target) is None:
            return ""
        return "has an MVC Cage modifier but no binding: it passes the mesh through; bind it"
    layer = live_update.layer_of(target, modifier)
    if layer is None or layer.data is not None:
        return ""
    return (f"the MVC Cage modifier '{modifier.name}' has no binding (a copy?): it passes the "
            "mesh through; bind it")


def binding_info(target, modifier=None) -> dict | None:
    """What the panel shows about a binding, or None when it is not bound: the binding of one
    of the target's MVC Cage modifiers, or by default its first binding."""
    if target is None or target.type != "MESH":
        return None
    if modifier is None:
        found = layers.bound(target)
        layer = next((each for each in found if each.primary), found[0] if found else None)
    else:
        layer = live_update.layer_of(target, modifier)
    if layer is None or layer.data is None:
        return None
    data = layer.data
    entry = live_update.entry_of(target, layer)
    shape = tuple(data.get("shape", (0, 0)))
    notes = "; ".join(entry.notes.values()) if entry else ""
    if layer.primary:
        cage = target.mvc_cage.cage
    else:
        cage = nodes.get_input(layer.modifier, "Cage") if layer.modifier is not None else None
    return {
        "version": data.get("version"),
        "modifier": layer.modifier.name if layer.modifier is not None else None,
        "cage": cage.name if cage else None,
        "cage_source": data.get("cage_source"),
        "target_vertices": shape[0],
        "cage_vertices": shape[1],
        "cage_triangles": data.get("triangle_count"),
        "inside": data.get("inside"),
        "on_surface": data.get("on_surface"),
        "outside": data.get("outside"),
        "bind_seconds": data.get("bind_seconds"),
        "memory_bytes": shape[0] * shape[1] * 4,
        "jacobian_bytes": storage.jacobian_count(data) * 4,
        "residual": data.get("residual"),
        "beyond_range": data.get("beyond_range", 0),
        "status": (entry.status if entry else "") or live_update.static_status(
            target, data, layer.modifier, layer.primary) or notes,
        "warnings": bind_warnings(data) + layers.overlap_warnings(target, layer),
        # Not stored: the stack can change after the bind.
        "render_warnings": render_traps.render_trap_messages(target, layer.modifier),
    }
