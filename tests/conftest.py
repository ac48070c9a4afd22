import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))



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
