"""Reading mesh positions and the evaluated cage with numpy."""

import bpy
import numpy as np


def mesh_vertices(mesh: bpy.types.Mesh) -> np.ndarray:
    """(n,3) float64 vertex positions of a mesh, read with foreach_get."""
    buffer = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", buffer)
    return buffer.reshape(-1, 3).astype(np.float64)


def transform(matrix, points: np.ndarray) -> np.ndarray:
    """points (n,3) mapped by a 4x4 matrix."""
    m = np.array(matrix, dtype=np.float64)
    return points @ m[:3, :3].T + m[:3, 3]


def evaluated_cage(cage: bpy.types.Object, target: bpy.types.Object, depsgraph,
                   triangulate: bool = False):
    """The cage's evaluated vertices in the target's object space, (V,3), and (F,3) triangles."""
    cage_eval = cage.evaluated_get(depsgraph)
    target_eval = target.evaluated_get(depsgraph)
    mesh = cage_eval.to_mesh()
    try:
        vertices = mesh_vertices(mesh)
        triangles = None
        if triangulate:
            mesh.calc_loop_triangles()
            triangles = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
            mesh.loop_triangles.foreach_get("vertices", triangles)
            triangles = triangles.reshape(-1, 3).astype(np.int64)
    finally:
        cage_eval.to_mesh_clear()
    relative = target_eval.matrix_world.inverted() @ cage_eval.matrix_world
    return transform(relative, vertices), triangles


def triangle_faces(obj: bpy.types.Object, depsgraph) -> np.ndarray:
    """(F,) int: the face (polygon) index of each triangle of obj's evaluated mesh, in the
    order of evaluated_cage(..., triangulate=True)."""
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        mesh.calc_loop_triangles()
        faces = np.empty(len(mesh.loop_triangles), dtype=np.int32)
        mesh.loop_triangles.foreach_get("polygon_index", faces)
    finally:
        evaluated.to_mesh_clear()
    return faces.astype(np.int64)
