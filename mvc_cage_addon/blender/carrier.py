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


def _layer(target, layer):
    if layer is None:
        from .layers import Layer
        from .storage import PROPERTY

        layer = Layer(target, PROPERTY, None)
    return layer


def new_carrier(target, layer=None) -> bpy.types.Object:
    """A new, empty carrier for target's layer (by default its first binding), set as the
    layer's carrier and claimed by the target."""
    layer = _layer(target, layer)
    name = target.name if layer.primary else f"{target.name} {layer.modifier.name}"
    mesh = bpy.data.meshes.new(f"{name} MVC positions")
    carrier = bpy.data.objects.new(mesh.name, mesh)
    layer.set_carrier(carrier)
    registry.owns(target, carrier)
    return carrier


def ensure_carrier(target, layer=None) -> bpy.types.Object:
    """The layer's own carrier object: created when missing, when it is another's, or when it
    is linked from a library (a linked or overridden target gets a local one)."""
    layer = _layer(target, layer)
    carrier = layer.carrier()
    if (carrier is None or carrier.type != "MESH" or carrier.library is not None
            or not registry.owns(target, carrier)):
        carrier = new_carrier(target, layer)
    return carrier


def remove_carrier(target, layer=None) -> None:
    """Drop the layer's carrier; it is deleted unless another object still uses it."""
    layer = _layer(target, layer)
    carrier = layer.carrier()
    layer.set_carrier(None)
    if carrier is None or registry.sharing(target, carrier):
        return
    mesh = carrier.data
    bpy.data.objects.remove(carrier)
    if mesh is not None and mesh.users == 0:
        bpy.data.meshes.remove(mesh)


def write_positions(target, positions: np.ndarray, layer=None) -> None:
    """positions (n,3) float32 into the layer's carrier (resized to n points)."""
    mesh = ensure_carrier(target, layer).data
    if len(mesh.vertices) != len(positions):
        mesh.clear_geometry()
        mesh.vertices.add(len(positions))
    # Through the "position" attribute: much faster than vertices.foreach_set("co").
    if len(positions):
        mesh.attributes["position"].data.foreach_set("vector", positions.ravel())
    mesh.update()
