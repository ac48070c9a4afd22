# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The registry of bound targets, so that an update costs per binding, not per scene object.

It holds every object with a stored binding or an MVC Cage modifier, and which target owns each
carrier (a duplicated target shares its original's carrier until it is given its own).  Rebuilt
from bpy.data on load, undo, redo and registration; between those, new objects (duplicates,
appended or linked ones, copied modifiers) arrive through the depsgraph's updates.
"""

import bpy

from . import nodes
from .storage import PROPERTY

# target.session_uid -> target
_targets: dict[int, bpy.types.Object] = {}
# carrier.session_uid -> session_uid of the target that owns it
_owners: dict[int, int] = {}
_built = False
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


def invalidate() -> None:
    """Forget everything (rebuilt on next use): a file was loaded, or undo restored ID data."""
    global _built
    _targets.clear()
    _owners.clear()
    _built = False


def rebuild() -> None:
    global _built
    _targets.clear()
    _owners.clear()
    found = [obj for obj in bpy.data.objects if _wanted(obj)]
    for obj in found:
        _targets[obj.session_uid] = obj
    # The carrier's named owner claims it first; duplicates saved unfixed get their own later.
    for obj in found:
        for carrier in _carriers(obj):
            if carrier.get(OWNER) == obj.name:
                _owners.setdefault(carrier.session_uid, obj.session_uid)
    _built = True


def add_from_updates(updates) -> None:
    """Register the bound objects among a depsgraph's updated IDs."""
    if not _built:
        rebuild()
        return
    for update in updates:
        id_ = update.id
        if isinstance(id_, bpy.types.Object):
            obj = id_.original
            if obj.session_uid not in _targets and _wanted(obj):
                _targets[obj.session_uid] = obj


def add(obj) -> None:
    if not _built:
        rebuild()
    _targets[obj.session_uid] = obj


def discard(obj) -> None:
    uid = obj.session_uid
    _targets.pop(uid, None)
    for carrier, owner in list(_owners.items()):
        if owner == uid:
            del _owners[carrier]


def targets() -> list:
    """The registered objects still alive (removed ones are dropped)."""
    if not _built:
        rebuild()
    alive = []
    for uid, obj in list(_targets.items()):
        try:
            valid = obj.session_uid == uid
        except ReferenceError:
            valid = False
        if valid:
            alive.append(obj)
        else:
            del _targets[uid]
    return alive


def owns(target, carrier) -> bool:
    """Whether target owns carrier; a carrier nobody owns (yet) is claimed by target."""
    uid = target.session_uid
    owner = _owners.get(carrier.session_uid)
    if owner is not None and owner != uid:
        other = _targets.get(owner)
        try:
            still_shared = other is not None and carrier in _carriers(other)
        except ReferenceError:
            still_shared = False
        if still_shared:
            return False
    _owners[carrier.session_uid] = uid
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
