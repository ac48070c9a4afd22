# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Helpers for tests under the bpy module: scenes, meshes from arrays, evaluated positions."""

import bpy
import numpy as np

from mvc_cage_addon.blender.mesh_data import mesh_vertices


def reset_scene():
    bpy.ops.wm.read_homefile(app_template="")
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    for mesh in list(bpy.data.meshes):
        bpy.data.meshes.remove(mesh)


def mesh_object(name, vertices, faces=()):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(vertices, float).tolist(), [], [list(map(int, f)) for f in faces])
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


# The faces of the box of box_cage, outward: vertex k is the corner with x, y, z = the bits of k
# (x the highest), so BOX_QUADS[5] is the +z face.  BOX_QUADS[:5] is an open box.
BOX_QUADS = ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3))


def box_vertices(size=2.0):
    """(8,3) corners of the cube of edge `size` centred on the origin, in BOX_QUADS' order."""
    return np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * size / 2


def box_cage(name="Cage", size=2.0, quads=BOX_QUADS, vertices=None):
    """A cube mesh object of quads; quads : BOX_QUADS or a variant of it (open, a face flipped),
    vertices : (8,3) corners to use instead of box_vertices(size)."""
    return mesh_object(name, box_vertices(size) if vertices is None else vertices, quads)


def evaluated_positions(obj):
    """(n,3) float64 vertex positions of obj's evaluated mesh, in its object space."""
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    try:
        return mesh_vertices(evaluated.to_mesh())
    finally:
        evaluated.to_mesh_clear()


def positions_per_frame(obj, frames) -> dict:
    """{frame: (n,3) float64 evaluated positions of obj, object space} with the scene set to each
    frame in turn (left at the last)."""
    positions = {}
    for frame in frames:
        bpy.context.scene.frame_set(frame)
        positions[frame] = evaluated_positions(obj)
    return positions


def own_positions(obj):
    buffer = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
    obj.data.vertices.foreach_get("co", buffer)
    return buffer.reshape(-1, 3)


def set_vertices(obj, vertices):
    obj.data.vertices.foreach_set("co", np.asarray(vertices, np.float32).ravel())
    obj.data.update()


def add_shape_key(obj, name, positions, keys=()):
    """A shape key of obj holding positions ((n,3), obj local), after a Basis (added when obj has
    no shape keys yet); keys : (frame, value) pairs keyframing its value."""
    if obj.data.shape_keys is None:
        obj.shape_key_add(name="Basis")
    key = obj.shape_key_add(name=name)
    key.data.foreach_set("co", np.asarray(positions, np.float32).ravel())
    for frame, value in keys:
        key.value = value
        key.keyframe_insert("value", frame=frame)
    return key


def drive_strength(target):
    """A control Empty whose custom property "amount" (0 now) drives target.mvc_cage.strength,
    as a rig's control does; returns it (see move_control)."""
    control = bpy.data.objects.new("Control", None)
    bpy.context.scene.collection.objects.link(control)
    control["amount"] = 0.0
    driver = target.driver_add("mvc_cage.strength").driver
    driver.type = "AVERAGE"
    variable = driver.variables.new()
    variable.targets[0].id, variable.targets[0].data_path = control, '["amount"]'
    return control


def move_control(control, amount: float) -> None:
    """The control's "amount" set and the scene updated, with no frame change (a rig posed)."""
    control["amount"] = amount
    control.update_tag()
    bpy.context.view_layer.update()


def add_camera(location, rotation=(np.pi / 2, 0.0, 0.0)):
    """A camera at location (looking along +y unless rotation, Euler XYZ, says otherwise), made
    the scene's camera."""
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    bpy.context.scene.collection.objects.link(camera)
    camera.location = location
    camera.rotation_euler = rotation
    bpy.context.scene.camera = camera
    return camera


def workbench_render(width, height):
    """Render the scene with Workbench at width x height pixels (100 %)."""
    render = bpy.context.scene.render
    render.engine = "BLENDER_WORKBENCH"
    render.resolution_x, render.resolution_y = width, height
    render.resolution_percentage = 100


def image_pixels(path, width, height):
    """(height, width, 4) float RGBA pixels of the image file at path (bottom row first)."""
    image = bpy.data.images.load(str(path))
    pixels = np.array(image.pixels[:]).reshape(height, width, 4)
    bpy.data.images.remove(image)
    return pixels


# The start of a script for a fresh Python process (`python -c`): the add-on registered from the
# checkout at {root}, the core made to fail if it is asked to compute coordinates (a reopened
# file must use the stored ones), the .blend at {path} opened, and evaluated(obj) -> (n,3)
# float32 positions of obj's evaluated mesh.  Format with root= and path= (and the rest's keys).
FRESH_PROCESS_REOPEN = r"""
import sys
sys.path.insert(0, {root!r})
import bpy, numpy as np
import mvc_cage_addon
mvc_cage_addon.register()
from mvc_cage_addon import api
import mvc_cage_addon.core.mvc as core
def refuse(*a, **k):
    raise AssertionError("recomputed the coordinates on reopening")
core.evaluate = refuse
core.mean_value_coordinates = refuse
bpy.ops.wm.open_mainfile(filepath={path!r})
def evaluated(obj):
    obj_eval = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = obj_eval.to_mesh()
    out = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", out)
    obj_eval.to_mesh_clear()
    return out.reshape(-1, 3)
"""


# Positions go through float32 weights and attributes: 1e-5 of the mesh size (the bound).
POSITION_TOLERANCE = 1e-5


def sphere_target(name="Target", radius=0.6, subdivisions=2):
    """An icosphere mesh object (cages.icosphere) of this radius, centred on the origin."""
    from cages import icosphere

    vertices, faces = icosphere(subdivisions)
    return mesh_object(name, radius * vertices, faces)


def key_setting(target, name: str, keys) -> None:
    """Key the panel setting target.mvc_cage.<name> at (frame, value) pairs, as I over the field
    does, linear in between."""
    for frame, value in keys:
        setattr(target.mvc_cage, name, value)
        target.keyframe_insert(f"mvc_cage.{name}", frame=frame)
    from mvc_cage_addon.blender.compat import animation_fcurves

    for fcurve in animation_fcurves(target.animation_data):
        for point in fcurve.keyframe_points:
            point.interpolation = "LINEAR"
