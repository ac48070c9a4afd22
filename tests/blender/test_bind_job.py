# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""What the bind says: limits, warnings and failures, through api.bind and bpy.ops.mvc_cage.bind.

Every failure of the operator ends its progress bar and reports one line; a bind that would be
wrong (NaN anywhere) stores nothing; what is imprecise (open cage, far vertices) is reported.
"""

import os
import re
import tracemalloc

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import (  # noqa: E402  # noqa: E402
    BOX_QUADS,
    box_cage,
    box_vertices,
    evaluated_positions,
    mesh_object,
    own_positions,
    sphere_target,
)
from child_process import run_python  # noqa: E402

from mvc_cage_addon import (  # noqa: E402
    api,
)
from mvc_cage_addon.blender import (  # noqa: E402
    bind_job,
    storage,
)
from mvc_cage_addon.blender.operators import (  # noqa: E402
    job,
)
from mvc_cage_addon.core.tolerances import (  # noqa: E402
    EXTRAPOLATION_RANGE,
)

from cages import (  # noqa: E402
    icosphere,
)
from conftest import (  # noqa: E402
    ROOT,
)

BOX_VERTICES = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)


def box(name="Cage", faces=BOX_QUADS, vertices=BOX_VERTICES):
    return mesh_object(name, vertices, faces)


def sphere(name="Target", radius=0.6, subdivisions=2):
    vertices, faces = icosphere(subdivisions)
    return mesh_object(name, radius * vertices, faces)


class OperatorRun:
    """bpy.ops.mvc_cage.bind() on a target, with its progress-bar calls and reports recorded."""

    def __init__(self, monkeypatch, capfd):
        self.calls = []
        self.capfd = capfd
        begin, end = job.progress_begin, job.progress_end
        monkeypatch.setattr(job, "progress_begin",
                            lambda wm: (self.calls.append("begin"), begin(wm)))
        monkeypatch.setattr(job, "progress_end",
                            lambda wm: (self.calls.append("end"), end(wm)))

    def __call__(self, target):
        """(result set or None, error message or None, report lines printed)."""
        self.capfd.readouterr()
        result, error = None, None
        with bpy.context.temp_override(object=target, active_object=target,
                                       selected_objects=[target]):
            try:
                result = bpy.ops.mvc_cage.bind()
            except RuntimeError as raised:  # Blender's form of an ERROR report from Python
                error = str(raised)
        out = self.capfd.readouterr().out
        reports = [line for line in out.splitlines()
                   if line.startswith(("Error:", "Warning:", "Info:"))]
        assert "Traceback" not in out
        return result, error, reports

    def assert_failed_in_one_line(self, target, *words):
        result, error, reports = self(target)
        assert result is None and error is not None
        assert len(error.strip().splitlines()) == 1, error
        assert [line for line in reports if line.startswith("Error:")] == [error.strip()]
        for word in words:
            assert word in error, error
        # Each begun progress bar was ended.
        assert self.calls.count("begin") == self.calls.count("end"), self.calls
        assert api.binding_info(target) is None
        return error


def draw_panel(target) -> list[str]:
    """The messages the sidebar shows for target (drawn into a recording layout)."""
    from sidebar_layout import sidebar_messages

    return sidebar_messages(target)


# -- item 12: NaN in a target vertex; every failure path of the operator -------------------------

def test_nan_target_vertex_is_a_bind_error_naming_it(scene):
    points = 0.5 * icosphere(1)[0]
    points[7] = [np.nan, 0.0, 0.0]
    points[30, 2] = np.inf
    target = mesh_object("Target", points)
    with pytest.raises(api.BindError, match=r"NaN or infinite coordinates at 2 vertices: 7, 30"):
        api.bind(target, box())
    assert api.binding_info(target) is None


def test_operator_failures_end_the_progress_bar_and_report_one_line(scene, monkeypatch, capfd):
    run = OperatorRun(monkeypatch, capfd)
    cage = box()
    # A refused cage (before the progress bar begins).
    target = sphere()
    target.mvc_cage.cage = box("Open", BOX_QUADS[:-1])
    run.assert_failed_in_one_line(target, "open")
    # NaN in a target vertex.
    points = 0.5 * icosphere(1)[0]
    points[3] = np.nan
    nan_target = mesh_object("NaN", points)
    nan_target.mvc_cage.cage = cage
    run.assert_failed_in_one_line(nan_target, "vertex 3")
    # A failure in a step, after the progress bar began (an unexpected error, not a BindError).
    target.mvc_cage.cage = cage

    def broken(*args, **kwargs):
        raise RuntimeError("evaluation broke\nsecond line")

    with monkeypatch.context() as patch:
        patch.setattr(bind_job, "evaluate", broken)
        error = run.assert_failed_in_one_line(target, "RuntimeError", "evaluation broke")
    assert "second line" in error  # folded into the one line
    assert "begin" in run.calls
    # A failure when storing: non-finite weights (the core's result for vertex 2 made NaN; a
    # vertex 1e20 from the cage gets finite weights since the core extrapolates far points).
    real = bind_job.evaluate

    def nan_row(*args, **kwargs):
        result = real(*args, **kwargs)
        result.weights[2] = np.nan
        return result

    with monkeypatch.context() as patch:
        patch.setattr(bind_job, "evaluate", nan_row)
        run.assert_failed_in_one_line(target, "vertex 2", "not finite")
    assert run.calls.count("begin") >= 2
    # And a bind that works still finishes, with the progress bar ended.
    result, error, _ = run(target)
    assert result == {"FINISHED"} and error is None
    assert run.calls.count("begin") == run.calls.count("end")


def test_unbind_operator_failure_is_one_line(scene, monkeypatch, capfd):
    target = sphere()
    api.bind(target, box())

    def refuse(obj, modifier=None):
        raise TypeError("cannot modify linked data\nsecond line")

    monkeypatch.setattr(bind_job, "unbind", refuse)
    capfd.readouterr()
    with bpy.context.temp_override(object=target, active_object=target,
                                   selected_objects=[target]):
        with pytest.raises(RuntimeError) as error:
            bpy.ops.mvc_cage.unbind()
    out = capfd.readouterr().out
    assert "Traceback" not in out
    assert len(str(error.value).strip().splitlines()) == 1
    assert "unbind failed: TypeError: cannot modify linked data; second line" in str(error.value)


# -- item 13 and issue 12: non-finite results, residual, far vertices ---------------------------

def test_non_finite_weights_fail_the_bind_naming_the_vertices(scene, monkeypatch):
    target = sphere()
    real = bind_job.evaluate

    def nan_and_inf_rows(*args, **kwargs):
        result = real(*args, **kwargs)
        result.weights[7, 0] = np.nan
        result.weights[30, 2] = np.inf
        return result

    monkeypatch.setattr(bind_job, "evaluate", nan_and_inf_rows)
    with pytest.raises(api.BindError, match=r"weights of 2 vertices: 7, 30 are not finite"):
        api.bind(target, box())
    assert storage.stored(target) is None and "MVC Cage" not in target.modifiers


def test_residual_cannot_hide_a_nan(scene, monkeypatch):
    target, cage = sphere(), box()
    real = bind_job.evaluate

    def one_nan_row(*args, **kwargs):
        result = real(*args, **kwargs)
        result.weights[5] = np.nan
        return result

    monkeypatch.setattr(bind_job, "evaluate", one_nan_row)
    job = bind_job.BindJob(target, cage)
    while not job.step():
        pass
    assert np.isnan(job.residual)  # max(0.0, nan) would have given 0.0
    with pytest.raises(api.BindError, match=r"vertex 5 are not finite"):
        job.finish()
    assert storage.stored(target) is None


def test_vertices_beyond_the_extrapolation_range_bind_and_are_reported(scene, monkeypatch,
                                                                        capfd):
    cage = box()  # diagonal 2 sqrt(3), centre 0
    diagonal = 2 * np.sqrt(3)
    far = 1.5 * EXTRAPOLATION_RANGE * diagonal
    # 1e20 and 3e19: the core extrapolates beyond tolerances.EXTRAPOLATE_BEYOND (its direct
    # formulas returned NaN there).
    points = [[0, 0, 0], [0.5, 0, 0], [far, 0, 0], [0, 0, -far],
              [0.9 * EXTRAPOLATION_RANGE * diagonal, 0, 0], [1e20, 0, 0], [0, -1e20, 3e19]]
    target = mesh_object("Far", points)
    info = api.bind(target, cage)
    assert info["beyond_range"] == 4 and api.binding_info(target)["beyond_range"] == 4
    warning = next(w for w in info["warnings"] if "extrapolation range" in w)
    assert warning.startswith("4 vertices lie beyond")
    # Their weights are finite and sum to 1 (to float32, relative to their size).
    weights = storage.weights_view(target).astype(float)  # (V, N) cage-major
    assert np.isfinite(weights).all()
    rows = np.abs(weights).max(axis=0)
    assert (np.abs(weights.sum(axis=0) - 1.0) <= 1e-5 * np.maximum(rows, 1.0)).all()
    assert any(warning in label for label in draw_panel(target))
    api.unbind(target)
    target.mvc_cage.cage = cage
    result, error, reports = OperatorRun(monkeypatch, capfd)(target)
    assert result == {"FINISHED"}
    assert f"Warning: {warning}" in reports
    # Within the range: no warning.
    near = mesh_object("Near", points[:2] + points[4:5])
    assert api.bind(near, cage)["warnings"] == []


# -- item 9: an open cage says how much it misses the mesh ------------------------------------

def test_open_cage_reports_how_much_it_misses_the_mesh(scene, monkeypatch, capfd):
    target = sphere()
    cage = box("Open", BOX_QUADS[:-1])  # one face missing
    target.mvc_cage.cage = cage
    target.mvc_cage.allow_open = True
    result, _, reports = OperatorRun(monkeypatch, capfd)(target)
    assert result == {"FINISHED"}
    rest = own_positions(target).astype(float)
    size = np.linalg.norm(np.ptp(rest, axis=0))
    line = next(line for line in reports if "cage is open" in line)
    found = re.search(r"miss the mesh by up to ([0-9.e+-]+) units \(([0-9.e+-]+)% of its size\)",
                      line)
    assert found, line
    miss = float(found[1])
    assert miss > 0.1  # the box gave 0.37 units
    assert float(found[2]) == pytest.approx(100 * miss / size, rel=1e-2)
    # What that means: at rest the mesh stays put; the cage scaled by 2 about the origin
    # misplaces the mesh by (2 - 1) x the reported amount at most (and reaches it).
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(target), rest, atol=1e-5)
    cage.scale = (2.0, 2.0, 2.0)
    bpy.context.view_layer.update()
    error = np.linalg.norm(evaluated_positions(target) - 2.0 * rest, axis=1).max()
    assert error == pytest.approx(miss, rel=2e-3)
    labels = draw_panel(target)
    assert any("its weights miss the mesh by up to" in label for label in labels)
    # A closed cage: no such warning.
    closed = sphere("Closed")
    assert api.bind(closed, box("Closed cage"))["warnings"] == []


# -- item 10: bind in edit mode binds what the user sees ----------------------------------------

def _edit(obj, change):
    import bmesh

    bpy.context.view_layer.objects.active = obj
    with bpy.context.temp_override(active_object=obj, object=obj, selected_objects=[obj]):
        bpy.ops.object.mode_set(mode="EDIT")
    mesh = bmesh.from_edit_mesh(obj.data)
    for vertex in mesh.verts:
        vertex.co = change(np.array(vertex.co))
    bmesh.update_edit_mesh(obj.data)


def _leave_edit_mode(obj):
    with bpy.context.temp_override(active_object=obj, object=obj, selected_objects=[obj]):
        bpy.ops.object.mode_set(mode="OBJECT")


@pytest.mark.parametrize("how", ["api", "operator"])
def test_bind_in_edit_mode_uses_the_unsynced_edits(scene, how, monkeypatch, capfd):
    target, cage = sphere(), box()
    before = own_positions(target).astype(float)
    _edit(target, lambda co: co * [1.5, 1.0, 1.0])
    try:
        if how == "api":
            api.bind(target, cage)
        else:
            target.mvc_cage.cage = cage
            assert OperatorRun(monkeypatch, capfd)(target)[0] == {"FINISHED"}
    finally:
        _leave_edit_mode(target)
    edited = before * [1.5, 1.0, 1.0]
    np.testing.assert_allclose(own_positions(target), edited, atol=1e-6)
    assert api.binding_info(target)["status"] == ""  # not "edited since binding"
    cage.location.z = 0.5
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(target), edited + [0, 0, 0.5], atol=1e-5)


def test_cage_in_edit_mode_is_bound_as_edited(scene):
    target, cage = sphere(radius=0.3), box()
    _edit(cage, lambda co: co * [2.0, 1.0, 1.0])
    try:
        api.bind(target, cage)
    finally:
        _leave_edit_mode(cage)
    bpy.context.view_layer.update()
    # Bound to the edited (wider) cage: its rest shape leaves the target where it is.
    np.testing.assert_allclose(evaluated_positions(target), own_positions(target), atol=1e-5)
    view = storage.weights_view(target)
    rest = (view.T.astype(float) @ (BOX_VERTICES * [2.0, 1.0, 1.0]))
    np.testing.assert_allclose(rest, own_positions(target), atol=1e-5)


# -- item 14: a failed api.bind changes nothing; zero-area faces by face index ------------------

def test_failed_api_bind_leaves_allow_open_unchanged(scene):
    target = sphere()
    open_cage = box("Open", BOX_QUADS[:-1])
    assert target.mvc_cage.allow_open is False
    with pytest.raises(api.BindError, match="over the limit"):
        api.bind(target, open_cage, allow_open=True, memory_limit=1)
    assert target.mvc_cage.allow_open is False
    api.bind(target, open_cage, allow_open=True)
    assert target.mvc_cage.allow_open is True
    with pytest.raises(api.BindError):
        api.bind(target, box("Closed", BOX_QUADS[:-1] + (BOX_QUADS[-1],)), allow_open=False,
                 memory_limit=1)
    assert target.mvc_cage.allow_open is True


def test_zero_area_faces_are_named_by_face_index(scene):
    vertices = BOX_VERTICES.copy()
    vertices[1] = vertices[0]  # collapses the two faces through vertices 0 and 1
    # Those two faces last, as faces 4 and 5: their triangles are 8..11 after triangulation.
    faces = [(4, 6, 7, 5), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3), (0, 4, 5, 1), (0, 1, 3, 2)]
    cage = box("Flat", faces, vertices)
    target = sphere(radius=0.3)
    with pytest.raises(api.BindError) as error:
        api.bind(target, cage)
    message = str(error.value)
    assert "zero area" in message and "face indices: 4, 5" in message, message
    assert not re.search(r"\b(8|9|10|11)\b", message), message
    target.mvc_cage.cage = cage
    labels = draw_panel(target)
    assert "2 zero-area faces: 4, 5" in labels, labels


# -- item 11: the memory estimate is the real peak; the limit's source ---------------------------

def _estimate_from_message(target, cage) -> float:
    """The bind's own estimate, in MiB, read from its refusal at a 1-byte limit."""
    with pytest.raises(api.BindError) as error:
        api.bind(target, cage, memory_limit=1)
    found = re.search(r"needs about ([0-9,.]+) MiB", str(error.value))
    assert found, str(error.value)
    return float(found[1].replace(",", ""))


def _measured_peak(target, cage) -> float:
    """The bind's peak in MiB: tracemalloc (numpy's memory) over the steps, and over the store
    plus the ID property's copy of the weights (Blender's memory, unseen by tracemalloc)."""
    tracemalloc.start()
    try:
        job = bind_job.BindJob(target, cage)
        while not job.step():
            pass
        _, step_peak = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        weights = job.weights
        job.finish()
        _, store_peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    stored = memoryview(storage.arrays(target[storage.PROPERTY])["weights"])
    # The property holds its own copy: both exist while storing.
    assert stored.nbytes == weights.nbytes
    assert not np.shares_memory(np.frombuffer(stored, dtype=np.float32), weights)
    return max(step_peak, store_peak + weights.nbytes) / 2**20


@pytest.mark.parametrize("case", ["steps dominate", "store dominates"])
def test_memory_estimate_is_the_real_peak_within_2x(scene, case, rng, monkeypatch):
    if case == "steps dominate":  # one step of 20k points, 320 triangles
        cage_vertices, cage_faces = icosphere(2)
        points = rng.uniform(-0.5, 0.5, (20_000, 3))
    else:  # 150k points in steps of 12k: the weights and their copy weigh most
        cage_vertices, cage_faces = icosphere(1)
        points = rng.uniform(-0.5, 0.5, (150_000, 3))
        monkeypatch.setattr(bind_job, "STEP_BYTES", 4 * 2**20)
    cage = mesh_object("Cage", cage_vertices, cage_faces)
    target = mesh_object("Target", points)
    estimate = _estimate_from_message(target, cage)
    measured = _measured_peak(target, cage)
    weights = len(points) * len(cage_vertices) * 4 / 2**20
    assert measured > 1.8 * weights  # the copy while storing is part of the peak
    assert measured / 2 <= estimate <= 2 * measured, (estimate, measured)


@pytest.mark.parametrize("limit", [0, -1])
def test_memory_limit_that_is_not_positive_is_refused_by_name(scene, limit):
    target, cage = sphere(), box()
    with pytest.raises(api.BindError, match=r"memory_limit must be a positive number"):
        api.bind(target, cage, memory_limit=limit)
    assert api.binding_info(target) is None


def test_memory_limit_message_names_its_source(scene):
    target, cage = sphere(), box()
    with pytest.raises(api.BindError, match=r"over the limit of .* passed as memory_limit"):
        api.bind(target, cage, memory_limit=1000)
    assert api.binding_info(target) is None
    # Registered from a checkout there is no preferences entry: the default limit applies.
    assert bpy.context.preferences.addons.get("mvc_cage_addon") is None
    small = mesh_object("Small", np.random.default_rng(3).uniform(-0.5, 0.5, (2000, 3)))
    assert api.bind(small, cage)["target_vertices"] == 2000
    # 250k vertices in a 2562-vertex cage: 2.4 GiB of weights, twice that at the peak.
    mesh = bpy.data.meshes.new("Big")
    mesh.vertices.add(250_000)
    mesh.vertices.foreach_set("co", np.random.default_rng(4).uniform(-0.4, 0.4, 750_000))
    big = bpy.data.objects.new("Big", mesh)
    bpy.context.scene.collection.objects.link(big)
    vertices, faces = icosphere(4)
    with pytest.raises(api.BindError, match=r"over the limit of 4,096 MiB by default"):
        api.bind(big, mesh_object("Fine cage", vertices, faces))
    assert api.binding_info(big) is None


PREFERENCE_SCRIPT = r"""
import importlib, shutil, sys
from pathlib import Path
import bpy
import numpy as np

folder = Path({folder!r})
staged = folder / "mvc_cage_addon"
shutil.copytree(Path({package!r}), staged, ignore=shutil.ignore_patterns("__pycache__"))
shutil.copy2(Path({manifest!r}), staged / "blender_manifest.toml")
bpy.context.preferences.extensions.repos.new(name="mvc_dev", module="mvc_dev",
                                            custom_directory=str(folder))
module = "bl_ext.mvc_dev.mvc_cage_addon"
bpy.ops.preferences.addon_enable(module=module)
preferences = bpy.context.preferences.addons[module].preferences
api = importlib.import_module(module + ".api")
for obj in list(bpy.data.objects):
    bpy.data.objects.remove(obj)

def mesh(name, vertices, faces=()):
    data = bpy.data.meshes.new(name)
    data.from_pydata(np.asarray(vertices, float).tolist(), [], [list(f) for f in faces])
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    return obj

box = [[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
cage = mesh("Cage", box, {quads!r})
# 60k points x 8 cage vertices: weights 1.8 MiB, step temporaries ~16 MiB, over 16 MiB in all.
target = mesh("Target", np.random.default_rng(1).uniform(-0.5, 0.5, (60000, 3)))
preferences.memory_limit_mib = 16
try:
    api.bind(target, cage)
    print("BOUND-UNDER-16")
except api.BindError as error:
    print("REFUSED:", error)
preferences.memory_limit_mib = 4096
print("BOUND:", api.bind(target, cage)["target_vertices"])
"""


def test_api_bind_uses_the_preference_limit(tmp_path):
    script = PREFERENCE_SCRIPT.format(folder=str(tmp_path / "repo"),
                                      package=str(ROOT / "mvc_cage_addon"),
                                      manifest=str(ROOT / "blender_manifest.toml"),
                                      quads=BOX_QUADS)
    environment = dict(os.environ)
    for variable in ("BLENDER_USER_CONFIG", "BLENDER_USER_SCRIPTS", "BLENDER_USER_EXTENSIONS",
                     "BLENDER_USER_DATAFILES"):
        environment[variable] = str(tmp_path / variable.lower())
    done = run_python(script, cwd=tmp_path, env=environment)
    assert done.returncode == 0, done.stdout + done.stderr
    refused = [line for line in done.stdout.splitlines() if line.startswith("REFUSED:")]
    assert refused, done.stdout
    assert "over the limit of 16 MiB set in the add-on's preferences" in refused[0]
    assert "BOUND: 60000" in done.stdout


# -- cancelling through progress, also after the last step ----------------------------------------

def _untouched(target):
    return (api.binding_info(target) is None and len(target.modifiers) == 0
            and target.mvc_cage.cage is None and target.mvc_cage.carrier is None)


def test_progress_false_cancels_a_bind_done_in_one_step(scene):
    target, cage = sphere(), box()
    n = len(target.data.vertices)
    calls = []

    def cancel(done, total):
        calls.append((done, total))
        return False

    with pytest.raises(api.BindError, match="bind cancelled"):
        api.bind(target, cage, progress=cancel)
    assert calls == [(n, n)]  # one step: the only call comes when all are done
    assert _untouched(target)
    calls.clear()
    info = api.bind(target, cage, progress=lambda done, total: calls.append((done, total)))
    assert calls == [(n, n)] and info["target_vertices"] == n


def test_a_bind_cancelled_at_its_last_step_or_abandoned_leaves_the_target_untouched(
        scene, monkeypatch):
    target, cage = sphere(), box()
    before = own_positions(target).copy()
    monkeypatch.setattr(bind_job, "STEP_BYTES", 8 * 8 * 100)  # 100 points per step
    # The job computes in steps; abandoning it after the first leaves nothing behind.
    job = bind_job.BindJob(target, cage)
    assert not job.step()
    del job
    assert _untouched(target)
    calls = []

    def cancel_at_the_end(done, total):
        calls.append(done)
        return done < total

    with pytest.raises(api.BindError, match="bind cancelled"):
        api.bind(target, cage, progress=cancel_at_the_end)
    n = len(target.data.vertices)
    assert len(calls) == -(-n // 100) and calls[-1] == n
    assert _untouched(target)
    np.testing.assert_array_equal(own_positions(target), before)


# -- a target with no vertex inside the cage keeps its warning ------------------------------------

def test_a_target_entirely_outside_the_cage_keeps_its_warning(scene, monkeypatch, capfd):
    vertices, faces = icosphere(2)
    target = mesh_object("Target", 0.6 * vertices + [3.0, 0.0, 0.0], faces)
    cage = box()
    n = len(target.data.vertices)
    info = api.bind(target, cage)
    assert info["outside"] == n and info["inside"] == 0
    warning = next(w for w in info["warnings"] if "inside the cage" in w)
    assert warning.startswith(f"no vertex lies inside the cage ({n} of {n} outside)")
    cage.location.x = 0.2
    bpy.context.view_layer.update()
    assert api.binding_info(target)["warnings"] == info["warnings"]  # kept, not a one-off
    assert warning in draw_panel(target)
    api.unbind(target)
    target.mvc_cage.cage = cage
    result, error, reports = OperatorRun(monkeypatch, capfd)(target)
    assert result == {"FINISHED"} and error is None
    outside_lines = [line for line in reports if "outside" in line]
    assert outside_lines == [f"Warning: {warning}"], reports
    # Partly outside: the operator reports how many, and no warning stays on the binding.
    partly = sphere("Partly", radius=1.2)
    partly.mvc_cage.cage = cage
    cage.location.x = 0.0
    result, error, reports = OperatorRun(monkeypatch, capfd)(partly)
    info = api.binding_info(partly)
    assert 0 < info["outside"] < len(partly.data.vertices) and info["warnings"] == []
    assert f"Warning: {info['outside']} vertices lie outside the cage" in reports


def test_a_failure_after_storing_leaves_the_target_unbound(scene, monkeypatch):
    from mvc_cage_addon.blender import nodes, storage

    target, cage = sphere_target(subdivisions=2), box_cage()
    before = own_positions(target).copy()

    def broken(modifier, count):
        raise RuntimeError("socket missing")

    monkeypatch.setattr(nodes, "set_bound_count", broken)
    with pytest.raises(api.BindError, match="bind failed while adding the modifier .*left unbound"):
        api.bind(target, cage)
    assert storage.stored(target) is None and nodes.find_modifier(target) is None
    assert np.array_equal(evaluated_positions(target), before)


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


def test_outside_vertices_are_counted(scene):
    points = [[0, 0, 0], [0.5, 0.2, 0.1], [1.5, 0, 0], [0, -2, 0], [1.0, 0.3, 0.2]]
    target = mesh_object("Points", points)  # two outside the 2-unit box, one on its face
    info = api.bind(target, box_cage())
    assert (info["inside"], info["on_surface"], info["outside"]) == (2, 1, 2)


def test_bind_prints_progress_in_background(scene, capfd, monkeypatch):
    target, cage = sphere_target(subdivisions=3), box_cage()
    monkeypatch.setattr(bind_job, "STEP_BYTES", 8 * 8 * 64)  # 64 points per step
    target.mvc_cage.cage = cage
    assert run_bind_operator(target) == {"FINISHED"}
    out = capfd.readouterr().out
    lines = [line for line in out.splitlines() if line.startswith("MVC bind:")]
    assert lines[0] == "MVC bind: 0% (0/642 vertices)" and len(lines) >= 10
    assert "bound 642 vertices to 8 cage vertices" in out
# -- bind messages as the user reads them ------------------------------------------------------

def test_nan_cage_vertex_is_a_bind_error_and_the_panel_says_it(scene, monkeypatch, capfd):
    target = sphere()
    vertices = BOX_VERTICES.copy()
    vertices[5, 1] = np.nan
    cage = box("Broken", vertices=vertices)
    with pytest.raises(api.BindError, match=r"^the cage 'Broken' has NaN or infinite "
                                            r"coordinates at vertex 5$"):
        api.bind(target, cage)
    assert api.binding_info(target) is None
    target.mvc_cage.cage = cage
    labels = draw_panel(target)  # the pre-bind check: a line, not an exception
    assert "NaN or infinite coordinates at 1 vertex: 5" in labels, labels
    OperatorRun(monkeypatch, capfd).assert_failed_in_one_line(
        target, "the cage 'Broken' has NaN or infinite coordinates at vertex 5")


def test_one_vertex_outside_is_said_in_the_singular(scene, monkeypatch, capfd):
    target = sphere()
    points = own_positions(target).copy()
    points[3] = [3.0, 0.0, 0.0]
    target.data.vertices.foreach_set("co", points.ravel())
    target.data.update()
    target.mvc_cage.cage = box()
    result, _, reports = OperatorRun(monkeypatch, capfd)(target)
    assert result == {"FINISHED"}
    assert "Warning: 1 vertex lies outside the cage" in reports, reports


def test_an_open_cage_refused_in_the_panel_names_the_checkbox(scene, monkeypatch, capfd):
    target = sphere()
    target.mvc_cage.cage = box("Open", BOX_QUADS[:-1])
    error = OperatorRun(monkeypatch, capfd).assert_failed_in_one_line(target, "the cage is open")
    assert "turn on Allow Open Cage to accept it" in error and "allow_open" not in error, error
    with pytest.raises(api.BindError, match="pass allow_open=True"):  # the Python API's words
        api.bind(target, target.mvc_cage.cage)


def test_apply_ends_the_binding_without_calling_the_mesh_edited(scene, capfd):
    target, cage = sphere(), box()
    api.bind(target, cage)
    cage.location.x = 0.3
    bpy.context.view_layer.update()
    capfd.readouterr()
    (modifier,) = [m for m in target.modifiers if m.type == "NODES"]
    with bpy.context.temp_override(object=target, active_object=target):
        bpy.ops.object.modifier_apply(modifier=modifier.name)
    bpy.context.view_layer.update()
    out = capfd.readouterr().out
    assert "applied or removed: binding removed" in out
    assert "edited since binding" not in out, out
    assert api.binding_info(target) is None


def test_a_vertex_added_in_edit_mode_is_flagged_at_once(scene, capfd):
    import bmesh

    target, cage = sphere(), box()
    api.bind(target, cage)
    bpy.context.view_layer.objects.active = target
    with bpy.context.temp_override(active_object=target, object=target,
                                   selected_objects=[target]):
        bpy.ops.object.mode_set(mode="EDIT")
    try:
        mesh = bmesh.from_edit_mesh(target.data)
        mesh.verts.new((0.1, 0.1, 0.1))
        bmesh.update_edit_mesh(target.data)
        capfd.readouterr()
        bpy.context.view_layer.update()
        status = api.binding_info(target)["status"]
        assert "no longer has the 162 vertices it was bound with" in status, status
        assert "passed through unchanged, rebind" in capfd.readouterr().out
    finally:
        _leave_edit_mode(target)
    bpy.context.view_layer.update()
    assert "no longer has the 162 vertices" in api.binding_info(target)["status"]


def test_a_half_cage_with_a_mirror_is_refused_naming_the_mirror(scene):
    """The usual symmetric cage: half a box, open on the seam, and a Mirror modifier (its
    evaluated cage is closed). Bind uses its own mesh: the refusal says so and how to fix it,
    and does not suggest Allow Open Cage."""
    half = np.array([[x, y, z] for x in (0, 1) for y in (-1, 1) for z in (-1, 1)], float)
    quads = [(1, 5, 7, 3), (0, 2, 6, 4), (0, 4, 5, 1), (2, 3, 7, 6), (4, 6, 7, 5)]
    cage = mesh_object("Cage", half, quads)
    cage.modifiers.new("Mirror", "MIRROR").use_clip = True
    target = sphere(radius=0.4)
    with pytest.raises(api.BindError) as error:
        api.bind(target, cage)
    message = str(error.value)
    assert message.startswith("cage 'Cage': its own mesh was checked, without 'Mirror' (they "
                              "change its topology, so Bind uses the cage's own mesh): the cage "
                              "is open: 4 boundary edges"), message
    assert message.endswith("; apply 'Mirror' to bind the cage as you see it"), message
    assert "allow_open" not in message and "Allow Open Cage" not in message
    assert api.binding_info(target) is None


def split_box(name="Cage"):
    """A closed box whose six faces each have four vertices of their own (24 at 8 places), as
    an OBJ import with split normals gives."""
    vertices, faces = [], []
    for quad in BOX_QUADS:
        faces.append([len(vertices) + k for k in range(4)])
        vertices += [BOX_VERTICES[i] for i in quad]
    return mesh_object(name, np.array(vertices), faces)


def test_a_cage_of_split_vertices_is_refused_with_merge_by_distance(scene):
    cage = split_box()
    target = sphere(radius=0.4)
    with pytest.raises(api.BindError) as error:
        api.bind(target, cage)
    message = str(error.value)
    assert message.startswith("cage 'Cage': the cage is open: 24 boundary edges"), message
    assert message.endswith("; 16 of its vertices lie on others (split vertices, as imports "
                            "with split normals give): merge them (Mesh > Clean Up > Merge by "
                            "Distance) to close it"), message
    assert "allow_open" not in message
    target.mvc_cage.cage = cage
    assert "16 vertices lie on others: Merge by Distance" in draw_panel(target)
    # An open cage without split vertices keeps the Allow Open Cage hint.
    with pytest.raises(api.BindError, match="pass allow_open=True"):
        api.bind(target, box("Open", faces=BOX_QUADS[:5]))
