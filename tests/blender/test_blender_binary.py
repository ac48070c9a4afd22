# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The batch scripts in a real Blender binary, as a farm runs them:
`blender -b FILE --python scripts/X.py -- ARGS`, their exit codes and their one-line errors.

Collected only when MVC_CAGE_BLENDER names the command of a Blender binary (conftest.py; the
test matrix sets it to build/matrix/blender, Debian trixie's Blender 4.3.2); the pytest process
itself needs only numpy.  The expected positions come from the core (mean value coordinates of
the rest pose) and from the add-on's api inside the same Blender."""

import json
import os
import re
import shlex
import subprocess
from pathlib import Path

import numpy as np
import pytest

from mvc_cage_addon.core.cage import prepare_cage
from mvc_cage_addon.core.inside import points_inside
from mvc_cage_addon.core.mvc import mean_value_coordinates

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = ROOT / "scripts"
BLENDER = shlex.split(os.environ.get("MVC_CAGE_BLENDER", ""))
# A Blender run past this is taken as hung.
TIMEOUT_SECONDS = 180
TOLERANCE = 1e-5

pytestmark = pytest.mark.skipif(not BLENDER, reason="MVC_CAGE_BLENDER names no Blender binary "
                                                    "(bash scripts/dev.sh test-matrix sets it)")

# Ball (an icosphere of radius 0.6) in a box cage whose top leans and lifts from frame 1 to 10
# (a shape key); the cage's bottom corners and corner 7 are pinned ("mvc_pin"), and the Ball has a
# shape key "Wide" (scaled 1.25 in x) for fit.py.
SETUP = r"""
import sys, bpy
sys.path.insert(0, {root!r})
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=2, radius=0.6)
ball = bpy.context.object
ball.name = "Ball"
ball.shape_key_add(name="Basis")
wide = ball.shape_key_add(name="Wide")
for point in wide.data:
    point.co.x *= 1.25
box = [(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
mesh = bpy.data.meshes.new("Cage")
mesh.from_pydata(box, [], quads)
cage = bpy.data.objects.new("Cage", mesh)
bpy.context.scene.collection.objects.link(cage)
cage.vertex_groups.new(name="mvc_pin").add([i for i, p in enumerate(box) if p[2] < 0] + [7],
                                           1.0, "REPLACE")
cage.shape_key_add(name="Basis")
pose = cage.shape_key_add(name="Pose")
for point in pose.data:
    if point.co.z > 0:
        point.co.x += 0.4
        point.co.z += 0.3
for frame, value in ((1, 0.0), (10, 1.0)):
    pose.value = value
    pose.keyframe_insert("value", frame=frame)
bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, 10
bpy.ops.wm.save_as_mainfile(filepath={path!r})
"""

# Prints one JSON line: per frame the cage's and the Ball's evaluated positions, the rest pose,
# the cage's triangles, the add-on's view of the Ball, and what this Blender build has.
INSPECT = r"""
import json, sys, bpy
sys.path.insert(0, {root!r})
import mvc_cage_addon
mvc_cage_addon.register()
from mvc_cage_addon import api
from mvc_cage_addon.blender import compat

def evaluated(obj):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    mesh = obj.evaluated_get(depsgraph).to_mesh()
    positions = [list(v.co) for v in mesh.vertices]
    obj.evaluated_get(depsgraph).to_mesh_clear()
    return positions

ball, cage = bpy.data.objects["Ball"], bpy.data.objects["Cage"]
cage.data.calc_loop_triangles()
out = {{"version": list(bpy.app.version), "alembic": compat.has_alembic_exporter(),
       "ball_rest": [list(v.co) for v in ball.data.vertices],
       "cage_own": [list(v.co) for v in cage.data.vertices],
       "triangles": [list(t.vertices) for t in cage.data.loop_triangles],
       "info": api.binding_info(ball),
       "shape_keys": [k.name for k in ball.data.shape_keys.key_blocks]
                     if ball.data.shape_keys else [],
       "cage_keys": [k.name for k in cage.data.shape_keys.key_blocks]
                    if cage.data.shape_keys else [],
       "frames": {{}}}}
if {rigidify!r}:
    out["rigidified"] = [list(map(float, p)) for p in
                         api.rigidify(cage, rigidity=1.0, write=False)["vertices"]]
for frame in {frames!r}:
    bpy.context.scene.frame_set(frame)
    out["frames"][frame] = {{"cage": evaluated(cage), "ball": evaluated(ball)}}
print("INSPECT " + json.dumps(out, default=str))
"""


def blender(*args: str) -> subprocess.CompletedProcess:
    """Run the Blender binary in the background with `args`, within TIMEOUT_SECONDS."""
    return subprocess.run([*BLENDER, "-b", *args], capture_output=True, text=True,
                          timeout=TIMEOUT_SECONDS, cwd=ROOT)


def run_script(blend: Path, script: str, *args: str) -> subprocess.CompletedProcess:
    return blender(str(blend), "--python", str(SCRIPTS / script), "--", *args)


def run_python(code: str, blend: Path | None = None) -> subprocess.CompletedProcess:
    done = blender(*([str(blend)] if blend else []), "--python-exit-code", "1",
                   "--python-expr", code)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done


def inspect(blend: Path, frames=(1,), rigidify=False) -> dict:
    done = run_python(INSPECT.format(root=str(ROOT), frames=list(frames), rigidify=rigidify),
                      blend)
    line = next(x for x in done.stdout.splitlines() if x.startswith("INSPECT "))
    found = json.loads(line[len("INSPECT "):])
    found["frames"] = {int(k): {name: np.array(v) for name, v in frame.items()}
                       for k, frame in found["frames"].items()}
    return found


def error_lines(done: subprocess.CompletedProcess, script: str) -> list[str]:
    return [x for x in done.stderr.splitlines() if x.startswith(f"{script}: error:")]


def weights_of(found: dict) -> np.ndarray:
    """(n, 8) mean value coordinates of the Ball's rest positions in the rest cage."""
    rest_cage = np.array(found["cage_own"], float)
    return mean_value_coordinates(rest_cage, np.array(found["triangles"]),
                                  np.array(found["ball_rest"], float), order=0).weights


@pytest.fixture(scope="module")
def shot(tmp_path_factory) -> Path:
    """The scene saved by the binary itself (its own file version)."""
    path = tmp_path_factory.mktemp("binary") / "shot.blend"
    run_python(SETUP.format(root=str(ROOT), path=str(path)))
    assert path.is_file()
    return path


@pytest.fixture(scope="module")
def bound(shot, tmp_path_factory) -> Path:
    output = tmp_path_factory.mktemp("bound") / "bound.blend"
    done = run_script(shot, "bind.py", "--cage", "Cage", "--targets", "Ball", "--output",
                      str(output))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "binding 1/1: 'Ball'" in done.stdout and f"wrote {output}" in done.stdout
    return output


def test_bind_saves_a_binding_that_deforms_in_the_binary(bound):
    found = inspect(bound, frames=(1, 7))
    assert found["info"] is not None and found["info"]["status"] == ""
    weights = weights_of(found)
    for frame in (1, 7):
        expected = weights @ found["frames"][frame]["cage"]
        np.testing.assert_allclose(found["frames"][frame]["ball"], expected, atol=TOLERANCE)
    moved = found["frames"][7]["ball"] - found["frames"][1]["ball"]
    assert np.abs(moved).max() > 0.1


def test_bake_npz_in_the_binary(bound, tmp_path):
    npz = tmp_path / "ball.npz"
    done = run_script(bound, "bake.py", "--targets", "Ball", "--frames", "2", "9", "--npz",
                      str(npz))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    found = inspect(bound, frames=(2, 9))
    weights = weights_of(found)
    with np.load(npz) as cache:
        assert list(cache["frames"]) == list(range(2, 10))
        baked = cache["Ball"]
    assert baked.shape == (8, len(found["ball_rest"]), 3)
    for index, frame in ((0, 2), (7, 9)):
        np.testing.assert_allclose(baked[index], weights @ found["frames"][frame]["cage"],
                                   atol=TOLERANCE)


def test_bake_shape_keys_in_the_binary(bound, tmp_path):
    output = tmp_path / "baked.blend"
    done = run_script(bound, "bake.py", "--targets", "Ball", "--frames", "1", "4",
                      "--shape-keys", "--output", str(output))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    found = inspect(output, frames=(1, 3))
    assert [f"MVC bake {f}" for f in (1, 2, 3, 4)] == [
        name for name in found["shape_keys"] if name.startswith("MVC bake ")]
    expected = inspect(bound, frames=(3,))["frames"][3]["ball"]
    # The live deformation is off: frame 3 plays its baked shape key.
    np.testing.assert_allclose(found["frames"][3]["ball"], expected, atol=TOLERANCE)


# Corner 7 of the cage (a pin) lifted by 0.5, in the mesh and its Basis shape key.
LIFT_PIN = r"""
import bpy
cage = bpy.data.objects["Cage"]
for points in (cage.data.vertices, cage.data.shape_keys.key_blocks["Basis"].data):
    points[7].co.z += 0.5
bpy.ops.wm.save_as_mainfile(filepath={path!r})
"""


def test_rigidify_in_the_binary(bound, tmp_path):
    lifted = tmp_path / "lifted.blend"
    run_python(LIFT_PIN.format(path=str(lifted)), bound)
    before = inspect(lifted, rigidify=True)
    output = tmp_path / "solved.blend"
    done = run_script(lifted, "rigidify.py", "--cage", "Cage", "--rigidity", "1", "--output",
                      str(output))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "'Cage': solved" in done.stdout
    solved = inspect(output)["frames"][1]["cage"]
    np.testing.assert_allclose(solved, before["rigidified"], atol=1e-5)
    start = before["frames"][1]["cage"]
    pins = np.flatnonzero((start[:, 2] < 0) | (np.arange(8) == 7))
    np.testing.assert_allclose(solved[pins], start[pins], atol=1e-6)
    free = np.setdiff1d(np.arange(8), pins)
    assert np.abs(solved[free] - start[free]).max() > 0.05  # the free corners followed the pin


def test_fit_to_a_shape_key_in_the_binary(bound, tmp_path):
    output = tmp_path / "fitted.blend"
    done = run_script(bound, "fit.py", "--target", "Ball", "--shape-key", "Wide", "--output",
                      str(output))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    found = inspect(output)
    wide = np.array(found["ball_rest"]) * [1.25, 1.0, 1.0]
    # A scaling is reproduced exactly by a scaled box cage: the Ball now looks like "Wide".
    np.testing.assert_allclose(found["frames"][1]["ball"], wide, atol=1e-4)


def test_usage_errors_exit_2_with_one_line_in_the_binary(bound, tmp_path):
    missing = run_script(bound, "bind.py", "--cage", "Cage", "--targets", "Nobody", "--output",
                         str(tmp_path / "x.blend"))
    assert missing.returncode == 2, missing.stdout[-2000:] + missing.stderr[-2000:]
    lines = error_lines(missing, "bind.py")
    assert len(lines) == 1 and "Nobody" in lines[0], missing.stderr
    assert "Traceback" not in missing.stderr + missing.stdout
    inverted = run_script(bound, "bake.py", "--targets", "Ball", "--frames", "9", "2", "--npz",
                          str(tmp_path / "x.npz"))
    assert inverted.returncode == 2, inverted.stdout[-2000:] + inverted.stderr[-2000:]
    lines = error_lines(inverted, "bake.py")
    assert len(lines) == 1 and "9" in lines[0], inverted.stderr
    assert not list(tmp_path.iterdir())


def test_alembic_says_whether_this_blender_has_the_exporter(bound, tmp_path):
    abc = tmp_path / "ball.abc"
    done = run_script(bound, "bake.py", "--targets", "Ball", "--frames", "1", "3", "--alembic",
                      str(abc))
    if inspect(bound)["alembic"]:
        assert done.returncode == 0 and abc.is_file(), done.stderr[-2000:]
        return
    assert done.returncode == 2, done.stdout[-2000:] + done.stderr[-2000:]
    lines = error_lines(done, "bake.py")
    assert len(lines) == 1 and "this Blender has no Alembic exporter" in lines[0], done.stderr
    assert "could not be found" not in done.stdout + done.stderr and not abc.exists()


# What a generated cage looks like inside the binary: the Ball's and the cage's world positions,
# the cage's triangles and draw type, the Ball's binding, the distances from the Ball's
# vertices to the cage (mathutils' BVH, not the generator's own measure), and the Ball after
# the cage's top vertex is lifted by 0.3.
INSPECT_GENERATED = r"""
import json, sys, bpy
sys.path.insert(0, {root!r})
import mvc_cage_addon
mvc_cage_addon.register()
from mathutils.bvhtree import BVHTree
from mvc_cage_addon import api

def evaluated_world(obj):
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    positions = [list(obj.matrix_world @ v.co) for v in evaluated.to_mesh().vertices]
    evaluated.to_mesh_clear()
    return positions

ball, cage = bpy.data.objects["Ball"], bpy.data.objects["Ball_cage"]
cage.data.calc_loop_triangles()
cage_world = [list(cage.matrix_world @ v.co) for v in cage.data.vertices]
triangles = [list(t.vertices) for t in cage.data.loop_triangles]
tree = BVHTree.FromPolygons(cage_world, triangles, all_triangles=True)
ball_world = evaluated_world(ball)
out = {{"objects": sorted(o.name for o in bpy.data.objects), "display": cage.display_type,
       "ball_own": [list(v.co) for v in ball.data.vertices], "cage_world": cage_world,
       "cage_own": [list(v.co) for v in cage.data.vertices], "triangles": triangles,
       "ball_world": ball_world, "distances": [tree.find_nearest(p)[3] for p in ball_world],
       "info": api.binding_info(ball)}}
top = max(range(len(cage.data.vertices)), key=lambda i: cage.data.vertices[i].co.z)
cage.data.vertices[top].co.z += 0.3
cage.data.update()
bpy.context.view_layer.update()
out["top"] = top
out["cage_moved"] = [list(v.co) for v in cage.data.vertices]
out["ball_moved"] = [list(v.co) for v in ball.evaluated_get(
    bpy.context.evaluated_depsgraph_get()).to_mesh().vertices]
print("GENERATED " + json.dumps(out, default=str))
"""

REPORT_LINE = re.compile(r"generated 'Ball_cage': (\d+) vertices, mesh-to-cage distance "
                         r"([\d.e+-]+) to ([\d.e+-]+) \(margin ([\d.e+-]+)\), cage/mesh volume "
                         r"([\d.]+), ([\d.]+) s")


def test_generate_cage_binds_and_saves_in_the_binary(shot, tmp_path):
    output = tmp_path / "generated.blend"
    done = run_script(shot, "generate_cage.py", "--targets", "Ball", "--vertices", "40",
                      "--margin", "0.05", "--bind", "--output", str(output))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "Traceback" not in done.stdout + done.stderr
    # Progress in tenths, never going back, up to 100%.
    percents = [int(m) for m in re.findall(r"^  (\d+)% \(\w+\)$", done.stdout, re.MULTILINE)]
    assert percents == sorted(percents) and percents[-1] == 100 and len(percents) >= 4, percents
    report = REPORT_LINE.search(done.stdout)
    assert report is not None, done.stdout
    bound = re.search(r"bound 'Ball': (\d+) of (\d+) vertices inside", done.stdout)
    assert bound is not None and bound.group(1) == bound.group(2), done.stdout
    assert f"wrote {output}" in done.stdout and sorted(p.name for p in tmp_path.iterdir()) == [
        "generated.blend"]

    run = run_python(INSPECT_GENERATED.format(root=str(ROOT)), output)
    line = next(x for x in run.stdout.splitlines() if x.startswith("GENERATED "))
    found = json.loads(line[len("GENERATED "):])
    # One new cage object (besides the binding's own "... MVC positions" carrier), as wire.
    assert [n for n in found["objects"] if "MVC positions" not in n] == ["Ball", "Ball_cage",
                                                                         "Cage"]
    assert found["display"] == "WIRE"
    cage_world = np.array(found["cage_world"])
    triangles = np.array(found["triangles"])
    ball_world = np.array(found["ball_world"])
    # A cage the bind accepts, about 40 vertices, around every vertex at the margin.
    prepare_cage(cage_world, triangles)
    assert 20 <= len(cage_world) <= 50 and int(report.group(1)) == len(cage_world)
    assert points_inside(cage_world, triangles, ball_world).all()
    distances = np.array(found["distances"])
    assert distances.min() >= 0.05 * (1 - 1e-6)
    # The report line's figures are the ones measured here.
    assert float(report.group(2)) == pytest.approx(distances.min(), rel=1e-3)
    assert float(report.group(3)) == pytest.approx(distances.max(), rel=1e-3)
    assert float(report.group(4)) == 0.05
    info = found["info"]
    assert int(bound.group(2)) == len(ball_world) == info["inside"]
    assert info["cage"] == "Ball_cage" and info["status"] == ""
    # Bound and deforming: a cage vertex moved, the Ball follows its mean value coordinates.
    weights = mean_value_coordinates(np.array(found["cage_own"]), triangles,
                                     np.array(found["ball_own"]), order=0).weights
    expected = weights @ np.array(found["cage_moved"])
    np.testing.assert_allclose(found["ball_moved"], expected, atol=TOLERANCE)
    assert np.abs(expected - np.array(found["ball_own"])).max() > 0.01


# The shot with a second ball far from the first: one 5-vertex cage cannot hold both.
ADD_FAR_BALL = r"""
import bpy
bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=2, radius=0.3, location=(3.0, 0.0, 0.0))
bpy.context.object.name = "Far"
bpy.ops.wm.save_as_mainfile(filepath={path!r})
"""


def test_generate_cage_that_cannot_be_met_leaves_nothing_in_the_binary(shot, tmp_path):
    source = tmp_path / "far.blend"
    run_python(ADD_FAR_BALL.format(path=str(source)), shot)
    before = source.read_bytes()
    output = tmp_path / "out.blend"
    for extra in (["--output", str(output)], []):  # to another file, and over itself
        done = run_script(source, "generate_cage.py", "--targets", "Ball", "Far", "--vertices",
                          "5", "--margin", "0.05", "--bind", *extra)
        assert done.returncode == 1, done.stdout[-3000:] + done.stderr[-3000:]
        lines = error_lines(done, "generate_cage.py")
        assert len(lines) == 1, done.stderr
        assert re.search(r"cannot generate the cage: .*fewest reached was \d+", lines[0]), lines
        assert "Traceback" not in done.stdout + done.stderr
        assert source.read_bytes() == before and not output.exists()
        assert sorted(p.name for p in tmp_path.iterdir()) == ["far.blend"]
