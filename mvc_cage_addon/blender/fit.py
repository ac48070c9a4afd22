# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Fit to shape on Blender objects: pose the cage of a bound mesh so that the mesh matches a
shape (FromShapeKey, FromPositions, FromSource), predicted (predict_fit) or written into the cage
(write_fit); and over a frame range of a mesh sequence (FitFramesJob, fit_frames)."""

from __future__ import annotations

from dataclasses import dataclass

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


@dataclass(frozen=True)
class FromShapeKey:
    """The shape a shape key of the target holds.  Fitted while it adds to the mesh, it would
    show twice: its value is 0 while the mesh is read, and write_fit leaves it at 0."""

    name: str

    def read(self, target) -> tuple[np.ndarray, object | None]:
        """((N,3) float64 shape, target local; the shape key when it adds to the mesh now)."""
        block = _shape_key(target, self.name)
        return shape_key_positions(target, self.name), (block if _showing(target, block)
                                                         else None)


@dataclass(frozen=True)
class FromPositions:
    """A shape given as positions: (N,3) in the target's object space."""

    positions_target_local: object

    def read(self, target) -> tuple[np.ndarray, None]:
        return np.asarray(self.positions_target_local, dtype=np.float64), None


@dataclass(frozen=True)
class FromSource:
    """The shape of another mesh object: its evaluated mesh (modifiers and shape keys), in its
    object space."""

    source: object

    def read(self, target) -> tuple[np.ndarray, None]:
        if self.source.type != "MESH":
            raise RigidifyError(f"'{self.source.name}' is not a mesh")
        return evaluated_positions_local(self.source), None


@dataclass
class _Fit:
    """A solved fit of a bound target's cage, not written yet."""

    target: object
    cage: object
    shape_target_local: np.ndarray  # (N,3) what the mesh is to show
    incoming_target_local: np.ndarray  # (N,3) the mesh reaching the modifier
    stacked: list  # the MVC Cage modifiers stacked below
    stacked_offsets_target_local: np.ndarray | None  # (N,3) what they add, or None
    result: object  # core FitResult: vertices (V,3) in the target's object space
    vertices_cage_local: np.ndarray  # (V,3) the pose, cage local
    notes: list[str]


def _bound_cage(target):
    if storage.current(target) is None:
        raise RigidifyError(f"'{target.name}' is not bound (in the current format): bind it")
    cage = bound_cage(target)
    if cage is None:
        raise RigidifyError(f"the cage of '{target.name}' was deleted")
    return cage


def _read_shape(target, shape) -> tuple[np.ndarray, object | None]:
    """shape.read(target) checked against the binding: one x, y, z row per bound vertex."""
    shape_target_local, showing_key = shape.read(target)
    n_bound = storage.weights_view(target).shape[1]
    if shape_target_local.ndim != 2 or shape_target_local.shape[1] != 3:
        raise RigidifyError(f"the shape is {_shape_text(shape_target_local.shape)}, the binding "
                            f"needs ({n_bound}, 3): one x, y, z row per vertex")
    if len(shape_target_local) != n_bound:
        raise RigidifyError(f"the shape has {len(shape_target_local)} vertices, the binding "
                            f"{n_bound}")
    return shape_target_local, showing_key


def _solve(target, cage, shape_target_local: np.ndarray, showing_key,
           smoothness: float) -> _Fit:
    """The fit (nothing written; a showing shape key is back at its value on return).

    The mesh shows incoming + lambda @ (cage - rest): the incoming mesh (shape keys and
    modifiers above MVC Cage) now, not the bound positions.  So the fit's targets are the
    shape minus that difference (incoming - bound), and less what stacked cages below add
    (their offsets do not depend on this cage)."""
    weights = storage.weights_view(target).T  # (N,V) float32 view
    n_bound = weights.shape[0]
    value = showing_key.value if showing_key is not None else None
    if showing_key is not None:
        showing_key.value = 0.0  # read the incoming mesh without it
    stacked = stacked_below(target)
    later = None
    try:
        incoming = incoming_positions_target_local(target)
        if stacked:
            later = stacked_offsets_target_local(target, stacked)
    finally:
        if showing_key is not None:
            showing_key.value = value
    if incoming.shape != (n_bound, 3):
        raise RigidifyError(f"the mesh reaching the modifier of '{target.name}' has "
                            f"{len(incoming)} vertices, {n_bound} when bound: rebind")
    goal = shape_target_local - (incoming - bound_positions_target_local(target))
    notes = []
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
    if smoothness > 0:
        settings = cage.mvc_rigidify
        triangles = storage.cage_triangles(target).astype(np.int64)
        solver = get_solver(rest_in_target, triangles, settings.sample_count,
                            settings.margin, settings.seed, f"'{cage.name}'")
        result = solver.fit(weights, goal, smoothness=smoothness)
    else:
        result = fit_cage_result(weights, goal, current=rest_in_target)
    vertices = target_local_to_cage_local(target, cage, result.vertices)
    if len(vertices) != len(cage.data.vertices):
        raise RigidifyError(f"'{cage.name}' has {len(cage.data.vertices)} vertices, "
                            f"{len(vertices)} when '{target.name}' was bound: rebind")
    return _Fit(target, cage, shape_target_local, incoming, stacked, later, result, vertices,
                notes)


def _report(fit: _Fit, shown_target_local: np.ndarray, notes: list[str]) -> dict:
    """The fit's result dict, its misfit measured on the mesh as shown (its message also in
    the cage's settings, for the panel)."""
    rest_in_target = storage.rest_cage_in_target(fit.target)
    size = float(np.linalg.norm(np.ptp(rest_in_target, axis=0))) or 1.0
    misfit = float(np.sqrt(((shown_target_local - fit.shape_target_local) ** 2)
                           .sum(axis=1)).max()) / size
    result = fit.result
    message = "; ".join([f"fitted {len(fit.vertices_cage_local)} cage vertices to "
                         f"{len(fit.shape_target_local)} targets: largest misfit {misfit:.2e} "
                         "of the cage size on the mesh as shown", *result.warnings, *notes])
    fit.cage.mvc_rigidify.message = message
    return {
        "vertices": fit.vertices_cage_local,
        "misfit": misfit,
        "energy": result.energy,
        "message": message,
        "warnings": list(result.warnings) + notes,
        "regularised": result.regularised,
        "cage": fit.cage.name,
    }


def predict_fit(target, shape, smoothness: float = 0.0) -> dict:
    """The cage pose whose deformation of a bound target makes the mesh show shape (a
    FromShapeKey, FromPositions or FromSource), and its misfit on the mesh as the modifier
    would then show it; nothing is written.  Returns the dict of api.fit_cage.  Raises
    RigidifyError."""
    cage = _bound_cage(target)
    shape_target_local, showing_key = _read_shape(target, shape)
    fit = _solve(target, cage, shape_target_local, showing_key, smoothness)
    shown = deformed_positions_target_local(target, fit.incoming_target_local,
                                            fit.result.vertices)
    if fit.stacked_offsets_target_local is not None:
        shown += fit.stacked_offsets_target_local
    return _report(fit, shown, fit.notes)


def write_fit(target, shape, smoothness: float = 0.0, keyframe: bool = False) -> dict:
    """predict_fit's pose written into the cage (keyed at the current frame with keyframe), the
    misfit measured on the mesh as the modifier shows it after the write.  A fitted shape key
    that adds to the mesh is set to 0 (said in the message).  Raises RigidifyError; the cage
    is unchanged then."""
    cage = _bound_cage(target)
    check_writable(cage)
    shape_target_local, showing_key = _read_shape(target, shape)
    check_keyable(cage, keyframe)
    fit = _solve(target, cage, shape_target_local, showing_key, smoothness)
    notes = list(fit.notes)
    if showing_key is not None:
        notes.insert(0, f"shape key '{showing_key.name}' set to 0 (it was "
                        f"{showing_key.value:g}): the cage now shows it")
        showing_key.value = 0.0
    write_cage(cage, fit.vertices_cage_local)
    if keyframe:
        key_cage(cage)
    refresh_distortion_maps(cage)
    bpy.context.view_layer.update()
    shown = (stacked_shown_positions_target_local(target, fit.stacked)
             if fit.stacked_offsets_target_local is not None
             else shown_positions_target_local(target))
    return _report(fit, shown, notes)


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
            result = predict_fit(self.target, FromPositions(positions), self.smoothness)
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
