# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The sidebar as an artist sees it: every text the add-on's panels draw fits the factory
sidebar width (English, resolution scale 1.0), in each state the panels can be in; the panels
draw in background mode; a cage says whose cage it is.

Widths are Blender's own text widths (blf.dimensions, which measures in background bpy exactly
as in a window: checked against the window's numbers), against the width each text gets
(tests/sidebar_layout.py, with the paddings measured in a Blender 4.3.2 window:
tests/data/sidebar_calibration.json, written by scripts/capture_sidebar.py --calibrate).
"""

import json
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest
from blender_helpers import BOX_QUADS, box_cage, box_vertices, mesh_object
from sidebar_layout import RecordingLayout, draw_sidebar, messages, operators, sidebar_texts, texts

from mvc_cage_addon import api
from mvc_cage_addon.blender import bind_job, cage_pose, state
from mvc_cage_addon.blender import sidebar_text as st

from cages import icosphere

# The calibration rows as the window draws them (scripts/_sidebar_calibration.py).
sys.path.append(str(Path(__file__).resolve().parents[2] / "scripts"))
from _sidebar_calibration import calibration_layout, draw_calibration_row  # noqa: E402

CALIBRATION = json.loads((Path(__file__).resolve().parents[1] / "data" / "sidebar_calibration.json")
                         .read_text())


# -- the measure ----------------------------------------------------------------------------------

def test_blf_measures_in_background_as_in_the_window(addon):
    """Every calibration text has, in background bpy, the width blf gave in the window."""
    checked = 0
    for context in CALIBRATION["contexts"].values():
        for text, window_width in context["texts"]:
            assert st.text_width(text) == window_width, text
            checked += 1
    assert checked > 300
    assert st.text_width("Cache Jacobians") == 90 and st.text_width("") == 0


def calibration_budget(context: str) -> int:
    """The budget the width model gives a text drawn as in the calibration window."""
    width = st.panel_width(CALIBRATION["sidebar_width"])
    if context == "header":
        return width - st.HEADER_MARGINS
    if context == "subpanel_header":
        return width - st.SUBPANEL_HEADER_MARGINS
    root = RecordingLayout()
    draw_calibration_row(calibration_layout(root, context), context, "x")
    return next(text.budget for text in texts(root, width) if text.text == "x")


@pytest.mark.parametrize("context", sorted(CALIBRATION["contexts"]))
def test_the_width_model_gives_what_the_window_drew(addon, context):
    """The model never passes a text the window cut, and is at most 2 pixels stricter than
    the window (the calibration's rows are 3 to 4 pixels apart)."""
    measured = CALIBRATION["contexts"][context]
    budget = calibration_budget(context)
    assert measured["widest_whole"] - 2 <= budget < measured["narrowest_cut"], measured


def test_the_labels_seen_cut_in_the_window_are_too_wide_for_the_model(addon):
    """Labels of the earlier panels that the issue saw cut in a Blender 4.3.2 window at the
    factory width, each a label alone on its line: the model must call them too wide (the
    first is one pixel over)."""
    for text in ("No shape keys: fit from a script (api.fit_cage)",
                 "Cache: 2012 x 8 x 3 float32 would take 0.2 MiB at the next bind",
                 "(Hessians not cached: 0.6 MiB; mvc_hessian on request)"):
        layout = RecordingLayout()
        layout.label(text=text)
        (found,) = texts(layout, st.panel_width())
        assert not found.fits, text


def test_wrapped_messages_fit_and_keep_every_word(addon):
    text = ("the cage is open (4 boundary edges): its weights miss the mesh by up to 0.373 "
            "units (20.1% of its size); a_very_long_identifier_without_any_space_in_it_at_all")
    lines = st.wrap(text, 150)
    assert len(lines) > 3 and all(st.text_width(line) <= 150 for line in lines)
    assert "".join(lines).replace(" ", "") == text.replace(" ", "")


# -- the panels in each state ---------------------------------------------------------------------

def ball(name="Suzanne", radius=0.6, location=(0.0, 0.0, 0.0)):
    vertices, faces = icosphere(2)
    obj = mesh_object(name, radius * vertices, faces)
    obj.location = location
    return obj


def bound_ball(name="Suzanne"):
    target, cage = ball(name), box_cage()
    target.mvc_cage.cage = cage
    api.bind(target, cage)
    bpy.context.view_layer.update()
    return target, cage


def assert_all_fit(obj):
    found = sidebar_texts(obj)
    too_wide = [(t.text, t.width, t.budget, t.where) for t in found if not t.fits]
    assert not too_wide, too_wide
    return found


def panel_names(obj):
    return [panel.cls.bl_label for panel in draw_sidebar(obj)]


def all_messages(obj):
    return [text for panel in draw_sidebar(obj) for text in messages(panel.layout)]


def all_operators(obj):
    return [text for panel in draw_sidebar(obj) for text in operators(panel.layout)]


def test_an_unbound_mesh_with_a_closed_cage(scene):
    target, cage = ball(), box_cage()
    target.mvc_cage.cage = cage
    target.mvc_cage.cache_jacobians = True
    assert_all_fit(target)
    assert panel_names(target) == ["MVC Cage", "Cage Check", "Generate Cage"]
    assert {"Closed", "Consistent normals",
            f"Jacobians: {162 * 8 * 12 / 2**20:.1f} MiB at the next bind"} <= set(
        all_messages(target))
    assert all_operators(target) == ["Bind", "Generate Cage"]


def test_a_cage_with_every_defect_and_a_refused_bind(scene):
    vertices = np.vstack([box_vertices(), [[0.0, 0.0, 1.0]]])
    quads = [list(face) for face in BOX_QUADS[:4]] + [[2, 6, 4, 0][::-1], [1, 5, 8, 8]]
    target, cage = ball(), mesh_object("Broken Cage With A Long Name", vertices, quads)
    target.mvc_cage.cage = cage
    with bpy.context.temp_override(object=target, active_object=target):
        with pytest.raises(RuntimeError):  # the operator's ERROR report
            bpy.ops.mvc_cage.bind()
    assert_all_fit(target)
    shown = all_messages(target)
    failed = [text for text in shown if text.startswith("Bind failed: ")]
    assert len(failed) == 1 and "zero area" in failed[0], shown
    assert any(text.startswith("Open: ") for text in shown)
    # A bind that works takes the failure away: here to an open cage, allowed, whose warning
    # is long.
    target.mvc_cage.cage = box_cage("Open Cage", quads=BOX_QUADS[:5])
    target.mvc_cage.allow_open = True
    with bpy.context.temp_override(object=target, active_object=target):
        bpy.ops.mvc_cage.bind()
    shown = all_messages(target)
    assert not any(text.startswith("Bind failed") for text in shown)
    assert any(text.startswith("the cage is open") for text in shown), shown
    assert_all_fit(target)


def test_the_cage_check_of_a_half_cage_with_a_mirror_is_what_bind_uses(scene):
    half = np.array([[x, y, z] for x in (0, 1) for y in (-1, 1) for z in (-1, 1)], float)
    quads = [(1, 5, 7, 3), (0, 2, 6, 4), (0, 4, 5, 1), (2, 3, 7, 6), (4, 6, 7, 5)]
    cage = mesh_object("Cage", half, quads)
    cage.modifiers.new("Mirror", "MIRROR").use_clip = True
    target = ball(radius=0.4)
    target.mvc_cage.cage = cage
    assert_all_fit(target)
    shown = all_messages(target)
    assert ("Checked as its own mesh: 'Mirror' changes its topology (apply it to bind what you "
            "see)") in shown, shown
    assert "Open: 4 boundary edges" in shown and "Closed" not in shown  # what Bind refuses


def test_a_bound_mesh_and_its_binding_details(scene):
    target, _cage = bound_ball()
    found = assert_all_fit(target)
    assert panel_names(target) == ["MVC Cage", "Binding", "MVC Fit and Distortion",
                                  "Generate Cage"]
    assert {"Viewport", "Render", "Strength", "Vertex Group", "Rebind", "Unbind"} <= {
        text.text for text in found}
    assert "Target" in all_messages(target) and "162 vertices" in all_messages(target)


@pytest.mark.parametrize("how", ["cage deleted", "cage edited"])
def test_frozen_bindings_say_why_in_lines_that_fit(scene, how):
    target, cage = bound_ball()
    if how == "cage deleted":
        bpy.data.objects.remove(cage)
    else:
        cage.data.vertices.add(1)
        cage.data.update()
    bpy.context.view_layer.update()
    assert_all_fit(target)
    word = "was deleted" if how == "cage deleted" else "rebind"
    assert any(word in text for text in all_messages(target)), all_messages(target)


def test_the_subdivision_trap_is_shown_before_and_after_the_bind(scene):
    """A Subdivision (levels 1 and 2) that Bind cannot go above: a Displace after it."""
    target, cage = ball(), box_cage()
    subdivision = target.modifiers.new("Subdivision", "SUBSURF")
    subdivision.levels, subdivision.render_levels = 1, 2
    target.modifiers.new("Displace", "DISPLACE")
    target.mvc_cage.cage = cage
    fix = ("move 'Subdivision' below MVC Cage, or give it the same level in both")
    for _ in ("before", "after"):
        assert_all_fit(target)
        assert any(text.endswith(fix) for text in all_messages(target)), all_messages(target)
        api.bind(target, cage)
    # A Subdivision at the end: Bind goes above it, nothing to warn about.
    target.modifiers.remove(target.modifiers["Displace"])
    api.unbind(target)
    assert not any(fix in text for text in all_messages(target))
    api.bind(target, cage)
    assert [m.type for m in target.modifiers] == ["NODES", "SUBSURF"]
    assert not any(fix in text for text in all_messages(target))


def test_a_cage_says_whose_cage_it_is_and_offers_no_bind_for_itself(scene):
    target, cage = bound_ball()
    assert_all_fit(cage)
    assert "Cage of: Suzanne" in all_messages(cage)
    assert "Select Targets" in all_operators(cage)
    assert not {"Bind", "Rebind", "Unbind"} & set(all_operators(cage))
    assert panel_names(cage) == ["MVC Cage", "MVC Rigidify", "Solver", "Generate Cage"]
    with bpy.context.temp_override(active_object=cage, object=cage):
        assert bpy.ops.mvc_cage.select_targets() == {"FINISHED"}
    assert bpy.context.view_layer.objects.active == target and target.select_get()
    assert not cage.select_get()


def test_a_cage_of_two_targets_lists_both(scene):
    target, cage = bound_ball()
    other = ball("Suzanne Small With A Rather Long Name", radius=0.3)
    api.bind(other, cage)
    assert_all_fit(cage)
    shown = all_messages(cage)
    assert "Cage of 2 meshes:" in shown and "Suzanne" in shown
    assert "Suzanne Small With A Rather Long Name" in " ".join(shown)


def test_a_cage_that_is_bound_itself_keeps_its_target_controls(scene):
    target, cage = bound_ball()
    outer = box_cage("Outer", size=4.0)
    api.bind(cage, outer)
    assert_all_fit(cage)
    assert "Cage of: Suzanne" in all_messages(cage)
    assert {"Select Targets", "Rebind", "Unbind"} <= set(all_operators(cage))


@pytest.mark.parametrize("bound", [True, False])
def test_stacked_cages_in_lines_that_fit(scene, bound):
    target, big = bound_ball()
    small = box_cage("Small", 1.5)
    with bpy.context.temp_override(object=target, active_object=target):
        assert bpy.ops.mvc_cage.add_cage() == {"FINISHED"}
    added = target.modifiers.active
    if bound:
        from mvc_cage_addon.blender import nodes

        nodes.set_objects(added, small, None)  # what the modifier panel's Cage field does
        with bpy.context.temp_override(object=target, active_object=target):
            assert bpy.ops.mvc_cage.bind() == {"FINISHED"}
    assert_all_fit(target)
    shown = all_messages(target)
    assert f"{added.name}: {'Small' if bound else 'not bound'} (active)" in shown, shown
    assert panel_names(target) == ["MVC Cage", "MVC Fit and Distortion",  # its own details
                                  "Generate Cage"]
    target.modifiers.active = target.modifiers[0]
    assert_all_fit(target)
    assert "Add Cage" in all_operators(target)


def rigged():
    target, cage = bound_ball()
    group = cage.vertex_groups.new(name=cage_pose.PIN_GROUP)
    group.add([0, 1, 2, 3], 1.0, "REPLACE")
    api.add_handle(cage, (0.1, 0.2, 0.3))
    handle = api.add_handle(cage, (-0.2, 0.1, 0.0))
    handle.location.z += 0.3
    handle.mvc_handle.use_frame = True
    cage.mvc_rigidify.rigidity = 1.0
    api.rigidify(cage)
    with bpy.context.temp_override(active_object=cage, object=cage):
        bpy.ops.mvc_cage.rigidify()
    return target, cage, handle


def test_a_solved_cage_and_a_selected_handle(scene):
    _target, cage, handle = rigged()
    assert cage.mvc_rigidify.message
    found = assert_all_fit(cage)
    assert {"Handles: 2", "Pins", "4 vertices"} <= set(all_messages(cage))
    assert any(text.startswith("Energy ") for text in all_messages(cage))
    assert {"Solve", "Live", "Add Handle", "Smoothness", "Rigidity"} <= {t.text for t in found}
    found = assert_all_fit(handle)
    assert panel_names(handle) == ["MVC Rigidify", "Solver", "Active Handle"]
    assert {"Position", "Rotation/Scale", "Weight"} <= {text.text for text in found}
    assert f"Cage: {cage.name}" in all_messages(handle)


def test_fit_and_distortion_with_shape_keys_and_a_stale_hessian(scene):
    target, cage = bound_ball()
    target.shape_key_add(name="Basis")
    target.shape_key_add(name="Smile")
    target.mvc_cage.cache_jacobians = True
    api.bind(target, cage)
    target.mvc_cage.distortion_maps = True
    target.mvc_cage.distortion_color = "STRETCH"
    target.mvc_cage.fit_source = cage
    cage.location.x = 0.1
    bpy.context.view_layer.update()
    found = assert_all_fit(target)
    assert {"Distortion Maps", "Keep Updated", "Colour Map", "Sequence", "Stretch",
            "Fit to Smile", "Fit Frames 1-250"} <= {text.text for text in found}
    assert any("mvc_hessian" in text for text in all_messages(target)), all_messages(target)


def test_the_panel_during_a_bind_shows_its_progress(scene, monkeypatch):
    """The panel drawn from inside the bind's steps (the redraws of a modal bind)."""
    target, cage = ball(), box_cage()
    target.mvc_cage.cage = cage
    seen = []
    step = bind_job.BindJob.step

    def step_and_draw(job, *args, **kwargs):
        finished = step(job, *args, **kwargs)
        seen.append(([t for t in sidebar_texts(target) if not t.fits], all_messages(target),
                     [running.percent for running in state.jobs.values()]))
        return finished

    monkeypatch.setattr(bind_job.BindJob, "step", step_and_draw)
    monkeypatch.setattr(bind_job, "STEP_BYTES", 8 * 8 * 64)  # 64 points a step: three steps
    with bpy.context.temp_override(object=target, active_object=target):
        assert bpy.ops.mvc_cage.bind() == {"FINISHED"}
    assert seen
    assert len(seen) >= 3
    for too_wide, shown, (percent,) in seen:
        assert not too_wide
        assert f"Bind: {percent}% (Esc cancels)" in shown
    assert state.jobs == {}
    assert not any("Esc cancels" in text for text in all_messages(target))


def test_the_sidebar_wraps_to_its_width(scene):
    """Wider or narrower sidebars: messages wrap to the width they get."""
    target, cage = bound_ball()
    bpy.data.objects.remove(cage)
    bpy.context.view_layer.update()
    for width in (260, 400):
        layout = RecordingLayout()
        region = type("Region", (), {"type": "UI", "width": width})()
        context = type("Context", (), {"region": region, "preferences": bpy.context.preferences,
                                       "active_object": target, "scene": bpy.context.scene})()
        st.draw_message(layout, context, "a message " * 30, icon="ERROR")
        found = texts(layout, st.panel_width(width))
        assert len(found) > 2 and all(text.fits for text in found)
        assert max(text.width for text in found) > st.panel_width(width) - 80
