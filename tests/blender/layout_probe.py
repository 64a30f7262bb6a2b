"""A stand-in for bpy.types.UILayout that checks what a draw() asks for, for headless tests.

Background Blender draws no UI, so a typo in an icon, an operator id or a property name would only
show up in front of an animator. RecordingLayout accepts the UILayout calls our panels use, checks
each against Blender's own RNA (icons enum, registered operators, properties of the data) and
records the text shown. Use it inside run_in_blender snippets:

    from layout_probe import RecordingLayout
    layout = RecordingLayout(); SomePanel.draw(SimpleNamespace(layout=layout), bpy.context)
    layout.texts, layout.operators
"""
from types import SimpleNamespace

import bpy

_FILTER_ITEM = 1 << 30  # UILST_FLT_ITEM: Blender's "show this row" flag of UIList.filter_items
_ICONS = set(bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items.keys())


def _check_icon(icon: str) -> None:
    if icon not in _ICONS:
        raise AssertionError(f"unknown icon {icon!r}")


def _check_operator(idname: str) -> None:
    category, _, name = idname.partition(".")
    if name not in dir(getattr(bpy.ops, category)):
        raise AssertionError(f"operator {idname!r} is not registered")


class _OperatorProperties:
    """What layout.operator() returns: assignments must name real operator properties."""

    def __init__(self, idname: str):
        category, _, name = idname.partition(".")
        object.__setattr__(self, "_names", set(getattr(getattr(bpy.ops, category), name)
                                               .get_rna_type().properties.keys()))

    def __setattr__(self, key, value):
        if key not in self._names:
            raise AssertionError(f"operator has no property {key!r}")
        object.__setattr__(self, key, value)


class RecordingLayout:
    def __init__(self, root: "RecordingLayout | None" = None):
        self._root = root or self
        if root is None:
            self.texts: list[str] = []
            self.operators: list[str] = []
            self.props: list[str] = []
            self.lists: list[str] = []
            self.list_rows: list[str] = []

    def _child(self, *args, **kwargs) -> "RecordingLayout":
        return type(self)(self._root)

    row = column = box = split = _child

    def label(self, *, text: str = "", icon: str = 'NONE', **kwargs) -> None:
        _check_icon(icon)
        self._root.texts.append(text)

    def operator(self, idname: str, *, text: str | None = None, icon: str = 'NONE', **kwargs):
        _check_icon(icon)
        _check_operator(idname)
        self._root.operators.append(idname)
        if text:
            self._root.texts.append(text)
        return _OperatorProperties(idname)

    def operator_menu_enum(self, idname: str, property: str, *, text: str | None = None, icon: str = 'NONE',
                           **kwargs) -> None:
        """A drop-down of an operator's enum property: both must exist."""
        self.operator(idname, text=text, icon=icon)
        category, _, name = idname.partition(".")
        if property not in getattr(getattr(bpy.ops, category), name).get_rna_type().properties.keys():
            raise AssertionError(f"operator {idname!r} has no property {property!r}")

    def prop(self, data, name: str, *, icon: str = 'NONE', **kwargs) -> None:
        _check_icon(icon)
        if name not in data.bl_rna.properties.keys():
            raise AssertionError(f"{data.bl_rna.identifier} has no property {name!r}")
        self._root.props.append(name)

    def prop_search(self, data, name: str, search_data, search_name: str, *, icon: str = 'NONE', **kwargs) -> None:
        self.prop(data, name, icon=icon)
        if search_name not in search_data.bl_rna.properties.keys():
            raise AssertionError(f"{search_data.bl_rna.identifier} has no collection {search_name!r}")

    def template_list(self, list_type: str, list_id: str, data, name: str, active_data, active_name: str, **kwargs):
        """Checks the names, then runs the list's filter_items and draw_item the way Blender does:
        the shown rows (their names, in display order) go to `list_rows`."""
        ui_list = getattr(bpy.types, list_type)
        for owner, prop in ((data, name), (active_data, active_name)):
            if prop not in owner.bl_rna.properties.keys():
                raise AssertionError(f"{owner.bl_rna.identifier} has no property {prop!r}")
        items = list(getattr(data, name))
        getattr(active_data, active_name)  # the highlighted row's getter must work
        stand_in = SimpleNamespace(bitflag_filter_item=_FILTER_ITEM, filter_name="", use_filter_invert=False,
                                   use_filter_sort_alpha=False, use_filter_sort_reverse=False)
        flags, order = ui_list.filter_items(stand_in, bpy.context, data, name) if hasattr(ui_list, "filter_items") else ([], [])
        flags = flags or [_FILTER_ITEM] * len(items)
        order = order or list(range(len(items)))
        shown = sorted((position, index) for index, position in enumerate(order) if flags[index] & _FILTER_ITEM)
        self._root.lists.append(list_type)
        for _position, index in shown:
            self._root.list_rows.append(items[index].name)
            ui_list.draw_item(stand_in, bpy.context, self, data, items[index], 'NONE', active_data, active_name, index)

    def separator(self, **kwargs) -> None:
        pass

    def progress(self, *, text: str = "", **kwargs) -> None:
        self._root.texts.append(text)
