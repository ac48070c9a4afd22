"""Distortion maps: point attributes of a bound target measuring how its cage deforms it.

At each target vertex x (rest position), with the cage P now (target space):

- "mvc_stretch": largest over smallest singular value of J f(x) (1 for a similarity);
- "mvc_volume": det J f(x) (1 for a volume-preserving map, negative where it inverts);
- "mvc_hessian": ||H f(x)||_F over the three coordinates (0 for an affine map).

They are evaluated from the exact gradients and Hessians of the coordinates in chunks of points,
so memory stays bounded (the derivatives are not cached: each refresh re-evaluates them), and
written as FLOAT point attributes of the target's mesh, which the MVC Cage modifier passes on to
shaders (Attribute node).  Vertices on the cage surface have no derivatives: 0 is written there
and counted in the result.
"""

import time

import bpy
import numpy as np

from ..core.mvc import mean_value_coordinates
from ..core.rigidify import RigidifyError
from . import storage
from .mesh_data import cage_to_target, mesh_vertices, transform

NAMES = ("mvc_stretch", "mvc_volume", "mvc_hessian")

# Points per order-2 evaluation: about 2,300 bytes of temporaries per (point, triangle) pair and
# 96 bytes per (point, cage vertex) of outputs, so 1024 points stay near 30 MB for V = 200.
CHUNK = 1024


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
        values = np.linalg.svd(jacobian, compute_uv=False)
        s = np.zeros(piece.stop - piece.start)
        s[ok] = values[:, 0] / np.maximum(values[:, 2], 1e-300)
        stretch[piece] = s
        v = np.zeros_like(s)
        v[ok] = np.linalg.det(jacobian)
        volume[piece] = v
        h = np.zeros_like(s)
        h[ok] = np.sqrt((np.einsum("vc,nvab->ncab", cage, mvc.hessians[ok]) ** 2)
                        .sum(axis=(1, 2, 3)))
        hessian[piece] = h
        surface[piece] = mvc.on_surface
        if progress is not None and progress(piece.stop, n) is False:
            raise RigidifyError("distortion maps cancelled")
    return stretch, volume, hessian, surface


def write_distortion_maps(target, progress=None) -> dict:
    """Compute the three attributes for target's current cage pose and write them on its mesh.
    Returns {"vertices", "on_surface", "stretch_max", "volume_min", "hessian_max", "seconds"}."""
    start = time.perf_counter()
    data = storage.current(target)
    if data is None:
        raise RigidifyError(f"'{target.name}' is not bound (in the current format): bind it")
    from .rigidify import bound_cage, cage_positions

    cage = bound_cage(target)
    if cage is None:
        raise RigidifyError(f"the cage of '{target.name}' was deleted")
    rest_cage = storage.rest_cage_in_target(target)
    triangles = storage.cage_triangles(target).astype(np.int64)
    points = mesh_vertices(target.data)
    if len(points) != data["shape"][0]:
        raise RigidifyError(f"'{target.name}' has {len(points)} vertices, {data['shape'][0]} "
                            "when bound: rebind")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    cage_now = transform(cage_to_target(cage, target, depsgraph), cage_positions(cage))
    if len(cage_now) != len(rest_cage):
        raise RigidifyError(f"'{cage.name}' has {len(cage_now)} vertices, {len(rest_cage)} "
                            "when bound: rebind")
    stretch, volume, hessian, surface = distortion(rest_cage, triangles, cage_now, points,
                                                   progress=progress)
    mesh = target.data
    for name, values in zip(NAMES, (stretch, volume, hessian)):
        attribute = mesh.attributes.get(name)
        if attribute is not None and (attribute.domain, attribute.data_type) != ("POINT", "FLOAT"):
            mesh.attributes.remove(attribute)
            attribute = None
        if attribute is None:
            attribute = mesh.attributes.new(name, "FLOAT", "POINT")
        attribute.data.foreach_set("value", values.astype(np.float32))
    mesh.update()
    return {"vertices": len(points), "on_surface": int(surface.sum()),
            "stretch_max": float(stretch.max(initial=0.0)),
            "volume_min": float(volume.min(initial=0.0)),
            "hessian_max": float(hessian.max(initial=0.0)),
            "seconds": time.perf_counter() - start}
