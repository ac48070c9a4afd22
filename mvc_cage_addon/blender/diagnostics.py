# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The cage checks: the panel's pre-bind counts (cached by content) and bad faces named by index."""

import bpy
import numpy as np

from ..core.cage import diagnose_cage
from .mesh_data import cage_to_target, read_cage, transform, triangle_faces
from .messages import coincident_vertices
from .storage import fingerprint

# Pre-bind cage diagnostics for the panel, keyed by the content fingerprint of the checked
# cage (its vertices in the target's space and its triangles, storage.fingerprint), the oldest
# dropped first.  A key names no object, so an entry stays true across undo and file loads (it
# is not session state); entries are never changed, callers get copies.
DIAGNOSTICS_CACHE_SIZE = 16
_diagnostics_cache: dict[str, dict] = {}


def cage_diagnostics(cage: bpy.types.Object, target: bpy.types.Object, depsgraph) -> dict:
    """Counts of what would stop a bind: boundary, non-manifold, misoriented edges, zero-area;
    with NaN or infinite vertex coordinates, only those ("non_finite": their vertex indices).
    Of the mesh Bind uses: the evaluated cage, or its own mesh when its modifiers change its
    topology ("own": True then)."""
    read = read_cage(cage, depsgraph, triangulate=True)
    vertices = transform(cage_to_target(cage, target, depsgraph), read.local)
    triangles = read.triangles
    own = {"own": True} if read.source == "own" else {}
    bad = np.flatnonzero(~np.isfinite(vertices).all(axis=1))
    if len(bad):  # the other checks cannot be made on such coordinates
        return {"faces": len(triangles), "non_finite": bad, **own}
    if len(triangles) < 4:
        return {"faces": len(triangles), **own}
    # The panel asks on every redraw and the check costs more than reading the cage: keyed by
    # content, so any edit (or a new transform) gives a new entry.
    key = fingerprint(vertices, triangles)
    cached = _diagnostics_cache.get(key)
    if cached is not None:
        return {**cached, **own}
    d = diagnose_cage(vertices, triangles)
    result = {"faces": len(triangles), "boundary_edges": len(d.boundary_edges),
              "nonmanifold_edges": len(d.nonmanifold_edges),
              "misoriented_edges": len(d.misoriented_edges),
              "degenerate_triangles": len(d.degenerate_triangles),
              "closed": d.closed, "consistently_oriented": d.consistently_oriented,
              "outward": d.outward, "coincident_vertices": coincident_vertices(vertices)}
    if len(_diagnostics_cache) >= DIAGNOSTICS_CACHE_SIZE:
        _diagnostics_cache.pop(next(iter(_diagnostics_cache)))  # the oldest entry
    _diagnostics_cache[key] = result
    return {**result, **own}


def faces_of_triangles(cage: bpy.types.Object, depsgraph, triangles,
                       source: str = "evaluated") -> np.ndarray:
    """The cage's faces (Blender face indices, sorted, unique) holding the given triangles of
    its triangulation (the core's triangle indices) of its evaluated or own mesh (source)."""
    triangles = np.asarray(triangles, dtype=np.int64)
    if not len(triangles):
        return triangles
    return np.unique(triangle_faces(cage, depsgraph, source)[triangles])


def zero_area_faces(cage: bpy.types.Object, target: bpy.types.Object, depsgraph) -> np.ndarray:
    """The cage's zero-area faces (Blender face indices), for the panel's pre-bind check: of
    the mesh Bind uses (cage_diagnostics)."""
    read = read_cage(cage, depsgraph, triangulate=True)
    vertices = transform(cage_to_target(cage, target, depsgraph), read.local)
    if len(read.triangles) < 4 or not np.isfinite(vertices).all():
        return np.zeros(0, dtype=np.int64)
    return faces_of_triangles(cage, depsgraph, diagnose_cage(vertices, read.triangles)
                              .degenerate_triangles, read.source)


def index_list(indices: np.ndarray, limit: int = 8) -> str:
    """'3, 5, 9' or '3, 5, ... and 4 more' (at most limit indices shown)."""
    shown = ", ".join(str(int(i)) for i in indices[:limit])
    return shown + (f" and {len(indices) - limit} more" if len(indices) > limit else "")


def vertex_list(indices: np.ndarray, limit: int = 8) -> str:
    """'vertex 3' or '12 vertices: 3, 5, ... and 4 more' (Blender vertex indices)."""
    if len(indices) == 1:
        return f"vertex {int(indices[0])}"
    return f"{len(indices)} vertices: {index_list(indices, limit)}"
