# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""A Workbench render of a deformed frame differs from the rest frame where the cage moved."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import (  # noqa: E402
    add_camera,
    box_cage,
    evaluated_positions,
    image_pixels,
    own_positions,
    positions_per_frame,
    sphere_target,
    workbench_render,
)

from mvc_cage_addon import api  # noqa: E402
from mvc_cage_addon.blender.mesh_data import mesh_vertices  # noqa: E402


def render(path):
    workbench_render(160, 120)
    bpy.context.scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    return image_pixels(path, 160, 120)


def silhouette_columns(pixels):
    background = pixels[0, 0, :3]
    columns = np.flatnonzero((np.abs(pixels[..., :3] - background).sum(axis=2) > 0.1).any(axis=0))
    return columns.min(), columns.max()


def test_render_shows_the_deformation(scene, tmp_path):
    target, cage = sphere_target(), box_cage()
    cage.hide_render = True
    api.bind(target, cage)
    add_camera((0.0, -5.0, 0.0))
    before = render(tmp_path / "rest.png")
    # Move the cage's right half: the sphere's right side should bulge out to +x.
    for vertex in cage.data.vertices:
        if vertex.co.x > 0:
            vertex.co.x += 1.0
    cage.data.update()
    bpy.context.view_layer.update()
    after = render(tmp_path / "posed.png")
    difference = np.abs(after[..., :3] - before[..., :3]).sum(axis=2) > 0.05
    assert difference.sum() > 100, "the deformation does not show in the render"
    # The sphere's silhouette (pixels unlike the background corner) stretches to the right: its
    # right edge moves much further than its left edge, as the cage's right half moved.
    left_before, right_before = silhouette_columns(before)
    left_after, right_after = silhouette_columns(after)
    assert right_after - right_before > 10
    assert abs(left_after - left_before) < (right_after - right_before) / 2


def test_animation_render_with_a_cage_hidden_from_renders(scene, tmp_path):
    """The render depsgraph evaluates the hidden, animated cage (the modifier depends on it)."""
    target, cage = sphere_target(), box_cage()
    cage.hide_render = True
    api.bind(target, cage)
    for frame, x in ((1, 0.0), (3, 1.0)):
        cage.location = (x, 0.0, 0.0)
        cage.keyframe_insert("location", frame=frame)
    add_camera((0.0, -5.0, 0.0))
    scene_ = bpy.context.scene
    scene_.frame_set(1)
    # F12 of the current frame, then an animation render of frames 1..3 (as `blender -b -a`).
    still = render(tmp_path / "still.png")
    scene_.frame_start, scene_.frame_end = 1, 3
    scene_.render.filepath = str(tmp_path / "frame_####")
    bpy.ops.render.render(animation=True)
    images = [image_pixels(tmp_path / f"frame_{frame:04d}.png", 160, 120) for frame in (1, 3)]
    first, last = (silhouette_columns(image) for image in images)
    assert silhouette_columns(still) == first
    # One unit to the right at frame 3: the whole silhouette shifts right.
    assert last[0] - first[0] > 10 and last[1] - first[1] > 10


def test_animation_render_follows_a_keyed_strength(scene, tmp_path):
    """The panel's Strength keyed 0 at frame 1 to 1 at frame 3, rendered from frame 1: each
    rendered frame at its own strength (not the viewport frame's)."""
    from blender_helpers import key_setting

    target, cage = sphere_target(), box_cage()
    cage.hide_render = True
    api.bind(target, cage)
    add_camera((0.0, -5.0, 0.0))
    rest = silhouette_columns(render(tmp_path / "rest.png"))
    cage.location.x = 1.0
    bpy.context.view_layer.update()
    full = silhouette_columns(render(tmp_path / "full.png"))
    key_setting(target, "strength", ((1, 0.0), (3, 1.0)))
    scene_ = bpy.context.scene
    scene_.frame_set(1)
    scene_.frame_start, scene_.frame_end = 1, 3
    scene_.render.filepath = str(tmp_path / "frame_####")
    bpy.ops.render.render(animation=True)
    first, middle, last = (silhouette_columns(image_pixels(tmp_path / f"frame_{frame:04d}.png",
                                                           160, 120)) for frame in (1, 2, 3))
    assert first == rest and last == full
    assert abs(middle[0] - (rest[0] + full[0]) / 2) <= 1  # half way at strength 0.5
    # The viewport (frame 1, strength 0) gets its own value back.
    bpy.context.view_layer.update()
    np.testing.assert_allclose(own_positions(target), evaluated_positions(target), atol=1e-5)


class PositionProbe(bpy.types.RenderEngine):
    """A render engine that renders nothing and keeps, for each frame it renders, the evaluated
    positions of the objects named in PositionProbe.names from the render's own depsgraph (what
    any engine draws)."""

    bl_idname = "MVC_TEST_POSITION_PROBE"
    bl_label = "Position probe"
    names: tuple = ()
    seen: dict = {}

    def render(self, depsgraph):
        frame = depsgraph.scene.frame_current
        for name in self.names:
            evaluated = bpy.data.objects[name].evaluated_get(depsgraph)
            try:
                PositionProbe.seen[frame, name] = mesh_vertices(evaluated.to_mesh())
            finally:
                evaluated.to_mesh_clear()
        result = self.begin_result(0, 0, 4, 4)
        self.end_result(result)


@pytest.fixture
def probe(scene):
    """Renders through PositionProbe at 4x4 pixels; yields {(frame, name): (n,3) positions}."""
    bpy.utils.register_class(PositionProbe)
    PositionProbe.seen = {}
    render = bpy.context.scene.render
    render.engine = PositionProbe.bl_idname
    render.resolution_x = render.resolution_y = 4
    try:
        yield PositionProbe.seen
    finally:
        bpy.utils.unregister_class(PositionProbe)


def live_cage_scene(handle_hide_render: bool):
    """Target bound to a box Cage with Live on, its bottom pinned, one handle moving up and to
    the side from frame 1 to 5."""
    target, cage = sphere_target(), box_cage(size=2.0)
    cage.hide_render = True
    api.bind(target, cage)
    rest = own_positions(cage).astype(float)
    cage.vertex_groups.new(name="mvc_pin").add(np.flatnonzero(rest[:, 2] < 0).tolist(), 1.0,
                                               "REPLACE")
    handle = api.add_handle(cage, (0.0, 0.0, 0.6))
    handle.hide_render = handle_hide_render
    handle.keyframe_insert("location", frame=1)
    handle.location = (0.6, 0.0, 0.8)
    handle.keyframe_insert("location", frame=5)
    cage.mvc_rigidify.live = True
    add_camera((0.0, -5.0, 0.0))
    return target, cage


def render_animation(frames, tmp_path, capsys) -> list[str]:
    """An animation render of frames (first, last), as `blender -b -a`; returns the add-on's
    lines about live cages."""
    scene_ = bpy.context.scene
    scene_.frame_start, scene_.frame_end = frames
    scene_.render.filepath = str(tmp_path / "frame_####")
    capsys.readouterr()
    bpy.ops.render.render(animation=True)
    return [line for line in capsys.readouterr().out.splitlines()
            if line.startswith("MVC rigidify: render frame")]


def test_animation_render_solves_a_live_cage_for_each_frame(probe, tmp_path, capsys):
    """Frames 1-3 rendered from the viewport at frame 2: each frame's target, in the render's
    own evaluation, is where scene.frame_set(frame) puts it in the viewport, and no line is
    printed."""
    live_cage_scene(handle_hide_render=False)
    viewport = positions_per_frame(bpy.data.objects["Target"], (1, 2, 3))
    assert np.abs(viewport[1] - viewport[3]).max() > 0.05  # the handle moves the target
    bpy.context.scene.frame_set(2)
    PositionProbe.names = ("Target",)
    assert render_animation((1, 3), tmp_path, capsys) == []
    for frame in (1, 2, 3):
        assert np.abs(probe[frame, "Target"] - viewport[frame]).max() < 1e-5, frame
    # The viewport gets its own frame's pose back.
    np.testing.assert_allclose(evaluated_positions(bpy.data.objects["Target"]), viewport[2],
                               atol=1e-5)
    # As pictures: Workbench frames 1 and 3 of an animation render are the stills (F12) of
    # those frames set in the viewport.
    stills = {}
    for frame in (1, 3):
        bpy.context.scene.frame_set(frame)
        stills[frame] = render(tmp_path / f"still_{frame}.png")
    bpy.context.scene.frame_set(2)
    render_animation((1, 3), tmp_path, capsys)
    for frame in (1, 3):
        image = image_pixels(tmp_path / f"frame_{frame:04d}.png", 160, 120)
        assert np.abs(image - stills[frame]).max() <= 0.02, frame
    assert silhouette_columns(stills[3])[1] - silhouette_columns(stills[1])[1] > 3


def test_animation_render_names_each_frame_a_live_cage_cannot_be_solved_in(probe, tmp_path,
                                                                           capsys):
    """The handle disabled in renders is not in the render's evaluation (its matrix there is
    the viewport's): frames 2-4 rendered from the viewport at frame 3 name the cage and the
    handle on frames 2 and 4, which render frame 3's pose as the line says; frame 3 is right
    and not named."""
    live_cage_scene(handle_hide_render=True)
    target = bpy.data.objects["Target"]
    viewport = positions_per_frame(target, (2, 3, 4))
    bpy.context.scene.frame_set(3)
    PositionProbe.names = ("Target",)
    lines = render_animation((2, 4), tmp_path, capsys)
    assert lines == [f"MVC rigidify: render frame {frame}, live cage 'Cage': not re-solved, its "
                     "handle 'MVC Handle' is not in the render (disabled in renders, or in a "
                     "collection that is), so it renders with the viewport's pose of frame 3: "
                     "enable the handles in renders (an Empty renders nothing), or key the cage "
                     "(Key Result, or scripts/rigidify.py --frames) before rendering"
                     for frame in (2, 4)]
    for frame in (2, 3, 4):
        assert np.abs(probe[frame, "Target"] - viewport[3]).max() < 1e-5, frame
    assert np.abs(viewport[2] - viewport[3]).max() > 0.05  # so frames 2 and 4 are wrong
    # The viewport still solves every frame.
    assert np.abs(positions_per_frame(target, (4,))[4] - viewport[4]).max() < 1e-5
