# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Handles: Empties whose settings (Object.mvc_handle) name the cage they drive, with the rest
location and frame captured in the cage's space when the handle was added; and the constraints
they give the solver."""

from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix

from ..core.rigidify import (
    MAX_SOFT_WEIGHT,
    RigidifyError,
)
from .binding import (
    cage_local_to_rest,
    cage_world,
    followed_cage_local,
    matrix_cage_local,
    rest_key,
    rest_pose,
    world_to_cage_local,
)
from .cage_pose import check_finite
from .mesh_data import transform


def handles(cage) -> list:
    """The handle Empties of a cage, by name."""
    found = [obj for obj in bpy.data.objects
             if obj.type == "EMPTY" and obj.mvc_handle.cage == cage]
    return sorted(found, key=lambda obj: obj.name)


def _capture(handle, cage, q: np.ndarray, jacobian: np.ndarray, matrix_world: np.ndarray,
             key: str, depsgraph) -> None:
    """Store what a handle stands for: its rest point q, the Jacobian there, its frame in the
    cage's local space now, the rest pose's key and its name."""
    settings = handle.mvc_handle
    settings.rest_location = q
    settings.rest_jacobian = np.asarray(jacobian, dtype=np.float64).ravel()
    settings.rest_matrix = np.asarray(matrix_world, dtype=np.float64).ravel()
    settings.rest_frame = matrix_cage_local(cage, matrix_world, depsgraph).ravel()
    settings.rest_key = key
    settings.rest_owner = handle.name


def _capture_where_it_is(handle, cage, rest, triangles, current, key, depsgraph) -> None:
    """Re-base a handle: it stands for the rest point under it now, with its current frame."""
    world = np.array(handle.evaluated_get(depsgraph).matrix_world, dtype=np.float64)
    point = world_to_cage_local(cage, world[:3, 3], depsgraph)[0]
    q, jacobian = cage_local_to_rest(rest, triangles, current, point)
    _capture(handle, cage, q, jacobian, world, key, depsgraph)


def add_handle(cage, location_world, name: str = "MVC Handle"):
    """A new handle Empty at a world location (3,) (the 3D cursor), standing for the rest-space
    point that the followed cage takes there (binding.cage_local_to_rest), so that adding it
    changes nothing.  Returns the Empty."""
    rest, triangles, _ = rest_pose(cage)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    current = followed_cage_local(cage, depsgraph)
    check_finite(cage, current)
    location_world = np.asarray(location_world, dtype=np.float64).reshape(3)
    if not np.isfinite(location_world).all():  # the cage-space inverse would return NaN
        raise RigidifyError(f"a handle for '{cage.name}' cannot be added at "
                            f"{location_world.tolist()}: the location must be finite")
    q, jacobian = cage_local_to_rest(rest, triangles, current,
                                     world_to_cage_local(cage, location_world, depsgraph)[0])
    # The cage's first collection that this file may change (not linked, not overridden),
    # else the scene's own.
    local = [c for c in cage.users_collection
             if c.library is None and c.override_library is None]
    collection = local[0] if local else bpy.context.scene.collection
    if collection.library is not None or collection.override_library is not None:
        raise RigidifyError(f"no collection of this file can hold a handle for '{cage.name}'")
    empty = bpy.data.objects.new(name, None)
    try:
        collection.objects.link(empty)
    except RuntimeError as error:
        bpy.data.objects.remove(empty)
        raise RigidifyError(f"the handle cannot be added to '{collection.name}': "
                            f"{str(error).splitlines()[-1]}") from None
    empty.empty_display_type = "ARROWS"
    empty.empty_display_size = 0.08 * float(np.linalg.norm(np.ptp(rest, axis=0)))
    empty.matrix_world = Matrix.Translation(location_world.tolist())
    empty.mvc_handle.cage = cage
    _capture(empty, cage, q, jacobian, np.array(empty.matrix_world, dtype=np.float64),
             rest_key(rest), depsgraph)
    return empty


def rebase_handles(cage) -> list:
    """After a bind at a new rest pose: every handle of the cage captured against another rest
    stands for the point under it now (the cage is at its new rest, so a solve with nothing
    moved keeps it).  Returns the names re-based; nothing when the rest pose is not one."""
    try:
        rest, triangles, _ = rest_pose(cage)
    except RigidifyError:
        return []
    key = rest_key(rest)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    current = followed_cage_local(cage, depsgraph)
    done = []
    for handle in handles(cage):
        if handle.mvc_handle.rest_key == key:
            continue
        try:
            _capture_where_it_is(handle, cage, rest, triangles, current, key, depsgraph)
        except RigidifyError:
            continue  # on the surface: the solve names it
        done.append(handle.name)
    return done


def _check_weight(handle) -> float | None:
    """A handle's weight for the core (None: hard), refused by name when not a number in
    0..MAX_SOFT_WEIGHT."""
    weight = float(handle.mvc_handle.weight)
    if not np.isfinite(weight) or weight < 0:
        raise RigidifyError(f"handle '{handle.name}' has weight {weight!r}: use 0 (hard) or a "
                            "positive number")
    if weight > MAX_SOFT_WEIGHT:
        raise RigidifyError(f"handle '{handle.name}' has weight {weight:g}, above the largest "
                            f"soft weight (at most {MAX_SOFT_WEIGHT:g}): use 0 to make it hard")
    return weight if weight > 0 else None


def handle_constraints(cage, objects, depsgraph=None, rest=None, triangles=None,
                       current=None) -> tuple[list, list, list]:
    """(point_handles, frame_handles, notes) for core.rigidify from handle Empties.

    Point: f(q) = the Empty's location in cage local space.  Frame: J f(q) = D J0, with D the
    change of the Empty's 3x3 frame since it was captured, both in the cage's local space (so
    that moving the cage object with its parented handles changes nothing) and J0 the Jacobian
    captured with it.  Weight 0 is a hard constraint.  Handles the depsgraph does not evaluate
    (excluded from the view layer, disabled in viewports, in another scene) are ignored;
    copies of a handle (same rest point, another name) are re-based where they are; both are
    said in notes.  Handles captured against another rest pose are refused by name.
    """
    # The evaluated matrices: animated and just-moved handles are where the scene shows them.
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    if rest is None:
        rest, triangles, _ = rest_pose(cage)
    if current is None:
        current = followed_cage_local(cage, depsgraph)
    key = rest_key(rest)
    to_local = np.linalg.inv(cage_world(cage, depsgraph))
    points, frames, ignored, notes = [], [], [], []
    for obj in objects:
        settings = obj.mvc_handle
        evaluated = obj.evaluated_get(depsgraph)
        if not evaluated.is_evaluated:
            ignored.append(obj.name)
            continue
        weight = _check_weight(obj)
        if settings.rest_key and settings.rest_key != key:
            raise RigidifyError(f"handle '{obj.name}' was added at another rest pose of "
                                f"'{cage.name}' (before a rebind): delete it and add it again")
        owner = settings.rest_owner
        if owner and owner != obj.name:
            original = bpy.data.objects.get(owner)
            if original is not None and original.type == "EMPTY" \
                    and original.mvc_handle.cage == cage \
                    and np.allclose(original.mvc_handle.rest_location, settings.rest_location):
                _capture_where_it_is(obj, cage, rest, triangles, current, key, depsgraph)
                notes.append(f"'{obj.name}' is a copy of handle '{owner}': re-based to hold "
                             "the point under it")
            else:
                settings.rest_owner = obj.name  # renamed
        world = np.array(evaluated.matrix_world, dtype=np.float64)
        q = np.array(settings.rest_location, dtype=np.float64)
        if settings.use_point:
            target = transform(to_local, world[:3, 3].reshape(1, 3))[0]
            points.append((q, target, weight))
        if settings.use_frame:
            if settings.is_property_set("rest_frame"):
                rest_local = np.array(settings.rest_frame, dtype=np.float64).reshape(4, 4)
            else:  # made by an earlier version, not loaded from a file (versioning): its world
                # frame, taken relative to the cage now
                rest_local = to_local @ np.array(settings.rest_matrix,
                                                 dtype=np.float64).reshape(4, 4)
            change = (to_local @ world)[:3, :3] @ np.linalg.inv(rest_local[:3, :3])
            jacobian = np.array(settings.rest_jacobian, dtype=np.float64).reshape(3, 3)
            frames.append((q, change @ jacobian, weight))
    if ignored:
        names = ", ".join(f"'{name}'" for name in ignored)
        notes.append(f"ignored {len(ignored)} handle(s) that this view layer does not evaluate "
                     f"(excluded, disabled in viewports or in another scene): {names}")
    return points, frames, notes
