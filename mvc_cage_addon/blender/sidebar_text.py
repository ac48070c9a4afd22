# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""How much text fits a line of the sidebar, and messages wrapped to fit it.

Widths are pixels at resolution scale 1.0, text widths Blender's own (blf.dimensions with the
UI font at its widget size, 11 pixels; the same numbers in a Blender window and in background
bpy).  The constants below were measured in a Blender 4.3.2 window at the factory sidebar width
(its region 291 pixels wide): scripts/capture_sidebar.py --calibrate draws rows of text of
growing width in each layout context and finds the widest drawn whole; the results are in
tests/data/sidebar_calibration.json, and tests/test_sidebar_text.py checks that these constants
give each of them.

A label's text gets its item's width less LABEL_PADDING, less ICON_WIDTH with an icon; a
button's less BUTTON_PADDING; a checkbox's less CHECKBOX_WIDTH and LABEL_PADDING.  With
use_property_split the label column is SPLIT_FACTOR of the width (less LABEL_PADDING) and
the value column the rest.  A box takes BOX_MARGINS.
"""

import math

FONT_SIZE = 11  # pixels: the widget text's 11 points at 72 dpi (resolution scale 1.0)
DEFAULT_REGION_WIDTH = 291  # the 3D view's sidebar in the factory startup file
PANEL_MARGINS = 51  # region width - a panel's layout width (margins, the tabs)
BOX_MARGINS = 10
LABEL_PADDING = 6
BUTTON_PADDING = 8
ICON_WIDTH = 25
CHECKBOX_WIDTH = 21
SPLIT_FACTOR = 0.4
HEADER_MARGINS = 33  # a panel's header: the arrow left, the drag grip right (text runs under it)
SUBPANEL_HEADER_MARGINS = 24


def text_width(text: str) -> int:
    """Pixels the text takes in the sidebar at resolution scale 1.0."""
    import blf

    blf.size(0, FONT_SIZE)
    return math.ceil(blf.dimensions(0, text)[0])


def region_width(context) -> float:
    """The sidebar's width at resolution scale 1.0 while a panel draws; the factory width
    where there is no sidebar (background mode, a recorded draw)."""
    region = getattr(context, "region", None)
    if region is None or region.type != "UI":
        return DEFAULT_REGION_WIDTH
    # The resolution scale with the display's DPI; 0 in background mode.
    return region.width / (context.preferences.system.ui_scale or 1.0)


def panel_width(region: float = DEFAULT_REGION_WIDTH) -> int:
    """A panel's layout width in a sidebar region that wide."""
    return int(region) - PANEL_MARGINS


def label_budget(width: float, icon: bool = False) -> int:
    """The text width a label of that item width shows whole."""
    return int(width) - LABEL_PADDING - (ICON_WIDTH if icon else 0)


def wrap(text: str, budget: int) -> list[str]:
    """text in lines of at most budget pixels, broken at spaces (a word wider than a line is
    broken where it must)."""
    lines, line = [], ""
    for word in text.split():
        candidate = f"{line} {word}" if line else word
        if text_width(candidate) <= budget:
            line = candidate
            continue
        if line:
            lines.append(line)
        while text_width(word) > budget:
            cut = len(word) - 1
            while cut > 1 and text_width(word[:cut]) > budget:
                cut -= 1
            lines.append(word[:cut])
            word = word[cut:]
        line = word
    if line:
        lines.append(line)
    return lines


def draw_message(layout, context, text: str, icon: str = "NONE", in_box: bool = False) -> None:
    """A message as labels wrapped to the sidebar's width (Blender has no wrapping label):
    the icon on the first line, the next lines indented under its text."""
    width = panel_width(region_width(context)) - (BOX_MARGINS if in_box else 0)
    has_icon = icon != "NONE"
    column = layout.column(align=True)
    for number, line in enumerate(wrap(text, label_budget(width, has_icon))):
        column.label(text=line, icon=(icon if number == 0 else "BLANK1") if has_icon else "NONE")
