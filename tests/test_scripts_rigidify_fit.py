# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""scripts/rigidify.py and scripts/fit.py end to end, both ways the bpy module runs them (see
test_scripts_batch.py): once, and per frame into keyed cage shape keys."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import (  # noqa: E402
    add_shape_key,
    evaluated_positions,
    mesh_object,
    own_positions,
)
from test_scripts_batch import MODES, leftovers, run  # noqa: E402

from mvc_cage_addon import api  # noqa: E402
from mvc_cage_addon.core.mvc import mean_value_coordinates  # noqa: E402

from cages import icosphere  # noqa: E402


def make_scene(path, pins=True, handle=False):
    """A sphere bound in a 42-vertex sphere cage; pins "mvc_pin" on the bottom (and the top, moved
    up by 0.4), or an animated handle above the centre; saved to path."""
    from blender_helpers import reset_scene

    reset_scene()
    vertices, faces = icosphere(2)
    target = mesh_object("Ball", 0.8 * vertices, faces)
    cage_vertices, cage_faces = icosphere(1)
    cage = mesh_object("Cage", 1.6 * cage_vertices, cage_faces)
    api.bind(target, cage)
    z = 1.6 * cage_vertices[:, 2]
    bottom, top = np.flatnonzero(z < -0.8), np.flatnonzero(z > 1.2)
    if pins:
        group = cage.vertex_groups.new(name="mvc_pin")
        group.add([int(i) for i in np.concatenate([bottom, top if not handle else []])], 1.0,
                  "REPLACE")
    if pins and not handle:
        moved = own_positions(cage).copy()
        moved[top, 2] += 0.4
        cage.data.vertices.foreach_set("co", moved.ravel())
        cage.data.update()
    if handle:
        empty = api.add_handle(cage, (0.0, 0.0, 0.9))
        empty.name = "Handle"
        for frame, lift in ((1, 0.0), (3, 0.5)):
            empty.location = (0.0, lift, 0.9 + lift)
            empty.keyframe_insert("location", frame=frame)
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return bottom, top


def cage_triangles(cage) -> np.ndarray:
    cage.data.calc_loop_triangles()
    return np.array([list(t.vertices) for t in cage.data.loop_triangles])


@pytest.mark.parametrize("mode", MODES)
def test_rigidify_once_writes_the_solved_cage(scene, tmp_path, capfd, mode):
    shot = tmp_path / "shot.blend"
    bottom, top = make_scene(shot)
    bpy.ops.wm.open_mainfile(filepath=str(shot))
    before = own_positions(bpy.data.objects["Cage"]).copy()
    expected = api.rigidify(bpy.data.objects["Cage"], rigidity=1.0, write=False)["vertices"]
    output = tmp_path / "solved.blend"
    code, out = run(mode, "rigidify.py", shot,
                    ["--cage", "Cage", "--rigidity", "1", "--output", str(output)], capfd)
    assert code == 0, out
    assert "'Cage': solved" in out and leftovers(tmp_path) == []
    bpy.ops.wm.open_mainfile(filepath=str(output))
    cage = bpy.data.objects["Cage"]
    solved = own_positions(cage)
    np.testing.assert_allclose(solved, expected, atol=1e-5)
    pins = np.concatenate([bottom, top])
    np.testing.assert_allclose(solved[pins], before[pins], atol=1e-6)
    free = np.setdiff1d(np.arange(len(solved)), pins)
    assert np.abs(solved[free] - before[free]).max() > 0.05  # the free vertices followed
    bpy.context.view_layer.update()
    ball = bpy.data.objects["Ball"]
    assert api.binding_info(ball)["status"] == ""
    assert np.abs(evaluated_positions(ball) - own_positions(ball)).max() > 0.05


@pytest.mark.parametrize("mode", MODES)
def test_rigidify_per_frame_keys_the_solved_poses(scene, tmp_path, capfd, mode):
    shot = tmp_path / "shot.blend"
    make_scene(shot, handle=True)
    bpy.ops.wm.open_mainfile(filepath=str(shot))
    expected = {}
    for frame in (1, 2, 3):
        bpy.context.scene.frame_set(frame)
        expected[frame] = api.rigidify(bpy.data.objects["Cage"], write=False)["vertices"]
    assert np.abs(expected[3] - expected[1]).max() > 0.1
    code, out = run(mode, "rigidify.py", shot, ["--cage", "Cage", "--frames", "1", "3"], capfd)
    assert code == 0, out
    assert "frame 3 (3/3): solved" in out
    bpy.ops.wm.open_mainfile(filepath=str(shot))
    cage, ball = bpy.data.objects["Cage"], bpy.data.objects["Ball"]
    names = [block.name for block in cage.data.shape_keys.key_blocks]
    assert names == ["Basis", "MVC rigidify 1", "MVC rigidify 2", "MVC rigidify 3"]
    assert not cage.mvc_rigidify.live
    triangles = cage_triangles(cage)
    weights = mean_value_coordinates(own_positions(cage).astype(float), triangles,
                                     own_positions(ball).astype(float), order=0).weights
    for frame in (1, 2, 3):
        bpy.context.scene.frame_set(frame)
        np.testing.assert_allclose(evaluated_positions(cage), expected[frame], atol=1e-5)
        np.testing.assert_allclose(evaluated_positions(ball), weights @ expected[frame],
                                   atol=1e-4)


def unpinned_shot(tmp_path):
    """The shot without pins, saved and open: (its path, ball, cage, the cage's rest (V,3) and
    the ball's (n,V) mean value coordinates in it)."""
    shot = tmp_path / "shot.blend"
    make_scene(shot, pins=False)
    bpy.ops.wm.open_mainfile(filepath=str(shot))
    ball, cage = bpy.data.objects["Ball"], bpy.data.objects["Cage"]
    rest_cage = own_positions(cage).astype(float)
    weights = mean_value_coordinates(rest_cage, cage_triangles(cage),
                                     own_positions(ball).astype(float), order=0).weights
    return shot, ball, cage, rest_cage, weights


@pytest.mark.parametrize("mode", MODES)
def test_fit_to_a_shape_key_gives_the_cage_that_made_it(scene, tmp_path, capfd, mode):
    shot, ball, cage, rest_cage, weights = unpinned_shot(tmp_path)
    posed = rest_cage * [1.0, 0.8, 1.3] + 0.2 * np.sin(3 * rest_cage)  # not an affine map
    add_shape_key(ball, "Smile", weights @ posed)
    bpy.ops.wm.save_mainfile()
    code, out = run(mode, "fit.py", shot, ["--target", "Ball", "--shape-key", "Smile"], capfd)
    assert code == 0, out
    bpy.ops.wm.open_mainfile(filepath=str(shot))
    np.testing.assert_allclose(own_positions(bpy.data.objects["Cage"]), posed, atol=1e-3)


@pytest.mark.parametrize("mode", MODES)
def test_fit_per_frame_follows_a_mesh_sequence(scene, tmp_path, capfd, mode):
    shot, ball, cage, rest_cage, weights = unpinned_shot(tmp_path)
    posed = rest_cage + 0.3 * np.cos(2 * rest_cage)
    # The "scan": a copy of the ball whose shape key animates it to weights @ posed.
    scan = mesh_object("Scan", own_positions(ball), [list(p.vertices) for p in ball.data.polygons])
    scan.location = (5.0, 0.0, 0.0)  # its own object space is what counts
    add_shape_key(scan, "Move", weights @ posed, keys=((1, 0.0), (5, 1.0)))
    bpy.ops.wm.save_mainfile()
    code, out = run(mode, "fit.py", shot,
                    ["--target", "Ball", "--source", "Scan", "--frames", "1", "5"], capfd)
    assert code == 0, out
    assert "frame 5 (5/5): misfit" in out and leftovers(tmp_path) == []
    bpy.ops.wm.open_mainfile(filepath=str(shot))
    cage = bpy.data.objects["Cage"]
    assert [b.name for b in cage.data.shape_keys.key_blocks][1:] == [f"MVC fit {f}"
                                                                    for f in range(1, 6)]
    scene = bpy.context.scene
    for frame in (1, 3, 5):
        scene.frame_set(frame)
        t = bpy.data.objects["Scan"].data.shape_keys.key_blocks["Move"].value
        np.testing.assert_allclose(evaluated_positions(cage), rest_cage + t * (posed - rest_cage),
                                   atol=1e-3)
        np.testing.assert_allclose(evaluated_positions(bpy.data.objects["Ball"]),
                                   evaluated_positions(bpy.data.objects["Scan"]), atol=1e-3)


@pytest.mark.parametrize("mode", MODES)
def test_rigidify_and_fit_failures(scene, tmp_path, capfd, mode):
    shot = tmp_path / "shot.blend"
    make_scene(shot, pins=False)
    before = shot.read_bytes()
    cases = [
        ("rigidify.py", ["--cage", "Cage"], 1, "cannot rigidify 'Cage': "),
        ("rigidify.py", ["--cage", "Ball"], 1, "cannot rigidify 'Ball': "),
        ("rigidify.py", ["--cage", "Nope"], 2, "no object named 'Nope'"),
        ("fit.py", ["--target", "Cage", "--shape-key", "X"], 2, "'Cage' is not bound"),
        ("fit.py", ["--target", "Ball", "--shape-key", "X"], 2, "has no shape key 'X'"),
        ("fit.py", ["--target", "Ball", "--shape-key", "X", "--frames", "1", "2"], 2,
         "--frames goes with --source"),
        ("fit.py", ["--target", "Ball", "--source", "Cage"], 1, "cannot fit the cage of 'Ball'"),
        # Out-of-range settings are usage errors, refused before the file is opened.
        ("rigidify.py", ["--cage", "Cage", "--iterations", "-3"], 2,
         "argument --iterations: must be at least 1, got -3"),
        ("rigidify.py", ["--cage", "Cage", "--rigidity", "-2"], 2,
         "argument --rigidity: must be a finite number of at least 0, got -2"),
        ("rigidify.py", ["--cage", "Cage", "--smoothness", "nan"], 2,
         "argument --smoothness: must be a finite number of at least 0, got nan"),
        ("fit.py", ["--target", "Ball", "--shape-key", "X", "--smoothness", "-1"], 2,
         "argument --smoothness: must be a finite number of at least 0, got -1"),
    ]
    for script, args, expected_code, message in cases:
        code, out = run(mode, script, shot, args, capfd)
        assert code == expected_code, (args, out)
        assert message in out, (args, out)
    assert shot.read_bytes() == before and leftovers(tmp_path) == []


@pytest.mark.parametrize("mode", MODES)
def test_per_frame_poses_refused_under_a_deforming_cage_modifier(scene, tmp_path, capfd, mode):
    # The keyed shape keys would be deformed again by the cage's Lattice: nothing is written.
    shot = tmp_path / "shot.blend"
    make_scene(shot, handle=True)
    bpy.ops.wm.open_mainfile(filepath=str(shot))
    lattice = bpy.data.objects.new("Lattice", bpy.data.lattices.new("Lattice"))
    bpy.context.scene.collection.objects.link(lattice)
    lattice.scale = (4.0, 4.0, 4.0)
    modifier = bpy.data.objects["Cage"].modifiers.new("Lattice", "LATTICE")
    modifier.object = lattice
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    before = shot.read_bytes()
    code, out = run(mode, "rigidify.py", shot, ["--cage", "Cage", "--frames", "1", "3"], capfd)
    assert code == 1, out
    assert "cannot rigidify 'Cage': 'Cage' is deformed by its modifier 'Lattice'" in out
    assert shot.read_bytes() == before


@pytest.mark.parametrize("mode", MODES)
def test_fit_per_frame_refused_before_any_frame_under_a_deforming_cage_modifier(
        scene, tmp_path, capfd, mode):
    shot, ball, cage, rest_cage, weights = unpinned_shot(tmp_path)
    scan = mesh_object("Scan", own_positions(ball), [list(p.vertices) for p in ball.data.polygons])
    lattice = bpy.data.objects.new("Lattice", bpy.data.lattices.new("Lattice"))
    bpy.context.scene.collection.objects.link(lattice)
    lattice.scale = (4.0, 4.0, 4.0)
    cage.modifiers.new("Lattice", "LATTICE").object = lattice
    bpy.ops.wm.save_mainfile()
    before = shot.read_bytes()
    code, out = run(mode, "fit.py", shot,
                    ["--target", "Ball", "--source", scan.name, "--frames", "1", "3"], capfd)
    assert code == 1, out
    assert "cannot fit the cage of 'Ball': 'Cage' is deformed by its modifier 'Lattice'" in out
    assert "misfit" not in out  # refused before the first frame was solved
    assert shot.read_bytes() == before
