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
