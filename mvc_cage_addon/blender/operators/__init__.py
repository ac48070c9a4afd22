# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The add-on's operators, one module per feature; registered from blender/__init__.py."""
