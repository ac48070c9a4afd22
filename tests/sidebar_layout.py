# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The add-on's panels drawn into a recording layout (background bpy has no UI to draw into),
with the width each text gets in the sidebar at its factory width.

RecordingLayout takes the UILayout calls the panels make and checks them as Blender would
(the property exists on the data, the operator is registered); after the draw, `texts()`
gives every text the sidebar would show, with the pixels it takes (blf) and the pixels it gets.
How wide an item is follows Blender's panel layout (interface_layout.cc) as seen in a Blender
window: a column gives its width to each item, a box less its margins; a row gives each item
that is an icon alone its unit (20 pixels) and shares the rest in proportion to the other
items' estimates (10 units for an item with text: in panels the estimate does not depend on
the text); a split gives `factor` to its first column; with use_property_split a property's
label takes SPLIT_FACTOR of its row and everything else in the row shares the rest.
The paddings are mvc_cage_addon.blender.sidebar_text's, measured in a Blender window.
"""

from dataclasses import dataclass, field

import bpy

from mvc_cage_addon.blender import sidebar_text as st

UNIT = 20  # UI_UNIT_X at resolution scale 1.0
TEXT_ESTIMATE = 10 * UNIT  # ui_text_icon_width in a panel (vertical layouts): unit_x * 10
ICON_ESTIMATE = UNIT
ROW_GAP = 8  # between the items of a row that is not aligned (style->buttonspacex, generous)


@dataclass
class Text:
    """A text drawn in the sidebar: what it says, the pixels it takes and gets, and where."""

    text: str
    width: int
    budget: int
    where: str  # "label", "button", "checkbox", "split label", "value", "header"

    @property
    def fits(self) -> bool:
        return self.width <= self.budget


@dataclass
class Item:
    kind: str  # label, prop, operator, separator
    text: str = ""
    icon: str = "NONE"
    button: bool = False  # drawn as a button (operator, toggle, enum value)
    checkbox: bool = False
    split_label: str | None = None  # the property-split label, if any
    value_text: str = ""  # text shown in the value (an enum's item name)
    estimate: int = TEXT_ESTIMATE
    split_value: bool = False  # a checkbox in the value column of a property split


_FUNCTIONS = bpy.types.UILayout.bl_rna.functions
_ICONS = set(_FUNCTIONS["label"].parameters["icon"].enum_items.keys())
_ATTRIBUTES = {prop.identifier for prop in bpy.types.UILayout.bl_rna.properties}
_ALIGNMENTS = set(bpy.types.UILayout.bl_rna.properties["alignment"].enum_items.keys())


def _check_call(function: str, keywords: dict) -> None:
    """As Blender checks a UILayout call: known keyword arguments, known icons."""
    parameters = _FUNCTIONS[function].parameters
    unknown = set(keywords) - set(parameters.keys())
    assert not unknown, f"UILayout.{function} has no parameter {sorted(unknown)}"
    icon = keywords.get("icon")
    assert icon is None or icon in _ICONS, f"unknown icon {icon!r}"


def _operator_label(idname: str) -> str:
    module, name = idname.split(".")
    operator = getattr(getattr(bpy.ops, module), name)
    return operator.get_rna_type().name  # raises if the operator is not registered


class OperatorProperties:
    """What layout.operator returns: its properties must exist on the operator."""

    def __init__(self, idname: str):
        object.__setattr__(self, "_rna", getattr(getattr(bpy.ops, idname.split(".")[0]),
                                                 idname.split(".")[1]).get_rna_type())

    def __setattr__(self, name, value):
        assert name in self._rna.properties, f"{self._rna.identifier} has no property {name}"


@dataclass
class RecordingLayout:
    """The subset of bpy.types.UILayout the panels use, recorded."""

    kind: str = "column"  # column, row, box, split
    align: bool = False
    factor: float = 0.0
    children: list = field(default_factory=list)
    use_property_split: bool = False
    use_property_decorate: bool = True
    enabled: bool = True
    active: bool = True
    alert: bool = False
    alignment: str = "EXPAND"
    scale_x: float = 1.0
    scale_y: float = 1.0

    def __setattr__(self, name, value):
        # The recorder's own fields, or UILayout's properties (a typo would raise in Blender).
        assert name in ("kind", "align", "factor", "children") or name in _ATTRIBUTES, name
        assert name != "alignment" or value in _ALIGNMENTS, value
        object.__setattr__(self, name, value)

    # -- sub-layouts --------------------------------------------------------------------------
    def _sub(self, kind, align=False, factor=0.0):
        sub = RecordingLayout(kind=kind, align=align, factor=factor,
                              use_property_split=self.use_property_split,
                              use_property_decorate=self.use_property_decorate)
        self.children.append(sub)
        return sub

    def row(self, align=False, heading="", **keywords):
        _check_call("row", keywords)
        assert not heading, "headings are not modelled"
        return self._sub("row", align)

    def column(self, align=False, heading="", **keywords):
        _check_call("column", keywords)
        assert not heading, "headings are not modelled"
        return self._sub("column", align)

    def box(self):
        return self._sub("box")

    def split(self, factor=0.0, align=False):
        return self._sub("split", align, factor)

    # -- items --------------------------------------------------------------------------------
    def label(self, text="", icon="NONE", **keywords):
        _check_call("label", {**keywords, "icon": icon})
        assert isinstance(text, str)
        self.children.append(Item("label", text, icon, estimate=_estimate(text, icon)))

    def separator(self, factor=1.0, **keywords):
        _check_call("separator", keywords)
        self.children.append(Item("separator", estimate=0))

    def operator(self, idname, text=None, icon="NONE", **keywords):
        _check_call("operator", {**keywords, "icon": icon})
        label = _operator_label(idname) if text is None else text
        self.children.append(Item("operator", label, icon, button=True,
                                  estimate=_estimate(label, icon)))
        return OperatorProperties(idname)

    def prop(self, data, name, text=None, icon="NONE", toggle=None, expand=False, slider=False,
             icon_only=False, **keywords):
        _check_call("prop", {**keywords, "icon": icon})
        rna = data.bl_rna.properties.get(name)
        assert rna is not None, f"{data.bl_rna.identifier} has no property {name}"
        label = rna.name if text is None else text
        if icon_only:
            label = ""
        kind = rna.type
        if kind == "ENUM" and expand:  # one button per item, sharing the row
            for entry in rna.enum_items:
                self.children.append(Item("prop", entry.name, "NONE", button=True,
                                          estimate=_estimate(entry.name, "NONE")))
            return
        item = Item("prop", label, icon, estimate=_estimate(label, icon))
        if kind == "BOOLEAN":
            if toggle or (icon != "NONE" and not label):
                item.button = True
            else:
                item.checkbox = True
        elif kind == "ENUM" and not expand:
            value = getattr(data, name)
            item.value_text = next((entry.name for entry in rna.enum_items
                                    if entry.identifier == value), "")
        if self.use_property_split and label:
            assert not item.button, f"{name}: a toggle with use_property_split is not modelled"
            if item.checkbox:
                item.split_value = True
            else:
                item.split_label, item.text = label, ""
        self.children.append(item)

    def prop_search(self, data, name, search_data, search_name, text=None, icon="NONE",
                    **keywords):
        _check_call("prop_search", {**keywords, "icon": icon})
        rna = data.bl_rna.properties.get(name)
        assert rna is not None, f"{data.bl_rna.identifier} has no property {name}"
        assert search_data.bl_rna.properties.get(search_name) is not None, search_name
        label = rna.name if text is None else text
        item = Item("prop", label, icon, estimate=_estimate(label, icon))
        if self.use_property_split and label:
            item.split_label, item.text = label, ""
        self.children.append(item)


def _estimate(text: str, icon: str) -> int:
    return ICON_ESTIMATE if not text and icon != "NONE" else TEXT_ESTIMATE


# -- widths ---------------------------------------------------------------------------------------

def _layout_estimate(node) -> int:
    if isinstance(node, Item):
        return node.estimate
    estimates = [_layout_estimate(child) for child in node.children]
    if not estimates:
        return 0
    return sum(estimates) if node.kind == "row" else max(estimates)


def _item_texts(item: Item, width: float, decorate: bool, out: list) -> None:
    if item.kind == "separator":
        return
    if item.split_label is not None:
        label_width = st.SPLIT_FACTOR * width
        out.append(Text(item.split_label, st.text_width(item.split_label),
                        int(label_width) - st.LABEL_PADDING, "split label"))
        value = width - label_width - (UNIT if decorate else 0)
        if item.value_text:
            # A drop-down: the item's name, and the arrow at the right.
            out.append(Text(item.value_text, st.text_width(item.value_text),
                            int(value) - st.BUTTON_PADDING - UNIT, "value"))
        return
    if item.value_text:
        out.append(Text(item.value_text, st.text_width(item.value_text),
                        int(width) - st.BUTTON_PADDING - UNIT, "value"))
    if not item.text:
        return
    icon = st.ICON_WIDTH if item.icon != "NONE" else 0
    if item.checkbox and item.split_value:
        value = width - st.SPLIT_FACTOR * width - (UNIT if decorate else 0)
        budget = int(value) - st.CHECKBOX_WIDTH - st.LABEL_PADDING
        where = "checkbox"
    elif item.checkbox:
        budget = int(width) - st.CHECKBOX_WIDTH - st.LABEL_PADDING
        where = "checkbox"
    elif item.button:
        budget = int(width) - st.BUTTON_PADDING - icon
        where = "button"
    else:
        budget = int(width) - st.LABEL_PADDING - icon
        where = "label"
    out.append(Text(item.text, st.text_width(item.text), budget, where))


def _split_row(layout, width: float) -> tuple[float, list] | None:
    """With use_property_split, the first property in a row with a label takes the label column
    of the whole row, and the row's other items go to the value column (Blender's
    ui_item_prop_split_layout_hack)."""
    for index, child in enumerate(layout.children):
        if isinstance(child, Item) and child.split_label is not None:
            return index, child
    return None


def _layout_texts(layout: RecordingLayout, width: float, out: list) -> None:
    decorate = layout.use_property_split and layout.use_property_decorate
    children = layout.children
    if layout.kind == "box":
        width -= st.BOX_MARGINS
    if layout.kind in ("column", "box"):
        for child in children:
            _node_texts(child, width, decorate, out)
        return
    if layout.kind == "split":
        if not children:
            return
        first = layout.factor * width if layout.factor else width / len(children)
        rest = (width - first) / max(len(children) - 1, 1)
        for number, child in enumerate(children):
            _node_texts(child, first if number == 0 else rest, decorate, out)
        return
    # A row.
    split = _split_row(layout, width) if layout.use_property_split else None
    if split is not None:
        index, item = split
        label_width = st.SPLIT_FACTOR * width
        out.append(Text(item.split_label, st.text_width(item.split_label),
                        int(label_width) - st.LABEL_PADDING, "split label"))
        value_width = width - label_width - (UNIT if decorate else 0)
        value_item = Item(item.kind, "", item.icon, value_text=item.value_text,
                          estimate=item.estimate)
        children = children[:index] + [value_item] + children[index + 1:]
        width = value_width
        decorate = False
    # An icon alone keeps its unit (seen in a Blender window: a label, two icon toggles and a
    # number field in a row; the label and the field shared what the icons left).
    fixed = [isinstance(child, Item) and child.estimate == ICON_ESTIMATE for child in children]
    estimates = [_layout_estimate(child) for child in children]
    gaps = 0 if layout.align else ROW_GAP * (len(children) - 1)
    shared = width - gaps - sum(e for e, f in zip(estimates, fixed) if f)
    total = sum(e for e, f in zip(estimates, fixed) if not f) or 1
    for child, estimate, is_fixed in zip(children, estimates, fixed):
        _node_texts(child, estimate if is_fixed else shared * estimate / total, decorate, out)


def _node_texts(node, width: float, decorate: bool, out: list) -> None:
    if isinstance(node, Item):
        _item_texts(node, width, decorate, out)
    else:
        _layout_texts(node, width, out)


def texts(layout: RecordingLayout, width: float) -> list[Text]:
    """Every text of a recorded layout drawn `width` pixels wide, with its budget."""
    out = []
    _layout_texts(layout, width, out)
    return out


def labels(layout: RecordingLayout) -> list[tuple[str, str]]:
    """(text, icon) of every label, in drawing order."""
    found = []

    def walk(node):
        if isinstance(node, Item):
            if node.kind == "label":
                found.append((node.text, node.icon))
        else:
            for child in node.children:
                walk(child)

    walk(layout)
    return found


def messages(layout: RecordingLayout, icons: bool = False) -> list:
    """The texts of labels with wrapped lines joined (sidebar_text.draw_message puts them in a
    column of their own): what a message says, whatever the width it was wrapped to; with
    icons, (text, icon of its first line) pairs."""
    found = []

    def walk(node):
        if isinstance(node, Item):
            if node.kind == "label":
                found.append((node.text, node.icon))
            return
        if node.kind == "column" and node.align and node.children and all(
                isinstance(child, Item) and child.kind == "label" for child in node.children):
            found.append((" ".join(child.text for child in node.children),
                          node.children[0].icon))
            return
        for child in node.children:
            walk(child)

    walk(layout)
    return found if icons else [text for text, _icon in found]


def operators(layout: RecordingLayout) -> list[str]:
    """The texts of the operator buttons drawn."""
    found = []

    def walk(node):
        if isinstance(node, Item):
            if node.kind == "operator":
                found.append(node.text)
        else:
            for child in node.children:
                walk(child)

    walk(layout)
    return found


# -- the panels -----------------------------------------------------------------------------------

@dataclass
class DrawnPanel:
    cls: type
    layout: RecordingLayout
    header: Text


def addon_panels() -> list[type]:
    """The add-on's panel classes, parents before their sub-panels (registration order)."""
    from mvc_cage_addon import blender

    return [cls for cls in blender.classes if issubclass(cls, bpy.types.Panel)]


def draw_sidebar(obj, region_width: int = st.DEFAULT_REGION_WIDTH) -> list[DrawnPanel]:
    """Draw every add-on panel shown with obj active (sub-panels as if open), as Blender would:
    poll, then draw into a fresh layout."""
    bpy.context.view_layer.objects.active = obj
    drawn, shown = [], set()
    with bpy.context.temp_override(active_object=obj, object=obj):
        context = bpy.context
        for cls in addon_panels():
            parent = getattr(cls, "bl_parent_id", "")
            if parent and parent not in shown:
                continue
            if hasattr(cls, "poll") and not cls.poll(context):
                continue
            shown.add(cls.__name__)
            layout = RecordingLayout()
            # A stand-in for the panel Blender makes: its layout, label and what draw() calls.
            panel = type("Panel", (), {"layout": layout, "bl_label": cls.bl_label,
                                       "draw_split": getattr(cls, "draw_split", None)})()
            cls.draw(panel, context)
            margins = st.SUBPANEL_HEADER_MARGINS if parent else st.HEADER_MARGINS
            width = st.panel_width(region_width)
            header = Text(cls.bl_label, st.text_width(cls.bl_label), width - margins, "header")
            drawn.append(DrawnPanel(cls, layout, header))
    return drawn


def sidebar_texts(obj, region_width: int = st.DEFAULT_REGION_WIDTH) -> list[Text]:
    """Every text the sidebar shows with obj active, headers included."""
    found = []
    for panel in draw_sidebar(obj, region_width):
        found.append(panel.header)
        found += texts(panel.layout, st.panel_width(region_width))
    return found


def sidebar_messages(obj, icons: bool = False) -> list:
    """messages() of every panel shown with obj active."""
    return [found for panel in draw_sidebar(obj) for found in messages(panel.layout, icons)]
