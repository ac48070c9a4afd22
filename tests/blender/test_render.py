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
    sphere_target,
    workbench_render,
)

from mvc_cage_addon import api  # noqa: E402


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


def test_animation_render_flags_each_frame_a_live_cage_is_not_solved_for(scene, tmp_path,
                                                                           capsys):
    """Live rigidify is not reliably re-solved in renders: an animation render of frames 2-4
    from the viewport at frame 3 names the live cage on frames 2 and 4 (rendered with frame 3's
    pose), and frame 3, rendered right, is not named."""
    target, cage = sphere_target(), box_cage(size=2.0)
    cage.hide_render = True
    api.bind(target, cage)
    rest = own_positions(cage).astype(float)
    cage.vertex_groups.new(name="mvc_pin").add(np.flatnonzero(rest[:, 2] < 0).tolist(), 1.0,
                                               "REPLACE")
    handle = api.add_handle(cage, (0.0, 0.0, 0.6))
    handle.hide_render = True
    handle.keyframe_insert("location", frame=1)
    handle.location = (0.6, 0.0, 0.8)
    handle.keyframe_insert("location", frame=5)
    cage.mvc_rigidify.live = True
    add_camera((0.0, -5.0, 0.0))
    scene_ = bpy.context.scene
    scene_.frame_set(3)
    still = render(tmp_path / "still_3.png")
    capsys.readouterr()
    scene_.frame_start, scene_.frame_end = 2, 4
    scene_.render.filepath = str(tmp_path / "frame_####")
    bpy.ops.render.render(animation=True)
    lines = [line for line in capsys.readouterr().out.splitlines()
             if line.startswith("MVC rigidify: render frame")]
    assert lines == [f"MVC rigidify: render frame {frame}, live cage 'Cage': Live is not "
                     "reliably re-solved in renders, it may render as solved at frame 3: key "
                     "it (Key Result, or scripts/rigidify.py --frames) before rendering"
                     for frame in (2, 4)]
    middle = image_pixels(tmp_path / "frame_0003.png", 160, 120)
    assert np.abs(middle - still).max() <= 0.02  # the frame not named renders right
    # The viewport still solves every frame: the handle's motion moves the cage.
    scene_.frame_set(2)
    at_2 = evaluated_positions(cage)
    scene_.frame_set(4)
    assert np.abs(evaluated_positions(cage) - at_2).max() > 0.05
