"""The "MVC Cage" Geometry Nodes group: positions from the attribute the add-on writes."""

import bpy

GROUP_NAME = "MVC Cage"
POSITION_ATTRIBUTE = "mvc_cage_position"
MODIFIER_NAME = "MVC Cage"
# Bumped when the group's sockets change: files with an older group get a new one.
VERSION = 2


def _build_group() -> bpy.types.NodeTree:
    group = bpy.data.node_groups.new(GROUP_NAME, "GeometryNodeTree")
    interface = group.interface
    interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    strength = interface.new_socket("Strength", in_out="INPUT", socket_type="NodeSocketFloat")
    strength.default_value, strength.min_value, strength.max_value = 1.0, 0.0, 1.0
    mask = interface.new_socket("Mask", in_out="INPUT", socket_type="NodeSocketFloat")
    mask.default_value, mask.min_value, mask.max_value = 1.0, 0.0, 1.0
    interface.new_socket("Invert Mask", in_out="INPUT", socket_type="NodeSocketBool")
    # Not used by the nodes: an object input makes the depsgraph evaluate the cage before the
    # target in every depsgraph, the render's too, even when the cage is hidden from renders.
    interface.new_socket("Cage", in_out="INPUT", socket_type="NodeSocketObject")
    interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")

    nodes, links = group.nodes, group.links
    group_in = nodes.new("NodeGroupInput")
    group_out = nodes.new("NodeGroupOutput")
    attribute = nodes.new("GeometryNodeInputNamedAttribute")
    attribute.data_type = "FLOAT_VECTOR"
    attribute.inputs["Name"].default_value = POSITION_ATTRIBUTE
    position = nodes.new("GeometryNodeInputPosition")
    # factor = strength * (invert ? 1 - mask : mask); positions = mix(rest, deformed, factor).
    inverted = nodes.new("ShaderNodeMath")
    inverted.operation = "SUBTRACT"
    inverted.inputs[0].default_value = 1.0
    switch = nodes.new("GeometryNodeSwitch")
    switch.input_type = "FLOAT"
    factor = nodes.new("ShaderNodeMath")
    factor.operation = "MULTIPLY"
    mix = nodes.new("ShaderNodeMix")
    mix.data_type = "VECTOR"
    set_position = nodes.new("GeometryNodeSetPosition")

    links.new(group_in.outputs["Mask"], inverted.inputs[1])
    links.new(group_in.outputs["Invert Mask"], switch.inputs["Switch"])
    links.new(group_in.outputs["Mask"], switch.inputs["False"])
    links.new(inverted.outputs[0], switch.inputs["True"])
    links.new(switch.outputs[0], factor.inputs[0])
    links.new(group_in.outputs["Strength"], factor.inputs[1])
    links.new(factor.outputs[0], mix.inputs["Factor"])
    links.new(position.outputs["Position"], mix.inputs["A"])
    links.new(attribute.outputs["Attribute"], mix.inputs["B"])
    # Points without the attribute (it exists on every bound vertex) keep their position.
    links.new(attribute.outputs["Exists"], set_position.inputs["Selection"])
    links.new(group_in.outputs["Geometry"], set_position.inputs["Geometry"])
    links.new(mix.outputs["Result"], set_position.inputs["Position"])
    links.new(set_position.outputs["Geometry"], group_out.inputs["Geometry"])
    return group


def node_group() -> bpy.types.NodeTree:
    """The shared node group, built on first use."""
    group = bpy.data.node_groups.get(GROUP_NAME)
    if group is None or group.bl_idname != "GeometryNodeTree" or group.get("version") != VERSION:
        if group is not None:
            group.name = GROUP_NAME + " (old)"
        group = _build_group()
        group["version"] = VERSION
    return group


def socket_identifier(name: str) -> str:
    group = node_group()
    for item in group.interface.items_tree:
        if getattr(item, "in_out", None) == "INPUT" and item.name == name:
            return item.identifier
    raise KeyError(name)


def ensure_modifier(target: bpy.types.Object) -> bpy.types.Modifier:
    modifier = target.modifiers.get(MODIFIER_NAME)
    if modifier is None or modifier.type != "NODES":
        modifier = target.modifiers.new(MODIFIER_NAME, "NODES")
    modifier.node_group = node_group()
    return modifier


def set_mask(modifier: bpy.types.Modifier, vertex_group: str, invert: bool) -> None:
    """Drive the Mask input by a vertex group (or 1.0 when empty)."""
    identifier = socket_identifier("Mask")
    modifier[identifier + "_use_attribute"] = bool(vertex_group)
    modifier[identifier + "_attribute_name"] = vertex_group
    modifier[socket_identifier("Invert Mask")] = bool(invert)


def set_cage(modifier: bpy.types.Modifier, cage: bpy.types.Object | None) -> None:
    modifier[socket_identifier("Cage")] = cage


def set_strength(modifier: bpy.types.Modifier, strength: float) -> None:
    modifier[socket_identifier("Strength")] = float(strength)
