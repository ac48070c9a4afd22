# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""blender/storage.py: a binding saved in the .blend reopens in a fresh process."""

import subprocess
import sys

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
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    np.testing.assert_allclose(np.load(out_path), expected, atol=1e-6)
