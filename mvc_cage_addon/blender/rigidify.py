# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Rigidify and fit to shape on Blender objects: the cage's rest pose, pins, handles and solvers.

A cage's rest pose is the one stored with the bindings of its targets (binding.rest_pose, the
rest space).  Pins are the cage vertices in the vertex group "mvc_pin" (or the edit-mode
selection) where the targets follow them (binding.followed_cage_local: the evaluated cage);
handles are Empties whose settings (Object.mvc_handle) name the cage, with the rest location
and frame captured when the handle was added.  Solved poses are written so that the followed
cage becomes them (write_cage), or refused (check_writable).  Solvers
(samples, Hessian energy matrix, factorisations: core.rigidify.CageSolver) are kept for the
session by the content of the rest pose and the sampling settings, and rebuilt on first use
after reopening a file.
"""

from __future__ import annotations

import bmesh
import bpy
import numpy as np
from mathutils import Matrix

from ..core.cage import cached_cage
from ..core.errors import CageError
from ..core.rigidify import (
    MAX_SOFT_WEIGHT,
    CageSolver,
    RigidifyError,
    cage_size,
    fit_cage,
    fit_cage_result,
)
from . import state, storage
from .binding import (
    bound_cage,
    bound_positions_target_local,
    bound_targets,
    cage_local_to_rest,
    cage_world,
    deformed_positions_target_local,
    evaluated_positions_local,
    followed_cage,
    followed_cage_local,
    followed_cage_target_local,
    incoming_positions_target_local,
    matrix_cage_local,
    rest_key,
    rest_pose,
    shown_positions_target_local,
    stacked_below,
    stacked_offsets_target_local,
    stacked_shown_positions_target_local,
    target_local_to_cage_local,
    world_to_cage_local,
)
from .diagnostics import index_list
from .mesh_data import mesh_vertices, transform

PIN_GROUP = "mvc_pin"

# Solvers kept for the session (state.solvers): V^2 matrices, 24 V S bytes of sample
# gradients each.
SOLVERS_KEPT = 4


def solver_memory() -> int:
    """Bytes the kept solvers hold (matrices, sample gradients, factorisations)."""
    total = 0
    for solver in state.solvers.values():
        total += solver.Q.nbytes + solver.M.nbytes + solver.gradients.nbytes
        for factor in solver._factors.values():
            total += sum(getattr(factor, name).nbytes for name in
                         ("system_free", "system_pinned", "inverse", "keep", "particular"))
    return total


def get_solver(rest: np.ndarray, triangles: np.ndarray, sample_count: int, margin: float,
               seed: int, name: str = "the cage") -> CageSolver:
    """The session's CageSolver for this rest pose; margin in cage sizes.  Building one (the
    first use in a session) shows progress: the window manager's bar and, headless, console
    lines naming the cage (name)."""
    if isinstance(sample_count, bool) or not isinstance(sample_count, (int, np.integer)) \
            or sample_count < 1:
        raise RigidifyError(f"sample_count must be a whole number of at least 1, got "
                            f"{sample_count!r}")
    if not (isinstance(margin, (int, float, np.floating)) and np.isfinite(margin)
            and margin > 0):
        raise RigidifyError(f"margin must be a positive number (in cage sizes), got {margin!r}")
    key = (storage.fingerprint(rest, triangles), int(sample_count), float(margin), int(seed))
    solver = state.solvers.get(key)
    if solver is None:
        try:
            size = cage_size(cached_cage(rest, triangles))
        except CageError as error:
            raise RigidifyError(f"the rest cage: {error}") from None
        window_manager = bpy.context.window_manager
        printed = [-1]

        def progress(done, total):
            percent = int(100 * done / max(total, 1))
            if window_manager is not None:
                window_manager.progress_update(percent)
            if bpy.app.background and percent // 25 != printed[0]:
                printed[0] = percent // 25
                print(f"MVC rigidify: building the solver of {name} ({total} samples): "
                      f"{percent}%", flush=True)

        if window_manager is not None:
            window_manager.progress_begin(0, 100)
        try:
            solver = CageSolver(rest, triangles, sample_count=int(sample_count),
                                margin=float(margin) * size, seed=int(seed), progress=progress)
        finally:
            if window_manager is not None:
                window_manager.progress_end()
        state.solvers[key] = solver
        while len(state.solvers) > SOLVERS_KEPT:
            state.solvers.popitem(last=False)
    state.solvers.move_to_end(key)
    return solver


# ---------------------------------------------------------------------------------------------
# Reading and writing the cage


# The positions the targets follow are the cage's evaluated mesh (shape keys and deforming
# modifiers applied; its own mesh when modifiers change its topology: mesh_data.read_cage).
# Pins, handles and distortion maps use them; a solved pose is written so that they become it.

# Modifier types that leave the vertex positions alone (the rest may move them).
_KEEPS_POSITIONS = {"UV_PROJECT", "UV_WARP", "VERTEX_WEIGHT_EDIT", "VERTEX_WEIGHT_MIX",
                    "VERTEX_WEIGHT_PROXIMITY", "NORMAL_EDIT", "WEIGHTED_NORMAL", "COLLISION"}


def check_finite(cage, positions: np.ndarray, indices: np.ndarray | None = None) -> None:
    """RigidifyError naming the cage vertices (of indices, default all) whose positions (V,3)
    are NaN or infinite."""
    indices = np.arange(len(positions)) if indices is None else np.asarray(indices)
    bad = indices[~np.isfinite(positions[indices]).all(axis=1)]
    if len(bad):
        where = f"vertex {int(bad[0])}" if len(bad) == 1 else \
            f"{len(bad)} vertices: {index_list(bad, 8)}"
        raise RigidifyError(f"the cage '{cage.name}' has NaN or infinite coordinates at {where}")


def check_writable(cage, depsgraph=None) -> None:
    """RigidifyError when a pose cannot be written so that the followed cage becomes it: mesh
    data from a library file (the write would not be saved), or modifiers that move the cage's
    vertices (no exact write exists under them)."""
    mesh = cage.data
    for owner, what in ((mesh, "mesh"), (mesh.shape_keys, "shape keys")):
        if owner is None:
            continue
        if owner.library is not None:
            how, library = "linked from", owner.library
        elif owner.override_library is not None:
            how, library = "a library override from", owner.override_library.reference.library
        else:
            continue
        where = f"'{library.filepath}'" if library is not None else "a library file"
        raise RigidifyError(
            f"'{cage.name}': its {what} '{owner.name}' is {how} {where}, so a pose written here "
            "would not be saved: pose the cage in the library file, or make its mesh local")
    editing = cage.mode == "EDIT"
    if followed_cage(cage, depsgraph).source != "evaluated":
        return  # the targets follow the own mesh, which is written
    moving = [m for m in cage.modifiers if m.show_viewport and m.type not in _KEEPS_POSITIONS
              and (m.show_in_editmode or not editing)]
    if moving:
        names = ", ".join(f"'{m.name}' ({m.type.title().replace('_', ' ')})" for m in moving)
        raise RigidifyError(
            f"'{cage.name}' is deformed by its modifier {names}: a pose cannot be written "
            "exactly under it; apply or disable the modifier (or pose what drives it)")


def write_cage(cage, vertices: np.ndarray, depsgraph=None) -> None:
    """Make the followed cage (binding.followed_cage_local) (V,3) vertices, cage local: in edit
    mode into the edit mesh; else the displacement vertices - followed is added to the own
    mesh and, with shape keys, to every key block (Basis included), which moves the evaluated
    mix by exactly that much.  check_writable first."""
    if cage.mode == "EDIT":
        mesh = bmesh.from_edit_mesh(cage.data)
        mesh.verts.ensure_lookup_table()
        for vertex, co in zip(mesh.verts, vertices):
            vertex.co = co
        bmesh.update_edit_mesh(cage.data)
        return
    displacement = np.asarray(vertices, dtype=np.float64) - followed_cage_local(cage, depsgraph)
    own = mesh_vertices(cage.data) + displacement
    cage.data.vertices.foreach_set("co", own.astype(np.float32).ravel())
    keys = cage.data.shape_keys
    if keys is not None:
        for block in keys.key_blocks:
            buffer = np.empty(len(block.data) * 3, dtype=np.float32)
            block.data.foreach_get("co", buffer)
            moved = buffer.reshape(-1, 3).astype(np.float64) + displacement
            block.data.foreach_set("co", moved.astype(np.float32).ravel())
    cage.data.update()


def _check_keyable(cage, keyframe: bool) -> None:
    """Refuse before anything is written: keying fails in edit mode (see key_cage)."""
    if keyframe and cage.mode == "EDIT":
        raise RigidifyError("leave edit mode to keyframe the cage")


def key_cage(cage, frame: int | None = None) -> None:
    """Keyframe every cage vertex position (with shape keys: every key block's) at frame
    (default: the current one), so that the solved poses play back as animation."""
    if cage.mode == "EDIT":
        raise RigidifyError("leave edit mode to keyframe the cage")
    frame = bpy.context.scene.frame_current if frame is None else int(frame)
    keys = cage.data.shape_keys
    blocks = [block.data for block in keys.key_blocks] if keys is not None else \
        [cage.data.vertices]
    for points in blocks:
        for point in points:
            point.keyframe_insert("co", frame=frame)


def pinned_vertices(cage, use_selection: bool = False) -> np.ndarray:
    """Indices of the pinned cage vertices: the vertex group "mvc_pin" (weight > 0), or the
    selection (edit mode: the edit mesh's)."""
    if cage.mode == "EDIT":
        mesh = bmesh.from_edit_mesh(cage.data)
        if use_selection:
            return np.array([v.index for v in mesh.verts if v.select], dtype=np.int64)
        group = cage.vertex_groups.get(PIN_GROUP)
        layer = mesh.verts.layers.deform.active
        if group is None or layer is None:
            return np.zeros(0, dtype=np.int64)
        return np.array([v.index for v in mesh.verts if v[layer].get(group.index, 0.0) > 0],
                        dtype=np.int64)
    if use_selection:
        selected = np.zeros(len(cage.data.vertices), dtype=bool)
        cage.data.vertices.foreach_get("select", selected)
        return np.flatnonzero(selected)
    group = cage.vertex_groups.get(PIN_GROUP)
    if group is None:
        return np.zeros(0, dtype=np.int64)
    index = group.index
    return np.array([v.index for v in cage.data.vertices
                     if any(g.group == index and g.weight > 0 for g in v.groups)],
                    dtype=np.int64)


# ---------------------------------------------------------------------------------------------
# Handles


def handles(cage) -> list:
    """The handle Empties of a cage, by name."""
    found = [obj for obj in bpy.data.objects
             if obj.type == "EMPTY" and obj.mvc_handle.cage == cage]
    return sorted(found, key=lambda obj: obj.name)


def _capture(handle, cage, q: np.ndarray, jacobian: np.ndarray, matrix_world: np.ndarray,
             key: str, depsgraph) -> None:
    """Store what a handle stands for: its rest point q, the Jacobian there, its frame in the
    cage's local space now, the rest pose's key and its name."""
    settings = handle.mvc_handle
    settings.rest_location = q
    settings.rest_jacobian = np.asarray(jacobian, dtype=np.float64).ravel()
    settings.rest_matrix = np.asarray(matrix_world, dtype=np.float64).ravel()
    settings.rest_frame = matrix_cage_local(cage, matrix_world, depsgraph).ravel()
    settings.rest_key = key
    settings.rest_owner = handle.name


def _capture_where_it_is(handle, cage, rest, triangles, current, key, depsgraph) -> None:
    """Re-base a handle: it stands for the rest point under it now, with its current frame."""
    world = np.array(handle.evaluated_get(depsgraph).matrix_world, dtype=np.float64)
    point = world_to_cage_local(cage, world[:3, 3], depsgraph)[0]
    q, jacobian = cage_local_to_rest(rest, triangles, current, point)
    _capture(handle, cage, q, jacobian, world, key, depsgraph)


def add_handle(cage, location_world, name: str = "MVC Handle"):
    """A new handle Empty at a world location (3,) (the 3D cursor), standing for the rest-space
    point that the followed cage takes there (binding.cage_local_to_rest), so that adding it
    changes nothing.  Returns the Empty."""
    rest, triangles, _ = rest_pose(cage)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    current = followed_cage_local(cage, depsgraph)
    check_finite(cage, current)
    location_world = np.asarray(location_world, dtype=np.float64).reshape(3)
    q, jacobian = cage_local_to_rest(rest, triangles, current,
                                     world_to_cage_local(cage, location_world, depsgraph)[0])
    # The cage's first collection that this file may change (not linked, not overridden),
    # else the scene's own.
    local = [c for c in cage.users_collection
             if c.library is None and c.override_library is None]
    collection = local[0] if local else bpy.context.scene.collection
    if collection.library is not None or collection.override_library is not None:
        raise RigidifyError(f"no collection of this file can hold a handle for '{cage.name}'")
    empty = bpy.data.objects.new(name, None)
    try:
        collection.objects.link(empty)
    except RuntimeError as error:
        bpy.data.objects.remove(empty)
        raise RigidifyError(f"the handle cannot be added to '{collection.name}': "
                            f"{str(error).splitlines()[-1]}") from None
    empty.empty_display_type = "ARROWS"
    empty.empty_display_size = 0.08 * float(np.linalg.norm(np.ptp(rest, axis=0)))
    empty.matrix_world = Matrix.Translation(location_world.tolist())
    empty.mvc_handle.cage = cage
    _capture(empty, cage, q, jacobian, np.array(empty.matrix_world, dtype=np.float64),
             rest_key(rest), depsgraph)
    return empty


def rebase_handles(cage) -> list:
    """After a bind at a new rest pose: every handle of the cage captured against another rest
    stands for the point under it now (the cage is at its new rest, so a solve with nothing
    moved keeps it).  Returns the names re-based; nothing when the rest pose is not one."""
    try:
        rest, triangles, _ = rest_pose(cage)
    except RigidifyError:
        return []
    key = rest_key(rest)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    current = followed_cage_local(cage, depsgraph)
    done = []
    for handle in handles(cage):
        if handle.mvc_handle.rest_key == key:
            continue
        try:
            _capture_where_it_is(handle, cage, rest, triangles, current, key, depsgraph)
        except RigidifyError:
            continue  # on the surface: the solve names it
        done.append(handle.name)
    return done


def _check_weight(handle) -> float | None:
    """A handle's weight for the core (None: hard), refused by name when not a number in
    0..MAX_SOFT_WEIGHT."""
    weight = float(handle.mvc_handle.weight)
    if not np.isfinite(weight) or weight < 0:
        raise RigidifyError(f"handle '{handle.name}' has weight {weight!r}: use 0 (hard) or a "
                            "positive number")
    if weight > MAX_SOFT_WEIGHT:
        raise RigidifyError(f"handle '{handle.name}' has weight {weight:g}, above the largest "
                            f"soft weight (at most {MAX_SOFT_WEIGHT:g}): use 0 to make it hard")
    return weight if weight > 0 else None


def handle_constraints(cage, objects, depsgraph=None, rest=None, triangles=None,
                       current=None) -> tuple[list, list, list]:
    """(point_handles, frame_handles, notes) for core.rigidify from handle Empties.

    Point: f(q) = the Empty's location in cage local space.  Frame: J f(q) = D J0, with D the
    change of the Empty's 3x3 frame since it was captured, both in the cage's local space (so
    that moving the cage object with its parented handles changes nothing) and J0 the Jacobian
    captured with it.  Weight 0 is a hard constraint.  Handles the depsgraph does not evaluate
    (excluded from the view layer, disabled in viewports, in another scene) are ignored;
    copies of a handle (same rest point, another name) are re-based where they are; both are
    said in notes.  Handles captured against another rest pose are refused by name.
    """
    # The evaluated matrices: animated and just-moved handles are where the scene shows them.
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    if rest is None:
        rest, triangles, _ = rest_pose(cage)
    if current is None:
        current = followed_cage_local(cage, depsgraph)
    key = rest_key(rest)
    to_local = np.linalg.inv(cage_world(cage, depsgraph))
    points, frames, ignored, notes = [], [], [], []
    for obj in objects:
        settings = obj.mvc_handle
        evaluated = obj.evaluated_get(depsgraph)
        if not evaluated.is_evaluated:
            ignored.append(obj.name)
            continue
        weight = _check_weight(obj)
        if settings.rest_key and settings.rest_key != key:
            raise RigidifyError(f"handle '{obj.name}' was added at another rest pose of "
                                f"'{cage.name}' (before a rebind): delete it and add it again")
        owner = settings.rest_owner
        if owner and owner != obj.name:
            original = bpy.data.objects.get(owner)
            if original is not None and original.type == "EMPTY" \
                    and original.mvc_handle.cage == cage \
                    and np.allclose(original.mvc_handle.rest_location, settings.rest_location):
                _capture_where_it_is(obj, cage, rest, triangles, current, key, depsgraph)
                notes.append(f"'{obj.name}' is a copy of handle '{owner}': re-based to hold "
                             "the point under it")
            else:
                settings.rest_owner = obj.name  # renamed
        world = np.array(evaluated.matrix_world, dtype=np.float64)
        q = np.array(settings.rest_location, dtype=np.float64)
        if settings.use_point:
            target = transform(to_local, world[:3, 3].reshape(1, 3))[0]
            points.append((q, target, weight))
        if settings.use_frame:
            if settings.is_property_set("rest_frame"):
                rest_local = np.array(settings.rest_frame, dtype=np.float64).reshape(4, 4)
            else:  # made by an earlier version, not loaded from a file (versioning): its world
                # frame, taken relative to the cage now
                rest_local = to_local @ np.array(settings.rest_matrix,
                                                 dtype=np.float64).reshape(4, 4)
            change = (to_local @ world)[:3, :3] @ np.linalg.inv(rest_local[:3, :3])
            jacobian = np.array(settings.rest_jacobian, dtype=np.float64).reshape(3, 3)
            frames.append((q, change @ jacobian, weight))
    if ignored:
        names = ", ".join(f"'{name}'" for name in ignored)
        notes.append(f"ignored {len(ignored)} handle(s) that this view layer does not evaluate "
                     f"(excluded, disabled in viewports or in another scene): {names}")
    return points, frames, notes


# ---------------------------------------------------------------------------------------------
# Solving


def rigidify(cage, *, smoothness: float | None = None, rigidity: float | None = None,
             iterations: int | None = None, use_selection: bool | None = None,
             sample_count: int | None = None, margin: float | None = None,
             seed: int | None = None, write: bool = True, keyframe: bool | None = None,
             depsgraph=None) -> dict:
    """Solve the cage's pose from its pins and handles and write it (see api.rigidify).

    Options default to the cage's panel settings (Object.mvc_rigidify); keyframe: key the
    written pose at the current frame (key_cage); depsgraph: where the
    handles are read (default: the context's).  Raises RigidifyError; the cage is unchanged
    then.
    """
    settings = cage.mvc_rigidify
    smoothness = settings.smoothness if smoothness is None else smoothness
    rigidity = settings.rigidity if rigidity is None else rigidity
    iterations = settings.iterations if iterations is None else iterations
    use_selection = settings.use_selection if use_selection is None else use_selection
    sample_count = settings.sample_count if sample_count is None else sample_count
    margin = settings.margin if margin is None else margin
    seed = settings.seed if seed is None else seed
    keyframe = settings.keyframe if keyframe is None else keyframe
    rest, triangles, _ = rest_pose(cage)
    if write:
        check_writable(cage, depsgraph)
        _check_keyable(cage, keyframe)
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
    if write:
        write_cage(cage, result.vertices, depsgraph)
        if keyframe:
            key_cage(cage)
        refresh_distortion_maps(cage)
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
        _check_keyable(cage, keyframe)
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


def refresh_distortion_maps(cage) -> list:
    """Rewrite the distortion maps of the cage's bound targets that have them switched on
    (target.mvc_cage.distortion_maps) now, rather than at the next depsgraph update (from
    cached Jacobians when the binding has them); returns their names."""
    from . import distortion

    done = []
    for target in bound_targets(cage):
        # The maps describe the target's first binding (a stacked cage's pose leaves them).
        if target.mvc_cage.distortion_maps and bound_cage(target) == cage:
            try:
                distortion.update_maps(target, followed_cage_target_local(target))
            except Exception as error:  # the pose is written: the maps' failure is only noted
                print(f"MVC rigidify: distortion maps of '{target.name}' not refreshed: "
                      f"{type(error).__name__}: {error}", flush=True)
                continue
            done.append(target.name)
    return done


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


# ---------------------------------------------------------------------------------------------
# Live mode


def live_cages() -> list:
    return [obj for obj in bpy.data.objects
            if obj.type == "MESH" and obj.mvc_rigidify.live and obj.library is None]


def _live_constraints(cage, depsgraph) -> bytes:
    """What a live solve depends on: the handles' matrices and settings, the pins' positions and
    the solver settings."""
    settings = cage.mvc_rigidify
    parts = [repr((settings.smoothness, settings.rigidity, settings.iterations,
                   settings.use_selection, settings.sample_count, settings.margin,
                   settings.seed)).encode(),
             np.array(cage.evaluated_get(depsgraph).matrix_world).tobytes()]
    for handle in handles(cage):
        h = handle.mvc_handle
        parts.append(np.array(handle.evaluated_get(depsgraph).matrix_world).tobytes())
        parts.append(repr((handle.name, h.use_point, h.use_frame, h.weight)).encode())
    pins = pinned_vertices(cage, settings.use_selection)
    parts.append(pins.tobytes())
    parts.append(followed_cage_local(cage, depsgraph)[pins].tobytes())
    return b"".join(parts)


def update_live(depsgraph) -> list:
    """Re-solve every live cage whose handles or pins changed; returns the cages written.

    A solve leaves the pins where they are, so the update its own write causes finds the same
    state and stops there.  Errors freeze the cage and are shown as its message.
    """
    written = []
    for cage in live_cages():
        if cage.mode == "EDIT":
            continue  # the edit mesh is written by the operator, not on every update
        try:
            constraints = _live_constraints(cage, depsgraph)
        except ReferenceError:
            continue
        if state.live_solved.get(cage.session_uid) == constraints:
            continue
        state.live_solved[cage.session_uid] = constraints
        try:
            rigidify(cage, depsgraph=depsgraph)
        except RigidifyError as error:
            cage.mvc_rigidify.message = f"live: {error}"
            print(f"MVC rigidify: live, '{cage.name}': {error}", flush=True)
            continue
        written.append(cage)
    return written


__all__ = ["rigidify", "fit_to_shape", "fit_cage", "add_handle", "handles", "pinned_vertices",
           "PIN_GROUP", "RigidifyError"]
