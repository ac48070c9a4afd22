# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Bad input gives a clear message and leaves everything intact; bindings survive save/reopen."""


import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import (  # noqa: E402
    BOX_QUADS,
    FRESH_PROCESS_REOPEN,
    box_cage,
    box_vertices,
    evaluated_positions,
    mesh_object,
    own_positions,
    set_vertices,
)
from child_process import run_python  # noqa: E402
from test_blender_binding import POSITION_TOLERANCE, sphere_target  # noqa: E402

from mvc_cage_addon import api  # noqa: E402
from mvc_cage_addon.blender import bind_job, state, storage  # noqa: E402
from mvc_cage_addon.blender.diagnostics import cage_diagnostics  # noqa: E402
from mvc_cage_addon.core.mvc import mean_value_coordinates  # noqa: E402

from cages import DATA, read_obj  # noqa: E402
from conftest import ROOT  # noqa: E402


def run_bind_operator(target):
    """Run mvc_cage.bind on target: its result set, or the error it reported.

    From Python, Blender turns an operator's ERROR report into a RuntimeError with the message.
    """
    with bpy.context.temp_override(object=target, active_object=target,
                                   selected_objects=[target]):
        try:
            return bpy.ops.mvc_cage.bind()
        except RuntimeError as error:
            return str(error)


def assert_untouched(target, before):
    assert api.binding_info(target) is None
    assert "MVC Cage" not in target.modifiers
    np.testing.assert_array_equal(own_positions(target), before)


@pytest.mark.parametrize("case", ["self", "not mesh", "no faces", "open", "misoriented",
                                  "zero area", "no cage"])
def test_bad_cages_report_and_change_nothing(scene, case):
    target = sphere_target()
    before = own_positions(target).copy()
    cage = box_cage()
    expected = {
        "self": "cannot be the target", "not mesh": "not a mesh", "no faces": "no faces",
        "open": "open: 2 boundary edges", "misoriented": "inconsistently oriented",
        "zero area": "zero area", "no cage": "choose a cage",
    }[case]
    if case == "self":
        cage = target
    elif case == "not mesh":
        cage = bpy.data.objects.new("Empty", None)
        bpy.context.scene.collection.objects.link(cage)
    elif case == "no faces":
        cage = mesh_object("Points", [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    elif case == "open":
        cage = box_cage("Open", quads=BOX_QUADS[:5])
        expected = "open: 4 boundary edges"
    elif case == "misoriented":
        cage = box_cage("Flip", quads=BOX_QUADS[:5] + (BOX_QUADS[5][::-1],))
    elif case == "zero area":
        v = box_vertices()
        v[1] = v[0]
        cage = box_cage("Flat", vertices=v)
    elif case == "no cage":
        cage = None
    with pytest.raises(api.BindError, match=expected):
        api.bind(target, cage)
    assert_untouched(target, before)
    # The operator reports the same message instead of raising.
    if case not in ("self", "not mesh"):  # the cage picker's poll refuses those two
        target.mvc_cage.cage = cage
        result = run_bind_operator(target)
        assert isinstance(result, str) and expected in result, result
        assert_untouched(target, before)


def test_open_cage_allowed_binds_with_warning(scene, capfd):
    cage = box_cage("Open", quads=BOX_QUADS[:5])
    target = sphere_target(radius=0.3)
    target.mvc_cage.cage = cage
    target.mvc_cage.allow_open = True
    assert run_bind_operator(target) == {"FINISHED"}
    assert "boundary edges" in capfd.readouterr().out
    assert api.binding_info(target) is not None


def test_memory_limit_refuses_the_bind(scene):
    target, cage = sphere_target(), box_cage()
    with pytest.raises(api.BindError, match="over the limit"):
        api.bind(target, cage, memory_limit=1000)
    assert api.binding_info(target) is None


def test_outside_vertices_are_counted(scene):
    points = [[0, 0, 0], [0.5, 0.2, 0.1], [1.5, 0, 0], [0, -2, 0], [1.0, 0.3, 0.2]]
    target = mesh_object("Points", points)  # two outside the 2-unit box, one on its face
    info = api.bind(target, box_cage())
    assert (info["inside"], info["on_surface"], info["outside"]) == (2, 1, 2)


def test_cage_deleted_renamed_or_edited_freezes_without_errors(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    cage.location = (0.5, 0, 0)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target) + [0.5, 0, 0],
                               atol=1e-5)
    cage.name = "Renamed"
    cage.location = (0.25, 0, 0)
    bpy.context.view_layer.update()
    assert api.binding_info(target)["cage"] == "Renamed"
    good = evaluated_positions(target)
    np.testing.assert_allclose(good, own_positions(target) + [0.25, 0, 0], atol=1e-5)
    # Cage topology changed: frozen at the last good shape, status says so.
    bpy.context.view_layer.objects.active = cage
    import bmesh

    mesh = bmesh.new()
    mesh.from_mesh(cage.data)
    bmesh.ops.subdivide_edges(mesh, edges=mesh.edges[:1], cuts=1)
    mesh.to_mesh(cage.data)
    mesh.free()
    cage.data.update()
    bpy.context.view_layer.update()
    assert "rebind" in api.binding_info(target)["status"]
    np.testing.assert_allclose(evaluated_positions(target), good, atol=1e-6)
    # Rebinding clears the status.
    api.bind(target, cage)
    assert api.binding_info(target)["status"] == ""
    # Cage deleted: frozen, status says so.
    bpy.data.objects.remove(cage)
    bpy.context.view_layer.update()
    assert "deleted" in api.binding_info(target)["status"]


def test_target_vertex_count_change_freezes(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    target.data.vertices.add(1)
    target.data.update()
    bpy.context.view_layer.update()
    info = api.binding_info(target)
    assert "vertices" in info["status"] and "rebind" in info["status"]
    positions = evaluated_positions(target)
    assert np.isfinite(positions).all()
    np.testing.assert_allclose(positions[:-1], own_positions(target)[:-1], atol=1e-5)


def test_unknown_format_version_is_reported(scene):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    target[storage.PROPERTY]["version"] = 999
    state.clear_on_load()
    cage.location = (1, 0, 0)
    bpy.context.view_layer.update()
    assert "unknown format version 999" in api.binding_info(target)["status"]


REOPEN_SCRIPT = FRESH_PROCESS_REOPEN + r"""
bpy.context.scene.frame_set(5)
np.save({out_path!r}, evaluated(bpy.data.objects["Target"]))
"""


def test_save_and_reopen_in_a_fresh_process(scene, tmp_path):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    for frame, z in ((1, 0.0), (10, 1.0)):
        cage.location = (0.0, 0.0, z)
        cage.keyframe_insert("location", frame=frame)
    bpy.context.scene.frame_set(5)
    expected = evaluated_positions(target)
    assert np.abs(expected - own_positions(target)).max() > 0.1
    path = str(tmp_path / "bound.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    out_path = str(tmp_path / "positions.npy")
    script = REOPEN_SCRIPT.format(root=str(ROOT), path=path, out_path=out_path)
    done = run_python(script)
    assert done.returncode == 0, done.stdout + done.stderr
    np.testing.assert_allclose(np.load(out_path), expected, atol=1e-6)


@pytest.mark.parametrize("model, rest, poses", [
    ("horse", "horse/bounding_meshb.obj",
     ["horse/deformed_bounding_mesh1b.obj", "horse/deformed_bounding_mesh3b.obj"]),
    ("armadillo", "armadillo/bounding_mesh.obj",
     ["armadillo/deformed_fixed_1.obj", "armadillo/deformed_bounding_mesh4.obj"]),
])
def test_ju_models_match_the_core(scene, model, rest, poses):
    mesh_file = {"horse": "horse/horse.obj", "armadillo": "armadillo/armadilloman.obj"}[model]
    points, faces = read_obj(DATA / mesh_file)
    cage_vertices, cage_faces = read_obj(DATA / rest)
    target = mesh_object(model, points, faces)
    cage = mesh_object(model + "_cage", cage_vertices, cage_faces)
    api.bind(target, cage)
    weights = mean_value_coordinates(cage_vertices, cage_faces, own_positions(target),
                                     order=0).weights
    size = float(np.linalg.norm(np.ptp(points, axis=0)))
    for pose in poses:
        posed, _ = read_obj(DATA / pose)
        set_vertices(cage, posed)
        bpy.context.view_layer.update()
        error = np.abs(evaluated_positions(target) - weights @ posed).max()
        assert error < POSITION_TOLERANCE * size, (pose, error)


def test_cancelled_bind_leaves_the_target_untouched(scene, monkeypatch):
    target, cage = sphere_target(subdivisions=3), box_cage()
    before = own_positions(target).copy()
    monkeypatch.setattr(bind_job, "STEP_BYTES", 8 * 8 * 100)  # 100 points per step
    # The job computes in steps; abandoning it after the first leaves nothing behind.
    job = bind_job.BindJob(target, cage)
    assert not job.step()
    del job
    assert_untouched(target, before)
    with pytest.raises(api.BindError, match="cancelled"):
        api.bind(target, cage, progress=lambda done, total: False)
    assert_untouched(target, before)


def test_bind_prints_progress_in_background(scene, capfd, monkeypatch):
    target, cage = sphere_target(subdivisions=3), box_cage()
    monkeypatch.setattr(bind_job, "STEP_BYTES", 8 * 8 * 64)  # 64 points per step
    target.mvc_cage.cage = cage
    assert run_bind_operator(target) == {"FINISHED"}
    out = capfd.readouterr().out
    lines = [line for line in out.splitlines() if line.startswith("MVC bind:")]
    assert lines[0] == "MVC bind: 0% (0/642 vertices)" and len(lines) >= 10
    assert "bound 642 vertices to 8 cage vertices" in out


def test_binding_holds_one_float32_copy_of_the_weights(scene):
    target, cage = sphere_target(), box_cage()
    info = api.bind(target, cage)
    stored = storage.arrays(target[storage.PROPERTY])["weights"]
    assert stored.typecode == "f" and len(stored) == info["target_vertices"] * 8
    view = storage.weights_view(target)  # cage-major: one row per cage vertex
    assert view.dtype == np.float32 and view.shape == (8, info["target_vertices"])
    assert np.shares_memory(view, np.frombuffer(memoryview(stored), dtype=np.float32))
    assert all(not hasattr(entry, "weights") for entry in state.targets.values())
    # The session cache holds the last cage and deformed positions only: (V + N) x 3 floats.
    entry = state.targets[target.session_uid]
    assert entry.cage_moved.shape == (8, 3)
    assert entry.offsets.shape == (len(target.data.vertices), 3)


def test_cage_diagnostics_shown_before_binding(scene):
    target = sphere_target()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    closed = cage_diagnostics(box_cage(), target, depsgraph)
    assert closed == {"faces": 12, "boundary_edges": 0, "nonmanifold_edges": 0,
                      "misoriented_edges": 0, "degenerate_triangles": 0, "closed": True,
                      "consistently_oriented": True, "outward": True,
                      "coincident_vertices": 0}
    open_box = box_cage("Open", quads=BOX_QUADS[:5])
    diagnostics = cage_diagnostics(open_box, target, bpy.context.evaluated_depsgraph_get())
    assert diagnostics["faces"] == 10 and diagnostics["boundary_edges"] == 4
    assert not diagnostics["closed"] and diagnostics["consistently_oriented"]


def test_cage_diagnostics_cache_follows_edits(scene):
    """The panel's diagnostics are cached by content: an edit of the cage must show at once."""
    target = sphere_target()
    cage = box_cage()
    first = cage_diagnostics(cage, target, bpy.context.evaluated_depsgraph_get())
    first["closed"] = "changed by the caller"  # a caller's change must not reach the cache
    again = cage_diagnostics(cage, target, bpy.context.evaluated_depsgraph_get())
    assert again["closed"] is True and again["degenerate_triangles"] == 0
    # Collapse one corner onto its neighbour: two faces get zero-area triangles.
    v = own_positions(cage)
    v[7] = v[6]
    set_vertices(cage, v)
    edited = cage_diagnostics(cage, target, bpy.context.evaluated_depsgraph_get())
    assert edited["degenerate_triangles"] > 0


def test_undo_handler_drops_session_state(scene):
    """Undo restores ID data (binding, carrier) but not the session cache; the undo_post handler
    must drop it so that the next update rewrites the carrier.  (The undo operator itself needs
    a window: bpy.ops.ed.undo.poll() fails under the bpy module, so it is simulated here.)"""
    from mvc_cage_addon.blender import handlers

    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    cage.location = (0.5, 0.0, 0.0)
    bpy.context.view_layer.update()
    good = evaluated_positions(target)
    # What an undo step could leave: the carrier as it was at another cage pose.
    carrier = target.mvc_cage.carrier
    carrier.data.vertices.foreach_set("co", np.zeros(3 * len(carrier.data.vertices), np.float32))
    carrier.data.update()
    for handler in bpy.app.handlers.undo_post:
        if handler.__name__ == handlers.on_undo.__name__:
            handler(bpy.context.scene)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(target), good, atol=1e-6)


def test_editing_the_bound_mesh_is_reported(scene, tmp_path):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    bpy.context.view_layer.update()
    assert api.binding_info(target)["status"] == ""
    edited = own_positions(target) * 1.1
    set_vertices(target, edited)
    bpy.context.view_layer.update()
    assert "edited since binding" in api.binding_info(target)["status"]
    # Reopened with a matching mesh: no warning; the check runs on first use after loading.
    set_vertices(target, edited / 1.1)
    path = str(tmp_path / "checked.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    assert api.binding_info(bpy.data.objects["Target"])["status"] == ""
    api.bind(bpy.data.objects["Target"], bpy.data.objects["Cage"])
    assert api.binding_info(bpy.data.objects["Target"])["status"] == ""


HELD_ONCE_SCRIPT = r"""
import ctypes, sys
sys.path.insert(0, {root!r}); sys.path.insert(0, {tests!r})
import bpy, numpy as np
import mvc_cage_addon
mvc_cage_addon.register()
from mvc_cage_addon import api
from blender_helpers import mesh_object, reset_scene
from cages import icosphere

def resident():
    ctypes.CDLL("libc.so.6").malloc_trim(0)  # freed temporaries back to the system first
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS"):
            return int(line.split()[1]) * 1024

reset_scene()
points = np.random.default_rng(3).uniform(-0.5, 0.5, (50_000, 3))
target = mesh_object("Cloud", points)
cage = mesh_object("Cage", *icosphere(3))
bpy.context.view_layer.update()
before = resident()
info = api.bind(target, cage)
for x in (0.01, 0.02):  # re-evaluations of the target (the evaluated copy made anew)
    cage.location.x = x
    bpy.context.view_layer.update()
print("HELD", resident() - before, info["memory_bytes"])
"""


def test_the_weights_are_held_once_in_memory(tmp_path):
    """Resident memory after binding and moving the cage: the weights once (the evaluated copy
    of the object must not hold a second copy), plus the small per-vertex state."""
    from conftest import ROOT

    script = HELD_ONCE_SCRIPT.format(root=str(ROOT), tests=str(ROOT / "tests"))
    done = run_python(script)
    assert done.returncode == 0, done.stdout + done.stderr
    held, weights = map(int, done.stdout.split("HELD")[1].split())
    assert weights == 50_000 * 642 * 4
    assert held < 1.5 * weights, (held / 2**20, weights / 2**20)
