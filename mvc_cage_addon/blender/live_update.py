"""What runs on every depsgraph update and frame change: the session cache and live deformation.

Per session, a cache keeps each bound target's last cage positions and deformed positions, for
the change test and incremental updates; the deformed positions go into the target's carrier.
"""

import bpy
import numpy as np

from . import threads
from .carrier import write_positions
from .mesh_data import evaluated_cage, mesh_vertices
from .messages import bind_warnings
from .storage import FORMAT_VERSION, PROPERTY, fingerprint, stored, view

# An edit of at most this fraction of the cage's vertices updates incrementally; after this many
# incremental updates a full one clears the float32 round-off they accumulate.
INCREMENTAL_FRACTION = 1 / 8
INCREMENTAL_LIMIT = 32

# target.session_uid -> {"cage": (V,3) float32 | None, "deformed": (N,3) float32 | None,
#                        "increments": int, "status": str (frozen: why), "warning": str}
_cache: dict[int, dict] = {}


def shutdown() -> None:
    """Drop the session cache and stop the update threads (the add-on is being disabled)."""
    clear_cache()
    threads.shutdown_pool()


def clear_cache() -> None:
    _cache.clear()


def new_entry(target) -> dict:
    """A fresh session entry for a target whose rest positions are those just bound."""
    entry = _cache[target.session_uid] = _new_entry()
    return entry


def drop_entry(target) -> None:
    _cache.pop(target.session_uid, None)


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
    now = fingerprint(mesh_vertices(target.data).astype(np.float32))
    entry["warning"] = "" if now == data.get("target_fingerprint") else (
        "the mesh was edited since binding: it deforms from its old shape, rebind")


def deform(weights_t: np.ndarray, cage: np.ndarray) -> np.ndarray:
    """Deformed positions (N,3) float32 = lambda @ cage, from cage-major weights (V,N) float32."""
    n = weights_t.shape[1]
    cage_t = np.ascontiguousarray(cage.T, dtype=np.float32)
    out = np.empty((3, n), dtype=np.float32)

    def part(a, b):
        np.matmul(cage_t, weights_t[:, a:b], out=out[:, a:b])

    threads.in_column_blocks(n, part)
    return np.ascontiguousarray(out.T)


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
    weights_t = view(data)
    v, n = weights_t.shape
    cage = target.mvc_cage.cage
    if cage is None:
        entry["status"] = "the cage was deleted: frozen at the last shape, choose a cage and rebind"
        return
    if len(target.data.vertices) != n:
        if not entry["status"]:
            # The vertices no longer match the weights: show the mesh's own shape.
            write_positions(target, np.empty((0, 3), np.float32))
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
            write_positions(target, deformed)
            return
    entry["status"] = ""
    entry["cage"] = cage32
    entry["deformed"] = deform(weights_t, cage32)
    entry["increments"] = 0
    write_positions(target, entry["deformed"])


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
        "beyond_range": data.get("beyond_range", 0),
        "status": (entry["status"] or entry["warning"]) if entry else "",
        "warnings": bind_warnings(data),
    }
