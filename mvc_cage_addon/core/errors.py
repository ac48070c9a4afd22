# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Exceptions of the core: bad cages, rigidify problems that cannot be posed, cancelled
computations."""


class CageError(ValueError):
    """The cage or the points are not valid input; the message names the offending elements."""


class ComputationCancelled(Exception):
    """The progress callback returned False; no partial result is returned."""


class RigidifyError(CageError):
    """A rigidify or fit-to-shape problem that cannot be posed: nothing constrained, every
    vertex pinned, NaN in a pin or handle, a frame handle on the cage surface, or a cage too thin
    for the sample margin.  A subclass of CageError (and so of ValueError)."""


class DistortionError(CageError):
    """Distortion maps that cannot be written: the target is not bound (in the current format),
    in edit mode, has another vertex count than bound, or the maps were cancelled."""
