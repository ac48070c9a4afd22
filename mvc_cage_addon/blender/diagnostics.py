"""The panel's pre-bind cage checks, cached by content."""

import bpy

from ..core.cage import diagnose_cage
from .mesh_data import evaluated_cage
from .storage import fingerprint

# Pre-bind cage diagnostics for the panel, by content fingerprint (oldest dropped first).
DIAGNOSTICS_CACHE_SIZE = 16
_diagnostics_cache: dict[str, dict] = {}


def cage_diagnostics(cage: bpy.types.Object, target: bpy.types.Object, depsgraph) -> dict:
    """Counts of what would stop a bind: boundary, non-manifold, misoriented edges, zero-area."""
    vertices, triangles = evaluated_cage(cage, target, depsgraph, triangulate=True)
    if len(triangles) < 4:
        return {"faces": len(triangles)}
    # The panel asks on every redraw and the check costs more than reading the cage: keyed by
    # content, so any edit (or a new transform) gives a new entry.
    key = fingerprint(vertices, triangles)
    cached = _diagnostics_cache.get(key)
    if cached is not None:
        return dict(cached)
    d = diagnose_cage(vertices, triangles)
    result = {"faces": len(triangles), "boundary_edges": len(d.boundary_edges),
              "nonmanifold_edges": len(d.nonmanifold_edges),
              "misoriented_edges": len(d.misoriented_edges),
              "degenerate_triangles": len(d.degenerate_triangles),
              "closed": d.closed, "consistently_oriented": d.consistently_oriented,
              "outward": d.outward}
    if len(_diagnostics_cache) >= DIAGNOSTICS_CACHE_SIZE:
        _diagnostics_cache.pop(next(iter(_diagnostics_cache)))  # the oldest entry
    _diagnostics_cache[key] = result
    return dict(result)
