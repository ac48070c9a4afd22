# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Modifiers above MVC Cage whose render vertex count differs from the viewport's
(render_traps): each case is rendered and the counts Blender evaluates are compared with what the
panel and the bind report say."""

import bpy
import numpy as np
import pytest
from blender_helpers import (
    BOX_QUADS,
    add_camera,
    box_cage,
    box_vertices,
    mesh_object,
    workbench_render,
)

from mvc_cage_addon import api
from mvc_cage_addon.blender import nodes, render_traps
from mvc_cage_addon.blender.mesh_data import mesh_vertices


def in_the_render(read):
    """read(depsgraph) during an 8 x 8 Workbench render, called in a frame_change_post handler
    (it runs there with the render depsgraph); what it returned."""
    seen = {}

    def record(scene, depsgraph):
        if depsgraph.mode == "RENDER":
            seen["value"] = read(depsgraph)

    if bpy.context.scene.camera is None:
        add_camera((0.0, -6.0, 0.0))
    workbench_render(8, 8)
    bpy.app.handlers.frame_change_post.append(record)
    try:
        bpy.ops.render.render()
    finally:
        bpy.app.handlers.frame_change_post.remove(record)
    return seen["value"]


def evaluated_counts(obj) -> tuple[int, int]:
    """(viewport, render) vertex counts of obj's evaluated mesh."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    viewport = len(obj.evaluated_get(depsgraph).data.vertices)
    return viewport, in_the_render(lambda render: len(obj.evaluated_get(render).data.vertices))


def cube(name="Target"):
    return box_cage(name, size=1.0)


def subdivision(obj, viewport, render):
    modifier = obj.modifiers.new("Subdivision", "SUBSURF")
    modifier.levels, modifier.render_levels = viewport, render
    return modifier


def is_viewport_switch(obj, name="Switch"):
    """A Geometry Nodes modifier: the input mesh in the viewport, subdivided once in renders."""
    group = bpy.data.node_groups.new(name, "GeometryNodeTree")
    group.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    group.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    nodes, links = group.nodes, group.links
    given, out = nodes.new("NodeGroupInput"), nodes.new("NodeGroupOutput")
    divide = nodes.new("GeometryNodeSubdivideMesh")
    switch = nodes.new("GeometryNodeSwitch")
    switch.input_type = "GEOMETRY"
    is_viewport = nodes.new("GeometryNodeIsViewport")
    links.new(given.outputs[0], divide.inputs["Mesh"])
    links.new(is_viewport.outputs[0], switch.inputs["Switch"])
    links.new(divide.outputs[0], switch.inputs["False"])
    links.new(given.outputs[0], switch.inputs["True"])
    links.new(switch.outputs[0], out.inputs[0])
    # Nested in a group node: the check looks inside groups.
    outer = bpy.data.node_groups.new(name + " Outer", "GeometryNodeTree")
    outer.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    outer.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    inner = outer.nodes.new("GeometryNodeGroup")
    inner.node_tree = group
    outer_in, outer_out = outer.nodes.new("NodeGroupInput"), outer.nodes.new("NodeGroupOutput")
    outer.links.new(outer_in.outputs[0], inner.inputs[0])
    outer.links.new(inner.outputs[0], outer_out.inputs[0])
    modifier = obj.modifiers.new("Nodes", "NODES")
    modifier.node_group = outer
    return modifier


def subdivide_nodes(obj):
    """A Geometry Nodes modifier subdividing once, the same in the viewport and in renders."""
    group = bpy.data.node_groups.new("Divide", "GeometryNodeTree")
    group.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    group.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    given, out = group.nodes.new("NodeGroupInput"), group.nodes.new("NodeGroupOutput")
    divide = group.nodes.new("GeometryNodeSubdivideMesh")
    group.links.new(given.outputs[0], divide.inputs["Mesh"])
    group.links.new(divide.outputs[0], out.inputs[0])
    obj.modifiers.new("Nodes", "NODES").node_group = group


def simplify(viewport_limit, render_limit):
    render = bpy.context.scene.render
    render.use_simplify = True
    render.simplify_subdivision = viewport_limit
    render.simplify_subdivision_render = render_limit


def multires(obj, viewport, render):
    modifier = obj.modifiers.new("Multires", "MULTIRES")
    with bpy.context.temp_override(object=obj, active_object=obj):
        for _ in range(max(viewport, render)):
            bpy.ops.object.multires_subdivide(modifier=modifier.name, mode="CATMULL_CLARK")
    modifier.levels, modifier.render_levels = viewport, render


def screw(obj, viewport, render):
    modifier = obj.modifiers.new("Screw", "SCREW")
    modifier.steps, modifier.render_steps = viewport, render


def ocean(obj, viewport, render):
    modifier = obj.modifiers.new("Ocean", "OCEAN")
    modifier.geometry_mode = "GENERATE"
    modifier.viewport_resolution, modifier.resolution = viewport, render


def shown(obj, kind, viewport, render):
    modifier = obj.modifiers.new(kind.title(), kind)
    modifier.show_viewport, modifier.show_render = viewport, render


# (id, set-up of the cube) for every kind of setting the check reads, with cases where the counts
# agree beside each one where they differ.
CASES = [
    ("subdivision 1/2", lambda obj: subdivision(obj, 1, 2)),
    ("subdivision 0/1", lambda obj: subdivision(obj, 0, 1)),
    ("subdivision 2/2", lambda obj: subdivision(obj, 2, 2)),
    ("subdivision 2/2, simplify 1/6", lambda obj: (subdivision(obj, 2, 2), simplify(1, 6))),
    ("subdivision 1/2, simplify 1/1", lambda obj: (subdivision(obj, 1, 2), simplify(1, 1))),
    ("subdivision 1/2, simplify 6/2", lambda obj: (subdivision(obj, 1, 2), simplify(6, 2))),
    ("subdivision off in both", lambda obj: shown(obj, "SUBSURF", False, False)),
    ("multires 1/2", lambda obj: multires(obj, 1, 2)),
    ("multires 2/2", lambda obj: multires(obj, 2, 2)),
    ("screw 4/8", lambda obj: screw(obj, 4, 8)),
    ("screw 6/6", lambda obj: screw(obj, 6, 6)),
    ("ocean 2/3", lambda obj: ocean(obj, 2, 3)),
    ("ocean 3/3", lambda obj: ocean(obj, 3, 3)),
    ("mirror render only", lambda obj: shown(obj, "MIRROR", False, True)),
    ("array viewport only", lambda obj: shown(obj, "ARRAY", True, False)),
    ("mirror in both", lambda obj: shown(obj, "MIRROR", True, True)),
    ("displace render only", lambda obj: shown(obj, "DISPLACE", False, True)),
    ("triangulate render only", lambda obj: shown(obj, "TRIANGULATE", False, True)),
    ("nodes subdivide", subdivide_nodes),
]


@pytest.mark.parametrize("set_up", [pytest.param(set_up, id=name) for name, set_up in CASES])
def test_the_check_flags_exactly_the_stacks_whose_render_count_differs(scene, set_up):
    target = cube()
    set_up(target)
    # Last, a modifier that changes nothing: Bind would go at the end of this stack, below
    # everything measured (not above a Subdivision that ends it).
    target.modifiers.new("Displace", "DISPLACE").strength = 0.0
    viewport, render = evaluated_counts(target)
    traps = render_traps.render_traps(target)
    assert bool(traps) == (viewport != render), (viewport, render, traps)
    assert all(trap.certain for trap in traps)


def test_a_node_tree_reading_is_viewport_is_flagged_as_a_possible_difference(scene):
    target = cube()
    is_viewport_switch(target)
    viewport, render = evaluated_counts(target)
    assert (viewport, render) == (8, 26)  # this tree does change the count
    (trap,) = render_traps.render_traps(target)
    assert not trap.certain
    assert "reads Is Viewport" in trap.message() and "move 'Nodes' below MVC Cage" in \
        trap.message()


def test_only_modifiers_above_mvc_cage_count(scene):
    target = mesh_object("Target", 0.3 * box_vertices(), BOX_QUADS)
    cage = box_cage()
    api.bind(target, cage)
    below = subdivision(target, 1, 2)  # added after the bind: below MVC Cage
    assert render_traps.render_traps(target) == []
    assert api.binding_info(target)["render_warnings"] == []
    with bpy.context.temp_override(object=target, active_object=target):
        bpy.ops.object.modifier_move_to_index(modifier=below.name, index=0)
    (message,) = render_traps.render_trap_messages(target)
    assert message == ("'Subdivision' above MVC Cage: level 1 in the viewport, level 2 in renders, "
                       "so renders pass the mesh through undeformed; move 'Subdivision' below "
                       "MVC Cage, or give it the same level in both")
    assert api.binding_info(target)["render_warnings"] == [message]


def render_positions(obj) -> np.ndarray:
    """(n,3) obj's evaluated vertices in the render of an 8 x 8 Workbench frame."""
    return in_the_render(lambda render: mesh_vertices(obj.evaluated_get(render).data))


def bind_operator(target) -> None:
    with bpy.context.temp_override(object=target, active_object=target):
        assert bpy.ops.mvc_cage.bind() == {"FINISHED"}


def test_add_subdivision_then_bind_puts_mvc_cage_above_it(scene, capfd):
    """The common order: add Subdivision (viewport level 1, render level 2), then Bind.  Bind
    puts MVC Cage above it, binds the mesh as modelled, and renders deform at level 2."""
    target = mesh_object("Target", 0.3 * box_vertices(), BOX_QUADS)
    subdivision(target, 1, 2)
    cage = target.mvc_cage.cage = box_cage()
    capfd.readouterr()
    bind_operator(target)
    out = capfd.readouterr().out
    assert [m.name for m in target.modifiers] == ["MVC Cage", "Subdivision"]
    assert api.binding_info(target)["target_vertices"] == 8  # not the 26 of level 1
    assert ("Warning: MVC Cage goes above 'Subdivision': the mesh is bound as modelled and "
            "'Subdivision' subdivides the deformed mesh, in the viewport and in renders"
            in out.splitlines()), out
    assert "above MVC Cage" not in out and api.binding_info(target)["render_warnings"] == []
    cage.location.x = 0.5
    positions = render_positions(target)
    assert len(positions) == 98 and "passed through" not in capfd.readouterr().out
    assert np.mean(positions[:, 0]) == pytest.approx(0.5, abs=1e-5)  # deformed in the render


def test_bind_reports_the_trap_of_a_stack_built_by_hand_and_renders_confirm_it(scene, capfd):
    """MVC Cage below a Subdivision with levels 1 and 2, where the user put it."""
    target = mesh_object("Target", 0.3 * box_vertices(), BOX_QUADS)
    subdivision(target, 1, 2)
    cage = target.mvc_cage.cage = box_cage()
    nodes.set_objects(nodes.add_modifier(target), cage, None)  # its Cage, as its panel sets it
    capfd.readouterr()
    bind_operator(target)
    out = capfd.readouterr().out
    warning = ("Warning: 'Subdivision' above MVC Cage: level 1 in the viewport, level 2 in "
               "renders, so renders pass the mesh through undeformed; move 'Subdivision' below "
               "MVC Cage, or give it the same level in both")
    assert warning in out.splitlines(), out
    assert evaluated_counts(target) == (26, 98)
    assert "passed through unchanged" in capfd.readouterr().out  # what the warning foretold


def test_add_cage_goes_above_a_trailing_subdivision_too(scene):
    target = mesh_object("Target", 0.3 * box_vertices(), BOX_QUADS)
    api.bind(target, box_cage())
    subdivision(target, 1, 2)
    with bpy.context.temp_override(object=target, active_object=target):
        assert bpy.ops.mvc_cage.add_cage() == {"FINISHED"}
    assert [m.name for m in target.modifiers] == ["MVC Cage", "MVC Cage.001", "Subdivision"]
    assert render_traps.render_traps(target, target.modifiers["MVC Cage.001"]) == []
