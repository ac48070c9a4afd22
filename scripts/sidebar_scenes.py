# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The scenes of the sidebar pictures, built inside a Blender window (capture_sidebar.py runs it).

    blender --factory-startup --python scripts/sidebar_scenes.py -- --scene NAME
        --exchange DIR [--addon-parent DIR]

A timer builds the scene once the window exists, shows the 3D view's sidebar and writes
DIR/state.json on every tick: the sidebar's rectangle on the screen (x, y from the top left,
width, height in pixels), its active tab, and "ready" once the scene shows what it is meant to.
The capture script switches the tab (Ctrl+Wheel over the sidebar's tabs:
Region.active_panel_category is read-only), takes the picture, writes DIR/recolour (the viewport's
background changes: what changed in a second picture is not the panels), then DIR/quit.
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

import bpy

TAB = "MVC Cage"


def parse() -> argparse.Namespace:
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    parser = argparse.ArgumentParser(prog="sidebar_scenes.py")
    parser.add_argument("--scene", required=True)
    parser.add_argument("--exchange", type=Path, required=True)
    parser.add_argument("--addon-parent", type=Path, default=None,
                        help="the folder holding mvc_cage_addon/ (default: the checkout)")
    return parser.parse_args(argv)


ARGS = parse()
sys.path.insert(0, str(ARGS.addon_parent or Path(__file__).resolve().parents[1]))

sys.path.append(str(Path(__file__).resolve().parent))  # _sidebar_calibration.py beside it

from _sidebar_calibration import CALIBRATION, calibration_rows, draw_calibration  # noqa: E402

import mvc_cage_addon  # noqa: E402
from mvc_cage_addon import api  # noqa: E402

# -- scene pieces ---------------------------------------------------------------------------------


def clear_scene() -> None:
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)


def suzanne(name: str = "Suzanne", location=(0.0, 0.0, 0.0), subdivisions: int = 0):
    bpy.ops.mesh.primitive_monkey_add(location=location)
    obj = bpy.context.active_object
    obj.name = obj.data.name = name
    if subdivisions:
        modifier = obj.modifiers.new("Subdivision", "SUBSURF")
        modifier.levels = modifier.render_levels = subdivisions
        with bpy.context.temp_override(object=obj, active_object=obj):
            bpy.ops.object.modifier_apply(modifier=modifier.name)
    bpy.ops.object.shade_smooth()
    return obj


def box_cage(name: str = "Cage", location=(0.0, 0.0, 0.0), size=(3.0, 2.4, 2.2), cuts: int = 1):
    """A subdivided box around Suzanne, drawn as wires."""
    bpy.ops.mesh.primitive_cube_add(location=location)
    cage = bpy.context.active_object
    cage.name = cage.data.name = name
    cage.scale = [s / 2 for s in size]
    with bpy.context.temp_override(object=cage, active_object=cage, selected_objects=[cage],
                                   selected_editable_objects=[cage]):
        bpy.ops.object.transform_apply(location=False, rotation=False, scale=True)
    if cuts:
        bpy.ops.object.mode_set(mode="EDIT")
        bpy.ops.mesh.select_all(action="SELECT")
        bpy.ops.mesh.subdivide(number_cuts=cuts)
        bpy.ops.object.mode_set(mode="OBJECT")
    cage.display_type = "WIRE"
    return cage


def activate(obj) -> None:
    for other in bpy.context.view_layer.objects:
        other.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


def bound_pair(name: str = "Suzanne"):
    target = suzanne(name)
    cage = box_cage()
    target.mvc_cage.cage = cage
    api.bind(target, cage)
    return target, cage


def pose_cage(cage) -> None:
    """Lift the cage's top ring of vertices and twist it a little (a visible pose)."""
    for vertex in cage.data.vertices:
        if vertex.co.z > 0.5:
            x, y = vertex.co.x, vertex.co.y
            angle = 0.3
            vertex.co.x = x * math.cos(angle) - y * math.sin(angle)
            vertex.co.y = x * math.sin(angle) + y * math.cos(angle)
            vertex.co.z += 0.4
    cage.data.update()


def pin_bottom(cage):
    group = cage.vertex_groups.new(name="mvc_pin")
    group.add([v.index for v in cage.data.vertices if v.co.z < -0.5], 1.0, "REPLACE")
    return group


# -- scenes ---------------------------------------------------------------------------------------
# Each returns the object to make active, and optionally a function run once the sidebar shows
# the tab, returning True once the scene is ready for its picture.


def scene_bound():
    target, cage = bound_pair()
    pose_cage(cage)
    return target, None


def scene_cage():
    target, cage = bound_pair()
    pin_bottom(cage)
    api.add_handle(cage, (0.0, -0.2, 0.8))
    handle = api.add_handle(cage, (0.9, 0.0, 0.2))
    handle.location.z += 0.5
    handle.mvc_handle.use_frame = True
    api.rigidify(cage)
    return cage, None


def scene_handle():
    target, cage = bound_pair()
    pin_bottom(cage)
    handle = api.add_handle(cage, (0.0, -0.2, 0.8))
    return handle, None


def scene_two_targets():
    target, cage = bound_pair()
    target.location.x = -0.6
    other = suzanne("Suzanne Small", location=(0.6, 0.0, 0.0))
    other.scale = (0.4, 0.4, 0.4)
    other.mvc_cage.cage = cage
    api.bind(other, cage)
    return cage, None


def scene_error():
    """A bound target whose cage was then edited (a face extruded): frozen, rebind."""
    target, cage = bound_pair()
    bpy.context.view_layer.update()
    activate(cage)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="DESELECT")
    bpy.ops.object.mode_set(mode="OBJECT")
    cage.data.polygons[0].select = True
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.extrude_region_move(TRANSFORM_OT_translate={"value": (0.0, 0.0, 0.3)})
    bpy.ops.object.mode_set(mode="OBJECT")
    return target, None


def scene_open_cage():
    """A cage with a hole, before binding: the panel's cage checks."""
    target = suzanne()
    cage = box_cage()
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="DESELECT")
    bpy.ops.object.mode_set(mode="OBJECT")
    cage.data.polygons[0].select = True
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.delete(type="FACE")
    bpy.ops.object.mode_set(mode="OBJECT")
    target.mvc_cage.cage = cage
    return target, None


def press_bind(target) -> None:
    """Bind pressed on target in the first window's 3D view, as a click on the button does
    (INVOKE_DEFAULT: the modal bind)."""
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
    region = next(r for r in area.regions if r.type == "WINDOW")
    with bpy.context.temp_override(window=window, area=area, region=region,
                                   active_object=target, object=target):
        bpy.ops.mvc_cage.bind("INVOKE_DEFAULT")


def scene_bind_error():
    """Bind pressed with a cage that has a hole: refused, and the panel says why."""
    target, step = scene_open_cage()
    tried = {}

    def press():
        if not tried:
            try:
                press_bind(target)
            except RuntimeError:  # the refusal, as a script sees it: the panel is the point
                pass
            tried["done"] = True
        return True

    return target, press


def scene_subdivision():
    """MVC Cage placed by hand below a Subdivision with viewport level 1, render level 2 (Bind
    itself goes above a Subdivision that ends the stack)."""
    from mvc_cage_addon.blender import nodes

    target = suzanne()
    modifier = target.modifiers.new("Subdivision", "SUBSURF")
    modifier.levels, modifier.render_levels = 1, 2
    cage = box_cage()
    target.mvc_cage.cage = cage
    nodes.add_modifier(target)
    api.bind(target, cage)
    return target, None


def scene_fit():
    target, cage = bound_pair()
    target.shape_key_add(name="Basis")
    key = target.shape_key_add(name="Smile")
    for index, point in enumerate(key.data):
        point.co.z += 0.1 * max(0.0, target.data.vertices[index].co.x)
    target.mvc_cage.distortion_maps = True
    target.mvc_cage.distortion_color = "STRETCH"
    target.mvc_cage.fit_source = cage
    pose_cage(cage)
    return target, None


def scene_progress():
    """A bind of a big mesh, pictured while it runs."""
    target = suzanne(subdivisions=3)
    cage = box_cage(cuts=3)
    target.mvc_cage.cage = cage
    started = {}

    def step():
        if not started:
            press_bind(target)
            started["time"] = time.monotonic()
            return False
        from mvc_cage_addon.blender import state

        # A quarter done (and the panel redrawn since), or give up waiting after a minute.
        running = state.jobs.get(target.session_uid)
        if running is not None and running.percent >= 25:
            started.setdefault("quarter", time.monotonic())
        return (time.monotonic() - started.get("quarter", time.monotonic()) > 0.5
                or time.monotonic() - started["time"] > 60)

    return target, step



def calibration_scene(context: str):
    def build():
        rows = calibration_rows(context)
        RUN.extra["rows"] = rows
        space = {"bl_space_type": "VIEW_3D", "bl_region_type": "UI", "bl_category": TAB}
        if context == "header":  # one closed panel per row: only its header shows
            for number, (text, _width) in enumerate(rows):
                bpy.utils.register_class(type(f"MVC_CAGE_PT_calibration_{number}",
                                              (bpy.types.Panel,),
                                              {**space, "bl_label": text, "bl_order": number,
                                               "bl_options": {"DEFAULT_CLOSED"},
                                               "draw": lambda self, _context: None}))
            return None, None
        parent = type("MVC_CAGE_PT_calibration", (bpy.types.Panel,), {
            **space, "bl_label": "Calibration", "bl_order": -1,
            "draw": lambda self, _context: (None if context.startswith("subpanel")
                                            else draw_calibration(self.layout, context, rows))})
        bpy.utils.register_class(parent)
        if context == "subpanel_label":
            bpy.utils.register_class(type("MVC_CAGE_PT_calibration_sub", (bpy.types.Panel,), {
                **space, "bl_label": "Sub", "bl_parent_id": "MVC_CAGE_PT_calibration",
                "draw": lambda self, _context: draw_calibration(self.layout, "label", rows)}))
        elif context == "subpanel_header":
            for number, (text, _width) in enumerate(rows):
                bpy.utils.register_class(type(f"MVC_CAGE_PT_calibration_{number}",
                                              (bpy.types.Panel,),
                                              {**space, "bl_label": text, "bl_order": number,
                                               "bl_parent_id": "MVC_CAGE_PT_calibration",
                                               "bl_options": {"DEFAULT_CLOSED"},
                                               "draw": lambda self, _context: None}))
        return None, None

    return build


SCENES = {name[len("scene_"):]: function for name, function in globals().items()
          if name.startswith("scene_")}
SCENES.update({f"calibrate_{context}": calibration_scene(context) for context in CALIBRATION})


# -- the window -----------------------------------------------------------------------------------


def sidebar():
    """The first 3D view's area and its sidebar region (shown)."""
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
    area.spaces[0].show_region_ui = True
    region = next(r for r in area.regions if r.type == "UI")
    return window, area, region


def recolour_viewport(window) -> None:
    """Another viewport background: the capture script tells the sidebar's panels from the
    viewport seen through the sidebar (region overlap) by what changed between two pictures."""
    gradients = bpy.context.preferences.themes[0].view_3d.space.gradients
    gradients.high_gradient = [1.0 - c for c in gradients.high_gradient]
    for area in window.screen.areas:
        area.tag_redraw()


class Run:
    def __init__(self):
        self.built = False
        self.step = None
        self.ready = False
        self.error = ""
        self.extra = {}
        self.recoloured = False

    def build(self):
        prefs = bpy.context.preferences
        prefs.view.show_splash = False
        prefs.view.show_tooltips = False  # the pointer passes over the sidebar
        mvc_cage_addon.register()
        clear_scene()
        active, self.step = SCENES[ARGS.scene]()
        if active is not None:
            activate(active)
        bpy.context.view_layer.update()
        self.built = True

    def tick(self):
        if (ARGS.exchange / "quit").exists():
            bpy.ops.wm.quit_blender()
            return None
        try:
            if not self.built:
                self.build()
            window, area, region = sidebar()
            on_tab = region.active_panel_category == TAB
            if on_tab and not self.ready:
                self.ready = self.step is None or self.step()
            if (ARGS.exchange / "recolour").exists() and not self.recoloured:
                recolour_viewport(window)
                self.recoloured = True
        except Exception as error:  # said in the state file: the capture script stops
            import traceback

            traceback.print_exc()
            self.error = f"{type(error).__name__}: {error}"
            self.ready = False
            on_tab = False
            window, area, region = sidebar()
        state = {
            "scene": ARGS.scene, "built": self.built, "ready": self.ready, "error": self.error,
            "category": region.active_panel_category,
            "window": [window.width, window.height],
            # Screen pixels from the top left (the window sits at 0, 0 without a window manager).
            "sidebar": [region.x, window.height - region.y - region.height, region.width,
                        region.height],
            "area": [area.x, window.height - area.y - area.height, area.width, area.height],
            "blender": bpy.app.version_string,
            "time": time.time(),
            "recoloured": self.recoloured,
            **self.extra,
        }
        path = ARGS.exchange / "state.json"
        path.with_suffix(".tmp").write_text(json.dumps(state))
        path.with_suffix(".tmp").replace(path)
        return 0.2


RUN = Run()
bpy.app.timers.register(RUN.tick, first_interval=0.5)
