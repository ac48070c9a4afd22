"""The carrier: a faces-free mesh, linked to no collection, holding a target's deformed positions.

The "MVC Cage" node group samples it (see nodes.py): writing a small carrier mesh is much cheaper
than tagging the target's own mesh, which Blender would copy in full on every update.
"""

import bpy
import numpy as np


def ensure_carrier(target) -> bpy.types.Object:
    """The target's carrier object (created when missing), linked to no collection."""
    carrier = target.mvc_cage.carrier
    if carrier is None or carrier.type != "MESH":
        mesh = bpy.data.meshes.new(f"{target.name} MVC positions")
        carrier = bpy.data.objects.new(mesh.name, mesh)
        target.mvc_cage.carrier = carrier
    return carrier


def remove_carrier(target) -> None:
    carrier = target.mvc_cage.carrier
    target.mvc_cage.carrier = None
    if carrier is not None:
        mesh = carrier.data
        bpy.data.objects.remove(carrier)
        if mesh is not None and mesh.users == 0:
            bpy.data.meshes.remove(mesh)


def write_positions(target, positions: np.ndarray) -> None:
    """positions (n,3) float32 into the target's carrier (resized to n points)."""
    carrier = ensure_carrier(target)
    mesh = carrier.data
    if len(mesh.vertices) != len(positions):
        mesh.clear_geometry()
        mesh.vertices.add(len(positions))
    # Through the "position" attribute: much faster than vertices.foreach_set("co").
    if len(positions):
        mesh.attributes["position"].data.foreach_set("vector", positions.ravel())
    mesh.update()
