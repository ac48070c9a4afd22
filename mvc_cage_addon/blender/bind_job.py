"""The bind: compute a target's weights in steps, store them, and remove a binding."""

import time

import bpy
import numpy as np

from ..core.cage import prepare_cage
from ..core.errors import CageError
from ..core.mvc import evaluate, memory_per_point
from . import live_update, nodes
from .carrier import ensure_carrier, remove_carrier
from .mesh_data import evaluated_cage, mesh_vertices
from .storage import FORMAT_VERSION, PROPERTY, fingerprint, stored
from .threads import in_column_blocks

# Points per bind step: their float64 weights take at most this many bytes before the float32 copy.
STEP_BYTES = 32 * 2**20


class BindError(Exception):
    """A bind that cannot be done, with a message for the user."""


class BindJob:
    """A bind computed in steps (for progress and cancelling); nothing is stored until finish().

    Raises BindError on construction for anything that makes the bind impossible.
    """

    def __init__(self, target, cage, *, allow_open=False, memory_limit=None):
        if target is None or target.type != "MESH":
            raise BindError("the target must be a mesh object")
        if cage is None:
            raise BindError("choose a cage object first")
        if cage == target:
            raise BindError("the cage cannot be the target itself")
        if cage.type != "MESH":
            raise BindError(f"the cage '{cage.name}' is not a mesh object")
        self.start = time.perf_counter()
        self.target, self.cage = target, cage
        depsgraph = bpy.context.evaluated_depsgraph_get()
        self.cage_vertices, self.triangles = evaluated_cage(cage, target, depsgraph,
                                                            triangulate=True)
        if len(self.triangles) == 0:
            raise BindError(f"the cage '{cage.name}' has no faces")
        try:
            self.topology = prepare_cage(self.cage_vertices, self.triangles, allow_open=allow_open)
        except CageError as error:
            raise BindError(f"cage '{cage.name}': {error}") from None
        self.points = mesh_vertices(target.data)
        if len(self.points) == 0:
            raise BindError(f"the target '{target.name}' has no vertices")
        n, v = len(self.points), len(self.cage_vertices)
        self.chunk = max(64, STEP_BYTES // (8 * v))
        needed = n * v * 4 + self.chunk * v * 8 + memory_per_point(len(self.triangles), 0) * min(
            n, self.chunk)
        if memory_limit is not None and needed > memory_limit:
            raise BindError(f"binding needs about {needed / 2**20:.0f} MiB, over the limit of "
                            f"{memory_limit / 2**20:.0f} MiB set in the add-on's preferences")
        # Cage-major from the start: storing it then makes one copy, not two.
        self.weights = np.empty((v, n), dtype=np.float32)
        self.on_surface = np.zeros(n, dtype=bool)
        self.inside = np.zeros(n, dtype=bool)
        self.residual = 0.0
        self.done = 0

    @property
    def total(self) -> int:
        return len(self.points)

    def step(self, max_points: int | None = None) -> bool:
        """Compute the next points (at most max_points); True when all are done."""
        count = min(max_points or self.chunk, self.chunk, self.total - self.done)
        piece = slice(self.done, self.done + count)
        result = evaluate(self.topology, self.points[piece], order=0)
        # The transposing float32 cast on the update threads: numpy releases the GIL while
        # copying.

        def store(a, b):
            self.weights[:, piece.start + a:piece.start + b] = result.weights[a:b].T

        in_column_blocks(count, store)
        self.on_surface[piece] = result.on_surface
        self.inside[piece] = result.inside
        residual = np.abs(result.weights @ self.cage_vertices - self.points[piece]).max()
        self.residual = max(self.residual, float(residual))
        self.done += count
        return self.done >= self.total

    def finish(self) -> dict:
        """Store the binding on the target, add the modifier and deform; returns binding_info."""
        target, cage = self.target, self.cage
        inside, on = self.inside, self.on_surface
        target[PROPERTY] = {
            "version": FORMAT_VERSION,
            "weights": self.weights.ravel(),
            "shape": [self.total, len(self.cage_vertices)],
            "triangles": self.triangles.astype(np.int32).ravel(),
            "target_fingerprint": fingerprint(self.points.astype(np.float32)),
            "cage_fingerprint": fingerprint(self.triangles.astype(np.int32),
                                            self.cage_vertices.astype(np.float32)),
            "bind_seconds": time.perf_counter() - self.start,
            "residual": self.residual,
            "inside": int((inside & ~on).sum()),
            "on_surface": int(on.sum()),
            "outside": int((~inside & ~on).sum()),
            "triangle_count": len(self.triangles),
        }
        self.weights = None  # the ID property holds the only copy from now on
        target.mvc_cage.cage = cage
        live_update.new_entry(target)  # the rest positions are those just bound
        carrier = ensure_carrier(target)
        modifier = nodes.ensure_modifier(target)
        settings = target.mvc_cage
        nodes.set_strength(modifier, settings.strength)
        nodes.set_mask(modifier, settings.vertex_group, settings.invert_mask)
        nodes.set_objects(modifier, cage, carrier)
        # Getting the depsgraph evaluates it, and the add-on's depsgraph handler then deforms
        # the new binding already; this call then finds the cage unchanged and returns.
        live_update.update_target(target, bpy.context.evaluated_depsgraph_get())
        return live_update.binding_info(target)


def bind(target, cage, *, allow_open=False, memory_limit=None, progress=None) -> dict:
    """Compute and store the binding of target to cage; returns binding_info(target).

    progress(done, total) may return False to cancel.  Raises BindError with a user-facing
    message (also when cancelled); the target is untouched then.
    """
    job = BindJob(target, cage, allow_open=allow_open, memory_limit=memory_limit)
    while not job.step():
        if progress is not None and progress(job.done, job.total) is False:
            raise BindError("bind cancelled")
    if progress is not None:
        progress(job.done, job.total)
    return job.finish()


def unbind(target) -> bool:
    """Remove the binding, the modifier and the carrier; True when there was one."""
    had = stored(target) is not None
    if had:
        del target[PROPERTY]
    modifier = target.modifiers.get(nodes.MODIFIER_NAME)
    if modifier is not None:
        target.modifiers.remove(modifier)
    remove_carrier(target)
    live_update.drop_entry(target)
    target.update_tag()
    return had
