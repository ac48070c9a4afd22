# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Every difference between the Blender versions the add-on supports (4.2 LTS .. 5.2 LTS), in one
place: the rest of the add-on calls these functions and never tests `bpy.app.version` itself.

- Geometry Nodes modifier inputs: up to Blender 5.0 they are ID properties on the modifier
  (`modifier[identifier]`, `modifier[identifier + "_use_attribute"]`); from 5.2 a modifier holds
  no ID properties ("this type doesn't support IDProperties") and the inputs are RNA properties,
  `modifier.properties.inputs.<identifier>.value` / `.type` / `.attribute_name`.  Both store the
  same data in the .blend: a file saved by 5.2 opens in 5.0 with the values as ID properties, and
  5.2 converts the ID properties of older files when it reads them (5.1 still has them).
- Interpreter exit: the bpy 4.5 module never returns from its own `GlobalState` destructor at
  interpreter shutdown, so a script that ends normally hangs after its work is done; the bpy
  4.2 module crashes (SIGSEGV) in its shutdown once an add-on is registered, losing the exit
  code.  `exit_process` flushes and leaves with `os._exit` on the 4.x modules (4.3 and 4.4 not
  measured: treated the same).
- Animation: from 4.4 an action's F-curves live in the channel bag of the assigned slot
  (`animation_fcurves`).
- Files: Blender before 4.5 cannot read a .blend saved by 5.0 or later (`READS_BLEND_FILES_OF_5`).
- Optional parts of a build: Debian's Blender 4.3.2 has no Alembic exporter
  (`has_alembic_exporter`).
"""

import os
import sys

import bpy

VERSION: tuple[int, int, int] = tuple(bpy.app.version)
# True for the bpy module from PyPI, False inside a Blender binary (`bpy.app.module` is new in
# 4.4; before it, the module's binary path is empty).
IS_MODULE: bool = bool(getattr(bpy.app, "module", not bpy.app.binary_path))

# Blender 5.2 replaced the modifier's ID properties by `NodesModifier.properties`.
MODIFIER_INPUTS_ARE_RNA: bool = "properties" in bpy.types.NodesModifier.bl_rna.properties

# Blender 5.0 writes a new .blend file header, which Blender reads from 4.5 on: 4.2 says "not a
# blend file" (Blender's own limit: a file for 4.2 users must be saved by 4.5 or earlier).
READS_BLEND_FILES_OF_5: bool = VERSION >= (4, 5)

# The bpy module versions whose interpreter shutdown hangs (4.5) or crashes (4.2): README,
# "Supported versions".
UNSAFE_SHUTDOWN: bool = IS_MODULE and (4, 2) <= VERSION[:2] <= (4, 5)


def _rna_input(modifier, identifier: str):
    """The RNA item of one group input on a 5.2+ modifier (KeyError when the group lacks it)."""
    interface = modifier.properties
    item = getattr(interface.inputs, identifier, None) if interface is not None else None
    if item is None:
        raise KeyError(identifier)
    return item


def modifier_input(modifier, identifier: str):
    """The value of the group input `identifier` on a Geometry Nodes modifier (None when the
    modifier has no value for it, or for an empty object input)."""
    if MODIFIER_INPUTS_ARE_RNA:
        try:
            return _rna_input(modifier, identifier).value
        except KeyError:
            return None
    return modifier.get(identifier)


def set_modifier_input(modifier, identifier: str, value) -> bool:
    """Set the group input `identifier` on the modifier; True when it changed (writing an unchanged
    value would still re-evaluate the modifier)."""
    if MODIFIER_INPUTS_ARE_RNA:
        item = _rna_input(modifier, identifier)
        if item.value == value:
            return False
        item.value = value
        return True
    if modifier.get(identifier) == value:
        return False
    modifier[identifier] = value
    return True


def set_modifier_input_attribute(modifier, identifier: str, attribute: str) -> bool:
    """Make the group input read the point attribute (or vertex group) `attribute`, or its single
    value when `attribute` is empty; True when it changed."""
    if MODIFIER_INPUTS_ARE_RNA:
        item = _rna_input(modifier, identifier)
        kind = "ATTRIBUTE" if attribute else "VALUE"
        changed = False
        if item.type != kind:
            item.type = kind
            changed = True
        if item.attribute_name != attribute:
            item.attribute_name = attribute
            changed = True
        return changed
    changed = False
    for suffix, value in (("_use_attribute", bool(attribute)), ("_attribute_name", attribute)):
        if modifier.get(identifier + suffix) != value:
            modifier[identifier + suffix] = value
            changed = True
    return changed


def modifier_input_attribute(modifier, identifier: str) -> str:
    """The attribute the group input reads, or "" when it uses its single value."""
    if MODIFIER_INPUTS_ARE_RNA:
        try:
            item = _rna_input(modifier, identifier)
        except KeyError:
            return ""
        return item.attribute_name if item.type == "ATTRIBUTE" else ""
    if not modifier.get(identifier + "_use_attribute"):
        return ""
    return modifier.get(identifier + "_attribute_name", "")


def animation_fcurves(animation_data):
    """The F-curves of the action assigned to `animation_data` (None without one): the assigned
    slot's channel bag from Blender 4.4 (slotted actions; `Action.fcurves` is gone in 5.0), the
    action's own F-curves before."""
    if animation_data is None or animation_data.action is None:
        return None
    try:
        from bpy_extras.anim_utils import animdata_get_channelbag_for_assigned_slot
    except ImportError:  # Blender 4.2, 4.3
        return animation_data.action.fcurves
    bag = animdata_get_channelbag_for_assigned_slot(animation_data)
    return bag.fcurves if bag is not None else None


def has_alembic_exporter() -> bool:
    """Whether this Blender build has the Alembic exporter (a build may leave it out: Debian's
    Blender 4.3.2 has none)."""
    try:
        bpy.ops.wm.alembic_export.get_rna_type()
    except KeyError:
        return False
    return True


def exit_process(code: int) -> None:
    """End the process with `code`: flush the output, then `os._exit` where the bpy module's
    shutdown hangs or crashes, `sys.exit` elsewhere (Blender's own exit runs its clean-up)."""
    sys.stdout.flush()
    sys.stderr.flush()
    if UNSAFE_SHUTDOWN:
        os._exit(code)
    sys.exit(code)
