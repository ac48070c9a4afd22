# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Pieces the add-on's panels and modal operators share: the sidebar tab and the modal timer."""


class SidebarPanel:
    """Mixin of the add-on's panels: the "MVC Cage" tab of the 3D view's sidebar (N-panel)."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "MVC Cage"


# Seconds between two timer events of a modal operator: its steps run on these events.
TIMER_SECONDS = 0.01


def run_modal(operator, context) -> set:
    """Start operator's modal loop (a timer in operator._timer, then its modal handler)."""
    window_manager = context.window_manager
    operator._timer = window_manager.event_timer_add(TIMER_SECONDS, window=context.window)
    window_manager.modal_handler_add(operator)
    return {"RUNNING_MODAL"}


def remove_timer(operator, context) -> None:
    """Remove operator._timer if it is running (every way out of a modal loop)."""
    if operator._timer is not None:
        context.window_manager.event_timer_remove(operator._timer)
        operator._timer = None
