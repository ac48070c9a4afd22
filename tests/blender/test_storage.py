# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""blender/storage.py: a binding saved in the .blend reopens in a fresh process."""


import numpy as np
import pytest

bpy = pytest.importorskip("bpy")


from blender_helpers import (  # noqa: E402
    FRESH_PROCESS_REOPEN,
    box_cage,
    evaluated_positions,
    own_positions,
    sphere_target,
)
from child_process import run_python  # noqa: E402

from mvc_cage_addon import (  # noqa: E402
    api,
)

from conftest import (  # noqa: E402
    ROOT,
)

REOPEN_SCRIPT = FRESH_PROCESS_REOPEN + r"""
bpy.context.scene.frame_set(5)
np.save({out_path!r}, evaluated(bpy.data.objects["Target"]))
"""


def test_save_and_reopen_in_a_fresh_process(scene, tmp_path):
    target, cage = sphere_target(), box_cage()
    api.bind(target, cage)
    for frame, z in ((1, 0.0), (10, 1.0)):
        cage.location = (0.0, 0.0, z)
        cage.keyframe_insert("location", frame=frame)
    bpy.context.scene.frame_set(5)
    expected = evaluated_positions(target)
    assert np.abs(expected - own_positions(target)).max() > 0.1
    path = str(tmp_path / "bound.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    out_path = str(tmp_path / "positions.npy")
    script = REOPEN_SCRIPT.format(root=str(ROOT), path=path, out_path=out_path)
    done = run_python(script)
    assert done.returncode == 0, done.stdout + done.stderr
    np.testing.assert_allclose(np.load(out_path), expected, atol=1e-6)


HELD_ONCE_SCRIPT = r"""
import ctypes, sys
sys.path.insert(0, {root!r}); sys.path.insert(0, {tests!r})
import bpy, numpy as np
import mvc_cage_addon
mvc_cage_addon.register()
from mvc_cage_addon import api
from blender_helpers import mesh_object, reset_scene
from cages import icosphere

def resident():
    ctypes.CDLL("libc.so.6").malloc_trim(0)  # freed temporaries back to the system first
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS"):
            return int(line.split()[1]) * 1024

reset_scene()
points = np.random.default_rng(3).uniform(-0.5, 0.5, (50_000, 3))
target = mesh_object("Cloud", points)
cage = mesh_object("Cage", *icosphere(3))
bpy.context.view_layer.update()
before = resident()
info = api.bind(target, cage)
for x in (0.01, 0.02):  # re-evaluations of the target (the evaluated copy made anew)
    cage.location.x = x
    bpy.context.view_layer.update()
print("HELD", resident() - before, info["memory_bytes"])
"""


def test_the_weights_are_held_once_in_memory(tmp_path):
    """Resident memory after binding and moving the cage: the weights once (the evaluated copy
    of the object must not hold a second copy), plus the small per-vertex state."""
    from conftest import ROOT

    script = HELD_ONCE_SCRIPT.format(root=str(ROOT), tests=str(ROOT / "tests"))
    done = run_python(script)
    assert done.returncode == 0, done.stdout + done.stderr
    held, weights = map(int, done.stdout.split("HELD")[1].split())
    assert weights == 50_000 * 642 * 4
    assert held < 1.5 * weights, (held / 2**20, weights / 2**20)
