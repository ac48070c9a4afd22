# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""blender/handlers.py: undo and redo drop the session state that names objects (state.py) and
keep the solvers."""


import numpy as np
import pytest

bpy = pytest.importorskip("bpy")


from blender_helpers import evaluated_positions, move_control  # noqa: E402
from test_live_update import driven_target  # noqa: E402
from test_rigidify_objects import (  # noqa: E402
    bound_character,
    pin,
)

from mvc_cage_addon.blender import rigidify as glue  # noqa: E402
from mvc_cage_addon.blender import (  # noqa: E402
    state,
)


def test_undo_drops_the_session_state_and_keeps_the_solvers(scene, monkeypatch):
    """Undo restores ID data (binding, carrier) but not the session state: the undo_post handler
    drops what names objects, so that the next update rewrites the carrier, and keeps the
    solvers, keyed by the rest cage's content.  (The undo operator itself needs a window:
    bpy.ops.ed.undo.poll() fails under the bpy module, so Blender's call of the handlers after
    Ctrl+Z is made here.)"""
    from mvc_cage_addon.core import rigidify as core_rigidify

    rng = np.random.default_rng(6)
    cage, target = bound_character(rng)
    pin(cage, range(8))
    glue.rigidify(cage)
    cage.location = (0.5, 0.0, 0.0)
    bpy.context.view_layer.update()
    good = evaluated_positions(target)
    state.live_solved["marker"] = b""
    # What an undo step could leave: the carrier as it was at another cage pose.
    carrier = target.mvc_cage.carrier
    carrier.data.vertices.foreach_set("co", np.zeros(3 * len(carrier.data.vertices), np.float32))
    carrier.data.update()
    built = []
    real = core_rigidify.CageSolver.__init__

    def counting(self, *args, **kwargs):
        built.append(1)
        real(self, *args, **kwargs)

    monkeypatch.setattr(core_rigidify.CageSolver, "__init__", counting)
    for handler in list(bpy.app.handlers.undo_post):
        handler(bpy.context.scene)
    assert "marker" not in state.live_solved
    bpy.context.view_layer.update()
    np.testing.assert_allclose(evaluated_positions(target), good, atol=1e-6)
    glue.rigidify(cage)
    assert built == []  # the content-keyed solver was reused


def test_undo_drops_the_registry_and_the_driven_settings_which_are_found_again(scene):
    """The registry's lists, the driven settings found on the last frame change and the node
    group's socket tables name objects: undo drops them, and the next frame change finds them
    in the file again, so that a driven Strength still follows its control."""
    target, rest, control = driven_target()
    assert state.registered.objects == {target.session_uid: target}
    assert state.animated.driven == {target.session_uid: {"strength"}}
    assert state.socket_identifiers
    for handler in list(bpy.app.handlers.undo_post):
        handler(bpy.context.scene)
    assert not state.registered.built and state.registered.objects == {}
    assert state.animated.driven == {} and state.socket_identifiers == {}
    bpy.context.scene.frame_set(2)
    move_control(control, 0.6)  # the driven setting is synced on the update
    np.testing.assert_allclose(evaluated_positions(target), rest + [0.6, 0.0, 0.0], atol=1e-5)
    assert state.registered.objects == {target.session_uid: target}
