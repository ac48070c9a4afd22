# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Bring the settings of files saved by earlier versions of the add-on up to date, on loading.

Version 0 (up to the add-on of December 2026) kept the bound mesh's settings Cache Jacobians,
Distortion Maps, Colour Map and Sequence in Object.mvc_rigidify; they are Object.mvc_cage's
now.  Their old places stay registered, hidden (props.MovedSettings), so that their saved values
can be read: each value set there is moved and the old place cleared, so a file is brought up
to date once, and a file saved afterwards holds each setting in one place.

Handles saved before their rest frame was kept relative to the cage (Object.mvc_handle
.rest_frame) hold it in world space only (rest_matrix): it is taken relative to the cage as the
file has it on loading, the closest to when the handle was added that the file still knows.
"""

import bpy
import numpy as np

# The bound mesh's settings that moved from Object.mvc_rigidify to Object.mvc_cage.
MOVED_TO_MESH_SETTINGS = ("cache_jacobians", "distortion_maps", "distortion_color", "fit_source")


def update_object(obj) -> list[str]:
    """Move obj's settings saved in their old places; returns the names moved."""
    old = obj.mvc_rigidify
    moved = [name for name in MOVED_TO_MESH_SETTINGS if old.is_property_set(name)]
    for name in moved:
        setattr(obj.mvc_cage, name, getattr(old, name))
        old.property_unset(name)
    return moved


def update_handle(obj) -> bool:
    """Give a handle saved with only its world rest frame its frame in the cage's space; True
    when it changed."""
    handle = obj.mvc_handle
    if obj.type != "EMPTY" or handle.cage is None or handle.is_property_set("rest_frame") \
            or not handle.is_property_set("rest_matrix"):
        return False
    world = np.array(handle.rest_matrix, dtype=np.float64).reshape(4, 4)
    cage = np.array(handle.cage.matrix_world, dtype=np.float64)
    handle.rest_frame = (np.linalg.inv(cage) @ world).ravel()
    return True


def update_settings() -> int:
    """Bring every local object's settings up to date; returns how many objects changed.

    Linked objects are left as their library has them (they cannot be written here)."""
    changed = 0
    for obj in bpy.data.objects:
        if obj.library is None and (bool(update_object(obj)) | update_handle(obj)):
            changed += 1
    return changed
