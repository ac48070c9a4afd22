# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Exceptions of the core: bad cages and cancelled computations."""


class CageError(ValueError):
    """The cage or the points are not valid input; the message names the offending elements."""


class ComputationCancelled(Exception):
    """The progress callback returned False; no partial result is returned."""
