"""The "MVC Cage" Geometry Nodes group: target positions sampled from the add-on's carrier mesh.

The add-on writes the deformed positions into a small faces-free mesh (the carrier) instead of the
target's own mesh: tagging the target's mesh would make Blender copy all of it again on every
update, several times slower than writing the carrier.
"""

import bpy

GROUP_NAME = "MVC Cage"
MODIFIER_NAME = "MVC Cage"
# Bumped when the group's sockets change: files with an older group get a new one.
VERSION = 3


def _build_group() -> bpy.types.NodeTree:
    group = bpy.data.node_groups.new(GROUP_NAME, "GeometryNodeTree")
    interface = group.interface
    interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    strength = interface.new_socket("Strength", in_out="INPUT", socket_type="NodeSocketFloat")
    strength.default_value, strength.min_value, strength.max_value = 1.0, 0.0, 1.0
    mask = interface.new_socket("Mask", in_out="INPUT", socket_type="NodeSocketFloat")
    mask.default_value, mask.min_value, mask.max_value = 1.0, 0.0, 1.0
    interface.new_socket("Invert Mask", in_out="INPUT", socket_type="NodeSocketBool")
    # The deformed positions, one point per target vertex, in the target's object space.
    interface.new_socket("Positions", in_out="INPUT", socket_type="NodeSocketObject")
    # Not used by the nodes: an object input makes the depsgraph evaluate the cage before the
    # target in every depsgraph, the render's too, even when the cage is hidden from renders.
    interface.new_socket("Cage", in_out="INPUT", socket_type="NodeSocketObject")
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
    count = nodes.new("GeometryNodeAttributeDomainSize")
    count.component = "MESH"
    in_range = nodes.new("ShaderNodeMath")
    in_range.operation = "LESS_THAN"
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

    links.new(group_in.outputs["Positions"], carrier.inputs["Object"])
    links.new(carrier.outputs["Geometry"], sample.inputs["Geometry"])
    links.new(carrier_position.outputs["Position"], sample.inputs["Value"])
    links.new(index.outputs["Index"], sample.inputs["Index"])
    # Only vertices the carrier has a point for move (none while the binding is frozen).
    links.new(carrier.outputs["Geometry"], count.inputs["Geometry"])
    links.new(index.outputs["Index"], in_range.inputs[0])
    links.new(count.outputs["Point Count"], in_range.inputs[1])
    links.new(in_range.outputs[0], set_position.inputs["Selection"])
    links.new(group_in.outputs["Mask"], inverted.inputs[1])
    links.new(group_in.outputs["Invert Mask"], switch.inputs["Switch"])
    links.new(group_in.outputs["Mask"], switch.inputs["False"])
    links.new(inverted.outputs[0], switch.inputs["True"])
    links.new(switch.outputs[0], factor.inputs[0])
    links.new(group_in.outputs["Strength"], factor.inputs[1])
    links.new(factor.outputs[0], mix.inputs["Factor"])
    links.new(position.outputs["Position"], mix.inputs["A"])
    links.new(sample.outputs[0], mix.inputs["B"])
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


def set_objects(modifier: bpy.types.Modifier, cage, carrier) -> None:
    modifier[socket_identifier("Cage")] = cage
    modifier[socket_identifier("Positions")] = carrier


def set_strength(modifier: bpy.types.Modifier, strength: float) -> None:
    modifier[socket_identifier("Strength")] = float(strength)
