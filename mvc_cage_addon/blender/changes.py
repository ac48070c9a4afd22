# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""What a depsgraph update changed, from its ID updates alone (no mesh is read): whether objects
may have been added or relinked, and which bound targets may have to follow their cages.

The idle path rests on this: an update that moved nothing a binding follows reads no cage and
takes no fingerprint (live_update.update_all).
"""

import bpy

from . import layers, nodes, state


def structural(updates) -> bool:
    """Whether objects may have been added, deleted or relinked (a relations update)."""
    return any(isinstance(update.id, (bpy.types.Scene, bpy.types.Collection))
               for update in updates)


def touched(updates) -> set[int]:
    """session_uid of the original IDs the depsgraph re-evaluated (any reason: transform,
    geometry, modifiers, settings)."""
    return {update.id.original.session_uid for update in updates}


def may_have_moved(target, touched: set[int]) -> bool:
    """Whether target's deformation may differ from the one written, from the depsgraph's
    updates alone (no cage read): the target or one of its bound cages (object or mesh)
    re-evaluated, which covers what drives a cage (an armature, hooks, drivers, parents), or a
    binding not yet followed since the file was opened, or frozen (its state is checked on every
    update)."""
    if target.session_uid in touched:
        return True
    found = layers.of(target)
    if not found:
        return True
    for layer in found:
        if layer.data is None:
            continue  # an unbound modifier: passes the mesh through (copies touch the target)
        entry = state.targets.get(layer.state_key)
        if entry is None or entry.cage_moved is None or entry.status:
            return True
        cage = nodes.get_input(layer.modifier, "Cage") if layer.modifier is not None else None
        if cage is None or cage.session_uid in touched:
            return True
        if cage.data is not None and cage.data.session_uid in touched:
            return True
    return False
