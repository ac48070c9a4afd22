# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The add-on's runtime state for the session: what is not saved in the .blend.

Everything here is rebuilt on demand: `clear_on_load()` drops it all when a file is opened (or
the add-on is disabled), `clear_on_undo()` drops what names objects (undo and redo restore ID
data, so an entry may describe other data) and keeps the solvers, which are keyed by the rest
cage's content.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np


@dataclass
class TargetState:
    """The live update's state of one bound target (state.targets[target.session_uid])."""

    # (V,3) float32 cage displacement (cage now - cage at rest, target space) last written
    cage_moved: np.ndarray | None = None
    # (N,3) float32 offsets lambda(rest) @ cage_moved last written into the carrier
    offsets: np.ndarray | None = None
    # incremental updates since the last full one (they accumulate float32 round-off)
    increments: int = 0
    # why the target is frozen at its last good shape ("" when it follows its cage)
    status: str = ""
    # warnings that do not freeze it, by kind ("mask", "edited", "source", "distortion")
    notes: dict[str, str] = field(default_factory=dict)
    # the last line printed about it (one console line per change of state)
    printed: str = ""
    # the add-on wrote attributes on the target's mesh (distortion maps) outside an update: the
    # next update's geometry change of that mesh is this write, not an edit, and needs no
    # fingerprint of its vertices (cleared at the end of every update)
    own_mesh_write: bool = False


@dataclass
class DistortionState:
    """The distortion maps last written on one target (state.distortion[target.session_uid])."""

    # (V,3) cage (target space) of the last stretch and volume written; None: write them next
    pose: np.ndarray | None = None
    # (V,3) cage of the last mvc_hessian written, or None
    hessian: np.ndarray | None = None


@dataclass
class LiveSolve:
    """What the last live solve of a cage was for (state.live_solved[cage.session_uid])."""

    # the handles' matrices and settings, the pins' positions and the solver settings, as bytes
    constraints: bytes
    # session_uid of the cage's handles then
    handles: frozenset[int]
    # the solver and handle settings then (they change without a depsgraph update)
    settings: tuple


@dataclass
class JobProgress:
    """A job operator (Bind, Fit Frames) running on an object, for its panel."""

    label: str  # the operator's label
    percent: int = 0


@dataclass
class Registered:
    """The registry's lists (registry.py): the objects with a binding or an MVC Cage modifier,
    and the target that owns each carrier."""

    # target.session_uid -> target
    objects: dict[int, object] = field(default_factory=dict)
    # carrier.session_uid -> session_uid of the target that owns it
    carrier_owners: dict[int, int] = field(default_factory=dict)
    # False: rebuilt from bpy.data on next use
    built: bool = False


@dataclass
class AnimatedSettings:
    """What animated_settings.py found on the last frame change."""

    # target.session_uid -> the panel settings its drivers animate (synced on every update)
    driven: dict[int, set[str]] = field(default_factory=dict)
    # the last sync wrote a render's values into the modifiers: the viewport's next update
    # writes its own back
    rendered: bool = False


# the bound objects and carriers' owners of the open file (registry.py)
registered = Registered()
# the animated panel settings (animated_settings.py)
animated = AnimatedSettings()
# (node group name, its "version") -> {input name: socket identifier} (nodes.socket_identifier):
# a group of that name may be another one after undo or load
socket_identifiers: dict[tuple[str, int], dict[str, str]] = {}
# target.session_uid -> its live-update state
targets: dict[int, TargetState] = {}
# target.session_uid -> its distortion maps' state
distortion: dict[int, DistortionState] = {}
# The rigidify solvers, by the content of the rest cage and the solver settings (the oldest is
# dropped first): they survive undo, as their key does not name objects.
solvers: OrderedDict = OrderedDict()
# cage.session_uid -> what its last live solve was for
live_solved: dict[int, LiveSolve] = {}
# cage.session_uid -> the frame (with subframe) the viewport last checked its live pose at: a
# render of that frame shows it right even when the render cannot re-solve it
live_frame: dict[int, float] = {}
# cage.session_uid -> (V,3) float64 cage-local positions a live solve wrote during this frame
# change, not evaluated yet: the targets follow them (mesh_data.read_cage) within the same
# frame change; emptied when the handler ends
live_pending: dict = {}
# (frame, cage name, console line) for each render frame a live cage was not re-solved in
# (live_rigidify.flag_render), in order; scripts/bake.py empties it and reads it
render_flags: list = []
# cage.session_uid -> the cages with Live on (None: not known, found in bpy.data on next use);
# kept by the Live setting's update and the depsgraph's new objects, so that an update does not
# scan every object of the file
live_cages: dict | None = None
# obj.session_uid -> the job running on it (the panels show its progress)
jobs: dict[int, JobProgress] = {}
# (obj.session_uid, operator label) -> the one line of that job's last failure on it, shown by
# the panels until the job runs again (a report in the status bar is gone in seconds)
job_errors: dict[tuple[int, str], str] = {}


def clear_on_undo() -> None:
    """Drop the state that names objects: undo or redo restored ID data."""
    global live_cages, registered, animated
    live_cages = None
    registered = Registered()
    animated = AnimatedSettings()
    socket_identifiers.clear()
    targets.clear()
    distortion.clear()
    live_solved.clear()
    live_frame.clear()
    live_pending.clear()
    render_flags.clear()
    job_errors.clear()


def clear_on_load() -> None:
    """Drop every session state: a file was opened, or the add-on is being disabled."""
    clear_on_undo()
    solvers.clear()
