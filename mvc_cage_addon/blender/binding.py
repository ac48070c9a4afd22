# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""A binding's spaces: the one place that says which positions a feature reads, in which space.

Rigidify, handles, fit to shape and distortion maps all ask the same questions of a binding.
Each answer names its space:

- `*_world`: Blender's world space (the 3D cursor, an Empty's matrix_world);
- `*_cage_local`: the cage object's own space, now (what the cage's mesh holds);
- `*_target_local`: the bound target's object space (where the weights were computed: the rest
  cage and the bound positions are stored there);
- `*_rest`: the rest space, the cage's local space at bind (storage.rest_cage_vertices), where a
  handle's rest point lives and where the solver's samples are.

Queries: the bound targets of a cage (bound_targets), the cage a target follows (bound_cage),
what an object stands for (cage_of), the rest pose (rest_pose), the positions the mesh was
bound at (bound_positions_target_local), the mesh reaching the modifier now
(incoming_positions_target_local) and leaving it (shown_positions_target_local), the followed
(evaluated) cage (followed_cage_local, followed_cage_target_local) and evaluated sources
(mesh_data.evaluated_positions_local: a mesh object with its modifiers and shape keys as shown).
Conversions between spaces: cage_world, world_to_cage_local, cage_local_to_world,
matrix_cage_local, cage_to_target_matrix, target_local_to_cage_local, and cage_local_to_rest
(a point of the followed, possibly posed, cage back to the rest point it shows).
"""

from __future__ import annotations

import bmesh
import bpy
import numpy as np

from ..core.mvc import mean_value_coordinates
from ..core.rigidify import RigidifyError
from . import layers, nodes, registry, storage
from .mesh_data import (
    CageMesh,
    cage_to_target,
    incoming_vertices,
    read_cage,
    transform,
)

# ---------------------------------------------------------------------------------------------
# Who is bound to whom


def bound_cage(target):
    """The cage object a bound target's modifier follows, or None."""
    if storage.current(target) is None:
        return None
    modifier = nodes.find_modifier(target)
    cage = nodes.get_input(modifier, "Cage") if modifier is not None else None
    return cage if cage is not None else target.mvc_cage.cage


def cage_bindings(cage) -> list:
    """[(target, binding group)] for every binding (in the current format) that follows this
    cage: a target's first binding or a stacked one (layers.py), in registry order."""
    found = []
    for target in registry.targets():
        if target == cage:
            continue
        for layer in layers.bound(target):
            data = layer.data
            if data.get("version") != storage.FORMAT_VERSION:
                continue
            modifier = layer.modifier
            followed = nodes.get_input(modifier, "Cage") if modifier is not None else None
            if followed is None and layer.primary:
                followed = target.mvc_cage.cage
            if followed == cage:
                found.append((target, data))
    return found


def bound_targets(cage) -> list:
    """The targets with a binding (in the current format) to this cage, each once."""
    return list(dict.fromkeys(target for target, _ in cage_bindings(cage)))


def cage_of(obj):
    """The cage an object stands for: itself when it is a bound cage, its cage for a handle."""
    if obj is None:
        return None
    if obj.type == "EMPTY":
        return obj.mvc_handle.cage
    if obj.type == "MESH" and bound_targets(obj):
        return obj
    return None


# ---------------------------------------------------------------------------------------------
# The rest space


def rest_pose(cage):
    """(V,3) rest vertices (the rest space: cage local at bind), (F,3) triangles and the bound
    targets of a cage.

    Raises RigidifyError for an unbound cage, a cage whose vertex count changed since binding,
    and a cage bound by several targets at different rest poses.
    """
    bindings = cage_bindings(cage)
    if not bindings:
        raise RigidifyError(f"'{cage.name}' is not the cage of a bound mesh: bind a mesh to it "
                            "first")
    first, data = bindings[0]
    rest = storage.rest_cage_vertices(first, data)
    triangles = storage.cage_triangles(first, data).astype(np.int64)
    if len(rest) != len(cage.data.vertices):
        raise RigidifyError(f"'{cage.name}' has {len(cage.data.vertices)} vertices, "
                            f"{len(rest)} when '{first.name}' was bound: rebind")
    size = float(np.linalg.norm(np.ptp(rest, axis=0))) or 1.0
    for other, other_data in bindings[1:]:
        other_rest = storage.rest_cage_vertices(other, other_data)
        if other_rest.shape != rest.shape or np.abs(other_rest - rest).max() > 1e-6 * size:
            raise RigidifyError(f"'{cage.name}' is bound by '{first.name}' and "
                                f"'{other.name}' at different rest poses: rebind them at one "
                                "pose")
    return rest, triangles, list(dict.fromkeys(target for target, _ in bindings))


def rest_key(rest_rest: np.ndarray) -> str:
    """A fingerprint of a rest pose (V,3), for what was captured against it (handles)."""
    return storage.fingerprint(np.asarray(rest_rest, dtype=np.float64))


# ---------------------------------------------------------------------------------------------
# The target's positions


def bound_positions_target_local(target) -> np.ndarray:
    """(N,3) float64: the positions the target's mesh was bound at (the mesh as it reached the
    modifier then), target local.  Those the weights and any cached Jacobians belong to.

    Bindings stored without them are given lambda @ rest cage, which is the same by linear
    precision for a closed cage (to the float32 weights' round-off).
    """
    data = storage.current(target)
    if data is None:
        raise RigidifyError(f"'{target.name}' is not bound (in the current format): bind it")
    stored = storage.bound_positions(target)
    if stored is not None:
        return stored
    return storage.view(data).T.astype(np.float64) @ storage.rest_cage_in_target(target)


def incoming_positions_target_local(target) -> np.ndarray:
    """(N,3) float64: the target's mesh as it reaches its MVC Cage modifier now (shape keys and
    the modifiers above it included), target local; what the modifier adds its offsets to."""
    return incoming_vertices(target, nodes.find_modifier(target))


def shown_positions_target_local(target) -> np.ndarray:
    """(N,3) float64: the target's mesh as its MVC Cage modifier leaves it now (the modifiers
    below it switched off for one evaluation), target local: what the deformation shows."""
    modifiers = list(target.modifiers)
    ours = nodes.find_modifier(target)
    below = modifiers[modifiers.index(ours) + 1:] if ours is not None else []
    return incoming_vertices(target, below[0] if below else None)


def stacked_below(target) -> list:
    """The bound MVC Cage modifiers below the target's first one that are on in the viewport:
    the stacked cages whose offsets add to what the first leaves (layers.py)."""
    bound = [layer.modifier for layer in layers.bound(target) if layer.modifier is not None]
    return [modifier for modifier in nodes.find_modifiers(target)[1:]
            if modifier.show_viewport and modifier in bound]


def stacked_offsets_target_local(target, stacked: list) -> np.ndarray | None:
    """(N,3) float64: what the stacked MVC Cage modifiers (stacked_below) and any modifiers
    between them add now to the mesh the first one leaves, target local; None when they change
    its vertex count.  A stacked cage adds offsets of its own cage only, whatever reaches it:
    the same for any pose of the first cage."""
    modifiers = list(target.modifiers)
    after = modifiers[modifiers.index(stacked[-1]) + 1:]
    after_all = incoming_vertices(target, after[0] if after else None)
    after_first = shown_positions_target_local(target)
    return after_all - after_first if after_all.shape == after_first.shape else None


def stacked_shown_positions_target_local(target, stacked: list) -> np.ndarray:
    """(N,3) float64: the target's mesh as the last of the stacked MVC Cage modifiers leaves it
    (the modifiers below that switched off for one evaluation), target local."""
    modifiers = list(target.modifiers)
    after = modifiers[modifiers.index(stacked[-1]) + 1:]
    return incoming_vertices(target, after[0] if after else None)


def deformed_positions_target_local(target, incoming_target_local: np.ndarray,
                                    cage_target_local: np.ndarray) -> np.ndarray:
    """(N,3) what the modifier makes of incoming positions (N,3) with the cage at
    cage_target_local (V,3): incoming + lambda @ (cage - rest cage), in float64 blocks (the
    stored weights are float32: a whole float64 copy would take 8 N V bytes)."""
    weights = storage.weights_view(target)  # (V,N)
    delta = np.asarray(cage_target_local, dtype=np.float64) - storage.rest_cage_in_target(target)
    out = np.array(incoming_target_local, dtype=np.float64)
    for start in range(0, out.shape[0], 4096):
        stop = min(start + 4096, out.shape[0])
        out[start:stop] += weights[:, start:stop].T.astype(np.float64) @ delta
    return out


# ---------------------------------------------------------------------------------------------
# The followed cage


def followed_cage(cage, depsgraph=None) -> CageMesh:
    """mesh_data.CageMesh of the cage as its targets follow it (the first bound target's
    topology decides between the evaluated and the own mesh, as in the live update)."""
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    bindings = cage_bindings(cage)
    expected = bindings[0][1].get("cage_topology") if bindings else None
    return read_cage(cage, depsgraph, expected_topology=expected)


def followed_cage_local(cage, depsgraph=None) -> np.ndarray:
    """(V,3) float64 cage positions, cage local, as its targets follow them: the edit mesh in
    edit mode, else the evaluated mesh (shape keys and deforming modifiers applied), or the own
    mesh when the cage's modifiers change its topology."""
    if cage.mode == "EDIT":
        mesh = bmesh.from_edit_mesh(cage.data)
        mesh.verts.ensure_lookup_table()
        return np.array([v.co[:] for v in mesh.verts], dtype=np.float64)
    return followed_cage(cage, depsgraph).local


def followed_cage_target_local(target, depsgraph=None) -> np.ndarray:
    """(V,3) float64 the target's cage now as the target follows it, in the target's object
    space (the space of storage.rest_cage_in_target)."""
    cage = bound_cage(target)
    if cage is None:
        raise RigidifyError(f"the cage of '{target.name}' was deleted")
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    return transform(cage_to_target_matrix(cage, target, depsgraph),
                     followed_cage_local(cage, depsgraph))


# ---------------------------------------------------------------------------------------------
# Conversions between spaces


def cage_world(cage, depsgraph=None) -> np.ndarray:
    """(4,4) float64: the cage's local space to world, as evaluated in the depsgraph."""
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    return np.array(cage.evaluated_get(depsgraph).matrix_world, dtype=np.float64)


def world_to_cage_local(cage, points_world: np.ndarray, depsgraph=None) -> np.ndarray:
    """points (n,3) from world to the cage's local space now."""
    to_local = np.linalg.inv(cage_world(cage, depsgraph))
    return transform(to_local, np.asarray(points_world, dtype=np.float64).reshape(-1, 3))


def cage_local_to_world(cage, points_cage_local: np.ndarray, depsgraph=None) -> np.ndarray:
    """points (n,3) from the cage's local space now to world."""
    return transform(cage_world(cage, depsgraph),
                     np.asarray(points_cage_local, dtype=np.float64).reshape(-1, 3))


def matrix_cage_local(cage, matrix_world, depsgraph=None) -> np.ndarray:
    """(4,4) float64: an object's world matrix expressed in the cage's local space now (a
    handle's frame relative to the cage, which moving both together leaves unchanged)."""
    return np.linalg.inv(cage_world(cage, depsgraph)) @ np.array(matrix_world, dtype=np.float64)


def cage_to_target_matrix(cage, target, depsgraph=None) -> np.ndarray:
    """(4,4) float64: the cage's local space to the target's, now."""
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    return cage_to_target(cage, target, depsgraph)


def target_local_to_cage_local(target, cage, points_target_local: np.ndarray,
                               depsgraph=None) -> np.ndarray:
    """points (n,3) from the target's object space to the cage's, now."""
    to_cage = np.linalg.inv(cage_to_target_matrix(cage, target, depsgraph))
    return transform(to_cage, np.asarray(points_target_local, dtype=np.float64).reshape(-1, 3))


def cage_local_to_rest(rest_rest: np.ndarray, triangles: np.ndarray,
                       current_cage_local: np.ndarray,
                       point_cage_local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(q (3,) rest space, J f(q) (3,3)): the rest-space point that the cage at
    current_cage_local (V,3) takes to point_cage_local (3,), by Newton's method on f(q) = point
    from q = point (exact at rest).  Raises RigidifyError on the cage surface or when the
    posed cage does not reach the point (folded there)."""
    point = np.asarray(point_cage_local, dtype=np.float64).reshape(3)
    size = float(np.linalg.norm(np.ptp(rest_rest, axis=0))) or 1.0
    q = point.copy()

    def evaluate(at):
        mvc = mean_value_coordinates(rest_rest, triangles, at[None], order=1)
        if mvc.on_surface[0]:
            raise RigidifyError("a handle cannot sit on the cage surface: move the 3D cursor")
        return point - mvc.weights[0] @ current_cage_local, current_cage_local.T @ \
            mvc.gradients[0]

    residual, jacobian = evaluate(q)
    for _ in range(50):
        if np.linalg.norm(residual) <= 1e-12 * size:
            break
        try:
            step = np.linalg.solve(jacobian, residual)
        except np.linalg.LinAlgError:
            break
        for _ in range(20):  # halve the step until the residual falls
            trial_residual, trial_jacobian = evaluate(q + step)
            if np.linalg.norm(trial_residual) < np.linalg.norm(residual):
                break
            step = step / 2
        q, residual, jacobian = q + step, trial_residual, trial_jacobian
    if not np.linalg.norm(residual) <= 1e-9 * size:
        raise RigidifyError("the posed cage does not reach that point (it folds there): move "
                            "the 3D cursor, or add the handle with the cage at rest")
    return q, jacobian
