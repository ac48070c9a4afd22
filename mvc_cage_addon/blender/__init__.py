# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Blender glue: the one registration site of the add-on's classes, settings and handlers.

Settings are in props.py, operators in operators/, the N-panel in panels.py, the application
handlers in handlers.py and the session state in state.py.
"""

import bpy

from . import handlers, panels, props, state, threads, versioning

# Aliased: the package's own modules rigidify and distortion must keep their names here.
from .operators import bind as bind_operators
from .operators import distortion as distortion_operators
from .operators import fit as fit_operators
from .operators import generate_cage as generate_operators
from .operators import rigidify as rigidify_operators

# Registered in this order, unregistered in the reverse one (property groups before the
# settings and operators that use them, panels last).
classes = (
    props.MVCCageSettings,
    props.MVCRigidifySettings,
    props.MVCHandleSettings,
    props.MVCCagePreferences,
    bind_operators.MVC_CAGE_OT_bind,
    bind_operators.MVC_CAGE_OT_unbind,
    bind_operators.MVC_CAGE_OT_add_cage,
    bind_operators.MVC_CAGE_OT_select_targets,
    rigidify_operators.MVC_CAGE_OT_rigidify,
    rigidify_operators.MVC_CAGE_OT_add_handle,
    fit_operators.MVC_CAGE_OT_fit_to_shape,
    fit_operators.MVC_CAGE_OT_fit_frames,
    distortion_operators.MVC_CAGE_OT_distortion_maps,
    props.MVCGenerateSettings,
    generate_operators.MVC_CAGE_OT_generate_cage,
    panels.MVC_CAGE_PT_panel,
    panels.MVC_CAGE_PT_cage_check,
    panels.MVC_CAGE_PT_binding,
    panels.MVC_CAGE_PT_rigidify,
    panels.MVC_CAGE_PT_rigidify_solver,
    panels.MVC_CAGE_PT_handle,
    panels.MVC_CAGE_PT_fit,
    panels.MVC_CAGE_PT_generate,
)


def register() -> None:
    for cls in classes:
        bpy.utils.register_class(cls)
    for owner, name, group, override in props.POINTERS:
        setattr(owner, name, bpy.props.PointerProperty(type=group, override=override))
    handlers.register()
    if isinstance(bpy.data, bpy.types.BlendData):  # not while Blender starts (restricted)
        versioning.update_settings()  # enabled in a session with a file already open


def unregister() -> None:
    handlers.unregister()
    for owner, name, _group, _override in reversed(props.POINTERS):
        delattr(owner, name)
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
    state.clear_on_load()
    threads.shutdown_pool()
