# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""MVC Cage Deform: bind a mesh to a triangle cage with exact 3D mean value coordinates.

The numpy core (``mvc_cage_addon.core``) needs no Blender; the Blender glue is imported only when
the add-on is registered, so ``import mvc_cage_addon.core.mvc`` works in a plain Python.
"""


def register() -> None:
    from . import blender

    blender.register()


def unregister() -> None:
    from . import blender

    blender.unregister()
