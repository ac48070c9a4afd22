# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Render the README's pictures headless (Workbench) from the Ju 2005 models.

    python scripts/render_readme_pictures.py [--output-dir docs/images] [--data DIR]
        [--size W H] [--only NAME...]
    blender -b --python scripts/render_readme_pictures.py -- [...]

Pictures (NAME.png):
  horse, armadillo  the model at rest in its cage, then deformed through the add-on's binding by
                    the paper's deformed cages
  distortion        the deformed armadillo coloured by the add-on's distortion map "mvc_stretch"
                    (api.distortion_maps: the ratio of the largest to the smallest singular value
                    of the map's Jacobian, from the exact MVC gradients): 1 where the cage's
                    motion is locally a rotation and a scale
  generated         the armadillo and the horse in the cages Generate Cage makes for them at the
                    hand-made cages' vertex counts (110 and 51), default margin
  rigidify          the armadillo with its cage's feet pinned (dark) and hands raised (red): the
                    hands' vertices moved alone, then the rest of the cage rigidified (rendered
                    when mvc_cage_addon.core.rigidify exists)

The models come from tests/cages.py's DATA folder (or --data).
"""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _arguments  # noqa: E402
import _blend_files  # noqa: E402

sys.path.insert(0, str(_blend_files.ROOT))
sys.path.insert(0, str(_blend_files.ROOT / "tests"))

from cages import DATA, icosphere, read_obj  # noqa: E402

# Per model: its files, the poses shown, and a rotation taking its up axis to Blender's +Z and
# the side the camera looks at to -Y.
MODELS = {
    "horse": {"mesh": "horse/horse.obj", "cage": "horse/bounding_meshb.obj",
              "poses": ["horse/deformed_bounding_mesh1b.obj",
                        "horse/deformed_bounding_mesh3b.obj"],
              # its length along Y, up Z: seen from its side
              "rotation": np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])},
    "armadillo": {"mesh": "armadillo/armadilloman.obj", "cage": "armadillo/bounding_mesh.obj",
                  "poses": ["armadillo/deformed_fixed_1.obj",
                            "armadillo/deformed_bounding_mesh4.obj"],
                  # up Y, facing -Z: seen from the front
                  "rotation": np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])},
}
MESH_COLOUR = (0.85, 0.55, 0.32, 1.0)
CAGE_COLOUR = (0.05, 0.25, 0.95, 1.0)
LABEL_COLOUR = (0.08, 0.08, 0.08, 1.0)
PIN_COLOUR = (0.15, 0.15, 0.15, 1.0)
HANDLE_COLOUR = (0.9, 0.1, 0.1, 1.0)
BACKGROUND = (1.0, 1.0, 1.0)
GAP = 0.25  # between the models, as a fraction of a model's width


def parser() -> _arguments.Parser:
    p = _arguments.Parser(__file__, description="Render the README's pictures headless.")
    p.add_argument("--output-dir", type=Path, default=_blend_files.ROOT / "docs" / "images",
                   help="folder the PNGs are written to (default: docs/images)")
    p.add_argument("--data", type=Path, default=DATA, help=f"the Ju 2005 models (default {DATA})")
    p.add_argument("--size", type=int, nargs=2, default=(800, 450), metavar=("W", "H"),
                   help="width, and the largest height (each picture is as high as it needs)")
    p.add_argument("--only", nargs="+", metavar="NAME",
                   choices=["horse", "armadillo", "distortion", "rigidify", "generated"],
                   help="render only these pictures (default: all five)")
    return p


# -- scene ---------------------------------------------------------------------------------------

def reset() -> None:
    import bpy

    bpy.ops.wm.read_homefile(app_template="")
    for collection in (bpy.data.objects, bpy.data.meshes, bpy.data.curves, bpy.data.cameras):
        for item in list(collection):
            collection.remove(item)


def mesh_object(name, vertices, triangles, colour):
    import bpy

    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(vertices, float).tolist(), [], np.asarray(triangles).tolist())
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.color = colour
    return obj


def smooth(obj) -> None:
    obj.data.polygons.foreach_set("use_smooth", np.ones(len(obj.data.polygons), bool))
    obj.data.update()


def wires(cage, thickness: float):
    """A twin of the cage sharing its mesh, drawn as wires (the cage itself is not rendered)."""
    import bpy

    twin = bpy.data.objects.new(cage.name + " wires", cage.data)
    bpy.context.scene.collection.objects.link(twin)
    twin.location = cage.location
    modifier = twin.modifiers.new("Wireframe", "WIREFRAME")
    modifier.thickness = thickness
    modifier.use_even_offset = False
    twin.color = CAGE_COLOUR
    cage.hide_render = True
    return twin


def label(text: str, location, size: float):
    """The text as a mesh object, upright, facing the camera (-Y), centred on location."""
    import bpy

    curve = bpy.data.curves.new(text, "FONT")
    curve.body = text
    curve.align_x = "CENTER"
    curve.size = size
    font = bpy.data.objects.new("text", curve)
    bpy.context.scene.collection.objects.link(font)
    bpy.context.view_layer.update()
    mesh = bpy.data.meshes.new_from_object(font.evaluated_get(
        bpy.context.evaluated_depsgraph_get()))
    bpy.data.objects.remove(font)
    bpy.data.curves.remove(curve)
    obj = bpy.data.objects.new("label " + text, mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = location
    obj.rotation_euler = (np.pi / 2, 0.0, 0.0)
    obj.color = LABEL_COLOUR
    return obj


def paint(obj, colours) -> None:
    """Per-vertex colours (n,3), or one (3,), as the mesh's active colour attribute (what
    Workbench shows with colour type VERTEX)."""
    mesh = obj.data
    rgba = np.ones((len(mesh.vertices), 4), np.float32)
    rgba[:, :3] = colours
    attribute = mesh.color_attributes.new("colour", "FLOAT_COLOR", "POINT")
    attribute.data.foreach_set("color", rgba.ravel())
    mesh.color_attributes.active_color = attribute


def set_vertices(obj, vertices) -> None:
    obj.data.vertices.foreach_set("co", np.asarray(vertices, np.float32).ravel())
    obj.data.update()


def frame_camera(bounds_min, bounds_max, size) -> None:
    """An orthographic camera on -Y looking at +Y, fitting the box with a margin; the picture
    is size[0] wide and as high as the box needs, at most size[1]."""
    import bpy

    scene = bpy.context.scene
    extent = bounds_max - bounds_min
    height = min(size[1], int(np.ceil(size[0] * extent[2] / extent[0] / 2)) * 2 + 16)
    size = (size[0], height)
    scene.render.resolution_x, scene.render.resolution_y = size
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    camera.data.type = "ORTHO"
    centre = (bounds_min + bounds_max) / 2
    extent = bounds_max - bounds_min
    aspect = size[0] / size[1]
    camera.data.ortho_scale = 1.06 * max(extent[0], extent[2] * aspect)
    camera.location = (centre[0], bounds_min[1] - 10 * extent.max(), centre[2])
    camera.rotation_euler = (np.pi / 2, 0.0, 0.0)
    camera.data.clip_end = 100 * extent.max()
    scene.camera = camera


def setup_render(size) -> None:
    import bpy

    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    shading = scene.display.shading
    shading.light = "STUDIO"
    shading.color_type = "OBJECT"
    shading.show_cavity = True
    shading.cavity_type = "WORLD"
    shading.show_shadows = False
    world = scene.world or bpy.data.worlds.new("World")
    scene.world = world
    world.color = BACKGROUND  # what Workbench renders behind the models
    scene.view_settings.view_transform = "Standard"
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.compression = 100


def render(path: Path) -> None:
    import bpy

    bpy.context.scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    print(f"wrote {path} ({path.stat().st_size // 1024} KiB)", flush=True)


# -- pictures ------------------------------------------------------------------------------------

def load(data: Path, model: str):
    spec = MODELS[model]
    rotation = spec["rotation"]
    points, faces = read_obj(data / spec["mesh"])
    cage, cage_faces = read_obj(data / spec["cage"])
    poses = [read_obj(data / pose)[0] @ rotation.T for pose in spec["poses"]]
    return points @ rotation.T, faces, cage @ rotation.T, cage_faces, poses


def row_of_models(api, data: Path, model: str, size, columns=None, below: float = 0.0):
    """The model in each of columns, [(label, cage pose or None for the rest pose)] (default:
    rest, then the model's poses), side by side along X, the posed ones bound and deformed by
    the add-on; `below` leaves that much room (a fraction of the height) under the labels.
    Returns [(target, cage object, pose or None, offset)] and the labels and wires drawn."""
    points, faces, cage, cage_faces, poses = load(data, model)
    if columns is None:
        columns = [("rest", None)] + [(f"pose {k + 1}", pose) for k, pose in enumerate(poses)]
    everything = np.vstack([cage] + [pose for _, pose in columns if pose is not None])
    width = np.ptp(everything[:, 0])
    diagonal = float(np.linalg.norm(np.ptp(everything, axis=0)))
    step = width * (1 + GAP)
    low, high = everything.min(axis=0), everything.max(axis=0)
    text = 0.055 * step  # the same size in pixels in any row that the width limits
    bounds, shown, drawn = [], [], []
    for column, (name, pose) in enumerate(columns):
        offset = np.array([column * step, 0.0, 0.0])
        target = mesh_object(f"{model} {column}", points, faces, MESH_COLOUR)
        smooth(target)
        cage_obj = mesh_object(f"{model} cage {column}", cage, cage_faces, CAGE_COLOUR)
        target.location = cage_obj.location = offset
        drawn.append(wires(cage_obj, 0.005 * diagonal))
        if pose is not None:
            api.bind(target, cage_obj)
            set_vertices(cage_obj, pose)
        shown.append((target, cage_obj, pose, offset))
        drawn.append(label(name, offset + [(low[0] + high[0]) / 2, low[1],
                                           low[2] - 1.6 * text], text))
        room = below * (high[2] - low[2])
        bounds += [low + offset - [0, 0, 2.2 * text + room], high + offset]
    import bpy

    bpy.context.view_layer.update()
    bounds = np.array(bounds)
    frame_camera(bounds.min(axis=0), bounds.max(axis=0), size)
    return shown, drawn


def picture_model(api, data, model, output, size) -> None:
    reset()
    setup_render(size)
    row_of_models(api, data, model, size)
    render(output / f"{model}.png")


# A perceptual ramp (dark blue, teal, yellow, red) for the distortion, sampled at 0, 1/3, 2/3, 1.
RAMP = np.array([[0.20, 0.25, 0.60], [0.15, 0.65, 0.60], [0.95, 0.85, 0.25], [0.85, 0.15, 0.10]])


def ramp(t: np.ndarray) -> np.ndarray:
    """(n,) in [0,1] -> (n,3) colours, linear between the RAMP's stops."""
    t = np.clip(t, 0.0, 1.0) * (len(RAMP) - 1)
    low = np.minimum(t.astype(int), len(RAMP) - 2)
    f = (t - low)[:, None]
    return RAMP[low] * (1 - f) + RAMP[low + 1] * f


def picture_distortion(api, data, output, size, model="armadillo", top=2.0) -> None:
    """The posed models coloured by conformal distortion, 1 (blue) to `top` or more (red),
    with a colour bar under them."""
    import bpy

    reset()
    setup_render(size)
    points, _, _, _, poses = load(data, model)
    columns = [(f"pose {k + 1}", pose) for k, pose in enumerate(poses)]
    shown, drawn = row_of_models(api, data, model, size, columns, below=0.22)
    for target, _cage_obj, _pose, _offset in shown:
        api.distortion_maps(target)  # the add-on's own maps, as its panel shows them
        ratio = np.empty(len(points), np.float32)
        target.data.attributes["mvc_stretch"].data.foreach_get("value", ratio)
        print(f"distortion {target.name}: median {np.median(ratio):.2f}, "
              f"95th percentile {np.percentile(ratio, 95):.2f}, max {ratio.max():.2f}",
              flush=True)
        paint(target, ramp((ratio - 1.0) / (top - 1.0)))
    for obj in drawn:
        paint(obj, (CAGE_COLOUR if obj.modifiers else LABEL_COLOUR)[:3])
    bpy.context.scene.display.shading.color_type = "VERTEX"
    colour_bar(shown, drawn, top)
    render(output / "distortion.png")


def world_bounds(obj) -> np.ndarray:
    """(8,3) corners of obj's bounding box in world space."""
    corners = np.c_[np.array(obj.bound_box), np.ones(8)]
    return (corners @ np.array(obj.matrix_world).T)[:, :3]


def colour_bar(shown, drawn, top) -> None:
    """A ramp strip with its end values, centred under the labels."""
    import bpy

    bpy.context.view_layer.update()
    corners = np.vstack([world_bounds(obj) for obj in [s[0] for s in shown] + drawn])
    low, high = corners.min(axis=0), corners.max(axis=0)
    height = high[2] - low[2]
    centre = (low[0] + high[0]) / 2
    half = 0.2 * (high[0] - low[0])
    z = low[2] - 0.12 * height
    steps = 32
    xs = np.linspace(centre - half, centre + half, steps + 1)
    thickness = 0.04 * height
    y = low[1]
    vertices = [(x, y, z + dz) for x in xs for dz in (0.0, thickness)]
    quads = [(2 * i, 2 * i + 2, 2 * i + 3, 2 * i + 1) for i in range(steps)]
    bar = mesh_object("colour bar", vertices, quads, (1, 1, 1, 1))
    paint(bar, np.repeat(ramp(np.linspace(0, 1, steps + 1)), 2, axis=0))
    size = 0.045 * height
    for text, x in (("1", centre - half - 1.2 * size), (f"{top:g}+", centre + half + 1.8 * size)):
        paint(label(text, (x, y, z + 0.1 * thickness), size), LABEL_COLOUR[:3])
    paint(label("conformal distortion (largest / smallest stretch)",
                (centre, y, z - 1.5 * size), size), LABEL_COLOUR[:3])


def picture_rigidify(api, data, output, size) -> None:
    """The armadillo's cage with its feet pinned and its hands raised: the hands' cage vertices
    moved alone, then the rest of the cage rigidified (core.rigidify's CageSolver)."""
    import bpy

    from mvc_cage_addon.core.rigidify import CageSolver

    reset()
    setup_render(size)
    _, _, cage, cage_faces, _ = load(data, "armadillo")
    height = np.ptp(cage[:, 2])
    feet = np.flatnonzero(cage[:, 2] < cage[:, 2].min() + 0.1 * height)
    order = np.argsort(cage[:, 0])
    hands = np.concatenate([order[:3], order[-3:]])  # the outermost vertices on either side
    moved = cage.copy()
    moved[hands, 2] += 0.3 * height
    moved[hands, 0] += 0.1 * height * np.sign(cage[hands, 0] - cage[:, 0].mean())
    pins = np.concatenate([feet, hands])
    result = CageSolver(cage, cage_faces).solve(pinned=(pins, moved[pins]), rigidity=1.0)
    print(f"rigidify: {len(feet)} pinned feet vertices, {len(hands)} moved hand vertices; "
          f"{result.message}", flush=True)
    columns = [("rest", None), ("hands moved alone", moved), ("rigidified", result.vertices)]
    shown, _ = row_of_models(api, data, "armadillo", size, columns)
    radius = 0.012 * float(np.linalg.norm(np.ptp(cage, axis=0)))
    ball, ball_faces = icosphere(2)
    for _target, _cage_obj, pose, offset in shown:
        where = cage if pose is None else pose
        for index in pins:
            colour = HANDLE_COLOUR if index in hands else PIN_COLOUR
            marker = mesh_object("pin", where[index] + radius * ball, ball_faces, colour)
            marker.location = offset
    bpy.context.view_layer.update()
    render(output / "rigidify.png")


def picture_generated(api, data, output, size) -> None:
    """Both models in their generated cages (core.cage_generation), scaled to one height."""
    from mvc_cage_addon.core.cage_generation import generate_cage

    reset()
    setup_render(size)
    bounds, offset_x = [], 0.0
    for model in ("armadillo", "horse"):
        points, faces, cage, cage_faces, _ = load(data, model)
        result = generate_cage(points, faces, vertex_count=len(cage))
        scale = 1.0 / np.ptp(points[:, 2])
        low = points.min(axis=0) * scale
        shift = np.array([offset_x - low[0], 0.0, -low[2]])
        target = mesh_object(model, points * scale + shift, faces, MESH_COLOUR)
        smooth(target)
        cage_obj = mesh_object(f"{model} cage", result.vertices * scale + shift,
                               result.triangles, CAGE_COLOUR)
        wires(cage_obj, 0.004)
        text = 0.07
        drawn = result.vertices * scale + shift
        centre_x = (drawn[:, 0].min() + drawn[:, 0].max()) / 2
        label(f"{model}: {len(result.vertices)} vertices", [centre_x, drawn[:, 1].min(),
                                                           drawn[:, 2].min() - 1.6 * text], text)
        bounds += [drawn.min(axis=0) - [0, 0, 2.2 * text], drawn.max(axis=0)]
        offset_x = drawn[:, 0].max() + GAP
        print(f"{model}: {len(result.vertices)} cage vertices in {result.seconds:.1f} s",
              flush=True)
    import bpy

    bpy.context.view_layer.update()
    bounds = np.array(bounds)
    frame_camera(bounds.min(axis=0), bounds.max(axis=0), size)
    render(output / "generated.png")


def main(argv: list[str]) -> None:
    args = parser().parse_args(argv)
    if not args.data.is_dir():
        raise _blend_files.InputError(f"the Ju 2005 models are not at {args.data} "
                                      "(give --data DIR)")
    output = args.output_dir.resolve()
    output.mkdir(parents=True, exist_ok=True)
    api = _blend_files.addon_api()
    size = tuple(args.size)
    wanted = args.only or ["horse", "armadillo", "distortion", "rigidify", "generated"]
    for model in ("horse", "armadillo"):
        if model in wanted:
            picture_model(api, args.data, model, output, size)
    if "distortion" in wanted:
        picture_distortion(api, args.data, output, size)
    if "rigidify" in wanted:
        picture_rigidify(api, args.data, output, size)
    if "generated" in wanted:
        picture_generated(api, args.data, output, size)


if __name__ == "__main__":
    _blend_files.run(main, __file__)
