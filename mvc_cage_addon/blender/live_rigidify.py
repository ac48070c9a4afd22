# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Live rigidify: re-solve the live cages whose handles, pins or settings changed, on depsgraph
updates and frame changes (handlers.py)."""

from __future__ import annotations

import bpy
import numpy as np

from ..core.rigidify import (
    RigidifyError,
)
from . import state
from .binding import (
    followed_cage_local,
)
from .cage_pose import pinned_vertices
from .handles import handles
from .rigidify import rigidify

# The render flags kept for api.render_flags (scripts/bake.py empties them before each export).
RENDER_FLAGS_KEPT = 100_000


def live_cages() -> list:
    """The cages with Live on (local ones: linked data is not written), from the set kept in
    state.live_cages (found in bpy.data only when it is not known: after loading or undo)."""
    if state.live_cages is None:
        state.live_cages = {obj.session_uid: obj for obj in bpy.data.objects
                            if obj.type == "MESH" and obj.mvc_rigidify.live}
    found = []
    for uid, obj in list(state.live_cages.items()):
        try:
            live = obj.mvc_rigidify.live
        except ReferenceError:  # deleted
            live = False
        if not live:
            del state.live_cages[uid]
        elif obj.library is None:
            found.append(obj)
    return found


def add_live_cages(updates) -> None:
    """New objects among a depsgraph's updates (duplicates, appended) with Live on."""
    if state.live_cages is None:
        return  # all are found on next use
    for update in updates:
        obj = update.id.original
        if (isinstance(obj, bpy.types.Object) and obj.session_uid not in state.live_cages
                and obj.type == "MESH" and obj.mvc_rigidify.live):
            state.live_cages[obj.session_uid] = obj


def _live_settings(cage, handle_objects) -> tuple:
    """The solver's and the handles' settings (no depsgraph update tells when they change)."""
    settings = cage.mvc_rigidify
    return ((settings.smoothness, settings.rigidity, settings.iterations, settings.use_selection,
             settings.sample_count, settings.margin, settings.seed),
            tuple((handle.name, handle.mvc_handle.cage == cage, handle.mvc_handle.use_point,
                   handle.mvc_handle.use_frame, handle.mvc_handle.weight)
                  for handle in handle_objects))


def _live_constraints(cage, depsgraph) -> state.LiveSolve:
    """What a live solve depends on: the handles' matrices and settings, the pins' positions and
    the solver settings."""
    settings = cage.mvc_rigidify
    handle_objects = handles(cage)
    parts = [repr((settings.smoothness, settings.rigidity, settings.iterations,
                   settings.use_selection, settings.sample_count, settings.margin,
                   settings.seed)).encode(),
             np.array(cage.evaluated_get(depsgraph).matrix_world).tobytes()]
    for handle in handle_objects:
        h = handle.mvc_handle
        parts.append(np.array(handle.evaluated_get(depsgraph).matrix_world).tobytes())
        parts.append(repr((handle.name, h.use_point, h.use_frame, h.weight)).encode())
    pins = pinned_vertices(cage, settings.use_selection)
    parts.append(pins.tobytes())
    parts.append(followed_cage_local(cage, depsgraph)[pins].tobytes())
    return state.LiveSolve(b"".join(parts), frozenset(h.session_uid for h in handle_objects),
                           _live_settings(cage, handle_objects))


def _live_may_have_changed(cage, last, updates) -> bool:
    """From the depsgraph's updates and the settings alone (no cage read): whether the cage, a
    handle of it (or a new one) was re-evaluated, or a setting changed since the last solve.
    updates None: anything may have changed (a frame change)."""
    if updates is None or last is None:
        return True
    try:
        handle_objects = [obj for obj in (bpy.data.objects.get(name) for name, *_ in
                                          last.settings[1]) if obj is not None]
        if last.settings != _live_settings(cage, handle_objects):
            return True
    except ReferenceError:
        return True
    watched = last.handles | {cage.session_uid, cage.data.session_uid}
    for update in updates:
        obj = update.id.original
        if obj.session_uid in watched:
            return True
        if (isinstance(obj, bpy.types.Object) and obj.type == "EMPTY"
                and obj.mvc_handle.cage == cage):
            return True  # a new handle
    return False


def _frame(scene) -> float:
    return scene.frame_current + scene.frame_subframe


def handles_not_evaluated(cage, depsgraph) -> list:
    """The cage's handles that this depsgraph does not evaluate.  A render's depsgraph (Render
    Animation, the Alembic exporter's) holds only the objects enabled in renders and what they
    depend on: for a handle disabled in renders, evaluated_get returns the original object,
    whose matrix is the viewport's (the last frame the viewport evaluated), not this frame's."""
    return [handle for handle in handles(cage)
            if not handle.evaluated_get(depsgraph).is_evaluated]


def flag_render(depsgraph, cage, hidden: list, solved_at: float | None) -> str:
    """The console line for a render frame whose live cage is not re-solved because some of its
    handles are not in the render's depsgraph (solved_at: the viewport frame whose pose it
    keeps); recorded in state.render_flags.  Returns it."""
    frame = _frame(depsgraph.scene)
    pose = (f"the viewport's pose of frame {solved_at:g}" if solved_at is not None
            else "its last solved pose")
    names = ", ".join(f"'{handle.name}'" for handle in hidden)
    handle_is = "handle " + names + " is" if len(hidden) == 1 else "handles " + names + " are"
    line = (f"MVC rigidify: render frame {frame:g}, live cage '{cage.name}': not re-solved, its "
            f"{handle_is} not in the render (disabled in renders, or in a collection that is), "
            f"so it renders with {pose}: enable the handles in renders (an Empty renders "
            f"nothing), or key the cage (Key Result, or scripts/rigidify.py --frames) before "
            f"rendering")
    state.render_flags.append((frame, cage.name, line))
    del state.render_flags[:-RENDER_FLAGS_KEPT]  # a long session's renders: the latest only
    print(line, flush=True)
    return line


def _flag_viewport(cage, hidden: list) -> None:
    """The cage's message, and a console line when it changes, for a viewport update that does
    not solve the cage because some of its handles are not in the viewport's evaluation."""
    names = ", ".join(f"'{handle.name}'" for handle in hidden)
    handle_is = "handle " + names + " is" if len(hidden) == 1 else "handles " + names + " are"
    message = (f"live: not re-solved, its {handle_is} not in the viewport (disabled in "
               f"viewports, or in a collection that is or is excluded): enable it, or switch "
               f"Live off")
    if cage.mvc_rigidify.message != message:
        cage.mvc_rigidify.message = message
        print(f"MVC rigidify: '{cage.name}': {message}", flush=True)


def update_live(depsgraph, updates=None) -> list:
    """Re-solve every live cage whose handles or pins changed; returns the cages written.

    updates: the depsgraph's ID updates, so that a cage none of whose inputs was re-evaluated
    is not read; None: every live cage is checked (a frame change), and the poses written are
    kept in state.live_pending for the targets of this frame change.  A solve leaves the pins
    where they are, so the update its own write causes finds the same state and stops there.
    Errors freeze the cage and are shown as its message.

    In a render's depsgraph (its frame change runs these handlers with the render frame
    evaluated) the handles are read there, so each frame is solved for itself; a cage the
    render does not evaluate is left alone, and one with a handle outside the render is not
    solved and is named in a console line (flag_render) on each frame change.  Likewise in the
    viewport, a handle outside its evaluation (disabled in viewports) stops the cage's solves,
    said in its message (_flag_viewport).
    """
    rendering = depsgraph.mode == "RENDER"
    if updates is not None:
        updates = list(updates)
        add_live_cages(updates)
    written = []
    for cage in live_cages():
        if cage.mode == "EDIT":
            continue  # the edit mesh is written by the operator, not on every update
        if rendering:
            if not cage.evaluated_get(depsgraph).is_evaluated:
                continue  # nothing in this render reads the cage
            hidden = handles_not_evaluated(cage, depsgraph)
            if hidden:  # their matrices here are the viewport's: a solve would be wrong
                solved_at = state.live_frame.get(cage.session_uid)
                if updates is None and (solved_at is None
                                        or abs(solved_at - _frame(depsgraph.scene)) > 1e-6):
                    flag_render(depsgraph, cage, hidden, solved_at)
                continue  # (the viewport's pose of this very frame is right: a still)
        else:
            state.live_frame[cage.session_uid] = _frame(depsgraph.scene)
        last = state.live_solved.get(cage.session_uid)
        if not _live_may_have_changed(cage, last, updates):
            continue
        if not rendering:
            hidden = handles_not_evaluated(cage, depsgraph)
            if hidden:  # their matrices are of the last time they were evaluated
                _flag_viewport(cage, hidden)
                continue
        try:
            constraints = _live_constraints(cage, depsgraph)
        except ReferenceError:
            continue
        state.live_solved[cage.session_uid] = constraints
        if last is not None and last.constraints == constraints.constraints:
            continue
        try:
            result = rigidify(cage, depsgraph=depsgraph)
        except RigidifyError as error:
            cage.mvc_rigidify.message = f"live: {error}"
            print(f"MVC rigidify: live, '{cage.name}': {error}", flush=True)
            continue
        if updates is None:  # a frame change: the targets follow the written pose itself
            state.live_pending[cage.session_uid] = np.asarray(result["vertices"], np.float64)
        written.append(cage)
    return written
