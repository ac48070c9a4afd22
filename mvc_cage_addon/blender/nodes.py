# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The "MVC Cage" Geometry Nodes group: the incoming mesh moved by offsets sampled from a carrier.

The add-on writes per-vertex offsets lambda(rest) @ (cage_now - cage_rest) into a small faces-free
mesh (the carrier, carrier.py) instead of the target's own mesh: tagging the target's mesh would
make Blender copy all of it again on every update, several times slower than writing the carrier.
The group adds the offsets to the positions reaching it, so shape keys and the modifiers before
it survive.  When the incoming vertex count is not the bound one, it passes the mesh through
unchanged and marks it with the point attribute COUNT_MISMATCH, which the live update reports.
"""

import bpy

from . import compat, state

GROUP_NAME = "MVC Cage"
MODIFIER_NAME = "MVC Cage"
# Bumped when the group's sockets or meaning change: files with an older group get a new one.
VERSION = 4
# A boolean point attribute on the modifier's output when the incoming vertex count differs from
# the bound count (the mesh passes through unchanged).
COUNT_MISMATCH = "mvc_cage_count_mismatch"


def _build_group() -> bpy.types.NodeTree:
    group = bpy.data.node_groups.new(GROUP_NAME, "GeometryNodeTree")
    interface = group.interface
    interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    strength = interface.new_socket("Strength", in_out="INPUT", socket_type="NodeSocketFloat")
    strength.default_value, strength.min_value, strength.max_value = 1.0, 0.0, 1.0
    mask = interface.new_socket("Mask", in_out="INPUT", socket_type="NodeSocketFloat")
    mask.default_value, mask.min_value, mask.max_value = 1.0, 0.0, 1.0
    interface.new_socket("Invert Mask", in_out="INPUT", socket_type="NodeSocketBool")
    # The offsets, one point per bound vertex, in the target's object space.
    interface.new_socket("Positions", in_out="INPUT", socket_type="NodeSocketObject")
    # Not used by the nodes: an object input makes the depsgraph evaluate the cage before the
    # target in every depsgraph, the render's too, even when the cage is hidden from renders.
    # It also names the cage the binding was made with.
    interface.new_socket("Cage", in_out="INPUT", socket_type="NodeSocketObject")
    interface.new_socket("Bound Count", in_out="INPUT", socket_type="NodeSocketInt")
    interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")

    nodes, links = group.nodes, group.links
    group_in = nodes.new("NodeGroupInput")
    group_out = nodes.new("NodeGroupOutput")
    carrier = nodes.new("GeometryNodeObjectInfo")
    carrier.transform_space = "ORIGINAL"
    sample = nodes.new("GeometryNodeSampleIndex")
    sample.data_type = "FLOAT_VECTOR"
    sample.domain = "POINT"
    carrier_position = nodes.new("GeometryNodeInputPosition")
    index = nodes.new("GeometryNodeInputIndex")
    carrier_count = nodes.new("GeometryNodeAttributeDomainSize")
    carrier_count.component = "MESH"
    incoming_count = nodes.new("GeometryNodeAttributeDomainSize")
    incoming_count.component = "MESH"
    in_range = nodes.new("FunctionNodeCompare")
    in_range.data_type, in_range.operation = "INT", "LESS_THAN"
    count_ok = nodes.new("FunctionNodeCompare")
    count_ok.data_type, count_ok.operation = "INT", "EQUAL"
    # factor = strength * (invert ? 1 - mask : mask); offset = factor * sampled offset.
    inverted = nodes.new("ShaderNodeMath")
    inverted.operation = "SUBTRACT"
    inverted.inputs[0].default_value = 1.0
    switch = nodes.new("GeometryNodeSwitch")
    switch.input_type = "FLOAT"
    factor = nodes.new("ShaderNodeMath")
    factor.operation = "MULTIPLY"
    scale = nodes.new("ShaderNodeVectorMath")
    scale.operation = "SCALE"
    set_position = nodes.new("GeometryNodeSetPosition")
    mark = nodes.new("GeometryNodeStoreNamedAttribute")
    mark.data_type, mark.domain = "BOOLEAN", "POINT"
    mark.inputs["Name"].default_value = COUNT_MISMATCH
    mark.inputs["Value"].default_value = True
    output = nodes.new("GeometryNodeSwitch")
    output.input_type = "GEOMETRY"

    links.new(group_in.outputs["Positions"], carrier.inputs["Object"])
    links.new(carrier.outputs["Geometry"], sample.inputs["Geometry"])
    links.new(carrier_position.outputs["Position"], sample.inputs["Value"])
    links.new(index.outputs["Index"], sample.inputs["Index"])
    # Only vertices the carrier has a point for move (none while the binding is frozen empty).
    links.new(carrier.outputs["Geometry"], carrier_count.inputs["Geometry"])
    links.new(index.outputs["Index"], in_range.inputs["A"])
    links.new(carrier_count.outputs["Point Count"], in_range.inputs["B"])
    links.new(in_range.outputs["Result"], set_position.inputs["Selection"])
    links.new(group_in.outputs["Geometry"], incoming_count.inputs["Geometry"])
    links.new(incoming_count.outputs["Point Count"], count_ok.inputs["A"])
    links.new(group_in.outputs["Bound Count"], count_ok.inputs["B"])
    links.new(group_in.outputs["Mask"], inverted.inputs[1])
    links.new(group_in.outputs["Invert Mask"], switch.inputs["Switch"])
    links.new(group_in.outputs["Mask"], switch.inputs["False"])
    links.new(inverted.outputs[0], switch.inputs["True"])
    links.new(switch.outputs[0], factor.inputs[0])
    links.new(group_in.outputs["Strength"], factor.inputs[1])
    links.new(sample.outputs[0], scale.inputs[0])
    links.new(factor.outputs[0], scale.inputs["Scale"])
    links.new(group_in.outputs["Geometry"], set_position.inputs["Geometry"])
    links.new(scale.outputs["Vector"], set_position.inputs["Offset"])
    links.new(group_in.outputs["Geometry"], mark.inputs["Geometry"])
    links.new(count_ok.outputs["Result"], output.inputs["Switch"])
    links.new(mark.outputs["Geometry"], output.inputs["False"])
    links.new(set_position.outputs["Geometry"], output.inputs["True"])
    links.new(output.outputs[0], group_out.inputs["Geometry"])
    return group


def node_group() -> bpy.types.NodeTree:
    """The shared node group, built on first use."""
    group = bpy.data.node_groups.get(GROUP_NAME)
    if group is None or group.bl_idname != "GeometryNodeTree" or group.get("version") != VERSION:
        if group is not None:
            group.name = GROUP_NAME + " (old)"
        group = _build_group()
        group["version"] = VERSION
        group["mvc_cage"] = True
    return group


def is_ours(group) -> bool:
    """Whether a node group is one of the add-on's (of any version, renamed or not)."""
    if group is None or group.get("version") is None:
        return False
    return bool(group.get("mvc_cage")) or group.name.startswith(GROUP_NAME)


def find_modifiers(target: bpy.types.Object) -> list:
    """The target's MVC Cage modifiers in stack order (found by their node group, so renaming
    them is fine)."""
    return [modifier for modifier in target.modifiers
            if modifier.type == "NODES" and is_ours(modifier.node_group)]


def find_modifier(target: bpy.types.Object):
    """The target's MVC Cage modifier (found by its node group, so renaming it is fine), or None."""
    for modifier in target.modifiers:
        if modifier.type == "NODES" and is_ours(modifier.node_group):
            return modifier
    return None


def socket_identifier(name: str, group=None) -> str:
    """The identifier of the group input `name` (of `group`, or of the current group); the
    tables are kept in state.socket_identifiers."""
    group = group if group is not None else node_group()
    key = (group.name, group.get("version", 0))
    table = state.socket_identifiers.get(key)
    if table is None:
        table = state.socket_identifiers[key] = {
            item.name: item.identifier for item in group.interface.items_tree
            if getattr(item, "in_out", None) == "INPUT"}
    return table[name]


def trailing_subdivision(target: bpy.types.Object):
    """The first of the Subdivision Surface modifiers that end the target's stack, or None.

    A new MVC Cage modifier goes above them, as riggers place Mesh Deform: the mesh is bound as
    modelled and subdivided after deforming, at the viewport's level and at the render's
    (below a Subdivision whose levels differ, every render would pass the mesh through).
    """
    found = None
    for modifier in reversed(target.modifiers):
        if modifier.type != "SUBSURF":
            break
        found = modifier
    return found


def add_modifier(target: bpy.types.Object, before=None) -> bpy.types.Modifier:
    """A new MVC Cage modifier at the end of the target's stack, or just above `before`."""
    modifier = target.modifiers.new(MODIFIER_NAME, "NODES")
    modifier.node_group = node_group()
    if before is not None:
        target.modifiers.move(len(target.modifiers) - 1, list(target.modifiers).index(before))
    return modifier


def _set(modifier, name: str, value) -> bool:
    """Set a group input on the modifier; True when it changed."""
    return compat.set_modifier_input(modifier, socket_identifier(name, modifier.node_group), value)


def get_input(modifier, name: str):
    """The value of a group input on the modifier (None for an empty object input)."""
    try:
        identifier = socket_identifier(name, modifier.node_group)
    except KeyError:
        return None
    return compat.modifier_input(modifier, identifier)


def set_mask(modifier: bpy.types.Modifier, vertex_group: str, invert: bool) -> bool:
    """Drive the Mask input by a vertex group (or 1.0 when empty); True when it changed."""
    identifier = socket_identifier("Mask", modifier.node_group)
    changed = compat.set_modifier_input_attribute(modifier, identifier, vertex_group)
    return _set(modifier, "Invert Mask", bool(invert)) or changed


def set_objects(modifier: bpy.types.Modifier, cage, carrier) -> None:
    changed = _set(modifier, "Cage", cage)
    changed = _set(modifier, "Positions", carrier) or changed
    if changed:
        # Writing the input does not tell the depsgraph that the modifier now
        # depends on other objects; assigning the group again rebuilds the relations.
        modifier.node_group = modifier.node_group


def set_bound_count(modifier: bpy.types.Modifier, count: int) -> bool:
    return _set(modifier, "Bound Count", int(count))


def set_strength(modifier: bpy.types.Modifier, strength: float) -> bool:
    """Set the Strength input; True when it changed."""
    return _set(modifier, "Strength", float(strength))
