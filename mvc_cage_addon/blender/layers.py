# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Stacked cages: a target's MVC Cage modifiers, each with a binding of its own (a layer).

As with Blender's Mesh Deform, each MVC Cage modifier deforms the mesh as it reaches it in the
stack: a second cage is bound to the output of the first.  Each layer has its own cage, stored
binding, carrier (the offsets its node group samples), strength, mask and Viewport/Render
toggles (the modifier's own inputs and toggles).

Where a layer's binding is kept:

- the target's first binding, the one a file saved before stacked cages holds, is the group
  storage.PROPERTY ("mvc_cage_binding"), with its settings and carrier in target.mvc_cage.  It
  belongs to the modifier whose persistent_uid it records as "modifier_uid" (files saved before
  record none: it belongs to the first MVC Cage modifier);
- every further binding is the group "mvc_cage_binding.<persistent_uid>" of its modifier, with
  its carrier in the group ("carrier") and its settings on the modifier.

A modifier copied within the stack (Duplicate, Copy Modifier) gets a new persistent_uid, so it
has no binding: it passes the mesh through with "bind it" until it is bound (never a second,
silent application of the same offsets).  Duplicating the object keeps the uids: the copy's
layers are the original's.
"""

from __future__ import annotations

from dataclasses import dataclass

from . import compat, nodes
from .storage import PROPERTY

EXTRA_PREFIX = PROPERTY + "."
MODIFIER_UID = "modifier_uid"
CARRIER = "carrier"


@dataclass
class Layer:
    """One MVC Cage modifier of a target and the binding stored for it (data None: unbound),
    or a stored binding whose modifier is gone (modifier None)."""

    target: object
    key: str
    modifier: object | None

    @property
    def primary(self) -> bool:
        """The target's first binding (storage.PROPERTY, settings in target.mvc_cage)."""
        return self.key == PROPERTY

    @property
    def data(self):
        return self.target.get(self.key)

    @property
    def state_key(self):
        """The key of its session state (state.targets)."""
        uid = self.target.session_uid
        return uid if self.primary else (uid, self.key)

    @property
    def label(self) -> str:
        """How messages name it: the target, and the modifier for a further layer."""
        if self.primary or self.modifier is None:
            return self.target.name
        return f"{self.target.name}' modifier '{self.modifier.name}"

    def carrier(self):
        if self.primary:
            return self.target.mvc_cage.carrier
        data = self.data
        return data.get(CARRIER) if data is not None else None

    def set_carrier(self, carrier) -> None:
        if self.primary:
            self.target.mvc_cage.carrier = carrier
        elif self.data is not None:
            if carrier is None:
                if CARRIER in self.data:
                    del self.data[CARRIER]
            else:
                self.data[CARRIER] = carrier


def extra_key(modifier) -> str:
    return f"{EXTRA_PREFIX}{modifier.persistent_uid}"


def primary_owner(target, modifiers=None):
    """The modifier the first binding (storage.PROPERTY) belongs to, or None."""
    data = target.get(PROPERTY)
    if data is None:
        return None
    modifiers = nodes.find_modifiers(target) if modifiers is None else modifiers
    uid = data.get(MODIFIER_UID)
    if uid is None:  # saved before stacked cages: the first MVC Cage modifier's
        return modifiers[0] if modifiers else None
    return next((m for m in modifiers if m.persistent_uid == uid), None)


def of(target) -> list[Layer]:
    """The target's layers: its first binding, then each other MVC Cage modifier in stack
    order (bound or not), then stored bindings whose modifier is gone."""
    if target is None or target.type != "MESH":
        return []
    modifiers = nodes.find_modifiers(target)
    layers = []
    owner = primary_owner(target, modifiers)
    if target.get(PROPERTY) is not None:
        layers.append(Layer(target, PROPERTY, owner))
    keys = set()
    for modifier in modifiers:
        if modifier != owner:
            layers.append(Layer(target, extra_key(modifier), modifier))
            keys.add(extra_key(modifier))
    for key in target.keys():
        if key.startswith(EXTRA_PREFIX) and key not in keys:
            layers.append(Layer(target, key, None))
    return layers


def bound(target) -> list[Layer]:
    """The layers with a stored binding, in stack order (those whose modifier is gone last)."""
    found = [layer for layer in of(target) if layer.data is not None]
    order = {m.name: i for i, m in enumerate(target.modifiers)} if found else {}
    return sorted(found, key=lambda layer: order.get(layer.modifier.name, len(order))
                  if layer.modifier is not None else len(order) + 1)


def of_modifier(target, modifier) -> Layer:
    """The layer of one of the target's MVC Cage modifiers."""
    if target.get(PROPERTY) is None or primary_owner(target) == modifier:
        # The first binding of a target goes to PROPERTY (what earlier versions read).
        if target.get(PROPERTY) is None and any(
                layer.data is not None and layer.modifier == modifier for layer in of(target)):
            return Layer(target, extra_key(modifier), modifier)
        return Layer(target, PROPERTY, modifier)
    return Layer(target, extra_key(modifier), modifier)


def has_binding(target) -> bool:
    return target.type == "MESH" and any(
        key == PROPERTY or key.startswith(EXTRA_PREFIX) for key in target.keys())


def mask_name(layer) -> str:
    """The vertex group the layer's modifier is masked by ("" for none), as its node group
    reads it (the first binding's is the panel's Vertex Group, copied into its modifier)."""
    modifier = layer.modifier
    return compat.modifier_input_attribute(
        modifier, nodes.socket_identifier("Mask", modifier.node_group))


def overlap_warnings(target, layer) -> list[str]:
    """A binding with no mask stacked with another one: the two deformations add up over the
    mesh, as with Mesh Deform, so a motion common to the cages (a rig's root) or the target's
    own motion is counted once per cage.  One line, or none."""
    if layer.modifier is None or layer.modifier.node_group is None or mask_name(layer):
        return []
    others = [other for other in bound(target)
              if other.key != layer.key and other.modifier is not None]
    if not others:
        return []
    names = ", ".join(f"'{other.modifier.name}'" for other in others)
    return [f"no mask, stacked with {names}: the deformations add up, so motion shared by the "
            "cages, or of the target object, counts once per cage; give each cage a mask (a "
            "vertex group)"]
