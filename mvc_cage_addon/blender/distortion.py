# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Distortion maps: point attributes of a bound target measuring how its cage deforms it.

At each target vertex x (rest position), with the cage P now (target space):

- "mvc_stretch": largest over smallest singular value of J f(x) (1 for a similarity);
- "mvc_volume": det J f(x) (1 for a volume-preserving map, negative where it inverts);
- "mvc_hessian": ||H f(x)||_F over the three coordinates (0 for an affine map).

J f(x) = sum_i p_i (x) grad lambda_i(x) and H f(x) = sum_i p_i (x) H lambda_i(x) are linear in
the cage.  Without a cache the derivatives are re-evaluated (order 2) for each refresh, in chunks
of CHUNK points, so memory stays bounded.  A binding made with "Cache Jacobians" stores
grad lambda at the bound vertices (storage.jacobians_view, N x V x 3 float32): refreshes then
take stretch and volume from it (chunks of CACHED_CHUNK points, no evaluation) and leave
"mvc_hessian" as last computed on request (write_distortion_maps), flagged in hessian_status.

They are written as FLOAT point attributes of the target's mesh, which the MVC Cage modifier
passes on to shaders (Attribute node), and, with a colour map chosen (target.mvc_cage
.distortion_color), as the colour attribute COLOR_ATTRIBUTE (active, for the viewport's solid
shading with colour "Attribute", color_type 'VERTEX').  Vertices on the cage surface have no
derivatives: 0 is written there and counted in the result.
"""

import time

import bpy
import numpy as np

from ..core.mvc import mean_value_coordinates
from ..core.rigidify import RigidifyError
from . import state, storage
from .binding import bound_positions_target_local, followed_cage_target_local

NAMES = ("mvc_stretch", "mvc_volume", "mvc_hessian")
COLOR_ATTRIBUTE = "mvc_distortion_color"

# Points per order-2 evaluation: about 2,300 bytes of temporaries per (point, triangle) pair and
# 96 bytes per (point, cage vertex) of outputs, so 1024 points stay near 30 MB for V = 200.
CHUNK = 1024
# Points per chunk from cached gradients: a float64 copy of their (c,V,3) gradients, 24 V bytes
# a point (10 MB for V = 110).
CACHED_CHUNK = 4096

def drop(target) -> None:
    """The target is unbound: its maps' state is not kept."""
    state.distortion.pop(target.session_uid, None)


def forget(target) -> None:
    """The next follow() writes the target's maps whatever its pose (settings changed)."""
    written = state.distortion.get(target.session_uid)
    if written is not None:
        written.pose = None


def _stretch_volume(jacobians: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """stretch, volume (n,) of Jacobians (n,3,3)."""
    values = np.linalg.svd(jacobians, compute_uv=False)
    return values[:, 0] / np.maximum(values[:, 2], 1e-300), np.linalg.det(jacobians)


def distortion(rest_cage: np.ndarray, triangles: np.ndarray, cage: np.ndarray,
               points: np.ndarray, chunk: int = CHUNK, progress=None) -> tuple:
    """(stretch, volume, hessian, on_surface) (N,) for points (N,3) in the rest cage's space,
    the cage moved from rest_cage (V,3) to cage (V,3).  progress(done, total) may return False
    to cancel (RigidifyError)."""
    n = len(points)
    stretch, volume, hessian = np.zeros(n), np.zeros(n), np.zeros(n)
    surface = np.zeros(n, dtype=bool)
    for start in range(0, n, chunk):
        piece = slice(start, min(start + chunk, n))
        mvc = mean_value_coordinates(rest_cage, triangles, points[piece], order=2)
        ok = ~mvc.on_surface
        jacobian = np.einsum("vc,nva->nca", cage, mvc.gradients[ok])
        s, v = np.zeros((2, piece.stop - piece.start))
        s[ok], v[ok] = _stretch_volume(jacobian)
        stretch[piece], volume[piece] = s, v
        h = np.zeros_like(s)
        h[ok] = np.sqrt((np.einsum("vc,nvab->ncab", cage, mvc.hessians[ok]) ** 2)
                        .sum(axis=(1, 2, 3)))
        hessian[piece] = h
        surface[piece] = mvc.on_surface
        if progress is not None and progress(piece.stop, n) is False:
            raise RigidifyError("distortion maps cancelled")
    return stretch, volume, hessian, surface


def distortion_from_gradients(gradients: np.ndarray, cage: np.ndarray,
                              chunk: int = CACHED_CHUNK) -> tuple:
    """(stretch, volume, on_surface) (N,) from cached gradients (N,V,3) float32 (rows of zeros
    for vertices on the cage surface) and the cage (V,3) in the same space."""
    n = len(gradients)
    stretch, volume = np.zeros(n), np.zeros(n)
    surface = np.zeros(n, dtype=bool)
    for start in range(0, n, chunk):
        piece = slice(start, min(start + chunk, n))
        jacobian = np.einsum("vc,nva->nca", cage, gradients[piece].astype(np.float64))
        stretch[piece], volume[piece] = _stretch_volume(jacobian)
        surface[piece] = ~jacobian.any(axis=(1, 2))
    stretch[surface] = volume[surface] = 0.0
    return stretch, volume, surface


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
        raise RigidifyError(f"'{target.name}' has {len(target.data.vertices)} vertices, "
                            f"{data['shape'][0]} when bound: rebind")
    return bound_positions_target_local(target)


def update_maps(target, cage_now: np.ndarray, *, evaluate: bool = False,
                progress=None) -> dict:
    """Write the maps of target for the cage at cage_now (V,3, target space).

    evaluate: re-evaluate the derivatives (all three maps) even when the binding caches its
    Jacobians; otherwise a cached binding updates stretch and volume only.  Returns
    {"vertices", "on_surface", "stretch_max", "volume_min", "hessian_max", "hessian_current",
    "cached", "seconds"}.  Raises RigidifyError.
    """
    start = time.perf_counter()
    data = storage.current(target)
    if data is None:
        raise RigidifyError(f"'{target.name}' is not bound (in the current format): bind it")
    if target.mode == "EDIT":  # the edit mesh would overwrite the attributes on leaving
        raise RigidifyError(f"'{target.name}' is in edit mode: leave it to write its maps")
    rest_cage = storage.rest_cage_in_target(target)
    if len(cage_now) != len(rest_cage):
        raise RigidifyError(f"the cage has {len(cage_now)} vertices, {len(rest_cage)} when "
                            f"'{target.name}' was bound: rebind")
    gradients = None if evaluate else storage.jacobians_view(target)
    mesh = target.data
    written = state.distortion.setdefault(target.session_uid, state.DistortionState())
    if gradients is None:
        points = _bound_points(target, data)
        triangles = storage.cage_triangles(target).astype(np.int64)
        stretch, volume, hessian, surface = distortion(rest_cage, triangles, cage_now, points,
                                                       progress=progress)
        _float_attribute(mesh, NAMES[2], hessian)
        written.hessian = np.array(cage_now)
    else:
        if len(mesh.vertices) != len(gradients):
            raise RigidifyError(f"'{target.name}' has {len(mesh.vertices)} vertices, "
                                f"{len(gradients)} when bound: rebind")
        stretch, volume, surface = distortion_from_gradients(gradients, cage_now)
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
        raise RigidifyError(f"'{target.name}' is not bound (in the current format): bind it")
    return update_maps(target, followed_cage_target_local(target), evaluate=True, progress=progress)


# ---------------------------------------------------------------------------------------------
# Colour maps

# Blue (low) - white - red (high), at t = 0, 0.5, 1.
_RAMP = np.array([[0.05, 0.15, 0.85], [1.0, 1.0, 1.0], [0.85, 0.05, 0.05]])


def color_map(kind: str, values: np.ndarray, size: float = 1.0) -> np.ndarray:
    """(n,4) float32 RGBA for a map's values (n,): "STRETCH" 1 white to 3 red; "VOLUME"
    log2(det) from -1 (blue, half the volume) through 0 (white) to 1 (red, double), inverted
    (det <= 0) black; "HESSIAN" ||H f|| times the cage size from 0 (white) to 4 (red)."""
    values = np.asarray(values, dtype=np.float64)
    if kind == "STRETCH":
        t = 0.5 + 0.25 * (values - 1.0)
    elif kind == "VOLUME":
        with np.errstate(divide="ignore", invalid="ignore"):
            t = 0.5 + 0.5 * np.log2(np.where(values > 0, values, 1.0))
    elif kind == "HESSIAN":
        t = 0.5 + values * size / 8.0
    else:
        raise ValueError(f"unknown colour map {kind!r}")
    t = np.clip(t, 0.0, 1.0)
    low = t < 0.5
    u = np.where(low, 2 * t, 2 * t - 1)[:, None]
    rgb = np.where(low[:, None], (1 - u) * _RAMP[0] + u * _RAMP[1],
                   (1 - u) * _RAMP[1] + u * _RAMP[2])
    if kind == "VOLUME":
        rgb[values <= 0] = 0.0
    return np.column_stack([rgb, np.ones(len(values))]).astype(np.float32)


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
