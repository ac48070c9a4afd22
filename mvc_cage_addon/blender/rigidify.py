# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Rigidify on Blender objects: solve a cage's pose from its pins and handles and write it.

A cage's rest pose is the one stored with the bindings of its targets (binding.rest_pose, the
rest space); the pins and handles are read where the targets follow the cage (cage_pose,
handles); the solvers are kept for the session (solvers).
"""

from __future__ import annotations

from .binding import (
    followed_cage_local,
    rest_pose,
)
from .cage_pose import (
    check_finite,
    check_keyable,
    check_writable,
    key_cage,
    pinned_vertices,
    refresh_distortion_maps,
    write_cage,
)
from .handles import handle_constraints, handles
from .solvers import get_solver


def solve(cage, *, smoothness: float | None = None, rigidity: float | None = None,
          iterations: int | None = None, use_selection: bool | None = None,
          sample_count: int | None = None, margin: float | None = None, seed: int | None = None,
          depsgraph=None) -> dict:
    """Solve the cage's pose from its pins and handles without writing it (see api.rigidify
    for the result); the cage's panel settings record the solve (energies, message).

    Options default to the cage's panel settings (Object.mvc_rigidify); depsgraph: where the
    handles are read (default: the context's).  Raises RigidifyError.
    """
    settings = cage.mvc_rigidify
    smoothness = settings.smoothness if smoothness is None else smoothness
    rigidity = settings.rigidity if rigidity is None else rigidity
    iterations = settings.iterations if iterations is None else iterations
    use_selection = settings.use_selection if use_selection is None else use_selection
    sample_count = settings.sample_count if sample_count is None else sample_count
    margin = settings.margin if margin is None else margin
    seed = settings.seed if seed is None else seed
    rest, triangles, _ = rest_pose(cage)
    current = followed_cage_local(cage, depsgraph)
    pins = pinned_vertices(cage, use_selection)
    check_finite(cage, current)
    points, frames, notes = handle_constraints(cage, handles(cage), depsgraph, rest, triangles,
                                               current)
    solver = get_solver(rest, triangles, sample_count, margin, seed, f"'{cage.name}'")
    pinned = (pins, current[pins]) if len(pins) else None
    result = solver.solve(pinned=pinned, point_handles=points, frame_handles=frames,
                          rigidity=rigidity, iterations=iterations, current=current,
                          smoothness=smoothness)
    message = "; ".join([result.message] + notes)
    before = solver.energy(current)
    settings.energy_before = before
    settings.energy_after = result.energy
    settings.message = message
    return {
        "vertices": result.vertices,
        "energy_before": before,
        "energy": result.energy,
        "rigidity_energy": result.rigidity_energy,
        "energies": [float(e) for e in result.energies],
        "rigidity_energies": [float(e) for e in result.rigidity_energies],
        "iterations": result.iterations,
        "constraint_residual": result.constraint_residual,
        "soft_residual": result.soft_residual,
        "message": message,
        "warnings": list(result.warnings) + notes,
        "regularised": result.regularised,
        "conflicting": result.conflicting,
        "pins": len(pins),
        "point_handles": len(points),
        "frame_handles": len(frames),
        "samples": len(solver.samples),
        "margin": solver.margin,
    }


def rigidify(cage, *, keyframe: bool | None = None, depsgraph=None, **options) -> dict:
    """Solve the cage's pose (solve, with these options) and write it so that the followed cage
    becomes it; keyframe: key the written pose at the current frame (default: the cage's Key
    Result setting).  Refused before solving when the pose could not be written or keyed.
    Raises RigidifyError; the cage is unchanged then.
    """
    keyframe = cage.mvc_rigidify.keyframe if keyframe is None else keyframe
    rest_pose(cage)  # "not the cage of a bound mesh" first
    check_writable(cage, depsgraph)
    check_keyable(cage, keyframe)
    result = solve(cage, depsgraph=depsgraph, **options)
    write_cage(cage, result["vertices"], depsgraph)
    if keyframe:
        key_cage(cage)
    refresh_distortion_maps(cage)
    return result
