# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Fit to shape on Blender objects: pose the cage of a bound mesh so that the mesh matches a
shape key, positions or another mesh; and over a frame range of a mesh sequence (a job)."""

from __future__ import annotations

import bpy
import numpy as np

from ..core.rigidify import (
    RigidifyError,
    fit_cage_result,
)
from . import storage
from .binding import (
    bound_cage,
    bound_positions_target_local,
    deformed_positions_target_local,
    incoming_positions_target_local,
    shown_positions_target_local,
    stacked_below,
    stacked_offsets_target_local,
    stacked_shown_positions_target_local,
    target_local_to_cage_local,
)
from .cage_pose import (
    check_keyable,
    check_writable,
    key_cage,
    refresh_distortion_maps,
    write_cage,
)
from .mesh_data import evaluated_positions_local
from .solvers import get_solver


def _shape_key(target, name: str):
    keys = target.data.shape_keys
    block = keys.key_blocks.get(name) if keys is not None else None
    if block is None:
        raise RigidifyError(f"'{target.name}' has no shape key '{name}'")
    return block


def shape_key_positions(target, name: str) -> np.ndarray:
    """(N,3) float64 positions a shape key of the target holds (target local)."""
    block = _shape_key(target, name)
    buffer = np.empty(len(block.data) * 3, dtype=np.float32)
    block.data.foreach_get("co", buffer)
    return buffer.reshape(-1, 3).astype(np.float64)


def _showing(target, block) -> bool:
    """Whether a relative shape key (not the reference) adds to the mesh now."""
    keys = target.data.shape_keys
    return (keys.use_relative and block != keys.reference_key and not block.mute
            and block.value != 0.0 and not target.show_only_shape_key)


def fit_to_shape(target, *, shape_key: str | None = None, positions=None, source=None,
                 smoothness: float = 0.0, write: bool = True, keyframe: bool = False) -> dict:
    """The cage pose whose deformation of a bound target makes the mesh show a shape (see
    api.fit_cage); written into the cage (and keyed at the current frame with keyframe).

    The mesh shows incoming + lambda @ (cage - rest): the incoming mesh (shape keys and
    modifiers above MVC Cage) now, not the bound positions.  So the fit's targets are the
    shape minus that difference (incoming - bound), and the misfit is measured on the mesh as
    the modifier leaves it after the write (predicted the same way with write=False).  A
    shape key fitted while it shows would show twice: its value is set to 0 (said in the
    message).  A source mesh object is read evaluated (its modifiers and shape keys).
    Raises RigidifyError; the cage is unchanged then.
    """
    if storage.current(target) is None:
        raise RigidifyError(f"'{target.name}' is not bound (in the current format): bind it")
    cage = bound_cage(target)
    if cage is None:
        raise RigidifyError(f"the cage of '{target.name}' was deleted")
    if write:
        check_writable(cage)
    given = [x is not None for x in (shape_key, positions, source)]
    if sum(given) != 1:
        raise RigidifyError("give one of shape_key, positions or source")
    weights = storage.weights_view(target).T  # (N,V) float32 view
    n_bound = weights.shape[0]
    notes = []
    hidden_key = None
    if shape_key is not None:
        wanted = shape_key_positions(target, shape_key)
        block = _shape_key(target, shape_key)
        if _showing(target, block):
            hidden_key = (block, block.value)
    elif source is not None:
        if source.type != "MESH":
            raise RigidifyError(f"'{source.name}' is not a mesh")
        wanted = evaluated_positions_local(source)
    else:
        wanted = np.asarray(positions, dtype=np.float64)
    if wanted.ndim != 2 or wanted.shape[1] != 3:
        raise RigidifyError(f"the shape is {_shape_text(wanted.shape)}, the binding needs "
                            f"({n_bound}, 3): one x, y, z row per vertex")
    if len(wanted) != n_bound:
        raise RigidifyError(f"the shape has {len(wanted)} vertices, the binding {n_bound}")
    if write:
        check_keyable(cage, keyframe)
    if hidden_key is not None:
        hidden_key[0].value = 0.0  # read the incoming mesh without it (restored below)
    stacked = stacked_below(target)
    later = None
    try:
        incoming = incoming_positions_target_local(target)
        if stacked:
            later = stacked_offsets_target_local(target, stacked)
    finally:
        if hidden_key is not None and not write:
            hidden_key[0].value = hidden_key[1]
    if incoming.shape != (n_bound, 3):
        raise RigidifyError(f"the mesh reaching the modifier of '{target.name}' has "
                            f"{len(incoming)} vertices, {n_bound} when bound: rebind")
    if hidden_key is not None and write:
        notes.append(f"shape key '{shape_key}' set to 0 (it was {hidden_key[1]:g}): the cage "
                     "now shows it")
    # What the fit must make lambda @ cage: the shape less what the incoming mesh adds now, and
    # less what stacked cages below add (their offsets do not depend on this cage).
    goal = wanted - (incoming - bound_positions_target_local(target))
    names = ", ".join(f"'{modifier.name}'" for modifier in stacked)
    if later is not None:
        goal -= later
        notes.append(f"the stacked cage modifiers below ({names}) add their deformation: fitted "
                     "and measured with it")
    elif stacked:
        notes.append(f"the stacked cage modifiers below ({names}) change the vertex count: "
                     "measured where the first MVC Cage modifier leaves the mesh, the mesh as "
                     "shown differs by what they add")
    rest_in_target = storage.rest_cage_in_target(target)
    triangles = storage.cage_triangles(target).astype(np.int64)
    try:
        if smoothness > 0:
            settings = cage.mvc_rigidify
            solver = get_solver(rest_in_target, triangles, settings.sample_count,
                                settings.margin, settings.seed, f"'{cage.name}'")
            result = solver.fit(weights, goal, smoothness=smoothness)
        else:
            result = fit_cage_result(weights, goal, current=rest_in_target)
    except RigidifyError:
        if hidden_key is not None and write:
            hidden_key[0].value = hidden_key[1]
        raise
    vertices = target_local_to_cage_local(target, cage, result.vertices)
    if len(vertices) != len(cage.data.vertices):
        raise RigidifyError(f"'{cage.name}' has {len(cage.data.vertices)} vertices, "
                            f"{len(vertices)} when '{target.name}' was bound: rebind")
    if write:
        write_cage(cage, vertices)
        if keyframe:
            key_cage(cage)
        refresh_distortion_maps(cage)
        bpy.context.view_layer.update()
        shown = (stacked_shown_positions_target_local(target, stacked) if later is not None
                 else shown_positions_target_local(target))
    else:
        shown = deformed_positions_target_local(target, incoming, result.vertices)
        if later is not None:
            shown += later
    size = float(np.linalg.norm(np.ptp(rest_in_target, axis=0))) or 1.0
    misfit = float(np.sqrt(((shown - wanted) ** 2).sum(axis=1)).max()) / size
    message = "; ".join([f"fitted {len(vertices)} cage vertices to {n_bound} targets: largest "
                         f"misfit {misfit:.2e} of the cage size on the mesh as shown",
                         *result.warnings, *notes])
    cage.mvc_rigidify.message = message
    return {
        "vertices": vertices,
        "misfit": misfit,
        "energy": result.energy,
        "message": message,
        "warnings": list(result.warnings) + notes,
        "regularised": result.regularised,
        "cage": cage.name,
    }


def _shape_text(shape: tuple) -> str:
    return "(" + ", ".join(str(n) for n in shape) + ")"


class FitFramesJob:
    """Fit to shape over a frame range of a mesh sequence, in steps (for progress and Esc).

    Each step sets one frame and fits the cage to source's evaluated mesh there (a mesh
    sequence, an animated mesh with the target's vertex count, its local positions), writing
    nothing; finish() then writes and keys every frame's cage.  A failure or a cancel before or
    during finish() leaves the cage and its animation as they were (its action is restored from
    a copy) and the scene at its frame.  Raises RigidifyError.
    """

    def __init__(self, target, source, frame_start: int, frame_end: int,
                 smoothness: float = 0.0):
        if source is None or source.type != "MESH":
            raise RigidifyError(f"'{getattr(source, 'name', source)}' is not a mesh")
        if storage.current(target) is None:
            raise RigidifyError(f"'{target.name}' is not bound (in the current format): bind it")
        cage = bound_cage(target)
        if cage is None:
            raise RigidifyError(f"the cage of '{target.name}' was deleted")
        if cage.mode == "EDIT":
            raise RigidifyError("leave edit mode to keyframe the cage")
        check_writable(cage)
        if cage.mvc_rigidify.live:
            raise RigidifyError(f"'{cage.name}' is in Live mode, which would re-solve it on "
                                "every frame: switch Live off to fit a frame range")
        self.frames = list(range(int(frame_start), int(frame_end) + 1))
        if not self.frames:
            raise RigidifyError("the frame range is empty")
        self.target, self.source, self.cage, self.smoothness = target, source, cage, smoothness
        self.scene = bpy.context.scene
        self.start_frame = self.scene.frame_current
        self.poses: list[np.ndarray] = []
        self.misfits: list[float] = []

    @property
    def done(self) -> int:
        return len(self.poses)

    @property
    def total(self) -> int:
        return len(self.frames)

    def step(self) -> bool:
        """Fit the next frame; True when every frame is fitted."""
        frame = self.frames[self.done]
        try:
            self.scene.frame_set(frame)
            positions = evaluated_positions_local(self.source)
            result = fit_to_shape(self.target, positions=positions, smoothness=self.smoothness,
                                  write=False)
        except RigidifyError as error:
            self.cancel()
            raise RigidifyError(f"frame {frame}: {error}; nothing was keyed") from None
        self.poses.append(result["vertices"])
        self.misfits.append(result["misfit"])
        return self.done >= self.total

    def cancel(self) -> None:
        """Stop before finish(): nothing was written; the scene goes back to its frame."""
        self.scene.frame_set(self.start_frame)

    def finish(self) -> dict:
        """Write and key the cage on every frame; returns {"frames", "misfits", "message"}."""
        cage = self.cage
        owner = cage.data.shape_keys or cage.data
        before = owner.animation_data.action if owner.animation_data is not None else None
        backup = before.copy() if before is not None else None
        saved = _own_data(cage)
        try:
            for frame, pose in zip(self.frames, self.poses):
                # On its frame: animated shape key values or positions are those of that frame.
                self.scene.frame_set(frame)
                write_cage(cage, pose)
                key_cage(cage, frame)
        except Exception:
            _restore_action(owner, before, backup)
            self.scene.frame_set(self.start_frame)
            _set_own_data(cage, saved)
            raise
        if backup is not None:
            bpy.data.actions.remove(backup)
        self.scene.frame_set(self.start_frame)
        cage.mvc_rigidify.message = (
            f"fitted and keyed {self.total} frames ({self.frames[0]}-{self.frames[-1]}): "
            f"largest misfit {max(self.misfits):.2e} of the cage size")
        return {"frames": list(self.frames), "misfits": list(self.misfits),
                "message": cage.mvc_rigidify.message}


def _own_data(cage) -> list:
    """Copies of the cage's own positions: the mesh's, then each shape key's (float32)."""
    keys = cage.data.shape_keys
    blocks = [cage.data.vertices] + ([b.data for b in keys.key_blocks] if keys else [])
    saved = []
    for points in blocks:
        buffer = np.empty(len(points) * 3, dtype=np.float32)
        points.foreach_get("co", buffer)
        saved.append(buffer)
    return saved


def _set_own_data(cage, saved: list) -> None:
    keys = cage.data.shape_keys
    blocks = [cage.data.vertices] + ([b.data for b in keys.key_blocks] if keys else [])
    for points, buffer in zip(blocks, saved):
        points.foreach_set("co", buffer)
    cage.data.update()


def _restore_action(owner, before, backup) -> None:
    """Put back the action an ID had (before, now half-keyed) from its copy, or none."""
    data = owner.animation_data
    current = data.action if data is not None else None
    if before is None:
        if data is not None:
            owner.animation_data_clear()
        if current is not None and current.users == 0:
            bpy.data.actions.remove(current)
        return
    name = before.name
    data.action = backup
    if before.users == 0:
        bpy.data.actions.remove(before)
    backup.name = name


def fit_frames(target, source, frame_start: int, frame_end: int,
               smoothness: float = 0.0, progress=None) -> dict:
    """Fit the cage to source's evaluated mesh on every frame of the range and key it there
    (FitFramesJob).  progress(done, total) may return False to cancel (RigidifyError, nothing
    keyed).  Returns {"frames", "misfits" (largest per frame, in cage sizes), "message"}."""
    job = FitFramesJob(target, source, frame_start, frame_end, smoothness)
    while not job.step():
        if progress is not None and progress(job.done, job.total) is False:
            job.cancel()
            raise RigidifyError(f"fit cancelled after {job.done} of {job.total} frames: "
                                "nothing was keyed")
    if progress is not None:
        progress(job.done, job.total)
    return job.finish()
