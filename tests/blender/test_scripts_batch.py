# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""scripts/bind.py and scripts/bake.py end to end, both ways the bpy module runs them: as
`python scripts/X.py FILE ARGS` in a subprocess, and in this process as Blender would
(`blender -b FILE --python scripts/X.py -- ARGS`: the file opened first, argv as Blender's)."""

import os
import runpy
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import (  # noqa: E402
    add_shape_key,
    evaluated_positions,
    mesh_object,
    own_positions,
    positions_per_frame,
)
from child_process import run_python  # noqa: E402

from mvc_cage_addon import api  # noqa: E402
from mvc_cage_addon.core.mvc import mean_value_coordinates  # noqa: E402

from cages import icosphere  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = ROOT / "scripts"
# Positions go through float32 weights: 1e-5 of the mesh size, as in test_blender_binding.
TOLERANCE = 1e-5
BOX = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
QUADS = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
MODES = ["subprocess", "blender"]


def make_scene(path: Path, open_cage: bool = False) -> None:
    """Two spheres in a box cage whose top leans and lifts from frame 1 to 10; saved to path."""
    from blender_helpers import reset_scene

    reset_scene()
    vertices, faces = icosphere(2)
    mesh_object("Ball", 0.6 * vertices, faces)
    mesh_object("Pebble", 0.3 * vertices + [0.2, 0.1, -0.3], faces)
    cage = mesh_object("Cage", BOX, QUADS[:-1] if open_cage else QUADS)
    cage.shape_key_add(name="Basis")
    pose = cage.shape_key_add(name="Pose")
    for point in pose.data:  # not an affine map of the box: one corner moves on its own
        if point.co.z > 0:
            point.co.x += 0.4
        if min(point.co) > 0:
            point.co += type(point.co)((0.3, 0.2, 0.5))
    for frame, value in ((1, 0.0), (10, 1.0)):
        pose.value = value
        pose.keyframe_insert("value", frame=frame)
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, 10
    bpy.ops.wm.save_as_mainfile(filepath=str(path))


def run(mode: str, script: str, blend: Path | None, args: list[str], capfd) -> tuple[int, str]:
    """(exit code, stdout + stderr) of scripts/<script> run one of the two ways."""
    path = str(SCRIPTS / script)
    if mode == "subprocess":
        command = [sys.executable, path] + ([str(blend)] if blend else []) + args
        done = subprocess.run(command, capture_output=True, text=True, timeout=300)
        return done.returncode, done.stdout + done.stderr
    capfd.readouterr()
    saved = sys.argv
    blender_args = ["-b", str(blend)] if blend else ["-b"]
    if blend is not None and blend.is_file():
        bpy.ops.wm.open_mainfile(filepath=str(blend))  # what `blender -b FILE` does first
    sys.argv = ["blender", *blender_args, "--python", path, "--", *args]
    try:
        with pytest.raises(SystemExit) as done:
            runpy.run_path(path, run_name="__main__")
    finally:
        sys.argv = saved
    captured = capfd.readouterr()
    return done.value.code, captured.out + captured.err


def bake_npz(blend: Path, targets: list[str], frames: tuple[int, int], capfd,
             mode: str = "blender") -> tuple[dict, str]:
    """bake.py --npz of these targets and frames START END to cache.npz beside blend, its exit
    code 0 asserted: ({target name: (F,N,3) float32 positions, "frames": (F,) frame numbers},
    the script's output)."""
    npz = blend.parent / "cache.npz"
    code, out = run(mode, "bake.py", blend, ["--targets", *targets, "--frames",
                                             *map(str, frames), "--npz", str(npz)], capfd)
    assert code == 0, out
    with np.load(npz) as cache:
        return {name: cache[name] for name in cache.files}, out


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".partial" in p.name)


def cage_at(frame: int) -> np.ndarray:
    bpy.context.scene.frame_set(frame)
    return evaluated_positions(bpy.data.objects["Cage"])


def expected_at(name: str, frame: int) -> np.ndarray:
    """lambda(rest) @ cage(frame) from the core, for the object of this name in the open file."""
    target, cage = bpy.data.objects[name], bpy.data.objects["Cage"].data
    cage.calc_loop_triangles()  # the triangles Blender splits the quads into, as the bind does
    triangles = np.array([list(t.vertices) for t in cage.loop_triangles])
    weights = mean_value_coordinates(BOX, triangles, own_positions(target).astype(float),
                                     order=0).weights
    return weights @ cage_at(frame)


def bind_shot(tmp_path: Path, capfd, mode: str) -> Path:
    """A .blend with Ball and Pebble bound to Cage by bind.py, run the way mode names."""
    make_scene(tmp_path / "shot.blend")
    code, out = run(mode, "bind.py", tmp_path / "shot.blend",
                    ["--cage", "Cage", "--targets", "Ball", "Pebble",
                     "--output", str(tmp_path / "bound.blend")], capfd)
    assert code == 0, out
    return tmp_path / "bound.blend"


@pytest.fixture
def bound_file(scene, tmp_path, capfd):
    """A .blend with Ball and Pebble bound to Cage by bind.py (subprocess)."""
    return bind_shot(tmp_path, capfd, "subprocess")


@pytest.mark.parametrize("mode", MODES)
def test_bind_saves_bound_targets_that_deform(scene, tmp_path, capfd, mode):
    shot = tmp_path / "shot.blend"
    make_scene(shot)
    output = tmp_path / "out.blend" if mode == "subprocess" else shot  # Blender way: in place
    args = ["--cage", "Cage", "--targets", "Ball", "Pebble"]
    code, out = run(mode, "bind.py", shot, args + (["--output", str(output)]
                                                  if output != shot else []), capfd)
    assert code == 0, out
    assert "binding 1/2: 'Ball'" in out and "binding 2/2: 'Pebble'" in out
    assert "100% (162/162 vertices)" in out and f"wrote {output}" in out
    assert leftovers(tmp_path) == [] and not list(tmp_path.glob("*.blend1"))
    bpy.ops.wm.open_mainfile(filepath=str(output))
    for name in ("Ball", "Pebble"):
        info = api.binding_info(bpy.data.objects[name])
        assert info is not None and info["cage"] == "Cage" and info["status"] == ""
        rest = own_positions(bpy.data.objects[name]).astype(float)
        expected = expected_at(name, 7)
        assert np.abs(expected - rest).max() > 0.1  # the cage moved it
        assert np.abs(evaluated_positions(bpy.data.objects[name]) - expected).max() < TOLERANCE


@pytest.mark.parametrize("mode", MODES)
def test_bake_npz_matches_the_evaluated_meshes(bound_file, tmp_path, capfd, mode):
    arrays, out = bake_npz(bound_file, ["Ball", "Pebble"], (3, 8), capfd, mode)
    assert "frame 3 (1/6)" in out and "frame 8 (6/6)" in out and leftovers(tmp_path) == []
    assert sorted(arrays) == ["Ball", "Pebble", "frames"]
    np.testing.assert_array_equal(arrays.pop("frames"), np.arange(3, 9))
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    for name, array in arrays.items():
        assert array.dtype == np.float32
        assert array.shape == (6, len(bpy.data.objects[name].data.vertices), 3)
        for index, frame in enumerate(range(3, 9)):
            expected = expected_at(name, frame)
            evaluated = evaluated_positions(bpy.data.objects[name])
            assert np.abs(array[index] - evaluated).max() < 1e-6
            assert np.abs(array[index] - expected).max() < TOLERANCE
    assert np.abs(arrays["Ball"][-1] - arrays["Ball"][0]).max() > 0.1


def test_bake_npz_follows_a_keyed_strength(bound_file, tmp_path, capfd):
    from blender_helpers import key_setting

    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    key_setting(bpy.data.objects["Ball"], "strength", ((1, 0.0), (9, 1.0)))
    bpy.ops.wm.save_mainfile()
    baked = bake_npz(bound_file, ["Ball"], (3, 7), capfd)[0]["Ball"]
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    rest = own_positions(bpy.data.objects["Ball"]).astype(float)
    for index, frame in enumerate(range(3, 8)):
        strength = (frame - 1) / 8
        expected = rest + strength * (expected_at("Ball", frame) - rest)
        assert np.abs(baked[index] - expected).max() < TOLERANCE, frame


def test_bake_npz_leaves_out_later_modifiers_and_restores_them(bound_file, tmp_path, capfd):
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    ball = bpy.data.objects["Ball"]
    ball.modifiers.new("Subdivision", "SUBSURF")
    bpy.ops.wm.save_mainfile()
    baked = bake_npz(bound_file, ["Ball"], (5, 5), capfd)[0]["Ball"]
    ball = bpy.data.objects["Ball"]
    assert ball.modifiers["Subdivision"].show_viewport  # restored
    assert baked.shape == (1, 162, 3)
    assert np.abs(baked[0] - expected_at("Ball", 5)).max() < TOLERANCE


@pytest.mark.parametrize("mode", MODES)
def test_bake_alembic_exports_the_deformation(bound_file, tmp_path, capfd, mode):
    abc = tmp_path / "shot.abc"
    code, out = run(mode, "bake.py", bound_file,
                    ["--targets", "Ball", "--frames", "2", "9", "--alembic", str(abc)], capfd)
    assert code == 0, out
    assert abc.stat().st_size > 0 and leftovers(tmp_path) == []
    # Read it back with Blender's importer: the frames in range follow the cage, and only the
    # selected target was exported.
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    before = set(bpy.data.objects)
    bpy.ops.wm.alembic_import(filepath=str(abc))
    imported = [obj for obj in bpy.data.objects if obj not in before]
    assert [obj.type for obj in imported] == ["MESH"]
    for frame in (2, 6, 9):
        expected = expected_at("Ball", frame)
        assert np.abs(evaluated_positions(imported[0]) - expected).max() < TOLERANCE, frame


@pytest.mark.parametrize("mode", MODES)
def test_bake_shape_keys_play_back_without_the_binding(bound_file, tmp_path, capfd, mode):
    output = tmp_path / "keys.blend"
    code, out = run(mode, "bake.py", bound_file,
                    ["--targets", "Ball", "--frames", "2", "6", "--shape-keys", "--output",
                     str(output)], capfd)
    assert code == 0, out
    assert leftovers(tmp_path) == []
    bpy.ops.wm.open_mainfile(filepath=str(output))
    ball = bpy.data.objects["Ball"]
    names = [block.name for block in ball.data.shape_keys.key_blocks]
    assert names == ["Basis"] + [f"MVC bake {f}" for f in range(2, 7)]
    assert not ball.modifiers["MVC Cage"].show_viewport
    assert not ball.modifiers["MVC Cage"].show_render
    scene = bpy.context.scene
    for frame in range(1, 9):
        scene.frame_set(frame)
        values = [block.value for block in ball.data.shape_keys.key_blocks[1:]]
        assert values == [1.0 if f == frame else 0.0 for f in range(2, 7)], (frame, values)
        if 2 <= frame <= 6:
            expected = expected_at("Ball", frame)
            assert np.abs(evaluated_positions(ball) - expected).max() < TOLERANCE, frame
    # Between frames the keys hold (constant interpolation): frame 3.5 shows frame 3's bake.
    scene.frame_set(3, subframe=0.5)
    assert [b.value for b in ball.data.shape_keys.key_blocks[1:]] == [0, 1, 0, 0, 0]

    # Baking again replaces the keys: with the live deformation back on for the bake.
    code, out = run("blender", "bake.py", output,
                    ["--targets", "Ball", "--frames", "4", "5", "--shape-keys"], capfd)
    assert code == 0, out
    bpy.ops.wm.open_mainfile(filepath=str(output))
    ball = bpy.data.objects["Ball"]
    assert [b.name for b in ball.data.shape_keys.key_blocks] == ["Basis", "MVC bake 4",
                                                                  "MVC bake 5"]
    bpy.context.scene.frame_set(5)
    assert np.abs(evaluated_positions(ball) - expected_at("Ball", 5)).max() < TOLERANCE


@pytest.mark.parametrize("mode", MODES)
def test_help_and_usage_errors(scene, tmp_path, capfd, mode):
    for script in ("bind.py", "bake.py"):
        code, out = run(mode, script, None, ["--help"], capfd)
        assert code == 0 and f"usage: {script}" in out, out
    make_scene(tmp_path / "shot.blend")
    shot = tmp_path / "shot.blend"
    cases = [
        ("bind.py", shot, ["--cage", "Nope", "--targets", "Ball"], "no object named 'Nope'"),
        ("bind.py", shot, ["--cage", "Cage"], "the following arguments are required: --targets"),
        ("bind.py", shot, ["--cage", "Cage", "--targets", "Ball", "--output",
                           str(tmp_path / "missing" / "x.blend")], "no such folder"),
        ("bake.py", shot, ["--targets", "Ball", "--frames", "1", "3", "--npz",
                           str(tmp_path / "x.npz")], "'Ball' is not bound"),
        ("bake.py", shot, ["--targets", "Ball", "--frames", "3", "1", "--npz",
                           str(tmp_path / "x.npz")], "END (1) is before START (3)"),
        ("bake.py", shot, ["--targets", "Ball", "--frames", "1", "3"], "one of the arguments"),
    ]
    if mode == "subprocess":  # the Blender way opens the file before the script runs
        cases.append(("bake.py", tmp_path / "nothing.blend",
                      ["--targets", "Ball", "--frames", "1", "3", "--npz", "x.npz"],
                      "no such file"))
    for script, blend, args, message in cases:
        code, out = run(mode, script, blend, args, capfd)
        assert code == 2, (args, out)
        assert message in out, (args, out)
        assert f"{script}: error: " in out
    assert leftovers(tmp_path) == [] and not (tmp_path / "x.npz").exists()


def test_bind_goes_above_a_trailing_subdivision_and_warns_of_one_it_cannot(scene, tmp_path,
                                                                         capfd):
    """A farm binds then renders: Ball ends in a Subdivision (MVC Cage goes above it, said);
    Pebble has one that MVC Cage, placed there by hand, stays below (the trap, said)."""
    shot = tmp_path / "shot.blend"
    make_scene(shot)
    from mvc_cage_addon.blender import nodes

    for name in ("Ball", "Pebble"):
        subdivision = bpy.data.objects[name].modifiers.new("Subdivision", "SUBSURF")
        subdivision.levels, subdivision.render_levels = 1, 2
    nodes.add_modifier(bpy.data.objects["Pebble"])
    bpy.ops.wm.save_mainfile()
    code, out = run("subprocess", "bind.py", shot, ["--cage", "Cage", "--targets", "Ball",
                                                    "Pebble", "--output",
                                                    str(tmp_path / "out.blend")], capfd)
    assert code == 0, out
    lines = [line for line in out.splitlines() if "'Subdivision'" in line]
    assert lines == ["  note: 'Ball': MVC Cage goes above 'Subdivision': the mesh is bound as "
                     "modelled and 'Subdivision' subdivides the deformed mesh, in the viewport "
                     "and in renders",
                     "  warning: 'Pebble': 'Subdivision' above MVC Cage: level 1 in the "
                     "viewport, level 2 in renders, so renders pass the mesh through "
                     "undeformed; move 'Subdivision' below MVC Cage, or give it the same "
                     "level in both"], out
    assert "bound 'Ball': 162 vertices" in out  # as modelled, not subdivided


@pytest.mark.parametrize("mode", MODES)
def test_failures_exit_1_and_leave_outputs_as_they_were(scene, tmp_path, capfd, mode):
    # A bind that cannot be done (an open cage): exit 1, nothing saved.
    shot = tmp_path / "open.blend"
    make_scene(shot, open_cage=True)
    before = shot.read_bytes()
    code, out = run(mode, "bind.py", shot, ["--cage", "Cage", "--targets", "Ball"], capfd)
    assert code == 1, out
    assert "bind.py: error: cannot bind 'Ball': " in out and "open" in out
    assert shot.read_bytes() == before and leftovers(tmp_path) == []

    # A bake whose binding is frozen at some frame (the cage gained a vertex): exit 1 naming the
    # frame; the .npz already there is left as it was.
    make_scene(tmp_path / "shot.blend")
    code, out = run(mode, "bind.py", tmp_path / "shot.blend",
                    ["--cage", "Cage", "--targets", "Ball"], capfd)
    assert code == 0, out
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "shot.blend"))
    bpy.data.objects["Cage"].data.vertices.add(1)
    bpy.ops.wm.save_mainfile()
    npz = tmp_path / "cache.npz"
    npz.write_bytes(b"previous cache")
    code, out = run(mode, "bake.py", tmp_path / "shot.blend",
                    ["--targets", "Ball", "--frames", "1", "4", "--npz", str(npz)], capfd)
    assert code == 1, out
    error = [line for line in out.splitlines() if line.startswith("bake.py: error:")]
    assert len(error) == 1 and "frame 1: 'Ball': " in error[0] and "frozen" in error[0], out
    assert "Traceback" not in out
    assert npz.read_bytes() == b"previous cache" and leftovers(tmp_path) == []
    abc = tmp_path / "shot.abc"
    code, out = run(mode, "bake.py", tmp_path / "shot.blend",
                    ["--targets", "Ball", "--frames", "1", "4", "--alembic", str(abc)], capfd)
    assert code == 1 and not abc.exists() and leftovers(tmp_path) == [], out


def test_an_interrupted_write_leaves_the_old_output_and_no_partial_file(tmp_path):
    sys.path.insert(0, str(SCRIPTS))
    import _blend_files

    output = tmp_path / "cache.npz"
    output.write_bytes(b"previous")
    with pytest.raises(KeyboardInterrupt):
        with _blend_files.atomic_output(output, ".npz") as temporary:
            temporary.write_bytes(b"half of it")
            assert temporary.parent == tmp_path and temporary.name.endswith(".partial.npz")
            raise KeyboardInterrupt
    assert output.read_bytes() == b"previous" and leftovers(tmp_path) == []
    with pytest.raises(_blend_files.Failure, match="nothing was written"):
        with _blend_files.atomic_output(output, ".npz"):
            pass  # a writer that wrote nothing
    assert output.read_bytes() == b"previous" and leftovers(tmp_path) == []
    with _blend_files.atomic_output(output, ".npz") as temporary:
        temporary.write_bytes(b"new")
    assert output.read_bytes() == b"new" and leftovers(tmp_path) == []


def test_a_bake_stopped_by_the_job_queue_leaves_no_output(bound_file, tmp_path):
    """SIGTERM mid-bake (a farm manager cancelling the task): exit 1, no .npz, no partial file."""
    import signal

    npz = tmp_path / "cache.npz"
    command = [sys.executable, str(SCRIPTS / "bake.py"), str(bound_file), "--targets", "Ball",
               "--frames", "1", "100000", "--npz", str(npz)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in process.stdout:
            if line.startswith("frame 1 (1/100000)"):
                break
        time.sleep(0.5)
        assert any(p.name.startswith(".cache.partial") for p in tmp_path.iterdir())
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=120)
    finally:
        process.kill()
    assert process.returncode == 1, err
    assert "bake.py: error: terminated (SIGTERM)" in err
    assert not npz.exists() and leftovers(tmp_path) == []


def test_bake_shape_keys_over_a_corrective_key_play_back_the_live_result(bound_file, tmp_path,
                                                                          capfd):
    """The target's own shape keys are part of the live result: the bake holds them, so they
    are muted for playback (else they would count twice)."""
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    ball = bpy.data.objects["Ball"]
    add_shape_key(ball, "Bulge", own_positions(ball) * [1.2, 1.0, 1.0]).value = 1.0
    bpy.ops.wm.save_mainfile()
    live = positions_per_frame(ball, (2, 4))
    code, out = run("blender", "bake.py", bound_file,
                    ["--targets", "Ball", "--frames", "2", "4", "--shape-keys"], capfd)
    assert code == 0, out
    bpy.ops.wm.open_mainfile(filepath=str(bound_file))
    ball = bpy.data.objects["Ball"]
    assert ball.data.shape_keys.key_blocks["Bulge"].mute
    played = positions_per_frame(ball, (2, 4))
    for frame in (2, 4):
        np.testing.assert_allclose(played[frame], live[frame], atol=1e-5)


EXTENSION_SCRIPT = r"""
import runpy, sys
import bpy, numpy as np
bpy.ops.extensions.package_install_files(filepath={zip!r}, repo="user_default",
                                         enable_on_install=True)
for obj in list(bpy.data.objects):
    bpy.data.objects.remove(obj)
bpy.ops.mesh.primitive_ico_sphere_add(radius=0.5)
bpy.context.active_object.name = "Ball"
bpy.ops.mesh.primitive_cube_add(size=2.0)
cage = bpy.context.active_object
cage.name = "Cage"
for frame, x in ((1, 0.0), (3, 1.0)):
    cage.location.x = x
    cage.keyframe_insert("location", frame=frame)
bpy.ops.wm.save_as_mainfile(filepath={blend!r})
for script, args in (("bind.py", ["--cage", "Cage", "--targets", "Ball"]),
                     ("bake.py", ["--targets", "Ball", "--frames", "1", "3", "--npz", {npz!r}])):
    path = {scripts!r} + "/" + script
    sys.argv = ["blender", "-b", {blend!r}, "--python", path, "--", *args]
    try:
        runpy.run_path(path, run_name="__main__")
    except SystemExit as done:
        assert done.code == 0, (script, done.code)
assert "mvc_cage_addon" not in sys.modules, "the checkout's add-on was imported"
assert "bl_ext.user_default.mvc_cage_addon.api" in sys.modules
print("EXTENSION-SCRIPTS-OK")
"""


def test_scripts_use_the_installed_extension(tmp_path):
    """A farm worker with the extension installed: the scripts use it, not a checkout."""
    build = subprocess.run([sys.executable, str(SCRIPTS / "build_extension.py"),
                            "--output-dir", str(tmp_path / "dist")],
                           capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout + build.stderr
    zip_path = build.stdout.strip().splitlines()[-1]
    environment = dict(os.environ)
    for variable in ("BLENDER_USER_CONFIG", "BLENDER_USER_SCRIPTS", "BLENDER_USER_EXTENSIONS",
                     "BLENDER_USER_DATAFILES"):
        environment[variable] = str(tmp_path / variable.lower())
    npz = tmp_path / "ball.npz"
    script = EXTENSION_SCRIPT.format(zip=zip_path, blend=str(tmp_path / "shot.blend"),
                                     npz=str(npz), scripts=str(SCRIPTS))
    done = run_python(script, cwd=tmp_path, env=environment)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "EXTENSION-SCRIPTS-OK" in done.stdout
    with np.load(npz) as cache:
        moved = cache["Ball"][2] - cache["Ball"][0]
    np.testing.assert_allclose(moved, np.tile([1.0, 0.0, 0.0], (len(moved), 1)), atol=1e-5)
