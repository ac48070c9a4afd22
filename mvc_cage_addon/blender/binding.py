"""Bind a mesh to a cage, store the binding in the .blend, and deform live from it.

The binding lives in the target object's ID property "mvc_cage_binding": the weights as one
float32 array, cage-major ((V, N): each cage vertex's weights contiguous, so that a full update
reads them once in order and an edit of k cage vertices reads only k rows), with their shape, a
format version and fingerprints.  A saved file deforms on reopening with no recompute; the
weights are read through a zero-copy view, so the binding holds them once.

Deformed positions go into a faces-free carrier mesh that the "MVC Cage" node group samples (see
nodes.py).  Per session, a cache keeps the last cage positions and deformed positions, for the
change test and incremental updates.
"""

import hashlib
import time
from concurrent.futures import ThreadPoolExecutor

import bpy
import numpy as np

from ..core.cage import diagnose_cage, prepare_cage
from ..core.errors import CageError
from ..core.mvc import evaluate, memory_per_point
from . import nodes

PROPERTY = "mvc_cage_binding"
FORMAT_VERSION = 1
# Points per bind step: their float64 weights take at most this many bytes before the float32 copy.
STEP_BYTES = 32 * 2**20


class BindError(Exception):
    """A bind that cannot be done, with a message for the user."""


# An edit of at most this fraction of the cage's vertices updates incrementally; after this many
# incremental updates a full one clears the float32 round-off they accumulate.
INCREMENTAL_FRACTION = 1 / 8
INCREMENTAL_LIMIT = 32
# Threads for the full product (memory-bound: 38 ms with 2 against 50 ms with 1, 130k x 642).
UPDATE_THREADS = 2

# target.session_uid -> {"cage": (V,3) float32 | None, "deformed": (N,3) float32 | None,
#                        "increments": int, "status": str (frozen: why), "warning": str}
_cache: dict[int, dict] = {}
_pool: ThreadPoolExecutor | None = None
# Pre-bind cage diagnostics for the panel, by content fingerprint (oldest dropped first).
DIAGNOSTICS_CACHE_SIZE = 16
_diagnostics_cache: dict[str, dict] = {}


def _update_pool() -> ThreadPoolExecutor:
    global _pool
    if _pool is None:
        _pool = ThreadPoolExecutor(max_workers=UPDATE_THREADS, thread_name_prefix="mvc-update")
    return _pool


def shutdown() -> None:
    """Drop the session cache and stop the update threads (the add-on is being disabled)."""
    global _pool
    clear_cache()
    if _pool is not None:
        _pool.shutdown(wait=True)
        _pool = None


def clear_cache() -> None:
    _cache.clear()


def _fingerprint(*arrays: np.ndarray) -> str:
    digest = hashlib.sha1()
    for array in arrays:
        digest.update(np.ascontiguousarray(array).tobytes())
        digest.update(str(array.shape).encode())
    return digest.hexdigest()


def mesh_vertices(mesh: bpy.types.Mesh) -> np.ndarray:
    """(n,3) float64 vertex positions of a mesh, read with foreach_get."""
    buffer = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", buffer)
    return buffer.reshape(-1, 3).astype(np.float64)


def _transform(matrix, points: np.ndarray) -> np.ndarray:
    m = np.array(matrix, dtype=np.float64)
    return points @ m[:3, :3].T + m[:3, 3]


def evaluated_cage(cage: bpy.types.Object, target: bpy.types.Object, depsgraph,
                   triangulate: bool = False):
    """The cage's evaluated vertices in the target's object space, (V,3), and (F,3) triangles."""
    cage_eval = cage.evaluated_get(depsgraph)
    target_eval = target.evaluated_get(depsgraph)
    mesh = cage_eval.to_mesh()
    try:
        vertices = mesh_vertices(mesh)
        triangles = None
        if triangulate:
            mesh.calc_loop_triangles()
            triangles = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
            mesh.loop_triangles.foreach_get("vertices", triangles)
            triangles = triangles.reshape(-1, 3).astype(np.int64)
    finally:
        cage_eval.to_mesh_clear()
    relative = target_eval.matrix_world.inverted() @ cage_eval.matrix_world
    return _transform(relative, vertices), triangles


def stored(target: bpy.types.Object):
    """The ID property group of a bound target, or None."""
    return target.get(PROPERTY) if target.type == "MESH" else None


def cage_diagnostics(cage: bpy.types.Object, target: bpy.types.Object, depsgraph) -> dict:
    """Counts of what would stop a bind: boundary, non-manifold, misoriented edges, zero-area."""
    vertices, triangles = evaluated_cage(cage, target, depsgraph, triangulate=True)
    if len(triangles) < 4:
        return {"faces": len(triangles)}
    # The panel asks on every redraw; the check costs ~11 ms for a 20k-triangle cage, reading the
    # cage ~4 ms.  Keyed by content, so any edit (or a new transform) gives a new entry.
    key = _fingerprint(vertices, triangles)
    cached = _diagnostics_cache.get(key)
    if cached is not None:
        return dict(cached)
    d = diagnose_cage(vertices, triangles)
    result = {"faces": len(triangles), "boundary_edges": len(d.boundary_edges),
              "nonmanifold_edges": len(d.nonmanifold_edges),
              "misoriented_edges": len(d.misoriented_edges),
              "degenerate_triangles": len(d.degenerate_triangles),
              "closed": d.closed, "consistently_oriented": d.consistently_oriented,
              "outward": d.outward}
    if len(_diagnostics_cache) >= DIAGNOSTICS_CACHE_SIZE:
        _diagnostics_cache.pop(next(iter(_diagnostics_cache)))  # the oldest entry
    _diagnostics_cache[key] = result
    return dict(result)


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
        # The transposing float32 cast (~12 ms for the Ju horse) on the update threads: numpy
        # releases the GIL while copying.

        def store(a, b):
            self.weights[:, piece.start + a:piece.start + b] = result.weights[a:b].T

        _in_column_blocks(count, store)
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
            "target_fingerprint": _fingerprint(self.points.astype(np.float32)),
            "cage_fingerprint": _fingerprint(self.triangles.astype(np.int32),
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
        _cache[target.session_uid] = _new_entry()  # the rest positions are those just bound
        carrier = _ensure_carrier(target)
        modifier = nodes.ensure_modifier(target)
        settings = target.mvc_cage
        nodes.set_strength(modifier, settings.strength)
        nodes.set_mask(modifier, settings.vertex_group, settings.invert_mask)
        nodes.set_objects(modifier, cage, carrier)
        # Getting the depsgraph evaluates it, and the add-on's depsgraph handler then deforms
        # the new binding already; this call then finds the cage unchanged and returns.
        update_target(target, bpy.context.evaluated_depsgraph_get())
        return binding_info(target)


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


def _ensure_carrier(target) -> bpy.types.Object:
    """The target's carrier object (created when missing), linked to no collection."""
    carrier = target.mvc_cage.carrier
    if carrier is None or carrier.type != "MESH":
        mesh = bpy.data.meshes.new(f"{target.name} MVC positions")
        carrier = bpy.data.objects.new(mesh.name, mesh)
        target.mvc_cage.carrier = carrier
    return carrier


def _remove_carrier(target) -> None:
    carrier = target.mvc_cage.carrier
    target.mvc_cage.carrier = None
    if carrier is not None:
        mesh = carrier.data
        bpy.data.objects.remove(carrier)
        if mesh is not None and mesh.users == 0:
            bpy.data.meshes.remove(mesh)


def unbind(target) -> bool:
    """Remove the binding, the modifier and the carrier; True when there was one."""
    had = stored(target) is not None
    if had:
        del target[PROPERTY]
    modifier = target.modifiers.get(nodes.MODIFIER_NAME)
    if modifier is not None:
        target.modifiers.remove(modifier)
    _remove_carrier(target)
    _cache.pop(target.session_uid, None)
    target.update_tag()
    return had


def _entry(target):
    """The session state of a bound target (created on first use), or None when unbound.

    On first use (e.g. after opening a file) the target's rest positions are checked against
    the fingerprint stored at bind.
    """
    entry = _cache.get(target.session_uid)
    if entry is None and stored(target) is not None:
        entry = _cache[target.session_uid] = _new_entry()
        check_target(target)
    return entry


def _new_entry() -> dict:
    return {"cage": None, "deformed": None, "increments": 0, "status": "", "warning": ""}


def check_target(target) -> None:
    """Warn (entry["warning"]) when the target's rest positions differ from those bound."""
    entry, data = _cache.get(target.session_uid), stored(target)
    if entry is None or data is None:
        return
    if len(target.data.vertices) != data["shape"][0]:
        return  # update_target reports and freezes this case
    now = _fingerprint(mesh_vertices(target.data).astype(np.float32))
    entry["warning"] = "" if now == data.get("target_fingerprint") else (
        "the mesh was edited since binding: it deforms from its old shape, rebind")


def weights_view(target) -> np.ndarray | None:
    """(V,N) float32 cage-major view of the stored weights (no copy), or None.

    Take a new view for each use: the ID property's memory may move (undo, file reload).
    """
    data = stored(target)
    if data is None or data.get("version") != FORMAT_VERSION:
        return None
    return _view(data)


def _view(data) -> np.ndarray:
    """(V,N) float32 view of the weights of a stored binding of the current format version."""
    n, v = data["shape"]
    return np.frombuffer(memoryview(data["weights"]), dtype=np.float32).reshape(v, n)


def deform(weights_t: np.ndarray, cage: np.ndarray) -> np.ndarray:
    """Deformed positions (N,3) float32 = lambda @ cage, from cage-major weights (V,N) float32."""
    n = weights_t.shape[1]
    cage_t = np.ascontiguousarray(cage.T, dtype=np.float32)
    out = np.empty((3, n), dtype=np.float32)

    def part(a, b):
        np.matmul(cage_t, weights_t[:, a:b], out=out[:, a:b])

    _in_column_blocks(n, part)
    return np.ascontiguousarray(out.T)


def _in_column_blocks(n: int, work) -> None:
    """work(a, b) for UPDATE_THREADS consecutive blocks a:b of range(n), on the update threads."""
    bounds = np.linspace(0, n, UPDATE_THREADS + 1).astype(int)
    list(_update_pool().map(work, bounds[:-1], bounds[1:]))


def update_target(target, depsgraph) -> None:
    """Write lambda(rest) @ cage_now into the target's carrier if the cage changed."""
    entry = _entry(target)
    if entry is None:
        return
    data = stored(target)
    version = data.get("version")
    if version != FORMAT_VERSION:
        entry["status"] = f"bind data of unknown format version {version}: rebind"
        return
    weights_t = _view(data)
    v, n = weights_t.shape
    cage = target.mvc_cage.cage
    if cage is None:
        entry["status"] = "the cage was deleted: frozen at the last shape, choose a cage and rebind"
        return
    if len(target.data.vertices) != n:
        if not entry["status"]:
            # The vertices no longer match the weights: show the mesh's own shape.
            _write_positions(target, np.empty((0, 3), np.float32))
            entry["cage"] = entry["deformed"] = None
        entry["status"] = (f"the target has {len(target.data.vertices)} vertices, bound with "
                           f"{n}: frozen, rebind")
        return
    try:
        cage_now, _ = evaluated_cage(cage, target, depsgraph)
    except (ReferenceError, RuntimeError) as error:
        entry["status"] = f"cannot read the cage: {error}"
        return
    if len(cage_now) != v:
        entry["status"] = (f"the cage has {len(cage_now)} vertices, bound with {v}: "
                           "frozen at the last good shape, rebind")
        return
    cage32 = cage_now.astype(np.float32)
    last, deformed = entry["cage"], entry["deformed"]
    carrier = target.mvc_cage.carrier
    carrier_ok = carrier is not None and len(carrier.data.vertices) == n
    if last is not None and carrier_ok and not entry["status"]:
        changed = np.flatnonzero((cage32 != last).any(axis=1))
        if len(changed) == 0:
            return
        if len(changed) <= INCREMENTAL_FRACTION * v and entry["increments"] < INCREMENTAL_LIMIT:
            delta = cage32[changed] - last[changed]
            deformed += weights_t[changed].T @ delta
            entry["increments"] += 1
            entry["cage"] = cage32
            _write_positions(target, deformed)
            return
    entry["status"] = ""
    entry["cage"] = cage32
    entry["deformed"] = deform(weights_t, cage32)
    entry["increments"] = 0
    _write_positions(target, entry["deformed"])


def _write_positions(target, positions: np.ndarray) -> None:
    carrier = _ensure_carrier(target)
    mesh = carrier.data
    if len(mesh.vertices) != len(positions):
        mesh.clear_geometry()
        mesh.vertices.add(len(positions))
    # Through the "position" attribute: 0.2 ms for 130k vertices, where vertices.foreach_set("co")
    # took 25 ms (scripts/benchmark.py, live update).
    if len(positions):
        mesh.attributes["position"].data.foreach_set("vector", positions.ravel())
    mesh.update()


def update_all(scene, depsgraph, updates=()) -> None:
    """Update every bound target of the scene; `updates` are the depsgraph's ID updates (the
    targets whose own mesh geometry changed get their fingerprint checked)."""
    edited = {update.id.original.name for update in updates
              if update.is_updated_geometry and isinstance(update.id, bpy.types.Mesh)}
    for obj in scene.objects:
        if obj.type == "MESH" and PROPERTY in obj.keys():
            if obj.data.name in edited and obj.session_uid in _cache:
                check_target(obj)
            update_target(obj, depsgraph)


def binding_info(target) -> dict | None:
    """What the panel shows about a binding, or None when the target is not bound."""
    if target is None or target.type != "MESH":
        return None
    data = stored(target)
    if data is None:
        return None
    entry = _entry(target)
    shape = tuple(data.get("shape", (0, 0)))
    return {
        "version": data.get("version"),
        "cage": target.mvc_cage.cage.name if target.mvc_cage.cage else None,
        "target_vertices": shape[0],
        "cage_vertices": shape[1],
        "cage_triangles": data.get("triangle_count"),
        "inside": data.get("inside"),
        "on_surface": data.get("on_surface"),
        "outside": data.get("outside"),
        "bind_seconds": data.get("bind_seconds"),
        "memory_bytes": shape[0] * shape[1] * 4,
        "residual": data.get("residual"),
        "status": (entry["status"] or entry["warning"]) if entry else "",
    }
