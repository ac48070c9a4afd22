# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Generate Cage in Blender: api.generate_cage, the operator and the script, checked from what
the user sees (the new object, its world-space distances to the meshes, the bind's count of
vertices inside, the file left unchanged by a failure or a cancel)."""

import bpy
import numpy as np
import pytest
from blender_helpers import mesh_object
from mathutils import Matrix
from mathutils.bvhtree import BVHTree
from test_cage_generation import assert_valid_cage, uv_sphere
from test_scripts_batch import MODES, leftovers, run

from mvc_cage_addon import api
from mvc_cage_addon.blender import generate_cage as generation
from mvc_cage_addon.blender.binding_status import binding_info
from mvc_cage_addon.core.errors import ComputationCancelled


def world_vertices(obj) -> np.ndarray:
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    local = np.array([v.co[:] for v in mesh.vertices])
    evaluated.to_mesh_clear()
    matrix = np.array(obj.matrix_world)
    return local @ matrix[:3, :3].T + matrix[:3, 3]


def cage_world(cage):
    vertices = world_vertices(cage)
    triangles = np.array([list(p.vertices) for p in cage.data.polygons])
    return vertices, triangles


def transformed_suzanne(name="Body"):
    """Suzanne (open: holes at the eyes, loose eye parts), parented, rotated, scaled."""
    bpy.ops.mesh.primitive_monkey_add(size=2.0)
    body = bpy.context.active_object
    body.name = name
    parent = bpy.data.objects.new("Rig", None)
    bpy.context.scene.collection.objects.link(parent)
    parent.matrix_world = Matrix.Translation((1.0, -2.0, 0.5)) @ Matrix.Rotation(0.4, 4, "Z")
    body.parent = parent
    body.matrix_parent_inverse = Matrix.Identity(4)
    body.rotation_euler = (0.3, -0.5, 0.2)
    body.scale = (1.0, 1.6, 0.7)
    bpy.context.view_layer.update()
    return body


def test_api_cage_around_suzanne_transformed_and_parented_binds_every_vertex(scene):
    body = transformed_suzanne()
    report = api.generate_cage([body], vertex_count=60, margin=0.05, bind=True)
    cage = report["cage"]
    assert cage.name == "Body_cage" and cage.display_type == "WIRE"
    vertices, triangles = cage_world(cage)
    points = world_vertices(body)
    distances = assert_valid_cage(vertices, triangles, points, 0.05, 60)
    # The report's figures are what the user can measure.
    assert report["vertices"] == len(cage.data.vertices)
    assert report["min_distance"] == pytest.approx(distances.min(), rel=1e-4)
    assert report["max_distance"] == pytest.approx(distances.max(), rel=1e-4)
    assert 1.0 < report["volume_ratio"] < 4.0
    assert "volume" in report["message"] and f"{report['vertices']} vertices" in report["message"]
    info = binding_info(body)
    assert info is not None and info["inside"] == len(body.data.vertices)
    assert body.mvc_cage.cage == cage


def test_the_cage_encloses_the_mesh_as_shown_with_its_shape_key_and_modifiers(scene):
    """A showing shape key and a Displace modifier move the mesh outwards: the cage is made
    around the mesh the user sees (and binds), not around its own vertices."""
    body = transformed_suzanne()
    body.shape_key_add(name="Basis")
    swell = body.shape_key_add(name="Swell")
    for point in swell.data:
        point.co *= 1.4
    swell.value = 1.0
    displace = body.modifiers.new("Displace", "DISPLACE")
    displace.strength = 0.3
    bpy.context.view_layer.update()
    shown = world_vertices(body)
    own = np.array([v.co[:] for v in body.data.vertices])
    matrix = np.array(body.matrix_world)
    own_world = own @ matrix[:3, :3].T + matrix[:3, 3]
    assert np.linalg.norm(shown - own_world, axis=1).max() > 0.5  # the two differ widely
    report = api.generate_cage([body], vertex_count=60, margin=0.05, bind=True)
    vertices, triangles = cage_world(report["cage"])
    assert_valid_cage(vertices, triangles, shown, 0.05, 60)
    assert binding_info(body)["inside"] == len(body.data.vertices)


def test_symmetry_across_the_object_plane_in_world_space(scene):
    points, triangles = uv_sphere(rings=8, segments=10)
    body = mesh_object("Body", points + [0.4, 0, 0], triangles)
    body.rotation_euler = (0.0, 0.0, 0.7)
    body.location = (3.0, 1.0, 0.0)
    bpy.context.view_layer.update()
    report = api.generate_cage([body], vertex_count=60, margin=0.05, symmetry="X")
    cage = report["cage"]
    # Mirror-symmetric in the object's frame (the cage sits at its location and rotation).
    local = np.empty(len(cage.data.vertices) * 3, dtype=np.float32)
    cage.data.vertices.foreach_get("co", local)
    local = local.reshape(-1, 3)
    # Exact: negating a float32 is exact, so the stored mirror images match bit for bit.
    assert {tuple(v) for v in (local * [-1, 1, 1]).tolist()} == {tuple(v) for v in local.tolist()}
    assert (local[:, 0] == 0).any()  # the cage crosses the plane (one piece, not two halves)
    np.testing.assert_allclose(np.array(cage.matrix_world), np.array(body.matrix_world),
                               atol=1e-6)


def test_unmeetable_request_leaves_nothing(scene):
    a = mesh_object("A", *uv_sphere(radius=0.3))
    b = mesh_object("B", *uv_sphere(radius=0.3, centre=(3, 0, 0)))
    before = (set(bpy.data.objects), set(bpy.data.meshes))
    with pytest.raises(api.CageGenerationError, match="fewest reached"):
        api.generate_cage([a, b], vertex_count=5, margin=0.05)
    assert (set(bpy.data.objects), set(bpy.data.meshes)) == before


def test_cancelled_job_leaves_nothing(scene):
    body = mesh_object("Body", *uv_sphere())
    before = (set(bpy.data.objects), set(bpy.data.meshes))
    job = generation.GenerationJob([body], vertex_count=40)
    job.cancel()  # Esc in the modal operator does this, then waits for run() to end
    job.run()
    with pytest.raises(ComputationCancelled):
        job.finish()
    assert (set(bpy.data.objects), set(bpy.data.meshes)) == before
    # And a progress callback returning False cancels the api call the same way.
    with pytest.raises(ComputationCancelled):
        api.generate_cage([body], vertex_count=40, progress=lambda f, s: f < 0.3)
    assert (set(bpy.data.objects), set(bpy.data.meshes)) == before


def test_operator_generates_binds_and_reports(scene, capsys):
    body = mesh_object("Body", *uv_sphere())
    bpy.context.view_layer.objects.active = body
    body.select_set(True)
    result = bpy.ops.mvc_cage.generate_cage(vertex_count=40, margin=0.05)
    assert result == {"FINISHED"}
    cage = bpy.data.objects["Body_cage"]
    assert binding_info(body)["inside"] == len(body.data.vertices)
    out = capsys.readouterr().out
    assert "generated 'Body_cage'" in out and "bound" in out and "volume" in out
    assert body.mvc_cage.cage == cage
    # In the background, a progress line each time another tenth is reached, with its stage.
    lines = [line for line in out.splitlines() if line.startswith("MVC generate cage:")]
    assert lines[0] == "MVC generate cage: 0% (sample)", lines
    tenths = [int(line.split()[3].rstrip("%")) // 10 for line in lines]
    assert tenths == sorted(set(tenths)) and len(lines) >= 4, lines


def test_operator_failure_is_one_line_and_leaves_nothing(scene, capsys):
    a = mesh_object("A", *uv_sphere(radius=0.3))
    b = mesh_object("B", *uv_sphere(radius=0.3, centre=(3, 0, 0)))
    for obj in (a, b):
        obj.select_set(True)
    bpy.context.view_layer.objects.active = a
    before = set(bpy.data.objects)
    with pytest.raises(RuntimeError) as failure:  # the ERROR report of a script-called operator
        bpy.ops.mvc_cage.generate_cage(vertex_count=5, margin=0.05)
    assert "fewest reached" in str(failure.value)
    assert "Traceback" not in str(failure.value)
    assert set(bpy.data.objects) == before


@pytest.mark.parametrize("mode", MODES)
def test_script_generates_binds_and_saves(scene, tmp_path, capfd, mode):
    """Both ways a farm runs it: `python scripts/generate_cage.py FILE ARGS`, and as Blender
    does, `blender -b FILE --python scripts/generate_cage.py -- ARGS` (saved over FILE)."""
    count = len(mesh_object("Body", *uv_sphere()).data.vertices)
    source, output = tmp_path / "in.blend", tmp_path / "out.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(source))
    if mode == "blender":
        output = source
    args = ["--targets", "Body", "--vertices", "40", "--margin", "0.05", "--bind"]
    code, out = run(mode, "generate_cage.py", source,
                    args + (["--output", str(output)] if output != source else []), capfd)
    assert code == 0, out
    assert "generated 'Body_cage'" in out and "(margin 0.05)" in out, out
    assert f"bound 'Body': {count} of {count} vertices inside" in out and f"wrote {output}" in out
    assert leftovers(tmp_path) == []
    bpy.ops.wm.open_mainfile(filepath=str(output))
    body, cage = bpy.data.objects["Body"], bpy.data.objects["Body_cage"]
    assert binding_info(body)["inside"] == len(body.data.vertices)
    vertices, triangles = cage_world(cage)
    tree = BVHTree.FromPolygons(vertices.tolist(), triangles.tolist(), all_triangles=True)
    assert min(tree.find_nearest(p)[3] for p in world_vertices(body).tolist()) >= 0.05


@pytest.mark.parametrize("mode", MODES)
def test_script_that_cannot_be_met_saves_nothing(scene, tmp_path, capfd, mode):
    """Two balls far apart, 5 vertices: exit code 1, one line saying what was reached, the file
    and the output as they were."""
    mesh_object("A", *uv_sphere(radius=0.3))
    mesh_object("B", *uv_sphere(radius=0.3, centre=(3, 0, 0)))
    source, failed = tmp_path / "in.blend", tmp_path / "failed.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(source))
    before = source.read_bytes()
    for output in ([], ["--output", str(failed)]):
        code, out = run(mode, "generate_cage.py", source,
                        ["--targets", "A", "B", "--vertices", "5", "--margin", "0.05",
                         "--bind", *output], capfd)
        assert code == 1, out
        errors = [line for line in out.splitlines() if line.startswith("generate_cage.py: ")]
        assert len(errors) == 1 and "fewest reached was" in errors[0], out
        assert errors[0].startswith("generate_cage.py: error: cannot generate the cage: ")
        assert "Traceback" not in out
        assert source.read_bytes() == before and not failed.exists()
        assert sorted(p.name for p in tmp_path.iterdir()) == ["in.blend"]
