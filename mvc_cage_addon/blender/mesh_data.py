# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Reading mesh positions, the cage (evaluated or its own mesh) and the mesh reaching a modifier."""

import bmesh
import bpy
import numpy as np

from . import state
from .storage import fingerprint


def mesh_vertices(mesh: bpy.types.Mesh) -> np.ndarray:
    """(n,3) float64 vertex positions of a mesh, read with foreach_get."""
    buffer = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", buffer)
    return buffer.reshape(-1, 3).astype(np.float64)


def mesh_triangles(mesh: bpy.types.Mesh) -> np.ndarray:
    """(F,3) int64 triangles of a mesh's faces (Blender's own triangulation)."""
    mesh.calc_loop_triangles()
    triangles = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
    mesh.loop_triangles.foreach_get("vertices", triangles)
    return triangles.reshape(-1, 3).astype(np.int64)


def topology(mesh: bpy.types.Mesh) -> str:
    """A fingerprint of a mesh's vertex count and faces (corner vertex indices, face sizes).

    Reordering the vertices (Sort Mesh Elements) or editing the faces changes it; moving the
    vertices does not.
    """
    corners = np.empty(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", corners)
    starts = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    return fingerprint(np.array([len(mesh.vertices)]), starts, corners)


def edit_mesh(mesh: bpy.types.Mesh) -> tuple[np.ndarray, str]:
    """(n,3) float64 vertex positions and topology() of a mesh in edit mode, from its edit mesh
    (what the mesh will hold when edit mode is left)."""
    edited = bmesh.from_edit_mesh(mesh)
    # Read-only: the edit mesh's own indices may be dirty after an edit, and are not reset here.
    index = {vertex: i for i, vertex in enumerate(edited.verts)}
    sizes = np.array([len(face.verts) for face in edited.faces], dtype=np.int32)
    starts = np.zeros(len(sizes), dtype=np.int32)
    np.cumsum(sizes[:-1], out=starts[1:])
    corners = np.array([index[loop.vert] for face in edited.faces for loop in face.loops],
                       dtype=np.int32)
    positions = np.array([vertex.co for vertex in edited.verts], dtype=np.float32)
    key = fingerprint(np.array([len(edited.verts)]), starts, corners)
    return positions.reshape(-1, 3).astype(np.float64), key


def transform(matrix, points: np.ndarray) -> np.ndarray:
    """points (n,3) mapped by a 4x4 matrix."""
    m = np.array(matrix, dtype=np.float64)
    return points @ m[:3, :3].T + m[:3, 3]


def cage_to_target(cage: bpy.types.Object, target: bpy.types.Object, depsgraph) -> np.ndarray:
    """(4,4) float64: the cage's object space to the target's, in this depsgraph."""
    cage_eval = cage.evaluated_get(depsgraph)
    target_eval = target.evaluated_get(depsgraph)
    return np.array(target_eval.matrix_world.inverted() @ cage_eval.matrix_world, dtype=np.float64)


class CageMesh:
    """The cage as read in one depsgraph: local (V,3) float64 positions, the source used
    ("evaluated" or "own") and, when asked for, (F,3) triangles and the topology fingerprint."""

    def __init__(self, local, source, topology_key, triangles=None):
        self.local, self.source, self.topology, self.triangles = (local, source, topology_key,
                                                                  triangles)


def read_cage(cage: bpy.types.Object, depsgraph, expected_topology: str | None = None,
              triangulate: bool = False) -> CageMesh:
    """The cage's evaluated mesh when it has the topology of the cage's own mesh (shape keys and
    deforming modifiers only); otherwise (generative modifiers: Subdivision, Mirror...) its own
    mesh, whose topology does not depend on the depsgraph (viewport or render).

    With expected_topology (the bound one), the evaluated mesh is used whenever it matches, and
    the own mesh otherwise; the caller compares CageMesh.topology to see whether either matched.
    """
    cage_eval = cage.evaluated_get(depsgraph)
    mesh = cage_eval.to_mesh()
    try:
        evaluated_key = topology(mesh)
        wanted = expected_topology if expected_topology is not None else topology(cage.data)
        if evaluated_key == wanted:
            triangles = mesh_triangles(mesh) if triangulate else None
            # A live pose written in this frame change is not evaluated yet (handlers.py).
            pending = state.live_pending.get(cage.session_uid)
            if pending is None or len(pending) != len(mesh.vertices):
                pending = mesh_vertices(mesh)
            return CageMesh(pending, "evaluated", evaluated_key, triangles)
    finally:
        cage_eval.to_mesh_clear()
    own = cage.data
    if own.is_editmode and not triangulate:
        # In edit mode the edits live in the edit mesh until flushed: own.vertices and faces are
        # as they were on entering edit mode.  (The bind flushes them before triangulating.)
        local, key = edit_mesh(own)
        return CageMesh(local, "own", key)
    triangles = mesh_triangles(own) if triangulate else None
    return CageMesh(mesh_vertices(own), "own", topology(own), triangles)


def evaluated_positions_local(obj, depsgraph=None) -> np.ndarray:
    """(n,3) float64: a mesh object's evaluated mesh (its modifiers and shape keys as shown), in
    its own object space."""
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        return mesh_vertices(mesh)
    finally:
        evaluated.to_mesh_clear()


def incoming_vertices(target: bpy.types.Object, modifier) -> np.ndarray:
    """(n,3) float64: the target's mesh as it reaches `modifier` (or the end of its stack when
    None), shape keys and the modifiers before it included, in the viewport's evaluation.

    The modifier and those after it are switched off for one evaluation and restored.
    """
    modifiers = list(target.modifiers)
    start = modifiers.index(modifier) if modifier is not None else len(modifiers)
    switched = [m for m in modifiers[start:] if m.show_viewport]
    for m in switched:
        m.show_viewport = False
    try:
        return evaluated_positions_local(target)
    finally:
        for m in switched:
            m.show_viewport = True


def triangle_faces(cage: bpy.types.Object, depsgraph, source: str = "evaluated") -> np.ndarray:
    """(F,) int64: the face (polygon) index of each triangle of the cage's mesh as read_cage
    read it (source "evaluated" or "own"), in mesh_triangles' order."""
    def faces(mesh):
        mesh.calc_loop_triangles()
        found = np.empty(len(mesh.loop_triangles), dtype=np.int32)
        mesh.loop_triangles.foreach_get("polygon_index", found)
        return found.astype(np.int64)

    if source == "own":
        return faces(cage.data)
    evaluated = cage.evaluated_get(depsgraph)
    try:
        return faces(evaluated.to_mesh())
    finally:
        evaluated.to_mesh_clear()
