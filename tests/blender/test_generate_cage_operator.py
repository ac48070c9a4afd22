# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The Generate Cage operator as the artist runs it from the panel: invoked, with its progress
bar, driven by the window manager's timer events, and Esc; and what the file holds afterwards
(objects, mesh data, the meshes' modifiers and bindings, the selection), checked from the
outside."""

import threading
import time
import types

import bpy
import numpy as np
import pytest
from blender_helpers import box_cage, evaluated_positions, mesh_object, own_positions
from test_cage_generation import uv_sphere

from mvc_cage_addon import api
from mvc_cage_addon.blender import bind_job
from mvc_cage_addon.blender import generate_cage as generation
from mvc_cage_addon.blender.binding_status import binding_info
from mvc_cage_addon.blender.operators import generate_cage as operator_module
from mvc_cage_addon.blender.operators import job as job_module

# A modal run that has not ended after this long (timer events every 10 ms) is taken as hung.
RUN_SECONDS = 300


class _Event:
    def __init__(self, kind: str):
        self.type = kind
        self.value = "PRESS"


class _WindowManager:
    """The real window manager, recording the modal handler, the timers and the progress bar
    (its timers are added without a window: the bpy module has none)."""

    def __init__(self):
        self.real = bpy.context.window_manager
        self.handlers, self.timers, self.progress = [], [], []

    def __getattr__(self, name):
        return getattr(self.real, name)

    def modal_handler_add(self, operator) -> bool:
        self.handlers.append(operator)
        return True

    def event_timer_add(self, seconds, window=None):
        timer = self.real.event_timer_add(seconds, window=None)
        self.timers.append(timer)
        return timer

    def event_timer_remove(self, timer) -> None:
        self.timers.remove(timer)
        self.real.event_timer_remove(timer)

    def progress_begin(self, low, high) -> None:
        self.progress.append("begin")
        self.real.progress_begin(low, high)

    def progress_update(self, value) -> None:
        self.progress.append(value)
        self.real.progress_update(value)

    def progress_end(self) -> None:
        self.progress.append("end")
        self.real.progress_end()


class _Context:
    """bpy.context with a window (so invoke() goes modal) and the recording window manager."""

    def __init__(self):
        self.window = object()
        self.window_manager = _WindowManager()

    def __getattr__(self, name):
        return getattr(bpy.context, name)


class _Interface(types.ModuleType):
    """The bpy module as a Blender with its interface shows it (bpy.app.background False)."""

    def __init__(self):
        super().__init__("bpy")
        self.app = types.SimpleNamespace(
            **{name: getattr(bpy.app, name) for name in dir(bpy.app) if not name.startswith("_")})
        self.app.background = False

    def __getattr__(self, name):
        return getattr(bpy, name)


@pytest.fixture
def interactive(monkeypatch):
    """The operator modules see a Blender with an interface (the bpy module is background)."""
    for module in (operator_module, job_module):
        monkeypatch.setattr(module, "bpy", _Interface())


def operator_driver(**properties):
    """The Generate Cage operator's own methods on a stand-in instance (Blender makes the real
    ones), with its properties set and its reports recorded in .reports."""
    operator_class = bpy.types.MVC_CAGE_OT_generate_cage
    namespace = {}
    for klass in reversed(operator_class.__mro__):
        if klass.__module__.startswith("mvc_cage_addon"):
            namespace.update({key: value for key, value in vars(klass).items()
                              if not key.startswith("__")})
    namespace.pop("bl_rna", None)
    driver = type("GenerateCageDriver", (), namespace)()
    defaults = {"vertex_count": 150, "margin": 0.0, "symmetry": "NONE", "bind": True}
    for name, value in {**defaults, **properties}.items():
        setattr(driver, name, value)
    driver.reports = []
    driver.report = lambda kind, message: driver.reports.append((set(kind), message))
    return driver


def run_until_done(driver, context) -> set:
    """Timer events, as the window manager sends them, until the operator stops running."""
    deadline = time.monotonic() + RUN_SECONDS
    while time.monotonic() < deadline:
        result = driver.modal(context, _Event("TIMER"))
        if result != {"RUNNING_MODAL"}:
            return result
        time.sleep(0.01)
    raise AssertionError("the modal operator did not end")


def file_contents() -> dict:
    """What the file holds, as the Outliner's Blender File view and the meshes' panels show it:
    every datablock by name, the meshes' users, and per object its modifiers, add-on settings,
    binding and own vertices."""
    contents = {"ids": {}, "orphan meshes": sorted(m.name for m in bpy.data.meshes
                                                   if m.users == 0)}
    for attribute in dir(bpy.data):
        collection = getattr(bpy.data, attribute, None)
        if isinstance(collection, bpy.types.bpy_prop_collection) and attribute != "window_managers":
            contents["ids"][attribute] = sorted(item.name for item in collection
                                                if hasattr(item, "name"))
    for obj in bpy.data.objects:
        positions = None
        if obj.type == "MESH":
            positions = np.empty(len(obj.data.vertices) * 3)
            obj.data.vertices.foreach_get("co", positions)
            positions = positions.tolist()
        contents[obj.name] = {
            "modifiers": [(m.name, m.type) for m in obj.modifiers],
            "cage": getattr(obj.mvc_cage.cage, "name", None),
            "binding": binding_info(obj) if obj.type == "MESH" else None,
            "vertices": positions,
        }
    return contents


def selection() -> tuple:
    return (sorted(o.name for o in bpy.context.selected_objects),
            getattr(bpy.context.view_layer.objects.active, "name", None))


def select(*objects) -> None:
    for obj in bpy.data.objects:
        obj.select_set(obj in objects)
    bpy.context.view_layer.objects.active = objects[0]


@pytest.fixture
def body_and_cloth(scene):
    """A body (a sphere) and its clothes (a loose open band around it), both selected, the body
    active."""
    body = mesh_object("Body", *uv_sphere())
    vertices, triangles = uv_sphere(radius=1.1)
    band = np.abs(vertices[triangles][:, :, 2]).max(axis=1) < 0.5
    cloth = mesh_object("Cloth", vertices, triangles[band])
    select(body, cloth)
    return body, cloth


@pytest.fixture
def paused_generation(monkeypatch):
    """Generation that stops at its first step of the decimation (well inside the run) until
    it is cancelled; .reached is set once it is there."""
    real = generation.generate_cage
    reached = threading.Event()

    def paused(*args, progress=None, **kwargs):
        def hold(fraction, stage):
            if stage != "decimate":
                return progress(fraction, stage)
            reached.set()
            while progress(fraction, stage) is not False:  # the operator's own cancel check
                time.sleep(0.005)
            return False

        return real(*args, progress=hold, **kwargs)

    monkeypatch.setattr(generation, "generate_cage", paused)
    return types.SimpleNamespace(reached=reached)


def test_escape_cancels_and_leaves_nothing_behind(body_and_cloth, interactive,
                                                  paused_generation):
    threads = set(threading.enumerate())
    before, selected = file_contents(), selection()
    context = _Context()
    driver = operator_driver(vertex_count=60, margin=0.05)
    assert driver.invoke(context, _Event("LEFTMOUSE")) == {"RUNNING_MODAL"}
    assert context.window_manager.handlers == [driver] and len(context.window_manager.timers) == 1
    assert paused_generation.reached.wait(RUN_SECONDS)
    for kind in ("TIMER", "MOUSEMOVE", "TIMER"):  # still running: the artist keeps working
        assert driver.modal(context, _Event(kind)) in ({"RUNNING_MODAL"}, {"PASS_THROUGH"})
    progress = context.window_manager.progress
    assert progress[0] == "begin" and progress[-1] == 20  # the decimation starts at 20%

    assert driver.modal(context, _Event("ESC")) == {"CANCELLED"}
    assert driver.reports == [({"WARNING"}, "cage generation cancelled")]
    # The progress bar ended, the timer is gone and the worker thread has stopped.
    assert progress[-1] == "end" and progress.count("begin") == progress.count("end") == 1
    assert context.window_manager.timers == []
    assert set(threading.enumerate()) == threads
    # No new object, no orphan mesh, no modifier or binding on the meshes, the selection kept.
    assert file_contents() == before
    assert selection() == selected


def test_run_to_the_end_it_binds_the_selected_meshes(body_and_cloth, interactive):
    body, cloth = body_and_cloth
    context = _Context()
    driver = operator_driver(vertex_count=60, margin=0.05)
    assert driver.invoke(context, _Event("LEFTMOUSE")) == {"RUNNING_MODAL"}
    assert run_until_done(driver, context) == {"FINISHED"}
    [(kind, message)] = driver.reports
    assert kind == {"INFO"} and message.startswith("generated 'Body_cage': ")
    assert message.endswith(", bound") and "(margin 0.05)" in message
    cage = bpy.data.objects["Body_cage"]
    for obj in (body, cloth):
        info = binding_info(obj)
        assert info["cage"] == "Body_cage" and info["inside"] == len(obj.data.vertices)
        assert obj.mvc_cage.cage == cage
    assert context.window_manager.timers == [] and context.window_manager.progress[-1] == "end"
    percents = [p for p in context.window_manager.progress if isinstance(p, int)]
    assert percents == sorted(percents) and percents[-1] == 100


def test_an_unmeetable_request_says_what_was_reached_and_leaves_nothing(scene, interactive):
    a = mesh_object("A", *uv_sphere(radius=0.3))
    b = mesh_object("B", *uv_sphere(radius=0.3, centre=(3, 0, 0)))
    select(a, b)
    threads = set(threading.enumerate())
    before, selected = file_contents(), selection()
    context = _Context()
    driver = operator_driver(vertex_count=5, margin=0.05)
    assert driver.invoke(context, _Event("LEFTMOUSE")) == {"RUNNING_MODAL"}
    assert run_until_done(driver, context) == {"CANCELLED"}
    [(kind, message)] = driver.reports
    assert kind == {"ERROR"} and "\n" not in message
    assert message.startswith("cannot enclose the mesh at a margin of 0.05 with about 5 "
                              "vertices: the fewest reached was "), message
    assert context.window_manager.timers == [] and context.window_manager.progress[-1] == "end"
    assert set(threading.enumerate()) == threads
    assert file_contents() == before and selection() == selected


def test_generating_over_a_bound_mesh_stacks_the_new_cage_and_keeps_the_first(scene):
    """An artist regenerating (more vertices, another margin) on a mesh bound to its hand-made
    cage: that binding keeps following its cage, and the new cage deforms on top of it."""
    body = mesh_object("Body", *uv_sphere())
    box = box_cage("Box", size=3.0)
    api.bind(body, box)
    select(body)
    assert bpy.ops.mvc_cage.generate_cage(vertex_count=40, margin=0.05) == {"FINISHED"}
    cage = bpy.data.objects["Body_cage"]
    assert body.mvc_cage.cage == box  # the panel's Cage field: still the first binding's
    info = binding_info(body)
    assert info["cage"] == "Box" and info["status"] == ""
    rest = own_positions(body)
    box.location = (0.5, 0.0, 0.0)
    cage.location = (0.0, 0.0, 0.25)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(body), rest + [0.5, 0.0, 0.25], atol=1e-5)


def test_a_bind_that_fails_undoes_only_the_bindings_it_made(scene, monkeypatch):
    body = mesh_object("Body", *uv_sphere())
    cloth = mesh_object("Cloth", *uv_sphere(radius=1.1))
    box = box_cage("Box", size=3.0)
    api.bind(body, box)
    other = box_cage("Other", size=4.0)
    cloth.mvc_cage.cage = other  # set in the panel, not bound yet
    select(body, cloth)
    before = file_contents()
    real_bind = bind_job.bind

    def refuse_cloth(target, cage, **options):  # as the memory limit refuses a heavy mesh
        if target == cloth:
            raise bind_job.BindError("the bind needs 5,000 MiB, over the limit of 4,096 MiB")
        return real_bind(target, cage, **options)

    monkeypatch.setattr(bind_job, "bind", refuse_cloth)
    with pytest.raises(RuntimeError, match="binding 'Cloth' failed: the bind needs 5,000 MiB"):
        bpy.ops.mvc_cage.generate_cage(vertex_count=40, margin=0.05)
    # No cage, Body's own binding as it was (and deforming), Cloth's Cage field as set.
    assert file_contents() == before
    rest = own_positions(body)
    box.location = (0.5, 0.0, 0.0)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(body), rest + [0.5, 0.0, 0.0], atol=1e-5)


UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "µm": 1e-6, "km": 1e3}


def panel_margin_label() -> str | None:
    """The Generate Cage panel's line about the automatic margin, as drawn for the active
    object (None when there is none)."""
    from sidebar_layout import draw_sidebar, labels

    [panel] = [p for p in draw_sidebar(bpy.context.view_layer.objects.active)
               if p.cls.bl_label == "Generate Cage"]
    found = [text for text, _icon in labels(panel.layout) if "margin" in text.lower()]
    return found[0] if found else None


def shown_length(text: str) -> float:
    number, unit = text.rsplit(" ", 1)
    return float(number.split()[-1]) * UNITS[unit]


def test_the_panel_says_what_the_automatic_margin_will_be(scene):
    bpy.ops.mesh.primitive_monkey_add(size=2.0)
    body = bpy.context.active_object
    body.rotation_euler = (0.3, -0.5, 0.2)
    body.scale = (1.0, 1.6, 0.7)
    bpy.context.view_layer.update()
    select(body)
    assert bpy.context.scene.mvc_generate.margin == 0.0  # the field shows "0 m"
    label = panel_margin_label()
    assert label is not None and label.startswith("Automatic margin: "), label
    report = api.generate_cage([body], vertex_count=40)
    assert f"(margin {report['margin']:.4g})" in report["message"]
    assert shown_length(label) == pytest.approx(report["margin"], rel=1e-3), (label, report)

    # With clothes turned otherwise, the boxes give an upper bound, said so.
    bpy.ops.mesh.primitive_torus_add(major_radius=1.1, minor_radius=0.15, location=(0, 0, -0.6))
    cloth = bpy.context.active_object
    cloth.rotation_euler = (0.0, 0.0, 0.7)
    bpy.context.view_layer.update()
    select(body, cloth)
    label = panel_margin_label()
    assert label.startswith("Automatic margin: at most "), label
    margin = generation.GenerationJob([body, cloth], vertex_count=40).margin
    assert shown_length(label) * (1 + 1e-3) >= margin and shown_length(label) < 1.5 * margin
    # A margin typed in: no such line.
    bpy.context.scene.mvc_generate.margin = 0.05
    assert panel_margin_label() is None
