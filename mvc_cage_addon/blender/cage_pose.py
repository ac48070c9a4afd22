# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The cage's pose as the targets follow it: its pins, and writing or keying a solved pose so
that the followed cage (binding.followed_cage_local: the evaluated cage) becomes it.

Pins are the cage vertices in the vertex group "mvc_pin" (or the edit-mode selection).  After a
write, the distortion maps of the cage's targets are refreshed at once."""

from __future__ import annotations

import bmesh
import bpy
import numpy as np

from ..core.rigidify import (
    RigidifyError,
)
from . import distortion
from .binding import (
    bound_cage,
    bound_targets,
    followed_cage,
    followed_cage_local,
    followed_cage_target_local,
)
from .diagnostics import vertex_list
from .mesh_data import mesh_vertices

PIN_GROUP = "mvc_pin"


# Modifier types that leave the vertex positions alone (the rest may move them).
_KEEPS_POSITIONS = {"UV_PROJECT", "UV_WARP", "VERTEX_WEIGHT_EDIT", "VERTEX_WEIGHT_MIX",
                    "VERTEX_WEIGHT_PROXIMITY", "NORMAL_EDIT", "WEIGHTED_NORMAL", "COLLISION"}


def check_finite(cage, positions: np.ndarray, indices: np.ndarray | None = None) -> None:
    """RigidifyError naming the cage vertices (of indices, default all) whose positions (V,3)
    are NaN or infinite."""
    indices = np.arange(len(positions)) if indices is None else np.asarray(indices)
    bad = indices[~np.isfinite(positions[indices]).all(axis=1)]
    if len(bad):
        raise RigidifyError(f"the cage '{cage.name}' has NaN or infinite coordinates at "
                            f"{vertex_list(bad)}")


def check_writable(cage, depsgraph=None) -> None:
    """RigidifyError when a pose cannot be written so that the followed cage becomes it: mesh
    data from a library file (the write would not be saved), or modifiers that move the cage's
    vertices (no exact write exists under them)."""
    mesh = cage.data
    for owner, what in ((mesh, "mesh"), (mesh.shape_keys, "shape keys")):
        if owner is None:
            continue
        if owner.library is not None:
            how, library = "linked from", owner.library
        elif owner.override_library is not None:
            how, library = "a library override from", owner.override_library.reference.library
        else:
            continue
        where = f"'{library.filepath}'" if library is not None else "a library file"
        raise RigidifyError(
            f"'{cage.name}': its {what} '{owner.name}' is {how} {where}, so a pose written here "
            "would not be saved: pose the cage in the library file, or make its mesh local")
    editing = cage.mode == "EDIT"
    if followed_cage(cage, depsgraph).source != "evaluated":
        return  # the targets follow the own mesh, which is written
    moving = [m for m in cage.modifiers if m.show_viewport and m.type not in _KEEPS_POSITIONS
              and (m.show_in_editmode or not editing)]
    if moving:
        names = ", ".join(f"'{m.name}' ({m.type.title().replace('_', ' ')})" for m in moving)
        raise RigidifyError(
            f"'{cage.name}' is deformed by its modifier {names}: a pose cannot be written "
            "exactly under it; apply or disable the modifier (or pose what drives it)")


def write_cage(cage, vertices: np.ndarray, depsgraph=None) -> None:
    """Make the followed cage (binding.followed_cage_local) (V,3) vertices, cage local: in edit
    mode into the edit mesh; else the displacement vertices - followed is added to the own
    mesh and, with shape keys, to every key block (Basis included), which moves the evaluated
    mix by exactly that much.  check_writable first."""
    if cage.mode == "EDIT":
        mesh = bmesh.from_edit_mesh(cage.data)
        mesh.verts.ensure_lookup_table()
        for vertex, co in zip(mesh.verts, vertices):
            vertex.co = co
        bmesh.update_edit_mesh(cage.data)
        return
    displacement = np.asarray(vertices, dtype=np.float64) - followed_cage_local(cage, depsgraph)
    own = mesh_vertices(cage.data) + displacement
    cage.data.vertices.foreach_set("co", own.astype(np.float32).ravel())
    keys = cage.data.shape_keys
    if keys is not None:
        for block in keys.key_blocks:
            buffer = np.empty(len(block.data) * 3, dtype=np.float32)
            block.data.foreach_get("co", buffer)
            moved = buffer.reshape(-1, 3).astype(np.float64) + displacement
            block.data.foreach_set("co", moved.astype(np.float32).ravel())
    cage.data.update()


def check_keyable(cage, keyframe: bool) -> None:
    """Refuse before anything is written: keying fails in edit mode (see key_cage)."""
    if keyframe and cage.mode == "EDIT":
        raise RigidifyError("leave edit mode to keyframe the cage")


def key_cage(cage, frame: int | None = None) -> None:
    """Keyframe every cage vertex position (with shape keys: every key block's) at frame
    (default: the current one), so that the solved poses play back as animation."""
    if cage.mode == "EDIT":
        raise RigidifyError("leave edit mode to keyframe the cage")
    frame = bpy.context.scene.frame_current if frame is None else int(frame)
    keys = cage.data.shape_keys
    blocks = [block.data for block in keys.key_blocks] if keys is not None else \
        [cage.data.vertices]
    for points in blocks:
        for point in points:
            point.keyframe_insert("co", frame=frame)


def pinned_vertices(cage, use_selection: bool = False) -> np.ndarray:
    """Indices of the pinned cage vertices: the vertex group "mvc_pin" (weight > 0), or the
    selection (edit mode: the edit mesh's)."""
    if cage.mode == "EDIT":
        mesh = bmesh.from_edit_mesh(cage.data)
        if use_selection:
            return np.array([v.index for v in mesh.verts if v.select], dtype=np.int64)
        group = cage.vertex_groups.get(PIN_GROUP)
        layer = mesh.verts.layers.deform.active
        if group is None or layer is None:
            return np.zeros(0, dtype=np.int64)
        return np.array([v.index for v in mesh.verts if v[layer].get(group.index, 0.0) > 0],
                        dtype=np.int64)
    if use_selection:
        selected = np.zeros(len(cage.data.vertices), dtype=bool)
        cage.data.vertices.foreach_get("select", selected)
        return np.flatnonzero(selected)
    group = cage.vertex_groups.get(PIN_GROUP)
    if group is None:
        return np.zeros(0, dtype=np.int64)
    index = group.index
    return np.array([v.index for v in cage.data.vertices
                     if any(g.group == index and g.weight > 0 for g in v.groups)],
                    dtype=np.int64)


def refresh_distortion_maps(cage) -> list:
    """Rewrite the distortion maps of the cage's bound targets that have them switched on
    (target.mvc_cage.distortion_maps) now, rather than at the next depsgraph update (from
    cached Jacobians when the binding has them); returns their names."""
    done = []
    for target in bound_targets(cage):
        # The maps describe the target's first binding (a stacked cage's pose leaves them).
        if target.mvc_cage.distortion_maps and bound_cage(target) == cage:
            try:
                distortion.update_maps(target, followed_cage_target_local(target))
            except Exception as error:  # the pose is written: the maps' failure is only noted
                print(f"MVC rigidify: distortion maps of '{target.name}' not refreshed: "
                      f"{type(error).__name__}: {error}", flush=True)
                continue
            done.append(target.name)
    return done
