# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The registry of bound targets, so that an update costs per binding, not per scene object.

It holds every object with a stored binding or an MVC Cage modifier, and which target owns each
carrier (a duplicated target shares its original's carrier until it is given its own).  Rebuilt
from bpy.data on load, undo, redo and registration; between those, new objects (duplicates,
appended or linked ones, copied modifiers) arrive through the depsgraph's updates.  The lists
are session state (state.registered), dropped by state.clear_on_load and clear_on_undo.
"""

import bpy

from . import nodes, state
from .storage import PROPERTY

# The carrier's custom property naming its owner, to find it again after reopening a file.
OWNER = "mvc_cage_owner"


def _wanted(obj) -> bool:
    return obj.type == "MESH" and (any(key.startswith(PROPERTY) for key in obj.keys())
                                   or nodes.find_modifier(obj) is not None)


def _carriers(obj) -> list:
    """The carriers obj's bindings use (its first binding's, then its further layers')."""
    found = [obj.mvc_cage.carrier]
    for key in obj.keys():
        if key.startswith(PROPERTY + "."):
            group = obj.get(key)
            found.append(group.get("carrier") if hasattr(group, "get") else None)
    return [carrier for carrier in found if carrier is not None]


def rebuild() -> None:
    """Find the bound objects and the carriers' owners in bpy.data."""
    registered = state.registered
    registered.objects.clear()
    registered.carrier_owners.clear()
    found = [obj for obj in bpy.data.objects if _wanted(obj)]
    for obj in found:
        registered.objects[obj.session_uid] = obj
    # The carrier's named owner claims it first; duplicates saved unfixed get their own later.
    for obj in found:
        for carrier in _carriers(obj):
            if carrier.get(OWNER) == obj.name:
                registered.carrier_owners.setdefault(carrier.session_uid, obj.session_uid)
    registered.built = True


def _registered() -> state.Registered:
    """The lists, built first when they are not."""
    if not state.registered.built:
        rebuild()
    return state.registered


def add_from_updates(updates) -> None:
    """Register the bound objects among a depsgraph's updated IDs."""
    if not state.registered.built:
        rebuild()
        return
    objects = state.registered.objects
    for update in updates:
        id_ = update.id
        if isinstance(id_, bpy.types.Object):
            obj = id_.original
            if obj.session_uid not in objects and _wanted(obj):
                objects[obj.session_uid] = obj


def add(obj) -> None:
    _registered().objects[obj.session_uid] = obj


def discard(obj) -> None:
    uid = obj.session_uid
    registered = state.registered
    registered.objects.pop(uid, None)
    for carrier, owner in list(registered.carrier_owners.items()):
        if owner == uid:
            del registered.carrier_owners[carrier]


def targets() -> list:
    """The registered objects still alive (removed ones are dropped)."""
    objects = _registered().objects
    alive = []
    for uid, obj in list(objects.items()):
        try:
            valid = obj.session_uid == uid
        except ReferenceError:
            valid = False
        if valid:
            alive.append(obj)
        else:
            del objects[uid]
    return alive


def owns(target, carrier) -> bool:
    """Whether target owns carrier; a carrier nobody owns (yet) is claimed by target."""
    uid = target.session_uid
    registered = state.registered
    owner = registered.carrier_owners.get(carrier.session_uid)
    if owner is not None and owner != uid:
        other = registered.objects.get(owner)
        try:
            still_shared = other is not None and carrier in _carriers(other)
        except ReferenceError:
            still_shared = False
        if still_shared:
            return False
    registered.carrier_owners[carrier.session_uid] = uid
    if carrier.get(OWNER) != target.name:
        carrier[OWNER] = target.name
    return True


def sharing(target, carrier) -> list:
    """The other registered objects whose binding or modifier uses carrier."""
    others = []
    for obj in targets():
        if obj == target:
            continue
        if carrier in _carriers(obj) or any(nodes.get_input(modifier, "Positions") == carrier
                                            for modifier in nodes.find_modifiers(obj)):
            others.append(obj)
    return others
