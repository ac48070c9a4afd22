# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Distortion maps: point attributes of a bound target measuring how its cage deforms it.

At each target vertex x (rest position), with the cage P now (target space):

- "mvc_stretch": largest over smallest singular value of J f(x) (1 for a similarity);
- "mvc_volume": det J f(x) (1 for a volume-preserving map, negative where it inverts);
- "mvc_hessian": ||H f(x)||_F over the three coordinates (0 for an affine map).

J f(x) = sum_i p_i (x) grad lambda_i(x) and H f(x) = sum_i p_i (x) H lambda_i(x) are linear in
the cage (core/distortion.py computes the maps).  Without a cache the derivatives are
re-evaluated (order 2) for each refresh, in chunks of core.distortion.CHUNK points, so memory
stays bounded.  A binding made with "Cache Jacobians" stores
grad lambda at the bound vertices (storage.jacobians_view, N x V x 3 float32): refreshes then
take stretch and volume from it (no evaluation) and leave
"mvc_hessian" as last computed on request (write_distortion_maps), flagged in hessian_status.

They are written as FLOAT point attributes of the target's mesh, which the MVC Cage modifier
passes on to shaders (Attribute node), and, with a colour map chosen (target.mvc_cage
.distortion_color), as the colour attribute COLOR_ATTRIBUTE (active, for the viewport's solid
shading with colour "Attribute", color_type 'VERTEX').  Vertices on the cage surface have no
derivatives: 0 is written there and counted in the result.

The maps are measured in world units: the target's positions are in its local space, which a
non-uniform object scale skews, so J is taken as A J_local A^-1 with A the 3x3 of the target's
world matrix (a rotation of the cage object then reads stretch 1 whatever the target's scale).
"""

import time

import bpy
import numpy as np

from ..core.distortion import color_map, distortion, distortion_from_gradients
from ..core.errors import ComputationCancelled, DistortionError
from . import state, storage
from .binding import bound_positions_target_local, followed_cage_target_local

NAMES = ("mvc_stretch", "mvc_volume", "mvc_hessian")
COLOR_ATTRIBUTE = "mvc_distortion_color"

def drop(target) -> None:
    """The target is unbound: its maps' state is not kept."""
    state.distortion.pop(target.session_uid, None)


def forget(target) -> None:
    """The next follow() writes the target's maps whatever its pose (settings changed)."""
    written = state.distortion.get(target.session_uid)
    if written is not None:
        written.pose = None


def _float_attribute(mesh, name: str, values: np.ndarray) -> None:
    attribute = mesh.attributes.get(name)
    if attribute is not None and (attribute.domain, attribute.data_type) != ("POINT", "FLOAT"):
        mesh.attributes.remove(attribute)
        attribute = None
    if attribute is None:
        attribute = mesh.attributes.new(name, "FLOAT", "POINT")
    attribute.data.foreach_set("value", values.astype(np.float32))


def _read_attribute(mesh, name: str) -> np.ndarray | None:
    attribute = mesh.attributes.get(name)
    if attribute is None or (attribute.domain, attribute.data_type) != ("POINT", "FLOAT"):
        return None
    values = np.empty(len(mesh.vertices), dtype=np.float32)
    attribute.data.foreach_get("value", values)
    return values.astype(np.float64)


def _bound_points(target, data) -> np.ndarray:
    """(N,3) the positions the target was bound at (those the cached Jacobians belong to), not
    its own vertices: a modifier or shape key above MVC Cage moves them."""
    if len(target.data.vertices) != data["shape"][0]:
        raise DistortionError(f"'{target.name}' has {len(target.data.vertices)} vertices, "
                            f"{data['shape'][0]} when bound: rebind")
    return bound_positions_target_local(target)


def update_maps(target, cage_now: np.ndarray) -> dict:
    """Write the maps of target for the cage at cage_now (V,3, target space): stretch and
    volume from the binding's cached Jacobians when it has them (mvc_hessian stays as last
    evaluated, flagged by hessian_status), else all three evaluated.  Returns {"vertices",
    "on_surface", "stretch_max", "volume_min", "hessian_max", "hessian_current", "cached",
    "seconds"}.  Raises DistortionError.
    """
    return _write_maps(target, cage_now, storage.jacobians_view)


def evaluate_maps(target, cage_now: np.ndarray, progress=None) -> dict:
    """Write the three maps of target for the cage at cage_now (V,3, target space), their
    derivatives evaluated even when the binding caches its Jacobians; progress(done, total) may
    return False to cancel (DistortionError).  Returns what update_maps returns."""
    return _write_maps(target, cage_now, lambda _target: None, progress)


def _write_maps(target, cage_now: np.ndarray, cached_gradients, progress=None) -> dict:
    """update_maps and evaluate_maps: cached_gradients(target) gives the (N,V,3) gradients the
    maps are taken from, or None to evaluate them."""
    start = time.perf_counter()
    data = storage.current(target)
    if data is None:
        raise DistortionError(f"'{target.name}' is not bound (in the current format): bind it")
    if target.mode == "EDIT":  # the edit mesh would overwrite the attributes on leaving
        raise DistortionError(f"'{target.name}' is in edit mode: leave it to write its maps")
    rest_cage = storage.rest_cage_in_target(target)
    if len(cage_now) != len(rest_cage):
        raise DistortionError(f"the cage has {len(cage_now)} vertices, {len(rest_cage)} when "
                            f"'{target.name}' was bound: rebind")
    gradients = cached_gradients(target)
    mesh = target.data
    # Target local to world, without the translation: the space the artist sees distances in.
    linear = np.array(target.matrix_world, dtype=np.float64)[:3, :3]
    if not np.isfinite(linear).all() or abs(np.linalg.det(linear)) < 1e-12:
        linear = None  # a zero scale has no world measure: the local one is all there is
    written = state.distortion.setdefault(target.session_uid, state.DistortionState())
    if gradients is None:
        points = _bound_points(target, data)
        triangles = storage.cage_triangles(target).astype(np.int64)
        try:
            stretch, volume, hessian, surface = distortion(rest_cage, triangles, cage_now,
                                                           points, progress=progress,
                                                           linear=linear)
        except ComputationCancelled:
            raise DistortionError("distortion maps cancelled") from None
        _float_attribute(mesh, NAMES[2], hessian)
        written.hessian = np.array(cage_now)
    else:
        if len(mesh.vertices) != len(gradients):
            raise DistortionError(f"'{target.name}' has {len(mesh.vertices)} vertices, "
                                f"{len(gradients)} when bound: rebind")
        stretch, volume, surface = distortion_from_gradients(gradients, cage_now,
                                                             linear=linear)
        hessian = _read_attribute(mesh, NAMES[2])
    _float_attribute(mesh, NAMES[0], stretch)
    _float_attribute(mesh, NAMES[1], volume)
    written.pose = np.array(cage_now)
    size = float(np.linalg.norm(np.ptp(rest_cage, axis=0))) or 1.0
    kind = target.mvc_cage.distortion_color
    if kind != "NONE":
        values = {"STRETCH": stretch, "VOLUME": volume, "HESSIAN": hessian}[kind]
        if values is None:
            values = np.zeros(len(mesh.vertices))
        write_colors(mesh, color_map(kind, values, size))
    mesh.update()
    entry = state.targets.get(target.session_uid)
    if entry is not None:
        entry.own_mesh_write = True  # the next update of this mesh needs no edit check
    return {"vertices": len(stretch), "on_surface": int(surface.sum()),
            "stretch_max": float(stretch.max(initial=0.0)),
            # Vertices on the cage surface hold 0, not a determinant: left out.
            "volume_min": float(volume[~surface].min()) if (~surface).any() else None,
            "hessian_max": float(hessian.max(initial=0.0)) if hessian is not None else None,
            "hessian_current": hessian_status(target) == "",
            "cached": gradients is not None,
            "seconds": time.perf_counter() - start}


def _same_pose(a, b) -> bool:
    if a is None or b is None or a.shape != b.shape:
        return False
    size = float(np.linalg.norm(np.ptp(a, axis=0))) or 1.0
    # The live update's poses are rest + float32 offsets: equal poses agree to its round-off.
    return float(np.abs(a - b).max()) <= 1e-6 * size


def follow(target, cage_now: np.ndarray) -> bool:
    """The live update's hook after target's cage moved: refresh its maps when they are
    switched on and not already of this pose.  True when written."""
    if not target.mvc_cage.distortion_maps:
        return False
    written = state.distortion.get(target.session_uid)
    if written is not None and _same_pose(written.pose, cage_now):
        return False
    update_maps(target, cage_now)
    return True


def hessian_status(target) -> str:
    """"" when the target's mvc_hessian is of its maps' current pose, else why it is not."""
    written = state.distortion.get(target.session_uid)
    if written is None or written.pose is None:
        return ""
    if written.hessian is None:
        return "mvc_hessian is not of this pose: press Distortion Maps (not cached)"
    if not _same_pose(written.pose, written.hessian):
        return "mvc_hessian is of an earlier pose: press Distortion Maps (not cached)"
    return ""


def write_distortion_maps(target, progress=None) -> dict:
    """Compute the three attributes for target's current cage pose (derivatives evaluated) and
    write them on its mesh; see update_maps for the result."""
    if storage.current(target) is None:
        raise DistortionError(f"'{target.name}' is not bound (in the current format): bind it")
    return evaluate_maps(target, followed_cage_target_local(target), progress)


# ---------------------------------------------------------------------------------------------
# Colour attributes

def write_colors(mesh, rgba: np.ndarray) -> None:
    """rgba (n,4) into the colour attribute COLOR_ATTRIBUTE (FLOAT_COLOR, points), made the
    active and the default colour attribute (what solid shading in Attribute mode shows)."""
    attribute = mesh.color_attributes.get(COLOR_ATTRIBUTE)
    if attribute is not None and (attribute.domain, attribute.data_type) != ("POINT",
                                                                              "FLOAT_COLOR"):
        mesh.color_attributes.remove(attribute)
        attribute = None
    if attribute is None:
        attribute = mesh.color_attributes.new(COLOR_ATTRIBUTE, "FLOAT_COLOR", "POINT")
    attribute.data.foreach_set("color", rgba.ravel())
    mesh.color_attributes.active_color = attribute
    mesh.color_attributes.render_color_index = mesh.color_attributes.active_color_index


def remove_maps(mesh) -> None:
    """Remove every attribute the maps wrote (NAMES and the colour attribute) from a mesh."""
    for name in NAMES:
        attribute = mesh.attributes.get(name)
        if attribute is not None:
            mesh.attributes.remove(attribute)
    remove_colors(mesh)


def remove_colors(mesh) -> None:
    attribute = mesh.color_attributes.get(COLOR_ATTRIBUTE)
    if attribute is not None:
        mesh.color_attributes.remove(attribute)


def show_colors_in_viewports() -> int:
    """Switch every 3D view's solid shading to the active colour attribute; returns how many
    views were set (0 headless without screens)."""
    count = 0
    for screen in bpy.data.screens:
        for area in screen.areas:
            for space in area.spaces:
                if space.type == "VIEW_3D":
                    space.shading.color_type = "VERTEX"  # "Attribute" in the UI
                    count += 1
    return count
