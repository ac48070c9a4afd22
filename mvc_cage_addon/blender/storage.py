# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""What is saved in the .blend: the stored binding's format, its fingerprints and read helpers.

The binding lives in the target object's ID property "mvc_cage_binding" (format 2):

- "weights": float32, cage-major ((V, N) flattened: each cage vertex's weights contiguous, so that
  a full update reads them once in order and an edit of k cage vertices reads only k rows), with
  "shape" = [N, V].  N is the vertex count of the mesh as it reaches the modifier at bind time.
- "rest_cage": float64 (V*3), the cage's vertices as bound, in the cage object's local space;
  "rest_cage_in_target": the same in the target's object space (the positions the weights were
  computed from); "cage_to_target": the 4x4 matrix between the two at bind.
- "triangles": int32 (F*3), the bound cage's triangles; "cage_topology": a fingerprint of the
  cage mesh's faces (vertex order included), checked on every update.
- "cage_source": "evaluated" (the cage's evaluated mesh: its shape keys and deforming modifiers
  are followed) or "own" (its modifiers change its topology: its own mesh is followed).
- "target_fingerprint": the target mesh's own positions at bind, for the "edited since binding"
  warning; "cage_name": for messages once the cage is gone; statistics for the panel.
- "bound_positions" (bindings made since it was added): float32 (N*3), the target's mesh as it
  reached the modifier at bind, target local (the positions the weights and Jacobians belong to).
- "jacobians" (optional, the "Cache Jacobians" bind setting): float32 (N*V*3), grad lambda_i at
  each bound vertex, point-major ((N, V, 3) flattened), zero rows on the cage surface.

The two large arrays, "weights" and "jacobians", are kept in a datablock of their own (a Text
named ".mvc_cage arrays <target>", which the depsgraph never evaluates), referenced from the
group as "arrays": an ID property of the object itself would be copied into the object's
evaluated copy on every evaluation, holding the weights twice.  Bindings saved before keep them
in the group and are read there.  A duplicated target shares its original's arrays (they are
only read) until it is rebound.  The datablock is removed when no binding refers to it any more
(unbind, Apply or removal of the modifier, rebind; a deleted object's on the next save or load).

A saved file deforms on reopening with no recompute; the weights are read through a zero-copy
view, so the binding holds them once.  Format 1 (no rest pose, absolute positions) is recognised
and reported as needing a rebind.
"""

import hashlib

import bpy
import numpy as np

PROPERTY = "mvc_cage_binding"
FORMAT_VERSION = 2
# The binding's pointer to its arrays datablock, and the datablock's property holding them.
ARRAYS_POINTER = "arrays"
ARRAYS = "mvc_cage_arrays"
LARGE = ("weights", "jacobians")


def fingerprint(*arrays: np.ndarray) -> str:
    """A content hash of arrays (their bytes and shapes)."""
    digest = hashlib.sha1()
    for array in arrays:
        digest.update(np.ascontiguousarray(array).tobytes())
        digest.update(str(array.shape).encode())
    return digest.hexdigest()


def stored(target: bpy.types.Object):
    """The ID property group of a bound target, or None."""
    return target.get(PROPERTY) if target.type == "MESH" else None


def current(target: bpy.types.Object):
    """The stored binding when it is of the current format version, else None."""
    data = stored(target)
    if data is None or data.get("version") != FORMAT_VERSION:
        return None
    return data


def weights_view(target) -> np.ndarray | None:
    """(V,N) float32 cage-major view of the stored weights (no copy), or None.

    Take a new view for each use: the ID property's memory may move (undo, file reload).
    """
    data = current(target)
    return None if data is None else view(data)


def arrays(data):
    """The group holding a stored binding's "weights" and "jacobians": the arrays datablock's,
    or the binding's own group (bindings saved before the arrays had a datablock)."""
    block = data.get(ARRAYS_POINTER)
    if block is not None:
        return block[ARRAYS]
    return data


def view(data) -> np.ndarray:
    """(V,N) float32 view of the weights of a stored binding of the current format version."""
    n, v = data["shape"]
    return np.frombuffer(memoryview(arrays(data)["weights"]), dtype=np.float32).reshape(v, n)


def jacobian_count(data) -> int:
    """The number of float32 values in the binding's cached Jacobians (0 without them)."""
    held = arrays(data)
    return len(held["jacobians"]) if "jacobians" in held else 0


def jacobians_view(target) -> np.ndarray | None:
    """(N,V,3) float32 view of the gradients cached at bind ("Cache Jacobians"; zero rows for
    vertices on the cage surface), or None when the binding has none.  A new view for each use."""
    data = current(target)
    if data is None or "jacobians" not in arrays(data):
        return None
    n, v = data["shape"]
    return np.frombuffer(memoryview(arrays(data)["jacobians"]),
                         dtype=np.float32).reshape(n, v, 3)


def _rows(data, key: str, dtype) -> np.ndarray:
    return np.frombuffer(memoryview(data[key]), dtype=dtype).reshape(-1, 3).copy()


def rest_cage_vertices(target, data=None) -> np.ndarray | None:
    """(V,3) float64: the cage's vertices at bind time in the cage object's local space, or None
    (of the target's first binding, or of the binding group data: a stacked cage's)."""
    data = current(target) if data is None else data
    return None if data is None else _rows(data, "rest_cage", np.float64)


def rest_cage_in_target(target) -> np.ndarray | None:
    """(V,3) float64: the cage's vertices at bind time in the target's object space (those the
    weights were computed from), or None."""
    data = current(target)
    return None if data is None else _rows(data, "rest_cage_in_target", np.float64)


def bound_positions(target) -> np.ndarray | None:
    """(N,3) float64: the target's mesh as it reached the modifier at bind (target local), or
    None (not bound, or bound before they were stored: binding.bound_positions_target_local)."""
    data = current(target)
    if data is None or "bound_positions" not in data:
        return None
    return _rows(data, "bound_positions", np.float32).astype(np.float64)


def cage_triangles(target, data=None) -> np.ndarray | None:
    """(F,3) int32: the bound cage's triangles (indices into the cage's vertices), or None (of
    the target's first binding, or of the binding group data)."""
    data = current(target) if data is None else data
    return None if data is None else _rows(data, "triangles", np.int32)


def cage_to_target(target) -> np.ndarray | None:
    """(4,4) float64: the cage-to-target object matrix at bind time, or None."""
    data = current(target)
    if data is None:
        return None
    return np.frombuffer(memoryview(data["cage_to_target"]), dtype=np.float64).reshape(4, 4).copy()


def write(target, record: dict, key: str = PROPERTY) -> None:
    """Store a binding record (arrays and numbers, see the module docstring) on the target, as
    its first binding or (key) a further layer's (layers.py); its "weights" and "jacobians" go
    to a new arrays datablock (a duplicate may share the old one)."""
    record = dict(record)
    large = {name: record.pop(name) for name in LARGE if name in record}
    block = bpy.data.texts.new(f".mvc_cage arrays {target.name}")
    block[ARRAYS] = large
    previous = _arrays_block(target, key)
    target[key] = {"version": FORMAT_VERSION, **record, ARRAYS_POINTER: block}
    _remove_if_unused(previous)


def remove(target, key: str = PROPERTY) -> bool:
    """Delete a stored binding (and its arrays datablock once no binding uses it); True when
    there was one."""
    if target.type != "MESH" or target.get(key) is None:
        return False
    previous = _arrays_block(target, key)
    del target[key]
    _remove_if_unused(previous)
    return True


def _arrays_block(target, key: str = PROPERTY):
    data = target.get(key) if target.type == "MESH" else None
    return None if data is None else data.get(ARRAYS_POINTER)


def _remove_if_unused(block) -> None:
    """Remove an arrays datablock no binding refers to any more (a duplicate's still does).

    Its user count cannot tell: Blender gives every Text an extra user of its own (so that a
    text is kept without an editor showing it), so it has one user with no binding left.  The
    objects referring to it are counted instead."""
    if block is not None and block.library is None and not bpy.data.user_map(
            subset=[block]).get(block):
        bpy.data.texts.remove(block)


def remove_orphan_arrays() -> int:
    """Remove the arrays datablocks no object refers to (their bound object was deleted, or a
    file saved before their removal on unbind); returns how many.  Run on save and load."""
    blocks = [text for text in bpy.data.texts
              if text.library is None and text.get(ARRAYS) is not None]
    if not blocks:
        return 0
    used = bpy.data.user_map(subset=blocks)
    orphans = [block for block in blocks if not used.get(block)]
    for block in orphans:
        bpy.data.texts.remove(block)
    return len(orphans)
