# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Where the sidebar cuts a label: the calibration rows drawn by sidebar_scenes.py in a Blender
window (capture_sidebar.py --calibrate measures them) and by tests/blender/test_sidebar_text.py
for the width model's budget of the same rows.  Needs bpy (and blf for the texts), not the
add-on.
"""

import bpy

# Each context draws rows of text of growing width (blf.dimensions with the UI font at 11 px, the
# default widget text at resolution scale 1.0); capture_sidebar.py --calibrate finds the widest
# row drawn whole. (lowest, highest) widths in pixels, around where the cut is expected.
CALIBRATION = {
    "label": (190, 262), "icon": (170, 242), "box": (180, 252), "operator": (180, 252),
    "operator_half": (70, 142), "split_label": (50, 122), "checkbox": (170, 242),
    "split_checkbox": (90, 162), "box_split_label": (40, 112), "row_label_half": (70, 142),
    "subpanel_label": (180, 252), "header": (170, 242), "subpanel_header": (150, 222),
}
STEP = 3


def text_of_width(width: int, prefix: str) -> tuple[str, int]:
    """A text whose UI width is close to width (at most 1 px over when no closer exists)."""
    import blf

    blf.size(0, 11)
    text = prefix
    while blf.dimensions(0, text + "n")[0] <= width:
        text += "n"
    while blf.dimensions(0, text + "i")[0] <= width:
        text += "i"
    return text, int(blf.dimensions(0, text)[0])


def calibration_rows(context: str) -> list[tuple[str, int]]:
    low, high = CALIBRATION[context]
    return [text_of_width(width, f"{width} ") for width in range(low, high + 1, STEP)]


def calibration_layout(layout, context: str):
    """The layout the rows of context go in: layout itself, a box of it, with property split,
    as context says."""
    if context in ("box", "box_split_label"):
        layout = layout.box()
    if context in ("split_label", "split_checkbox", "box_split_label"):
        layout.use_property_split = True
        layout.use_property_decorate = False
    return layout


def draw_calibration_row(layout, context: str, text: str) -> None:
    """One row of text drawn as context draws it: a label, a button (beside another), a
    property's name."""
    scene = bpy.context.scene
    if context in ("label", "box", "subpanel_label"):
        layout.label(text=text)
    elif context == "icon":
        layout.label(text=text, icon="ERROR")
    elif context == "operator":
        layout.operator("wm.url_open", text=text)
    elif context == "operator_half":
        row = layout.row(align=True)
        row.operator("wm.url_open", text=text)
        row.operator("wm.url_open", text="B")
    elif context == "row_label_half":
        row = layout.row(align=True)
        row.label(text=text)
        row.label(text="B")
    elif context in ("split_label", "box_split_label"):
        layout.prop(scene, "frame_current", text=text)
    else:  # checkbox, split_checkbox
        layout.prop(scene.render, "use_simplify", text=text)


def draw_calibration(layout, context: str, rows) -> None:
    """The rows ((text, width) pairs) of a calibration context, in its layout."""
    layout = calibration_layout(layout, context)
    for text, _width in rows:
        draw_calibration_row(layout, context, text)
