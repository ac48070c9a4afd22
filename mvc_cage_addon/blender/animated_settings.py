# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Keyed and driven panel settings of a bound mesh reach its MVC Cage modifier on every frame.

The panel's Strength and Viewport/Render toggles (target.mvc_cage) are copied into the modifier
of the target's first binding by their update callbacks, which F-curves and drivers do not run.
So on every frame change the settings that the target's animation data animates are read from
the evaluated object (the depsgraph's own frame: a render's, not the viewport's) and written
into the modifier when they differ.  A driver may change a setting without a frame change (a
control bone moved): targets with driven settings are synced on every depsgraph update too.
After a render wrote its frames' values, the viewport's next update writes its own back.

A stacked cage's settings are its modifier's own inputs and toggles (layers.py): keying those
needs nothing from here.  The invert toggle of the mask follows through live_update's mask
check.
"""

from . import compat, layers, nodes, registry, state
from .storage import PROPERTY

# The settings copied into the modifier, by their path in the target's animation data.
SETTINGS = ("strength", "show_viewport", "show_render")
PATHS = {f"mvc_cage.{name}": name for name in SETTINGS}


def settings_modifier(target):
    """The modifier target.mvc_cage's settings go to: its first binding's (or, unbound, its
    first MVC Cage modifier), None when there is none."""
    if target.get(PROPERTY) is not None:
        return layers.primary_owner(target)
    return nodes.find_modifier(target)


def write(modifier, settings, names=SETTINGS) -> bool:
    """Copy the named SETTINGS of `settings` (target.mvc_cage or its evaluated copy) into the
    modifier; True when anything changed.  Only those named: a toggle the add-on switches off
    for one evaluation (mesh_data.incoming_vertices, bakes) is not switched back."""
    changed = False
    for name in names:
        value = getattr(settings, name)
        if name == "strength":
            changed = nodes.set_strength(modifier, value) or changed
        elif getattr(modifier, name) != value:
            setattr(modifier, name, value)
            changed = True
    return changed


def animated(target) -> tuple[set[str], set[str]]:
    """(the SETTINGS the target's action or drivers animate, those driven).  (NLA strips are
    not read: a setting keyed only in a strip is not followed.)"""
    data = target.animation_data
    if data is None:
        return set(), set()
    driven = {PATHS[fcurve.data_path] for fcurve in data.drivers if fcurve.data_path in PATHS}
    keyed = {PATHS[fcurve.data_path] for fcurve in compat.animation_fcurves(data) or ()
             if fcurve.data_path in PATHS}
    return keyed | driven, driven


def _sync(target, depsgraph, names) -> None:
    modifier = settings_modifier(target)
    evaluated = target.evaluated_get(depsgraph)
    if modifier is None or not evaluated.is_evaluated:
        return
    if write(modifier, evaluated.mvc_cage, names):
        target.update_tag()


def on_frame_change(depsgraph) -> None:
    """Write the animated settings of every bound target at this depsgraph's frame (the driven
    ones are kept in state.animated, for the updates between frame changes)."""
    found = state.animated
    rendering = depsgraph.mode == "RENDER"
    found.driven.clear()
    for target in registry.targets():
        if target.animation_data is None or target.library is not None:
            continue
        names, driven = animated(target)
        if driven:
            found.driven[target.session_uid] = driven
        if names:
            _sync(target, depsgraph, names)
            found.rendered = found.rendered or rendering


def on_depsgraph_update(depsgraph) -> None:
    """Write the driven settings (and after a render all animated ones) of the viewport's
    targets; nothing to read when there are none."""
    found = state.animated
    if not (found.driven or found.rendered) or depsgraph.mode == "RENDER":
        return
    if found.rendered:
        found.rendered = False
        on_frame_change(depsgraph)
        return
    for target in registry.targets():
        names = found.driven.get(target.session_uid)
        if names:
            _sync(target, depsgraph, names)
