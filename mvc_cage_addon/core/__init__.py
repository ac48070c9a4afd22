# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Numpy-only core: mean value coordinates, their gradients and Hessians (no bpy here)."""
