"""Helpers for tests under the bpy module: scenes, meshes from arrays, evaluated positions."""

import bpy
import numpy as np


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
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        buffer = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", buffer)
    finally:
        evaluated.to_mesh_clear()
    return buffer.reshape(-1, 3).astype(np.float64)


def own_positions(obj):
    buffer = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
    obj.data.vertices.foreach_get("co", buffer)
    return buffer.reshape(-1, 3)


def set_vertices(obj, vertices):
    obj.data.vertices.foreach_set("co", np.asarray(vertices, np.float32).ravel())
    obj.data.update()
