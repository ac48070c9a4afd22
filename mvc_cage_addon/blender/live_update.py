# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""What runs on every depsgraph update and frame change: the session cache and live deformation.

For each registered target (registry.py) the update reads the bound cage in the given depsgraph
(the viewport's, or the render's during renders), checks that it is still the bound cage with
its bound topology, and writes the offsets lambda(rest) @ (cage_now - cage_rest) into the
target's carrier; the node group adds them to the mesh reaching the modifier.  Per session, a
cache keeps each target's last cage displacement and offsets, for the change test and
incremental updates.  Every state that cannot be deformed right is frozen at the last good
shape (or passed through) with a status for the panel and one console line.
"""

import bpy
import numpy as np

from . import (
    changes,
    compat,
    distortion,
    layers,
    nodes,
    registry,
    render_traps,
    state,
    storage,
    threads,
)
from .carrier import ensure_carrier, remove_carrier, write_positions
from .diagnostics import index_list
from .mesh_data import cage_to_target, mesh_vertices, read_cage, transform
from .storage import FORMAT_VERSION, fingerprint, view

# An edit of at most this fraction of the cage's vertices updates incrementally; after this many
# incremental updates a full one clears the float32 round-off they accumulate.
INCREMENTAL_FRACTION = 1 / 8
INCREMENTAL_LIMIT = 32
PREFIX = "MVC Cage"

def after_load() -> None:
    """Check and update every binding of a file just opened.

    The first evaluation of a loaded file runs no depsgraph_update_post handler, and a file's
    carriers may not match its bindings any more (a library override reloads the library's
    binding, a library changed): evaluate now rather than show them until the next edit.
    """
    storage.remove_orphan_arrays()
    context = bpy.context
    if context.scene is None or context.view_layer is None or not registry.targets():
        return
    update_all(context.scene, context.evaluated_depsgraph_get(), structural=True)


def new_entry(target, layer=None) -> state.TargetState:
    """A fresh session entry for a binding whose rest positions are those just bound (the
    target's first binding, or a further layer)."""
    registry.add(target)
    if layer is None or layer.primary:
        distortion.forget(target)  # maps written for the previous binding describe another rest
    entry = state.targets[_state_key(target, layer)] = state.TargetState()
    return entry


def drop_entry(target, layer=None) -> None:
    state.targets.pop(_state_key(target, layer), None)
    if layer is None or layer.primary:
        distortion.drop(target)


def _state_key(target, layer):
    return target.session_uid if layer is None else layer.state_key


def entry_of(target, layer=None):
    """The session state of a binding (created on first use), or None when unbound.

    On first use (e.g. after opening a file) the target's rest positions are checked against
    the fingerprint stored at bind.
    """
    layer = layer if layer is not None else layers.Layer(target, storage.PROPERTY, None)
    entry = state.targets.get(layer.state_key)
    if entry is None and layer.data is not None:
        entry = state.targets[layer.state_key] = state.TargetState()
        _check_fingerprint(target, layer, entry)
    return entry


def _say(label, entry, line: str) -> None:
    """One console line per change of a binding's state (headless and render runs read these).
    label: the target, or a layer (named by its target and modifier)."""
    if line and entry.printed != line:
        print(f"{PREFIX}: '{_name(label)}': {line}", flush=True)
    entry.printed = line


def _name(label) -> str:
    return label.label if isinstance(label, layers.Layer) else label.name


def _freeze(label, entry, status: str) -> None:
    entry.status = status
    _say(label, entry, status)


def _note(label, entry, kind: str, message: str | None) -> None:
    if message:
        if entry.notes.get(kind) != message:
            print(f"{PREFIX}: '{_name(label)}': {message}", flush=True)
        entry.notes[kind] = message
    else:
        entry.notes.pop(kind, None)


def check_target(target) -> None:
    """Warn when the target's own rest positions differ from those bound (for each binding)."""
    for layer in layers.bound(target):
        entry = state.targets.get(layer.state_key)
        if entry is not None:
            _check_fingerprint(target, layer, entry)


def end_applied(target) -> None:
    """End the bindings whose MVC Cage modifier was applied or removed (before the fingerprint
    check of this update).  Applying one writes its result into the mesh: for the other
    bindings that is no edit (they deform the mesh as it reaches them, the applied result
    included), so their fingerprints are taken again, unless they were flagged as edited."""
    gone = [layer for layer in layers.bound(target) if layer.modifier is None]
    if not gone:
        return
    for layer in gone:
        _end_binding(target, layer, "its MVC Cage modifier was applied or removed"
                     if layer.primary else "an MVC Cage modifier was applied or removed")
    if target.library is not None or target.override_library is not None:
        return  # the library's binding is not ours to change
    now = None
    for layer in layers.bound(target):
        entry = state.targets.get(layer.state_key)
        data = layer.data
        if (entry is None or "edited" in entry.notes or layer.modifier is None
                or len(target.data.vertices) != data.get("base_vertices", data["shape"][0])):
            continue  # (no session state: the fingerprint check decides, as on opening)
        if now is None:
            now = fingerprint(mesh_vertices(target.data).astype(np.float32))
        data["target_fingerprint"] = now


def _check_fingerprint(target, layer, entry) -> None:
    data = layer.data
    if data is None or layer.modifier is None:
        return  # (no modifier: it was applied, and the binding ends in update_target)
    if len(target.data.vertices) != data.get("base_vertices", data["shape"][0]):
        return  # the node group passes such a mesh through; update_target reports it
    now = fingerprint(mesh_vertices(target.data).astype(np.float32))
    _note(layer, entry, "edited", None if now == data.get("target_fingerprint") else
          "the mesh was edited since binding: it deforms from its old shape, rebind")


def deform(weights_t: np.ndarray, cage: np.ndarray) -> np.ndarray:
    """(N,3) float32 = lambda @ cage, from cage-major weights (V,N) float32 and cage (V,3)."""
    n = weights_t.shape[1]
    cage_t = np.ascontiguousarray(cage.T, dtype=np.float32)
    out = np.empty((3, n), dtype=np.float32)

    def part(a, b):
        np.matmul(cage_t, weights_t[:, a:b], out=out[:, a:b])

    threads.in_column_blocks(n, part)
    return np.ascontiguousarray(out.T)


def _end_binding(target, layer, reason: str) -> None:
    """The modifier was applied or removed: the binding ends (stored data, carrier, cache)."""
    remove_carrier(target, layer)
    storage.remove(target, layer.key)
    drop_entry(target, layer)
    if not layers.has_binding(target):
        registry.discard(target)
    print(f"{PREFIX}: '{target.name}': {reason}: binding removed", flush=True)


def _detach_unbound_modifier(target, modifier) -> None:
    """A modifier without a binding (copied from a bound object, or duplicated in the stack)
    must not follow another binding's carrier: it would add the same offsets a second time."""
    if nodes.get_input(modifier, "Positions") is not None:
        nodes.set_objects(modifier, nodes.get_input(modifier, "Cage"), None)
        print(f"{PREFIX}: '{target.name}': the MVC Cage modifier '{modifier.name}' has no "
              "binding (copied?): it passes the mesh through; bind it", flush=True)


def layer_of(target, modifier):
    return next((layer for layer in layers.of(target) if layer.modifier == modifier), None)


def release_deleted_cage(target) -> None:
    """A cage in no collection was deleted by the user: drop the add-on's pointers to it, so
    that it is not kept alive (and saved) by the binding; the target freezes (update_target)."""
    for layer in layers.bound(target):
        modifier = layer.modifier
        if modifier is None or layer.data.get("version") != FORMAT_VERSION:
            continue
        cage = nodes.get_input(modifier, "Cage")
        if cage is None or cage.users_collection:
            continue
        _remember_cage_name(target, layer.data, cage)  # the name at deletion, for the status
        nodes.set_objects(modifier, None, nodes.get_input(modifier, "Positions"))
        if layer.primary and target.mvc_cage.cage == cage:
            target.mvc_cage.cage = None


def _remember_cage_name(target, data, cage) -> None:
    """Keep the stored cage name current (the cage may have been renamed since binding): the
    status names it once the cage is deleted.  Not on library data: its binding is the
    library's."""
    if target.library is not None or target.override_library is not None:
        return
    if data.get("version") == FORMAT_VERSION and data.get("cage_name") != cage.name:
        data["cage_name"] = cage.name


def _own_carrier(target, layer, entry) -> None:
    """Give a duplicate its own carrier, and point the modifier at the layer's carrier."""
    modifier = layer.modifier
    before = layer.carrier()
    carrier = ensure_carrier(target, layer)
    if carrier != before:
        entry.cage_moved = entry.offsets = None  # a full update into the new carrier
        if before is not None:
            why = ("were linked from a library" if before.library is not None else
                   "were shared with another binding (a duplicate)")
            print(f"{PREFIX}: '{_name(layer)}': its deformed positions {why}: it has its own "
                  "now", flush=True)
    if nodes.get_input(modifier, "Positions") != carrier:
        nodes.set_objects(modifier, nodes.get_input(modifier, "Cage"), carrier)
    # A modifier copied over from another binding (Copy Modifiers) carries its bound count.
    if nodes.set_bound_count(modifier, layer.data["shape"][0]):
        target.update_tag()


def _check_mask(target, modifier, entry) -> None:
    """A missing mask vertex group means no mask, as for Blender's modifiers, with a note."""
    settings = target.mvc_cage
    name = settings.vertex_group
    missing = bool(name) and target.vertex_groups.get(name) is None
    if nodes.set_mask(modifier, "" if missing else name, settings.invert_mask and not missing):
        target.update_tag()  # ID property writes do not re-evaluate the modifier by themselves
    _note(target, entry, "mask", f"vertex group '{name}' not found: deforming without a mask"
          if missing else None)


def _check_stacked_mask(target, layer, entry) -> None:
    """A stacked cage's mask is its modifier's own input: a vertex group it names that does not
    exist reads as 0 in Geometry Nodes (the modifier deforms nothing); say so."""
    modifier = layer.modifier
    identifier = nodes.socket_identifier("Mask", modifier.node_group)
    name = compat.modifier_input_attribute(modifier, identifier)
    missing = bool(name) and target.vertex_groups.get(name) is None
    _note(layer, entry, "mask", f"vertex group '{name}' not found: this modifier's mask is 0 "
                                "everywhere (it deforms nothing)" if missing else None)


def static_status(target, data, modifier, primary: bool = True) -> str:
    """Why a binding is frozen, for what can be told without evaluating anything ("" if not).
    The Cage field (target.mvc_cage.cage) is the first binding's."""
    version = data.get("version")
    if version != FORMAT_VERSION:
        if version == 1:
            return ("bind data of format version 1 (an older add-on, without the rest pose): "
                    "frozen at the last shape, rebind")
        return f"bind data of unknown format version {version}: frozen, rebind"
    if modifier is None:
        return "its MVC Cage modifier was removed: rebind"
    cage = nodes.get_input(modifier, "Cage")
    if cage is None:
        return (f"the cage '{data.get('cage_name', '')}' was deleted: frozen at the last shape, "
                "choose a cage and rebind")
    chosen = target.mvc_cage.cage
    if primary and chosen != cage:
        return (f"the Cage field is {repr(chosen.name) if chosen else 'empty'}, bound to "
                f"'{cage.name}': frozen, rebind to follow it")
    return ""


def _incoming_mismatch(target, depsgraph, data, modifier) -> bool:
    """Whether the node group passed the mesh through (its vertex count is not the bound one)."""
    if target.data.is_editmode:
        # In edit mode the evaluated mesh wraps the edit mesh and shows no attributes: count
        # the edit mesh's vertices (a vertex added or deleted there changes the incoming count).
        import bmesh

        count = len(bmesh.from_edit_mesh(target.data).verts)
        return count != data.get("base_vertices", data["shape"][0])
    mesh = target.evaluated_get(depsgraph).data
    if mesh is None or mesh.attributes.get(nodes.COUNT_MISMATCH) is None:
        return False
    # Some MVC Cage modifier of the stack passed the mesh through (the mark is the stack's, not
    # this modifier's): an unbound one added below (Add Cage) marks it too.  When nothing above
    # this modifier can change the vertex count, the mesh's own count is the incoming one.
    rendering = depsgraph.mode == "RENDER"
    for above in target.modifiers:
        if above == modifier:
            return len(target.data.vertices) != data.get("base_vertices", data["shape"][0])
        enabled = above.show_render if rendering else above.show_viewport
        if enabled and above.type not in render_traps.COUNT_KEEPING and not (
                above.type == "NODES" and nodes.is_ours(above.node_group)):
            return True  # (a generative modifier above: the mark may well be this one's)
    return True


def update_target(target, depsgraph) -> None:
    """Update each of the target's bindings (layers, in stack order) and pass its unbound MVC
    Cage modifiers through."""
    for layer in layers.of(target):
        if layer.data is None:
            _detach_unbound_modifier(target, layer.modifier)
        else:
            _update_layer(target, layer, depsgraph)


def _update_layer(target, layer, depsgraph) -> None:
    """Write lambda(rest) @ (cage_now - cage_rest) into the layer's carrier if the cage moved."""
    modifier, data = layer.modifier, layer.data
    entry = entry_of(target, layer)
    if modifier is None:
        _end_binding(target, layer, "its MVC Cage modifier was applied or removed"
                     if layer.primary else "an MVC Cage modifier was applied or removed")
        return
    if data.get("version") != FORMAT_VERSION:
        _freeze(layer, entry, static_status(target, data, modifier, layer.primary))
        return
    _own_carrier(target, layer, entry)
    if layer.primary:
        _check_mask(target, modifier, entry)
    else:
        _check_stacked_mask(target, layer, entry)
    weights_t = view(data)
    v, n = weights_t.shape
    bound_cage = nodes.get_input(modifier, "Cage")
    if bound_cage is not None:
        _remember_cage_name(target, data, bound_cage)
    frozen = static_status(target, data, modifier, layer.primary)
    if frozen:
        _freeze(layer, entry, frozen)
        return
    cage = nodes.get_input(modifier, "Cage")
    if _incoming_mismatch(target, depsgraph, data, modifier):
        _freeze(layer, entry, f"the mesh reaching the modifier no longer has the {n} vertices "
                              "it was bound with: passed through unchanged, rebind")
        return
    try:
        read = read_cage(cage, depsgraph, expected_topology=data["cage_topology"])
        relative = cage_to_target(cage, target, depsgraph)
    except (ReferenceError, RuntimeError) as error:
        _freeze(layer, entry, f"cannot read the cage: {error}")
        return
    if read.topology != data["cage_topology"]:
        _freeze(layer, entry, f"the cage '{cage.name}' has other vertices or faces than it was "
                              "bound with (reordered or edited): frozen at the last good shape, "
                              "rebind")
        return
    bad = _non_finite(read.local, relative)
    if bad:
        _freeze(layer, entry, f"the cage '{cage.name}' has NaN or infinite coordinates at {bad}: "
                              "frozen at the last good shape")
        return
    _note(layer, entry, "source", None if read.source == "evaluated" else
          f"the cage '{cage.name}' has modifiers that change its topology: it deforms from its "
          "own mesh, its modifiers and shape keys are not followed")
    rest = np.frombuffer(memoryview(data["rest_cage_in_target"]), np.float64).reshape(-1, 3)
    moved = (transform(relative, read.local) - rest).astype(np.float32)
    last, offsets = entry.cage_moved, entry.offsets
    carrier = layer.carrier()
    carrier_ok = len(carrier.data.vertices) == n and offsets is not None
    if last is not None and carrier_ok and not entry.status:
        changed = np.flatnonzero((moved != last).any(axis=1))
        if len(changed) == 0:
            _distortion(target, layer, entry, rest, moved)  # switched on since the last change
            return
        if len(changed) <= INCREMENTAL_FRACTION * v and entry.increments < INCREMENTAL_LIMIT:
            offsets += weights_t[changed].T @ (moved[changed] - last[changed])
            entry.increments += 1
            entry.cage_moved = moved
            write_positions(target, offsets, layer)
            _distortion(target, layer, entry, rest, moved)
            return
    if entry.status:
        entry.status = ""
        _say(layer, entry, "")
    entry.cage_moved = moved
    entry.offsets = deform(weights_t, moved)
    entry.increments = 0
    write_positions(target, entry.offsets, layer)
    _distortion(target, layer, entry, rest, moved)


def _non_finite(cage_local: np.ndarray, cage_to_target_matrix: np.ndarray) -> str:
    """Which part of the cage as read is NaN or infinite ("" when all is finite): a rig or
    driver glitch must freeze the target, not turn every vertex of it NaN.
    cage_local: (V,3) float64; cage_to_target_matrix: (4,4)."""
    if not np.isfinite(cage_to_target_matrix).all():
        return "its object transform (or the target's)"
    bad = np.flatnonzero(~np.isfinite(cage_local).all(axis=1))
    if len(bad) == 0:
        return ""
    if len(bad) == 1:
        return f"vertex {int(bad[0])}"
    return f"{len(bad)} vertices: {index_list(bad)}"


def _distortion(target, layer, entry, rest, moved) -> None:
    """Distortion maps follow the cage when the target has them on (one flag read otherwise);
    they describe the target's first binding."""
    if not layer.primary or not target.mvc_cage.distortion_maps:
        return
    try:
        distortion.follow(target, rest + moved)
    except Exception as error:  # in a handler: one line, and the other targets go on
        _note(target, entry, "distortion", f"distortion maps not updated: {error}")
    else:
        _note(target, entry, "distortion", None)


def update_all(scene, depsgraph, updates=None, structural: bool | None = None) -> None:
    """Update the registered targets evaluated in this depsgraph.

    updates: the depsgraph's ID updates (new objects are registered, targets whose own mesh
    changed get their fingerprint checked, and only the targets whose cage or own object was
    re-evaluated are updated); None (a frame change, a file loaded): anything may have
    changed, every target is updated.  Deleted cages are released after relinking changes, or
    when `structural`.
    """
    everything = updates is None
    updates = [] if everything else list(updates)
    registry.add_from_updates(updates)
    if structural is None:
        structural = changes.structural(updates)
    everything = everything or structural
    touched = changes.touched(updates)
    edited = {update.id.original.name for update in updates
              if update.is_updated_geometry and isinstance(update.id, bpy.types.Mesh)}
    rendering = depsgraph.mode == "RENDER"
    targets = registry.targets()
    for obj in targets:
        if not everything and not changes.may_have_moved(obj, touched):
            continue  # the idle path: nothing it follows was re-evaluated
        if obj.library is not None or not obj.evaluated_get(depsgraph).is_evaluated:
            continue  # linked data is not ours to change; or not in this depsgraph
        try:
            if structural:
                release_deleted_cage(obj)
            end_applied(obj)
            primary = state.targets.get(obj.session_uid)
            if obj.data.name in edited:
                if primary is not None and primary.own_mesh_write:
                    primary.own_mesh_write = False  # the distortion maps written on it
                else:
                    check_target(obj)
            update_target(obj, depsgraph)
        except Exception as error:  # one target's failure must not stop the others' updates
            entry = state.targets.setdefault(obj.session_uid, state.TargetState())
            _freeze(obj, entry, f"update failed ({type(error).__name__}: {error}): frozen at "
                                "the last good shape, rebind")
        if rendering:
            for layer in layers.bound(obj):
                entry = state.targets.get(layer.state_key)
                if entry is not None and entry.status:
                    print(f"{PREFIX}: render frame {scene.frame_current}, '{_name(layer)}': "
                          f"{entry.status}", flush=True)
    # Session state of targets that are gone (deleted, or unbound elsewhere) is not kept.
    alive = {obj.session_uid for obj in targets}
    for key in [key for key in state.targets
                if (key[0] if isinstance(key, tuple) else key) not in alive]:
        del state.targets[key]
    # Maps written during this update are evaluated with it (no handler sees them): a later
    # geometry update of those meshes is an edit.
    for entry in state.targets.values():
        entry.own_mesh_write = False


def before_save() -> None:
    """Release the cages deleted since the last update, and the weights of deleted targets, so
    that the file does not keep them."""
    for obj in registry.targets():
        if obj.library is None:
            release_deleted_cage(obj)
    storage.remove_orphan_arrays()
