# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The bind: compute a target's weights in steps, store them, and remove a binding."""

import time

import bpy
import numpy as np

from ..core.cage import diagnose_cage, prepare_cage
from ..core.errors import CageError
from ..core.mvc import evaluate
from ..core.tolerances import EXTRAPOLATION_RANGE
from . import (
    binding_status,
    distortion,
    handles,
    layers,
    live_update,
    memory,
    messages,
    nodes,
    registry,
    storage,
)
from .carrier import ensure_carrier, remove_carrier
from .diagnostics import faces_of_triangles, index_list, vertex_list
from .mesh_data import cage_to_target, incoming_vertices, mesh_vertices, read_cage, transform
from .storage import fingerprint
from .threads import in_column_blocks

# Points per bind step: their float64 weights take at most this many bytes before the float32 copy.
STEP_BYTES = 32 * 2**20


class BindError(Exception):
    """A bind that cannot be done, with a message for the user."""


def refuse_library_data(target) -> None:
    """Raise BindError for a linked or overridden target: its binding is the library's (Blender
    reloads it from the library with the file, so a bind or unbind made here would not last)."""
    if target.library is not None or target.override_library is not None:
        kind = "linked from" if target.library is not None else "a library override of"
        raise BindError(f"'{target.name}' is {kind} a library file: bind or unbind it there")


class BindJob:
    """A bind computed in steps (for progress and cancelling); nothing is stored until finish().

    The target is bound as its mesh reaches the MVC Cage modifier (shape keys and the modifiers
    before it included; the whole stack when there is no such modifier yet).  The cage is bound
    as read by mesh_data.read_cage: its evaluated mesh, or its own mesh when its modifiers change
    its topology (self.cage_source, self.notes).

    Raises BindError on construction for anything that makes the bind impossible.
    """

    def __init__(self, target, cage, *, allow_open=False, memory_limit=None,
                 cache_jacobians=None, modifier=None):
        if target is None or target.type != "MESH":
            raise BindError("the target must be a mesh object")
        if memory_limit is not None and not memory_limit > 0:  # would refuse every bind as memory
            raise BindError(f"memory_limit must be a positive number of bytes, not {memory_limit}")
        if cage is None:
            raise BindError("choose a cage object first")
        if cage == target:
            raise BindError("the cage cannot be the target itself")
        if cage.type != "MESH":
            raise BindError(f"the cage '{cage.name}' is not a mesh object")
        refuse_library_data(target)
        self.start = time.perf_counter()
        self.target, self.cage = target, cage
        # None: a new MVC Cage modifier at the end of the stack (stacked cages, layers.py), above
        # the Subdivision modifiers that end it (nodes.trailing_subdivision).
        self.modifier = choose_modifier(target, cage, modifier)
        self.insert_before = (nodes.trailing_subdivision(target) if self.modifier is None
                              else None)
        # Edits made in edit mode live in the edit mesh until flushed: bind what the user sees
        # (the mesh reaching the modifier and the fingerprint of the mesh's own vertices).
        for obj in (target, cage):
            if obj.mode == "EDIT":
                obj.update_from_editmode()
        # Read first: it evaluates the stack up to the modifier, then restores it.
        self.points = incoming_vertices(target, self.modifier if self.modifier is not None
                                        else self.insert_before)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        read = read_cage(cage, depsgraph, triangulate=True)
        self.cage_local, self.cage_source, self.cage_topology = (read.local, read.source,
                                                                 read.topology)
        self.cage_to_target = cage_to_target(cage, target, depsgraph)
        self.cage_vertices = transform(self.cage_to_target, read.local)
        self.triangles = read.triangles
        self.notes = []
        if self.insert_before is not None:
            name = self.insert_before.name
            self.notes.append(f"MVC Cage goes above '{name}': the mesh is bound as modelled and "
                              f"'{name}' subdivides the deformed mesh, in the viewport and in "
                              "renders")
        if read.source == "own":
            self.notes.append(f"the cage '{cage.name}' has modifiers that change its topology: "
                              "bound to its own mesh, its modifiers and shape keys are not "
                              "followed")
        if len(self.triangles) == 0:
            raise BindError(f"the cage '{cage.name}' has no faces")
        bad = np.flatnonzero(~np.isfinite(self.cage_vertices).all(axis=1))
        if len(bad):
            raise BindError(f"the cage '{cage.name}' has NaN or infinite coordinates at "
                            f"{vertex_list(bad)}")
        try:
            self.topology = prepare_cage(self.cage_vertices, self.triangles, allow_open=allow_open)
        except CageError as error:
            message = _cage_message(cage, depsgraph, read.source, self.cage_vertices,
                                    self.triangles, error)
            if read.source == "own":
                message = messages.own_mesh_refusal(cage, message)
            split = messages.coincident_vertices(self.cage_vertices)
            if split and len(diagnose_cage(self.cage_vertices, self.triangles).boundary_edges):
                message = messages.split_vertices_refusal(message, split)
            raise BindError(f"cage '{cage.name}': {message}") from None
        if len(self.points) == 0:
            raise BindError(f"the target '{target.name}' has no vertices")
        bad = np.flatnonzero(~np.isfinite(self.points).all(axis=1))
        if len(bad):
            raise BindError(f"the target '{target.name}' has NaN or infinite coordinates at "
                            f"{vertex_list(bad)}")
        n, v = len(self.points), len(self.cage_vertices)
        if cache_jacobians is None:  # the target's bind setting
            cache_jacobians = target.mvc_cage.cache_jacobians
        self.order = 1 if cache_jacobians else 0
        self.chunk = max(64, STEP_BYTES // (8 * v * (4 if cache_jacobians else 1)))
        needed = memory.bind_memory(n, v, len(self.triangles), self.chunk, cache_jacobians)
        refused = memory.check_memory(needed, n * v * 4, memory_limit)
        if refused:
            raise BindError(refused)
        # (N,V,3) float32 gradients of the coordinates at the target's vertices, or None.
        self.jacobians = np.zeros((n, v, 3), dtype=np.float32) if cache_jacobians else None
        # Cage-major from the start: storing it then makes one copy, not two.
        self.weights = np.empty((v, n), dtype=np.float32)
        self.on_surface = np.zeros(n, dtype=bool)
        self.inside = np.zeros(n, dtype=bool)
        self.residual = 0.0
        self.non_finite: list[np.ndarray] = []  # vertex indices, per step
        distance = np.linalg.norm(self.points - self.topology.centre, axis=1)
        self.beyond_range = int((distance > EXTRAPOLATION_RANGE * self.topology.diagonal).sum())
        self.done = 0

    @property
    def total(self) -> int:
        return len(self.points)

    def step(self, max_points: int | None = None) -> bool:
        """Compute the next points (at most max_points); True when all are done."""
        count = min(max_points or self.chunk, self.chunk, self.total - self.done)
        piece = slice(self.done, self.done + count)
        result = evaluate(self.topology, self.points[piece], order=self.order,
                          max_memory=memory.step_max_memory(len(self.triangles), self.order))
        if self.jacobians is not None:
            # Zero rows on the surface, where the derivatives are NaN (distortion reads 0 there).
            gradients = self.jacobians[piece]
            gradients[...] = result.gradients
            gradients[result.on_surface] = 0.0
        # The transposing float32 cast on the update threads: numpy releases the GIL while
        # copying.

        def store(a, b):
            self.weights[:, piece.start + a:piece.start + b] = result.weights[a:b].T

        in_column_blocks(count, store)
        self.on_surface[piece] = result.on_surface
        self.inside[piece] = result.inside
        with np.errstate(invalid="ignore", over="ignore"):
            residual = np.abs(result.weights @ self.cage_vertices - self.points[piece]).max(axis=1)
        # The stored float32 weights: a finite float64 weight above 3.4e38 would be infinite.
        bad = ~np.isfinite(self.weights[:, piece]).all(axis=0) | ~np.isfinite(residual)
        if bad.any():
            self.non_finite.append(piece.start + np.flatnonzero(bad))
        # np.max, not max(): max(0.0, nan) is 0.0, which would hide a NaN.
        self.residual = float(np.max([self.residual, residual.max()]))
        self.done += count
        return self.done >= self.total

    def cancel(self) -> None:
        """Stop before finish(): nothing was stored, the target is as it was."""
        self.weights = self.jacobians = None

    def finish(self) -> dict:
        """Store the binding on the target, add the modifier and deform; returns binding_info."""
        target, cage = self.target, self.cage
        if self.non_finite:
            bad = np.concatenate(self.non_finite)
            raise BindError(f"the weights of {vertex_list(bad)} are not finite (NaN or infinite), "
                            "nothing was stored: are those vertices very far from the cage?")
        inside, on = self.inside, self.on_surface
        own_points = mesh_vertices(target.data)
        try:
            modifier = self.modifier if self.modifier is not None else nodes.add_modifier(
                target, before=self.insert_before)
        except Exception as error:
            raise BindError(f"cannot add the MVC Cage modifier ({type(error).__name__}: "
                            f"{error}): nothing was stored") from error
        layer = layers.of_modifier(target, modifier)
        storage.write(target, {
            layers.MODIFIER_UID: modifier.persistent_uid,
            "weights": self.weights.ravel(),
            "shape": [self.total, len(self.cage_vertices)],
            "triangles": self.triangles.astype(np.int32).ravel(),
            "rest_cage": self.cage_local.astype(np.float64).ravel(),
            "rest_cage_in_target": self.cage_vertices.astype(np.float64).ravel(),
            "cage_to_target": self.cage_to_target.astype(np.float64).ravel(),
            "bound_positions": self.points.astype(np.float32).ravel(),
            "cage_topology": self.cage_topology,
            "cage_source": self.cage_source,
            "cage_name": cage.name,
            "base_vertices": len(own_points),
            "target_fingerprint": fingerprint(own_points.astype(np.float32)),
            "bind_seconds": time.perf_counter() - self.start,
            "residual": self.residual,
            "inside": int((inside & ~on).sum()),
            "on_surface": int(on.sum()),
            "outside": int((~inside & ~on).sum()),
            "triangle_count": len(self.triangles),
            "boundary_edges": len(self.topology.diagnostics.boundary_edges),
            "beyond_range": self.beyond_range,
            "target_size": float(np.linalg.norm(np.ptp(self.points, axis=0))),
            **({} if self.jacobians is None else {"jacobians": self.jacobians.ravel()}),
        }, layer.key)
        self.weights = self.jacobians = None  # the ID property holds the only copies now
        try:
            self._attach(target, cage, layer)
        except Exception as error:  # a stored binding without its modifier would mislead
            unbind(target, modifier if not layer.primary else None)
            raise BindError(f"bind failed while adding the modifier ({type(error).__name__}: "
                            f"{error}): '{target.name}' is left unbound") from error
        # Handles captured against an earlier rest stand for the points under them now.
        handles.rebase_handles(cage)
        info = binding_status.binding_info(target, modifier)
        info["notes"] = list(self.notes)  # what this bind did besides (not stored)
        return info

    def _attach(self, target, cage, layer) -> None:
        """The modifier, carrier and session state of the binding just stored."""
        modifier = layer.modifier
        live_update.new_entry(target, layer)  # the rest positions are those just bound
        carrier = ensure_carrier(target, layer)
        # Rest offsets are zero: an empty carrier until the first update fills it.
        modifier.node_group = nodes.node_group()
        if layer.primary:  # its settings are the panel's (target.mvc_cage)
            target.mvc_cage.cage = cage
            settings = target.mvc_cage
            nodes.set_strength(modifier, settings.strength)
            nodes.set_mask(modifier, settings.vertex_group, settings.invert_mask)
        nodes.set_objects(modifier, cage, carrier)
        nodes.set_bound_count(modifier, self.total)
        # Getting the depsgraph evaluates it, and the add-on's depsgraph handler then deforms
        # the new binding already; this call then finds the cage unchanged and returns.
        live_update.update_target(target, bpy.context.evaluated_depsgraph_get())


def _cage_message(cage, depsgraph, source, vertices, triangles, error: CageError) -> str:
    """The core's message, with zero-area triangles named by the cage's own (Blender) faces:
    the core counts the triangles of the triangulated cage (read from `source`, see
    mesh_data.read_cage)."""
    degenerate = diagnose_cage(vertices, triangles).degenerate_triangles
    faces = faces_of_triangles(cage, depsgraph, degenerate, source)
    if not len(faces):
        return str(error)
    return (f"{len(faces)} {'face has' if len(faces) == 1 else 'faces have'} zero area "
            f"(face indices: {index_list(faces)})")


def choose_modifier(target, cage, modifier=None):
    """The MVC Cage modifier a bind of target to cage goes to (None: a new one, added at the end
    of the stack): the given one; else the one already bound to this cage; else, for a target
    with no binding, its first MVC Cage modifier; else one without a binding; else a new one
    (a second cage is stacked, never silently put in place of the first)."""
    modifiers = nodes.find_modifiers(target)
    if modifier is not None:
        if modifier not in modifiers:
            raise BindError(f"'{modifier.name}' is not an MVC Cage modifier of '{target.name}'")
        return modifier
    for layer in layers.bound(target):
        if layer.modifier is not None and nodes.get_input(layer.modifier, "Cage") == cage:
            return layer.modifier
    if not layers.has_binding(target):
        return modifiers[0] if modifiers else None
    return next((layer.modifier for layer in layers.of(target)
                 if layer.data is None and layer.modifier is not None), None)


def bind(target, cage, *, allow_open=False, memory_limit=None, progress=None,
         cache_jacobians=None, modifier=None) -> dict:
    """Compute and store the binding of target to cage; returns binding_info(target, modifier).

    modifier: the MVC Cage modifier to bind (choose_modifier picks or adds one by default).

    progress(done, total) is called after every step, the last one included, and may return
    False to cancel.  cache_jacobians: also store the coordinates' gradients (default: the
    target's setting mvc_cage.cache_jacobians).  Raises BindError with a user-facing message
    (also when cancelled); the target is untouched then.
    """
    job = BindJob(target, cage, allow_open=allow_open, memory_limit=memory_limit,
                  cache_jacobians=cache_jacobians, modifier=modifier)
    finished = False
    while not finished:
        finished = job.step()
        # Also after the last step: a bind done in one step has no other call to cancel in.
        if progress is not None and progress(job.done, job.total) is False:
            raise BindError("bind cancelled")
    return job.finish()


def unbind(target, modifier=None) -> bool:
    """Remove a binding, its modifier and its carrier; True when there was one.  By default
    every binding of the target (each MVC Cage modifier); with modifier, that one's only.

    A carrier another object still uses (a duplicate not yet updated) is left to it.  Raises
    BindError for a linked or overridden target.
    """
    refuse_library_data(target)
    had = False
    for layer in layers.of(target):
        if modifier is not None and layer.modifier != modifier:
            continue
        remove_carrier(target, layer)
        had = storage.remove(target, layer.key) or had
        if layer.modifier is not None:
            target.modifiers.remove(layer.modifier)
        live_update.drop_entry(target, layer)
        if layer.primary:
            distortion.remove_maps(target.data)  # "the mesh exactly as it was"
    if not layers.has_binding(target):
        registry.discard(target)
    target.update_tag()
    return had
