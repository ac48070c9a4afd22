# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The extension zip builds, validates, installs into a temporary repository, enables and binds."""

import os
import subprocess
import sys

import pytest

pytest.importorskip("bpy")

from child_process import run_python  # noqa: E402

from conftest import ROOT  # noqa: E402

INSTALL_SCRIPT = r"""
import bpy, numpy as np
bpy.ops.extensions.package_install_files(filepath={zip!r}, repo="user_default",
                                         enable_on_install=True)
module = "bl_ext.user_default.mvc_cage_addon"
assert module in bpy.context.preferences.addons, list(bpy.context.preferences.addons.keys())
preferences = bpy.context.preferences.addons[module].preferences
assert preferences.memory_limit_mib == 4096
import importlib
api = importlib.import_module(module + ".api")
for obj in list(bpy.data.objects):
    bpy.data.objects.remove(obj)
bpy.ops.mesh.primitive_ico_sphere_add(radius=0.5)
target = bpy.context.active_object
bpy.ops.mesh.primitive_cube_add(size=2.0)
cage = bpy.context.active_object
target.mvc_cage.cage = cage
with bpy.context.temp_override(object=target, active_object=target):
    assert bpy.ops.mvc_cage.bind() == {{"FINISHED"}}
assert api.binding_info(target)["cage_vertices"] == 8
cage.location.x = 1.0
bpy.context.view_layer.update()
evaluated = target.evaluated_get(bpy.context.evaluated_depsgraph_get())
mesh = evaluated.to_mesh()
moved = np.array([v.co.x for v in mesh.vertices]) - np.array([v.co.x for v in target.data.vertices])
assert abs(moved - 1.0).max() < 1e-5, moved
print("INSTALLED-AND-BOUND")
"""


def test_built_zip_installs_enables_and_binds(tmp_path):
    build = subprocess.run([sys.executable, str(ROOT / "scripts" / "build_extension.py"),
                            "--output-dir", str(tmp_path / "dist")],
                           capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout + build.stderr
    zip_path = build.stdout.strip().splitlines()[-1]
    assert zip_path.endswith(".zip") and os.path.exists(zip_path)
    environment = dict(os.environ)
    for variable in ("BLENDER_USER_CONFIG", "BLENDER_USER_SCRIPTS", "BLENDER_USER_EXTENSIONS",
                     "BLENDER_USER_DATAFILES"):
        environment[variable] = str(tmp_path / variable.lower())
    # Run outside the checkout so that `mvc_cage_addon` cannot come from the source tree.
    done = run_python(INSTALL_SCRIPT.format(zip=zip_path), cwd=tmp_path,
                      env=environment)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "INSTALLED-AND-BOUND" in done.stdout
    installed = list((tmp_path / "blender_user_extensions").rglob("mvc_cage_addon/__init__.py"))
    assert installed, "the extension was not installed into the temporary user folder"
