# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""blender/diagnostics.py: the panel's pre-bind cage checks."""


import pytest

bpy = pytest.importorskip("bpy")


from blender_helpers import (  # noqa: E402
    BOX_QUADS,
    box_cage,
    own_positions,
    set_vertices,
    sphere_target,
)

from mvc_cage_addon.blender.diagnostics import (  # noqa: E402
    cage_diagnostics,
)


def test_cage_diagnostics_shown_before_binding(scene):
    target = sphere_target()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    closed = cage_diagnostics(box_cage(), target, depsgraph)
    assert closed == {"faces": 12, "boundary_edges": 0, "nonmanifold_edges": 0,
                      "misoriented_edges": 0, "degenerate_triangles": 0, "closed": True,
                      "consistently_oriented": True, "outward": True,
                      "coincident_vertices": 0}
    open_box = box_cage("Open", quads=BOX_QUADS[:5])
    diagnostics = cage_diagnostics(open_box, target, bpy.context.evaluated_depsgraph_get())
    assert diagnostics["faces"] == 10 and diagnostics["boundary_edges"] == 4
    assert not diagnostics["closed"] and diagnostics["consistently_oriented"]


def test_cage_diagnostics_cache_follows_edits(scene):
    """The panel's diagnostics are cached by content: an edit of the cage must show at once."""
    target = sphere_target()
    cage = box_cage()
    first = cage_diagnostics(cage, target, bpy.context.evaluated_depsgraph_get())
    first["closed"] = "changed by the caller"  # a caller's change must not reach the cache
    again = cage_diagnostics(cage, target, bpy.context.evaluated_depsgraph_get())
    assert again["closed"] is True and again["degenerate_triangles"] == 0
    # Collapse one corner onto its neighbour: two faces get zero-area triangles.
    v = own_positions(cage)
    v[7] = v[6]
    set_vertices(cage, v)
    edited = cage_diagnostics(cage, target, bpy.context.evaluated_depsgraph_get())
    assert edited["degenerate_triangles"] > 0
