# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Demo: bind a subdivided Suzanne to a generated cage, pose the cage, render before/after.

    bash scripts/dev.sh demo                       (sets up .venv, then runs this)
    python scripts/demo.py [--output-dir DIR] [--frames N]
    blender -b --python scripts/demo.py -- [--output-dir DIR]

Writes DIR/demo.blend (bound and animated: reopen it and scrub the timeline), DIR/rest.png,
DIR/posed.png and DIR/before_after.png, and prints their paths.
"""

import argparse
import sys
import time
from pathlib import Path

import bpy
import numpy as np

import bmesh  # isort: skip  (with the bpy module, bmesh needs bpy imported first)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

import _blend_files  # noqa: E402
from _arguments import Parser, at_least, writable_folder  # noqa: E402

import mvc_cage_addon  # noqa: E402
from mvc_cage_addon import api  # noqa: E402


def ensure_registered() -> None:
    if not hasattr(bpy.types.Object, "mvc_cage"):
        mvc_cage_addon.register()


def build_scene():
    bpy.ops.wm.read_homefile(app_template="")
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    bpy.ops.mesh.primitive_monkey_add(location=(0, 0, 0))
    suzanne = bpy.context.active_object
    suzanne.name = "Suzanne"
    subdivide = suzanne.modifiers.new("Subdivision", "SUBSURF")
    subdivide.levels = 2
    with bpy.context.temp_override(object=suzanne, active_object=suzanne):
        bpy.ops.object.modifier_apply(modifier=subdivide.name)
    bpy.ops.object.shade_smooth()

    # A 4x4x4 lattice-like box cage around Suzanne, 8% larger than her bounds.
    corners = np.array(suzanne.bound_box)
    centre, half = corners.mean(axis=0), 0.54 * np.ptp(corners, axis=0)
    mesh = bpy.data.meshes.new("Cage")
    box = bmesh.new()
    bmesh.ops.create_cube(box, size=2.0)
    bmesh.ops.subdivide_edges(box, edges=box.edges[:], cuts=2, use_grid_fill=True)
    for vertex in box.verts:
        vertex.co = [centre[k] + half[k] * vertex.co[k] for k in range(3)]
    box.to_mesh(mesh)
    box.free()
    cage = bpy.data.objects.new("Cage", mesh)
    bpy.context.scene.collection.objects.link(cage)
    cage.display_type = "WIRE"
    cage.hide_render = True
    # For the pictures: a twin sharing the cage's mesh (and so its shape keys) drawn as wires.
    # The modifier goes on the twin: the bound cage is read evaluated, with its own modifiers.
    wires = bpy.data.objects.new("Cage wires", mesh)
    bpy.context.scene.collection.objects.link(wires)
    wireframe = wires.modifiers.new("Wireframe", "WIREFRAME")
    wireframe.thickness = 0.015
    wires.hide_select = True
    return suzanne, cage, centre, half


def pose_cage(cage, centre, half, frames: int) -> None:
    """A shape key that leans the top to the right, lifts and widens it, and narrows the chin."""
    cage.shape_key_add(name="Basis")
    pose = cage.shape_key_add(name="Pose")
    for point in pose.data:
        x, y, z = (np.array(point.co) - centre) / half
        if z > 0.3:  # top: wider and higher
            point.co.x += 0.35 * half[0] * x
            point.co.z += 0.35 * half[2] * z
        if z < -0.3:  # chin: narrower
            point.co.x -= 0.35 * half[0] * x
        point.co.x += 0.45 * half[0] * z  # a lean to the right
    pose.value = 0.0
    pose.keyframe_insert("value", frame=1)
    pose.value = 1.0
    pose.keyframe_insert("value", frame=frames)
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, frames


def setup_render(resolution=(480, 360)):
    scene = bpy.context.scene
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    camera.location = (0.4, -9.0, 0.6)
    camera.rotation_euler = (np.radians(86), 0.0, 0.0)
    scene.camera = camera
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "STUDIO"
    scene.display.shading.color_type = "OBJECT"
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False


def render(path: Path) -> np.ndarray:
    scene = bpy.context.scene
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(path))
    width, height = image.size
    pixels = np.array(image.pixels[:], dtype=np.float32).reshape(height, width, 4)
    bpy.data.images.remove(image)
    return pixels


def save_png(pixels: np.ndarray, path: Path) -> None:
    height, width = pixels.shape[:2]
    image = bpy.data.images.new("before_after", width, height, alpha=True)
    image.pixels.foreach_set(pixels.ravel())
    image.filepath_raw = str(path)
    image.file_format = "PNG"
    image.save()
    bpy.data.images.remove(image)


def parser() -> argparse.ArgumentParser:
    parser = Parser(__file__, description="MVC Cage Deform demo")
    parser.add_argument("--output-dir", type=Path, default=ROOT / "build" / "demo",
                        help="folder for demo.blend and the pictures, created when missing "
                             "(default: build/demo)")
    parser.add_argument("--frames", type=at_least(2), default=24,
                        help="length of the posing animation in frames, from rest at frame 1 "
                             "to the pose at the last (at least 2; default 24)")
    return parser


def main(argv: list[str]) -> None:
    command_line = parser()
    args = command_line.parse_args(argv)
    output = writable_folder(command_line, "--output-dir", args.output_dir)
    ensure_registered()

    suzanne, cage, centre, half = build_scene()
    start = time.perf_counter()
    info = api.bind(suzanne, cage)
    print(f"bound {info['target_vertices']} vertices to a {info['cage_vertices']}-vertex cage "
          f"({info['cage_triangles']} triangles) in {time.perf_counter() - start:.2f} s; "
          f"linear-precision residual {info['residual']:.1e}")
    pose_cage(cage, centre, half, args.frames)
    suzanne.color = (0.9, 0.55, 0.3, 1.0)
    bpy.data.objects["Cage wires"].color = (0.1, 0.3, 0.9, 1.0)
    setup_render()

    scene = bpy.context.scene
    scene.frame_set(1)
    rest = render(output / "rest.png")
    for frame in range(1, args.frames + 1):  # every frame evaluates, as in playback
        scene.frame_set(frame)
    posed = render(output / "posed.png")
    save_png(np.concatenate([rest, posed], axis=1), output / "before_after.png")
    bpy.ops.wm.save_as_mainfile(filepath=str(output / "demo.blend"))
    for name in ("demo.blend", "rest.png", "posed.png", "before_after.png"):
        print(f"wrote {output / name}")


if __name__ == "__main__":
    _blend_files.run(main, __file__)
