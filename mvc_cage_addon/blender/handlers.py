# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The add-on's only application handlers, each running its steps in the order stated.

- depsgraph update and frame change: first the keyed and driven panel settings are copied into
  the modifiers (animated_settings), then the live cages are solved (rigidify), and their
  writes evaluated, then the bound targets follow their cages (live_update), so that targets
  show the cage solved in the same update;
- load: first the settings of older files are brought up to date (versioning), then the session
  state is dropped, then every binding of the file is checked and evaluated;
- undo and redo: the session state naming objects is dropped (the solvers stay);
- save: cages deleted since the last update are released, so the file does not keep them.
"""

import bpy
from bpy.app.handlers import persistent

from . import animated_settings, live_rigidify, live_update, state, versioning

# True while the evaluation of the live cages' own writes runs (a guard against this handler
# re-entering itself; False between updates, so nothing to drop on load or undo).
_solving_live = False


def _solve_live(depsgraph, updates=None) -> None:
    """Solve the live cages (those whose inputs are among the depsgraph's updates; all of them
    when None), so that the bound targets show the cage solved in the same update (no
    one-frame lag): after a depsgraph update the cage writes are evaluated before returning;
    after a frame change the targets read the poses written (state.live_pending) instead, as a
    depsgraph update nested in a frame change makes Blender (4.3, 5.0) crash at the next frame
    change when an object's visibility was keyed in the session (BKE_object_eval_eval_base_flags);
    Blender evaluates the writes in the frame change's second pass."""
    global _solving_live
    if _solving_live:
        return  # the evaluation of our own writes
    _solving_live = True
    try:
        if live_rigidify.update_live(depsgraph, updates) and updates is not None:
            depsgraph.update()
    finally:
        _solving_live = False


@persistent
def on_depsgraph_update(scene, depsgraph):
    animated_settings.on_depsgraph_update(depsgraph)
    _solve_live(depsgraph, depsgraph.updates)
    live_update.update_all(scene, depsgraph, depsgraph.updates)


@persistent
def on_frame_change(scene, depsgraph):
    animated_settings.on_frame_change(depsgraph)
    try:
        _solve_live(depsgraph)
        live_update.update_all(scene, depsgraph)
    finally:
        state.live_pending.clear()


@persistent
def on_load(_):
    versioning.update_settings()
    state.clear_on_load()
    live_update.after_load()


@persistent
def on_undo(_scene, _=None):
    # Undo restores ID data (including the stored binding) but not the session state.
    state.clear_on_undo()


@persistent
def on_save(_):
    live_update.before_save()


HANDLERS = (
    (bpy.app.handlers.depsgraph_update_post, on_depsgraph_update),
    (bpy.app.handlers.frame_change_post, on_frame_change),
    (bpy.app.handlers.load_post, on_load),
    (bpy.app.handlers.undo_post, on_undo),
    (bpy.app.handlers.redo_post, on_undo),
    (bpy.app.handlers.save_pre, on_save),
)


def register() -> None:
    for handlers, function in HANDLERS:
        if function not in handlers:
            handlers.append(function)


def unregister() -> None:
    for handlers, function in HANDLERS:
        if function in handlers:
            handlers.remove(function)
