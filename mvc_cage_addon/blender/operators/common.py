# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""What the operators and panels share: which object is active, and one-line reports."""

import traceback

import bpy

from .. import binding, layers, nodes


def active_mesh(context) -> bool:
    return context.active_object is not None and context.active_object.type == "MESH"


def active_cage(context):
    """The active object's cage for rigidify (itself, or the cage it is bound to), or None."""
    return binding.cage_of(context.active_object)


def targets_of_active(context) -> list:
    """The meshes bound to the active object as their cage (none when it is no cage)."""
    obj = context.active_object
    if obj is None or obj.type != "MESH":
        return []
    return binding.bound_targets(obj)


def active_bound_mesh(context) -> bool:
    obj = context.active_object
    return obj is not None and obj.type == "MESH" and binding.bound_cage(obj) is not None


def active_layer(target):
    """The binding the panel works on (layers.Layer): the active MVC Cage modifier's when the
    target's active modifier is one, else the first binding's (or the first MVC Cage
    modifier's), or None for a target without an MVC Cage modifier or binding."""
    found = layers.of(target)
    active = target.modifiers.active
    if active is not None and active.type == "NODES" and nodes.is_ours(active.node_group):
        layer = next((each for each in found if each.modifier == active), None)
        if layer is not None:
            return layer
    return next((each for each in found if each.primary), found[0] if found else None)


def one_line(text: str) -> str:
    """A message of several lines as one report line (parts joined by "; ")."""
    return "; ".join(line.strip() for line in str(text).strip().splitlines() if line.strip())


def refuse(operator, line: str) -> set:
    """Report line as the operator's error; the result set of a refused operator."""
    # Headless, Blender prints reports itself ("Info: ...", "Error: ..."): once is enough.
    operator.report({"ERROR"}, line)
    return {"CANCELLED"}


def failure_line(what: str, error: BaseException, suffix: str = "") -> str:
    """An unexpected error (a bug) as one report line, never a traceback (printed with
    --debug-python)."""
    if bpy.app.debug_python:
        traceback.print_exception(error)
    return f"{what} failed: {type(error).__name__}: {error}{suffix}"


def failed(operator, what: str, error: BaseException) -> set:
    """Refuse with the one line of an unexpected error (its lines joined by spaces)."""
    return refuse(operator, " ".join(failure_line(what, error).split()))
