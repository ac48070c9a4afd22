# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

import os
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
for tier in ("core", "blender"):  # test modules import helpers of their tier's other modules
    sys.path.insert(0, str(Path(__file__).resolve().parent / tier))


# Whole modules of long tests: the 60-digit reference, the soak, the scripts and the extension in
# subprocesses, renders.  Single long tests carry @pytest.mark.slow themselves.
SLOW_MODULES = {"test_mvc_reference", "test_soak", "test_scripts_batch",
                "test_scripts_rigidify_fit", "test_scripts_bake_exact", "test_extension_package",
                "test_readme_pictures", "test_render", "test_blender_binary"}



# Checks that need more than this interpreter, collected only when the test matrix provides it
# (bash scripts/dev.sh test-matrix): the default run then has nothing to skip.
# - test_blender_binary.py: a Blender binary, named by MVC_CAGE_BLENDER;
# - the cross-version file tests: other versions' interpreters, in MVC_CAGE_OTHER_PYTHONS.
NEEDS_MATRIX = {"test_blender_binary.py": "MVC_CAGE_BLENDER"}
CROSS_VERSION_TEST = "test_a_file_saved_here_deforms_the_same_in_another_version"


def pytest_ignore_collect(collection_path, config):
    variable = NEEDS_MATRIX.get(collection_path.name)
    if variable is not None and not os.environ.get(variable):
        return True
    return None


def pytest_collection_modifyitems(config, items):
    """Mark every test with its tier: "core" (tests/core, numpy only) or "blender"
    (tests/blender, the bpy module), unless it is "slow" (then it is in neither quick tier:
    `pytest -m core` stays under a minute).  Without the matrix's other interpreters, the
    cross-version file test is deselected, not skipped."""
    if not os.environ.get("MVC_CAGE_OTHER_PYTHONS"):
        deselected = [item for item in items if item.originalname == CROSS_VERSION_TEST]
        if deselected:
            config.hook.pytest_deselected(items=deselected)
            items[:] = [item for item in items if item.originalname != CROSS_VERSION_TEST]
    for item in items:
        if Path(str(item.fspath)).stem in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
        if item.get_closest_marker("slow") is not None:
            continue
        tier = Path(str(item.fspath)).parent.name
        if tier in ("core", "blender"):
            item.add_marker(getattr(pytest.mark, tier))


def pytest_sessionfinish(session, exitstatus):
    session.config.mvc_exit_status = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """Where the bpy module hangs or crashes in its own shutdown (compat.UNSAFE_SHUTDOWN), leave
    once pytest has reported everything, with pytest's exit status."""
    if "bpy" not in sys.modules:
        return
    from mvc_cage_addon.blender import compat

    if compat.UNSAFE_SHUTDOWN:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(getattr(config, "mvc_exit_status", 1))


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)


@pytest.fixture(scope="session")
def addon():
    """The add-on registered from the checkout (once per test session)."""
    bpy = pytest.importorskip("bpy")
    import mvc_cage_addon

    if not hasattr(bpy.types.Object, "mvc_cage"):
        mvc_cage_addon.register()
    yield mvc_cage_addon


@pytest.fixture
def scene(addon):
    from blender_helpers import reset_scene

    reset_scene()
    yield


def cage_params(*names):
    """pytest parameters for the named cages of cages.CATALOGUE (ids: their names)."""
    from cages import CATALOGUE

    return [pytest.param(CATALOGUE[name], id=name) for name in names]


@pytest.fixture
def scalar_rows(monkeypatch):
    """served(order, n) -> (n,) bool, True for the rows that the scalar path served in the
    evaluations at that order (of n points) since the test started (chunks.path_hook)."""
    from mvc_cage_addon.core import chunks

    records = []
    monkeypatch.setattr(chunks, "path_hook",
                        lambda order, rows, scalar: records.append((order, rows, scalar)))

    def served(order: int, n: int) -> np.ndarray:
        mask = np.zeros(n, dtype=bool)
        seen = np.zeros(n, dtype=bool)
        for recorded_order, rows, scalar in records:
            if recorded_order == order:
                mask[rows] = scalar
                seen[rows] = True
        assert seen.all(), "path_hook did not report every row"
        return mask

    return served
