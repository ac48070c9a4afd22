# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The carrier: a faces-free mesh, linked to no collection, holding a target's offsets.

The "MVC Cage" node group samples it (see nodes.py): writing a small carrier mesh is much cheaper
than tagging the target's own mesh, which Blender would copy in full on every update.  Each bound
target owns its carrier (registry.py): a duplicate gets its own before its first update.
"""

import bpy
import numpy as np

from . import registry


def new_carrier(target) -> bpy.types.Object:
    """A new, empty carrier for target (set as its carrier and claimed by it)."""
    mesh = bpy.data.meshes.new(f"{target.name} MVC positions")
    carrier = bpy.data.objects.new(mesh.name, mesh)
    target.mvc_cage.carrier = carrier
    registry.owns(target, carrier)
    return carrier


def ensure_carrier(target) -> bpy.types.Object:
    """The target's own carrier object: created when missing, when it is another's, or when it
    is linked from a library (a linked or overridden target gets a local one)."""
    carrier = target.mvc_cage.carrier
    if (carrier is None or carrier.type != "MESH" or carrier.library is not None
            or not registry.owns(target, carrier)):
        carrier = new_carrier(target)
    return carrier


def remove_carrier(target) -> None:
    """Drop the target's carrier; it is deleted unless another object still uses it."""
    carrier = target.mvc_cage.carrier
    target.mvc_cage.carrier = None
    if carrier is None or registry.sharing(target, carrier):
        return
    mesh = carrier.data
    bpy.data.objects.remove(carrier)
    if mesh is not None and mesh.users == 0:
        bpy.data.meshes.remove(mesh)


def write_positions(target, positions: np.ndarray) -> None:
    """positions (n,3) float32 into the target's carrier (resized to n points)."""
    mesh = ensure_carrier(target).data
    if len(mesh.vertices) != len(positions):
        mesh.clear_geometry()
        mesh.vertices.add(len(positions))
    # Through the "position" attribute: much faster than vertices.foreach_set("co").
    if len(positions):
        mesh.attributes["position"].data.foreach_set("vector", positions.ravel())
    mesh.update()
