# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Generate Cage: a cage object around selected meshes (the core's cage_generation), its report,
and the optional bind of the meshes to it."""

from __future__ import annotations

import threading
import time

import bpy
import numpy as np
from mathutils import Matrix
from mathutils.bvhtree import BVHTree

from ..core.cage_generation import AXES, CageGenerationError, default_margin, generate_cage
from ..core.errors import ComputationCancelled
from ..core.triangle_tests import enclosed_volume
from . import bind_job

__all__ = ["CageGenerationError", "GenerationJob", "generate", "cage_frame", "automatic_margin",
           "selected_meshes"]


def cage_frame(obj) -> Matrix:
    """The cage's object matrix: obj's world location and rotation without its scale, so that
    distances in the cage's space are world distances and obj's mirror planes stay planes."""
    location, rotation, _scale = obj.matrix_world.decompose()
    return Matrix.Translation(location) @ rotation.to_matrix().to_4x4()


#: Points (or triangles) per batch when measuring the meshes' volume and the report's
#: distances: a million-vertex sculpt is then held once, with small temporaries beside it.
BATCH = 1 << 16


def _evaluated_mesh(obj, depsgraph, matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """obj's evaluated mesh mapped by matrix (4,4) from obj's space: vertices (N,3) float64,
    triangles (F,3) int64."""
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        # Blender keeps float32 positions: read them as such (the "position" attribute is the
        # fastest way) and convert once in the transform.
        local = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        if len(local):
            mesh.attributes["position"].data.foreach_get("vector", local)
        mesh.calc_loop_triangles()
        triangles = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int64)
        mesh.loop_triangles.foreach_get("vertices", triangles)
    finally:
        evaluated.to_mesh_clear()
    points = local.reshape(-1, 3) @ matrix[:3, :3].T
    points += matrix[:3, 3]
    return points, triangles.reshape(-1, 3)


def _volume(points: np.ndarray, triangles: np.ndarray) -> float:
    """Signed volume enclosed by the triangles (F,3) of points (N,3), as enclosed_volume, in
    batches of triangles (its temporaries are 9 floats per triangle)."""
    if len(triangles) == 0:
        return 0.0
    centre = points.mean(axis=0)
    total = 0.0
    for start in range(0, len(triangles), BATCH):
        a, b, c = (points[triangles[start:start + BATCH, k]] - centre for k in range(3))
        total += float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum())
    return total / 6.0


def _nearest_distances(tree: BVHTree, points: np.ndarray) -> np.ndarray:
    """Distances (N,) from points (N,3) to the surface in tree, in batches (a Python list of
    every point would be ~150 bytes per point)."""
    distances = np.empty(len(points))
    for start in range(0, len(points), BATCH):
        distances[start:start + BATCH] = [tree.find_nearest(p)[3]
                                          for p in points[start:start + BATCH].tolist()]
    return distances


def selected_meshes(context) -> list:
    """The selected mesh objects, the active one first (it names and places the cage)."""
    selected = [obj for obj in context.selected_objects if obj.type == "MESH"]
    active = context.active_object
    if active is not None and active.type == "MESH":
        selected = [active] + [obj for obj in selected if obj != active]
    return selected


def automatic_margin(objects) -> tuple[float, bool]:
    """The margin a generation around objects takes when none is given (default_margin of
    their evaluated vertices in the cage's frame), from their bounding boxes: (margin, exact).
    Exact when each object's axes are those of the cage's frame, scaled (one mesh, or meshes
    turned alike); otherwise an upper bound.  Cheap enough to draw in a panel."""
    objects = list(objects)
    inverse = np.array(cage_frame(objects[0]).inverted(), dtype=np.float64)
    corners, exact = [], True
    for obj in objects:
        matrix = inverse @ np.array(obj.matrix_world, dtype=np.float64)
        linear = matrix[:3, :3]
        exact &= bool(np.abs(linear - np.diag(np.diag(linear))).max()
                      <= 1e-6 * np.abs(linear).max())
        corners.append(np.array(obj.bound_box, dtype=np.float64) @ linear.T + matrix[:3, 3])
    return default_margin(np.concatenate(corners)), exact


def _check_objects(objects) -> list:
    objects = list(objects)
    if not objects:
        raise CageGenerationError("select the meshes to enclose first")
    for obj in objects:
        if obj is None or obj.type != "MESH":
            name = getattr(obj, "name", obj)
            raise CageGenerationError(f"'{name}' is not a mesh object")
    return objects


class GenerationJob:
    """Reads the meshes (main thread), generates the cage (run(), any thread: numpy only) and
    builds the object (finish(), main thread).  cancel() makes a running run() stop; nothing is
    created before finish()."""

    def __init__(self, objects, *, vertex_count: int = 150, margin: float | None = None,
                 symmetry: str | None = None, name: str | None = None):
        self.objects = _check_objects(objects)
        if symmetry is not None and symmetry.upper() not in AXES:
            raise CageGenerationError(f"symmetry must be None, 'X', 'Y' or 'Z', not {symmetry!r}")
        self.symmetry = None if symmetry is None else symmetry.upper()
        self.vertex_count = int(vertex_count)
        self.name = name or f"{self.objects[0].name}_cage"
        self.start = time.perf_counter()
        depsgraph = bpy.context.evaluated_depsgraph_get()
        self.frame = cage_frame(self.objects[0])
        inverse = np.array(self.frame.inverted(), dtype=np.float64)
        points, triangles, offset = [], [], 0
        self.mesh_volume = 0.0
        for obj in self.objects:
            # Straight into the cage's space (a rigid frame: distances and volumes are the
            # world's), without a world-space copy.
            matrix = inverse @ np.array(obj.matrix_world, dtype=np.float64)
            cage_space, faces = _evaluated_mesh(obj, depsgraph, matrix)
            if not np.isfinite(cage_space).all():
                raise CageGenerationError(f"'{obj.name}' has vertices with NaN or infinite "
                                          "coordinates")
            self.mesh_volume += abs(_volume(cage_space, faces))
            faces += offset
            points.append(cage_space)
            triangles.append(faces)
            offset += len(cage_space)
        # In the cage's object space; one mesh is not copied again.
        self.points_cage = points[0] if len(points) == 1 else np.concatenate(points)
        self.triangles = triangles[0] if len(triangles) == 1 else np.concatenate(triangles)
        if len(self.points_cage) == 0:
            raise CageGenerationError("the selected meshes have no vertices")
        self.margin = default_margin(self.points_cage) if margin is None else float(margin)
        self.fraction, self.stage = 0.0, "sample"
        self.result = None
        self.error: BaseException | None = None
        self._cancelled = threading.Event()

    def _progress(self, fraction: float, stage: str) -> bool:
        self.fraction, self.stage = fraction, stage
        return not self._cancelled.is_set()

    def cancel(self) -> None:
        self._cancelled.set()

    def run(self) -> None:
        """Generate the cage (numpy only); errors are kept in self.error."""
        try:
            self.result = generate_cage(self.points_cage, self.triangles,
                                        vertex_count=self.vertex_count, margin=self.margin,
                                        symmetry=self.symmetry, progress=self._progress)
        except BaseException as error:  # re-raised in the main thread by finish()
            self.error = error

    def finish(self, collection=None) -> dict:
        """Create the cage object and measure it; returns the report (see generate)."""
        if self.error is not None:
            raise self.error
        if self.result is None:
            raise ComputationCancelled("cage generation cancelled")
        vertices, triangles = self.result.vertices, self.result.triangles
        mesh = bpy.data.meshes.new(self.name)
        mesh.from_pydata(vertices.tolist(), [], triangles.tolist())
        mesh.validate(verbose=False)
        mesh.update()
        cage = bpy.data.objects.new(self.name, mesh)
        cage.matrix_world = self.frame
        cage.display_type = "WIRE"
        cage.show_in_front = True
        if collection is None:
            users = self.objects[0].users_collection
            collection = next((c for c in users if c.library is None),
                              bpy.context.scene.collection)
        collection.objects.link(cage)
        # Distances measured with Blender's BVH, independently of the generator's own checks.
        tree = BVHTree.FromPolygons(vertices.tolist(), triangles.tolist(), all_triangles=True)
        distances = _nearest_distances(tree, self.points_cage)
        cage_volume = enclosed_volume(vertices, triangles)
        ratio = cage_volume / self.mesh_volume if self.mesh_volume > 0 else float("nan")
        seconds = time.perf_counter() - self.start
        report = {
            "cage": cage,
            "vertices": len(vertices),
            "triangles": len(triangles),
            "margin": self.margin,
            "min_distance": float(distances.min()),
            "max_distance": float(distances.max()),
            "volume_ratio": float(ratio),
            "seconds": seconds,
            "stages": dict(self.result.stages),
        }
        report["message"] = (
            f"generated '{cage.name}': {len(vertices)} vertices, mesh-to-cage distance "
            f"{report['min_distance']:.4g} to {report['max_distance']:.4g} (margin "
            f"{self.margin:.4g}), cage/mesh volume {ratio:.2f}, {seconds:.2f} s")
        return report


def bind_to_cage(objects, cage) -> list[dict]:
    """Bind each of objects to cage (as api.bind does: a mesh bound to another cage gets this
    one stacked over it); on a failure undo the bindings made here, and only those, and raise
    CageGenerationError."""
    made, infos = [], []
    for obj in objects:
        try:
            infos.append(bind_job.bind(obj, cage))
            obj.mvc_cage.allow_open = False  # what api.bind records once bound
            made.append((obj, bind_job.choose_modifier(obj, cage)))
        except bind_job.BindError as error:
            for done, modifier in made:
                bind_job.unbind(done, modifier)
            raise CageGenerationError(f"the cage was made but binding '{obj.name}' failed: "
                                      f"{error}") from None
    return infos


def remove_cage(cage) -> None:
    """Delete a generated cage object and its mesh."""
    mesh = cage.data
    bpy.data.objects.remove(cage)
    if mesh.users == 0:
        bpy.data.meshes.remove(mesh)


def generate(objects, *, vertex_count: int = 150, margin: float | None = None,
             symmetry: str | None = None, bind: bool = False, progress=None,
             name: str | None = None) -> dict:
    """Generate a cage around objects (mesh objects, their evaluated meshes in world space).

    Returns a dict: cage (the new object "<first object's name>_cage", drawn as wire, placed at
    the first object's location and rotation), vertices, triangles, margin (absolute, world
    units), min_distance and max_distance (from the meshes' vertices to the cage surface),
    volume_ratio (cage volume / the meshes' volume), seconds, stages, message, and binds (the
    bind infos when bind=True).  progress(fraction, stage) may return False to cancel.  Raises
    CageGenerationError (one line; ComputationCancelled when cancelled); nothing is left in the
    file then.
    """
    job = GenerationJob(objects, vertex_count=vertex_count, margin=margin, symmetry=symmetry,
                        name=name)
    if progress is not None:
        cancelled = job._cancelled  # not job itself: a cycle would hold the meshes' arrays

        def relay(fraction, stage):
            return progress(fraction, stage) is not False and not cancelled.is_set()
        job._progress = relay
    job.run()
    report = job.finish()
    if bind:
        try:
            report["binds"] = bind_to_cage(job.objects, report["cage"])
        except CageGenerationError:
            remove_cage(report["cage"])
            raise
    return report
