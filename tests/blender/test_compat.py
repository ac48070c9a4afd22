# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""What differs between Blender versions (blender/compat.py), seen from the running one, and
files saved by this version opened by the others (the test matrix names their interpreters in
MVC_CAGE_OTHER_PYTHONS, separated by os.pathsep; each is a command line; without it conftest.py
leaves that test out)."""

import json
import os
import shlex
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import evaluated_positions, mesh_object, own_positions  # noqa: E402
from child_process import run_python  # noqa: E402

from mvc_cage_addon import api  # noqa: E402
from mvc_cage_addon.blender import compat, nodes  # noqa: E402

from cages import icosphere  # noqa: E402
from conftest import ROOT  # noqa: E402

BOX = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
QUADS = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
OTHER_PYTHONS = [shlex.split(command) for command in
                 os.environ.get("MVC_CAGE_OTHER_PYTHONS", "").split(os.pathsep) if command]


def bound_scene():
    """Ball bound to a box cage that moves up by 1 from frame 1 to 11, Strength 0.5, masked by
    the vertex group "Upper" (the vertices above z = 0): (ball, cage)."""
    vertices, faces = icosphere(2)
    ball = mesh_object("Ball", 0.6 * vertices, faces)
    cage = mesh_object("Cage", BOX, QUADS)
    upper = ball.vertex_groups.new(name="Upper")
    upper.add([int(i) for i in np.flatnonzero(vertices[:, 2] > 0)], 1.0, "REPLACE")
    api.bind(ball, cage)
    ball.mvc_cage.strength = 0.5
    ball.mvc_cage.vertex_group = "Upper"
    for frame, z in ((1, 0.0), (11, 1.0)):
        cage.location = (0.0, 0.0, z)
        cage.keyframe_insert("location", frame=frame)
    return ball, cage


def test_modifier_inputs_go_through_the_api_this_version_has(scene):
    ball, _ = bound_scene()
    bpy.context.scene.frame_set(11)
    modifier = nodes.find_modifier(ball)
    strength = nodes.socket_identifier("Strength", modifier.node_group)
    mask = nodes.socket_identifier("Mask", modifier.node_group)
    if compat.MODIFIER_INPUTS_ARE_RNA:  # 5.2+: a modifier holds no ID properties
        with pytest.raises(TypeError):
            modifier.keys()
        assert getattr(modifier.properties.inputs, strength).value == pytest.approx(0.5)
    else:
        assert modifier[strength] == pytest.approx(0.5)
        assert modifier[mask + "_attribute_name"] == "Upper"
    assert compat.modifier_input(modifier, strength) == pytest.approx(0.5)
    assert compat.modifier_input_attribute(modifier, mask) == "Upper"
    # What the user sees: the upper half moved by half the cage's lift, the lower half stayed.
    moved = evaluated_positions(ball) - own_positions(ball)
    upper = own_positions(ball)[:, 2] > 0
    np.testing.assert_allclose(moved[upper], [[0.0, 0.0, 0.5]] * upper.sum(), atol=1e-5)
    np.testing.assert_allclose(moved[~upper], 0.0, atol=1e-6)
    # An unchanged value is not written again (it would re-evaluate the modifier).
    assert not compat.set_modifier_input(modifier, strength, 0.5)
    assert compat.set_modifier_input(modifier, strength, 0.25)
    assert not compat.set_modifier_input_attribute(modifier, mask, "Upper")


def test_os_exit_only_for_the_bpy_4_x_modules():
    assert compat.IS_MODULE  # the suite runs on the bpy module
    assert compat.UNSAFE_SHUTDOWN == (compat.VERSION[0] == 4)


def test_the_bpy_module_has_the_alembic_exporter():
    assert compat.has_alembic_exporter()


def test_a_script_ends_without_hanging_and_keeps_its_exit_code(tmp_path):
    """A child with the add-on registered (its shutdown would hang on the 4.5 module and crash
    on 4.2) ends in time with the exit code its script chose."""
    register = f"import sys\nsys.path.insert(0, {str(ROOT)!r})\nimport bpy, mvc_cage_addon\n" \
               "mvc_cage_addon.register()\n"
    done = run_python(register + "print('ran', bpy.app.version_string)\nraise SystemExit(3)",
                      timeout=120)
    assert done.returncode == 3 and "ran" in done.stdout, done.stderr[-2000:]
    failed = run_python(register + "raise ValueError('boom')", timeout=120)
    assert failed.returncode == 1 and "ValueError: boom" in failed.stderr


READ_BACK = r"""
import json, sys
sys.path.insert(0, {root!r})
import bpy
import mvc_cage_addon
mvc_cage_addon.register()
from mvc_cage_addon import api
try:
    bpy.ops.wm.open_mainfile(filepath={path!r})
except RuntimeError as error:
    print("RESULT " + json.dumps({{"version": list(bpy.app.version), "unreadable": str(error)}}))
    raise SystemExit(0)
ball = bpy.data.objects["Ball"]
bpy.context.scene.frame_set(11)
depsgraph = bpy.context.evaluated_depsgraph_get()
mesh = ball.evaluated_get(depsgraph).to_mesh()
positions = [list(v.co) for v in mesh.vertices]
ball.evaluated_get(depsgraph).to_mesh_clear()
print("RESULT " + json.dumps({{"version": list(bpy.app.version), "positions": positions,
                             "status": api.binding_info(ball)["status"],
                             "strength": ball.mvc_cage.strength,
                             "vertex_group": ball.mvc_cage.vertex_group}}))
"""


@pytest.mark.skipif(not OTHER_PYTHONS, reason="MVC_CAGE_OTHER_PYTHONS is empty (set by "
                                              "bash scripts/dev.sh test-matrix)")
@pytest.mark.parametrize("python", OTHER_PYTHONS, ids=[" ".join(p)[-40:] for p in OTHER_PYTHONS])
def test_a_file_saved_here_deforms_the_same_in_another_version(scene, tmp_path, python):
    ball, _ = bound_scene()
    bpy.context.scene.frame_set(11)
    expected = evaluated_positions(ball)
    path = tmp_path / f"saved-by-{bpy.app.version_string.split()[0]}.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    done = run_python(READ_BACK.format(root=str(ROOT), path=str(path)), python=python)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    line = next(x for x in done.stdout.splitlines() if x.startswith("RESULT "))
    result = json.loads(line[len("RESULT "):])
    reader = tuple(result["version"])
    if "unreadable" in result:
        # Blender itself: releases before 4.5 cannot read the .blend header of 5.0 and later
        # (compat.READS_BLEND_FILES_OF_5 there).
        assert reader < (4, 5) and compat.VERSION >= (5, 0), result["unreadable"]
        assert "not a blend file" in result["unreadable"]
        return
    assert result["status"] == "" and result["vertex_group"] == "Upper"
    assert result["strength"] == pytest.approx(0.5)
    np.testing.assert_allclose(np.array(result["positions"]), expected, atol=1e-5)


def test_other_pythons_are_commands():
    """The matrix's variable names runnable interpreters (a broken entry fails here, once)."""
    for python in OTHER_PYTHONS:
        done = subprocess.run([*python, "-c", "import sys; print(sys.version_info[0])"],
                              capture_output=True, text=True, timeout=120)
        assert done.stdout.strip() == "3", (python, done.stderr[-1000:])
    assert sys.version_info[0] == 3
