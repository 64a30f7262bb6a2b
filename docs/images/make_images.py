"""Draw the 3DiFACE sidebar tab as a diagram, from what its panels really draw.

Background Blender has no UI to take a screenshot of. This script opens the file `make demo`
saves (out/demo/demo.blend: the demo head, the demo clip as a sound strip, four takes) in a
throw-away Blender with the built extension installed as a user installs it, calls every panel's
own draw() with a layout that records each call (rows, columns, boxes, labels, buttons, fields,
the takes list with its rows), and paints that record into a PNG with Blender's own font (blf)
and image writer (imbuf). Labels, button texts, field names and values are the ones the panels
drew; the widget shapes and colours only imitate Blender's default theme, and icons are not
drawn (a button that shows only an icon gets a circled number, named in the legend).

    make demo                                   # once: writes out/demo/demo.blend
    .venv/bin/python docs/images/make_images.py     # docs/images/panel.png and contact_sheet.png
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from types import SimpleNamespace

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
DEMO_BLEND = ROOT / "out" / "demo" / "demo.blend"
DEMO_SHEET = ROOT / "out" / "demo" / "contact_sheet.png"

# --- recording (runs inside Blender) -------------------------------------------------------------

_FILTER_ITEM = 1 << 30  # Blender's "show this row" flag of UIList.filter_items


class TreeLayout:
    """Accepts the UILayout calls the panels make and keeps them as a tree of plain dicts."""

    def __init__(self, kind: str = "column", align: bool = False):
        self.node = {"kind": kind, "align": align, "children": []}

    def __setattr__(self, key, value):
        if key == "node":
            object.__setattr__(self, key, value)
        else:  # enabled, alert, scale_y, ...
            self.node[key] = value

    def _child(self, kind: str, align: bool = False) -> "TreeLayout":
        child = TreeLayout(kind, align)
        self.node["children"].append(child.node)
        return child

    def row(self, align: bool = False, **kwargs):
        return self._child("row", align)

    def column(self, align: bool = False, **kwargs):
        return self._child("column", align)

    def box(self, **kwargs):
        return self._child("box")

    def split(self, **kwargs):
        return self._child("row")

    def separator(self, **kwargs):
        self.node["children"].append({"kind": "separator"})

    def label(self, *, text: str = "", icon: str = 'NONE', **kwargs):
        self.node["children"].append({"kind": "label", "text": text, "icon": icon})

    def progress(self, *, text: str = "", factor: float = 0.0, **kwargs):
        self.node["children"].append({"kind": "progress", "text": text, "factor": factor})

    def operator(self, idname: str, *, text: str | None = None, icon: str = 'NONE', **kwargs):
        import bpy

        category, _, name = idname.partition(".")
        label = getattr(getattr(bpy.ops, category), name).get_rna_type().name
        self.node["children"].append({"kind": "operator", "idname": idname, "label": label,
                                      "text": label if text is None else text, "icon": icon})
        return SimpleNamespace()

    def prop(self, data, name: str, *, text: str | None = None, expand: bool = False,
             emboss: bool = True, icon: str = 'NONE', **kwargs):
        rna = data.bl_rna.properties[name]
        value = getattr(data, name)
        node = {"kind": "prop", "name": name, "type": rna.type, "subtype": rna.subtype,
                "label": rna.name if text is None else text, "expand": expand, "emboss": emboss}
        if rna.type == 'ENUM':
            import bpy

            # Dynamic enums (the model list) have no static items: ask the layout for the shown name.
            node["items"] = [item.name for item in rna.enum_items]
            node["value"] = bpy.types.UILayout.enum_item_name(data, name, value)
        elif rna.type == 'POINTER':
            node["value"] = value.name if value is not None else ""
        elif rna.type == 'FLOAT':
            import bpy

            if rna.unit == 'TIME_ABSOLUTE':  # shown in the scene's unit system, as Blender shows it
                node["value"] = bpy.utils.units.to_string(bpy.context.scene.unit_settings.system, 'TIME',
                                                          value, precision=rna.precision)
            else:
                node["value"] = f"{value:.{rna.precision}f}"
            if rna.subtype == 'FACTOR':
                node["factor"] = (value - rna.hard_min) / (rna.hard_max - rna.hard_min)
        else:
            node["value"] = value
        self.node["children"].append(node)

    def prop_search(self, data, name: str, search_data, search_name: str, **kwargs):
        self.prop(data, name, **kwargs)

    def template_list(self, list_type: str, list_id: str, data, name: str, active_data, active_name: str,
                      rows: int = 5, **kwargs):
        """Runs the list's filter_items and draw_item as Blender does; each shown row is recorded."""
        import bpy

        ui_list = getattr(bpy.types, list_type)
        items = list(getattr(data, name))
        stand_in = SimpleNamespace(bitflag_filter_item=_FILTER_ITEM, filter_name="", use_filter_invert=False,
                                   use_filter_sort_alpha=False, use_filter_sort_reverse=False)
        flags, order = ui_list.filter_items(stand_in, bpy.context, data, name)
        flags = flags or [_FILTER_ITEM] * len(items)
        order = order or list(range(len(items)))
        shown = sorted((position, index) for index, position in enumerate(order) if flags[index] & _FILTER_ITEM)
        active = getattr(active_data, active_name)
        node = {"kind": "list", "rows": rows, "items": []}
        for _position, index in shown:
            row = TreeLayout("row")
            ui_list.draw_item(stand_in, bpy.context, row, data, items[index], 'NONE', active_data, active_name, index)
            node["items"].append({"active": index == active, "row": row.node})
        self.node["children"].append(node)


def record_panels(bpy, addon) -> list[dict]:
    """Every panel of the tab, in the order Blender shows them: title, closed by default, tree."""
    panels = [cls for cls in addon.panels.classes if issubclass(cls, bpy.types.Panel)]
    recorded = []
    for cls in panels:
        layout = TreeLayout()
        cls.draw(SimpleNamespace(layout=layout), bpy.context)
        recorded.append({"title": cls.bl_label, "closed": 'DEFAULT_CLOSED' in getattr(cls, "bl_options", set()),
                         "tree": layout.node, "main": not hasattr(cls, "bl_parent_id")})
    return recorded


# --- painting (runs inside Blender: blf and imbuf) -----------------------------------------------

U = 40          # widget height (Blender's 20 px at 2x scale)
GAP = 4         # between widgets of a column or row that is not aligned
PAD = 12        # inside panels and boxes
WIDTH = 620     # one column of panels
FONT = 21
SMALL = 17

REGION = (0.11, 0.11, 0.11)
PANEL = (0.19, 0.19, 0.19)
HEADER = (0.16, 0.16, 0.16)
BOX = (0.22, 0.22, 0.22)
BUTTON = (0.33, 0.33, 0.33)
FIELD = (0.12, 0.12, 0.12)
NUMBER = (0.29, 0.29, 0.29)
ACTIVE = (0.28, 0.45, 0.70)
OUTLINE = (0.09, 0.09, 0.09)
TEXT = (0.90, 0.90, 0.90)
DIM = (0.62, 0.62, 0.62)


def _icon_only(node: dict) -> bool:
    return node["kind"] == "operator" and not node["text"]


def _fixed_width(node: dict) -> int | None:
    """Icon-only buttons (and columns of them) are one widget wide; everything else shares a row."""
    if _icon_only(node):
        return U
    if node["kind"] in ("column", "row") and node["children"] and all(_icon_only(c) for c in node["children"]):
        return U if node["kind"] == "column" else U * len(node["children"])
    return None


def _widths(children: list[dict], width: int, gap: int) -> list[int]:
    fixed = [_fixed_width(child) for child in children]
    free = width - sum(f for f in fixed if f) - gap * (len(children) - 1)
    flexible = sum(1 for f in fixed if not f)
    return [f if f else free // max(flexible, 1) for f in fixed]


def height(node: dict, width: int) -> int:
    kind = node["kind"]
    if kind == "separator":
        return U // 2
    if kind in ("label", "operator", "prop", "progress"):
        if kind == "prop" and node["type"] == 'ENUM' and node["expand"]:
            return U
        return U
    if kind == "list":
        return max(node["rows"], len(node["items"])) * U + 8
    gap = 0 if node.get("align") else GAP
    if kind == "row":
        widths = _widths(node["children"], width, gap)
        return max([height(child, w) for child, w in zip(node["children"], widths)] or [0])
    inner = width - 2 * PAD if kind == "box" else width
    heights = [height(child, inner) for child in node["children"]]
    total = sum(heights) + gap * max(len(heights) - 1, 0)
    return total + (2 * PAD if kind == "box" else 0)


class Painter:
    """Rectangles into a numpy image (row 0 at the bottom, as Blender's), text queued for blf."""

    def __init__(self, width: int, height_px: int):
        import numpy as np

        self.np = np
        self.size = (width, height_px)
        self.pixels = np.zeros((height_px, width, 4), np.float32)
        self.pixels[..., :3] = REGION
        self.pixels[..., 3] = 1.0
        self.texts: list[tuple] = []
        self.legend: list[str] = []

    def rect(self, x: int, top: int, w: int, h: int, colour, outline=OUTLINE) -> None:
        """A filled rectangle whose top edge is `top` pixels below the image's top."""
        y0 = self.size[1] - top - h
        self.pixels[max(y0, 0):y0 + h, max(x, 0):x + w, :3] = outline if outline else colour
        if outline:
            self.pixels[y0 + 1:y0 + h - 1, x + 1:x + w - 1, :3] = colour

    def text(self, x: int, top: int, h: int, text: str, *, size: int = FONT, colour=TEXT,
             max_width: int | None = None, align: str = "left", clip: str = "end") -> None:
        self.texts.append((x, top, h, str(text), size, colour, max_width, align, clip))

    def write(self, bpy, path: Path) -> None:
        import blf
        import imbuf

        flat = path.with_suffix(".background.png")
        image = bpy.data.images.new("panel_diagram", *self.size, alpha=False)
        image.pixels.foreach_set(self.pixels.ravel())
        image.filepath_raw, image.file_format = str(flat), 'PNG'
        image.save()
        buffer = imbuf.load(str(flat))
        flat.unlink()
        font = 0
        with blf.bind_imbuf(font, buffer):
            for x, top, h, text, size, colour, max_width, align, clip in self.texts:
                blf.size(font, size)
                text = _fit(blf, font, text, max_width, clip)
                cap = blf.dimensions(font, "X")[1]
                width = blf.dimensions(font, text)[0]
                if align == "right":
                    x -= width
                elif align == "center":
                    x -= width / 2
                blf.color(font, *colour, 1.0)
                blf.position(font, x, self.size[1] - top - h + (h - cap) / 2, 0)
                blf.draw_buffer(font, text)
        imbuf.write(buffer, filepath=str(path))


def _fit(blf, font: int, text: str, max_width: int | None, clip: str) -> str:
    """Cut the text with an ellipsis as Blender does: labels at the end, buttons and fields in the middle."""
    if max_width is None or blf.dimensions(font, text)[0] <= max_width:
        return text
    if clip == "end":
        while text and blf.dimensions(font, text + "…")[0] > max_width:
            text = text[:-1]
        return text + "…"
    head, tail = text[:len(text) // 2], text[len(text) // 2:]
    while (head or tail) and blf.dimensions(font, head + "…" + tail)[0] > max_width:
        if len(head) >= len(tail):
            head = head[:-1]
        else:
            tail = tail[1:]
    return head + "…" + tail


def paint(p: Painter, node: dict, x: int, top: int, width: int) -> int:
    """Paint `node` with its top-left corner at (x, top); returns its height."""
    kind = node["kind"]
    h = height(node, width)
    if kind == "label":
        p.text(x + 6, top, U, node["text"], max_width=width - 8)
    elif kind == "progress":
        p.rect(x, top, width, U, FIELD)
        p.rect(x, top, int(width * node["factor"]), U, ACTIVE)
        p.text(x + width // 2, top, U, node["text"], align="center")
    elif kind == "operator":
        p.rect(x, top, width, U, BUTTON)
        if node["text"]:
            p.text(x + width // 2, top, U, node["text"], align="center", max_width=width - 12, clip="middle")
        else:
            p.legend.append(node["label"])
            p.text(x + width // 2, top, U, chr(0x2460 + len(p.legend) - 1), align="center")
    elif kind == "prop":
        _paint_prop(p, node, x, top, width)
    elif kind == "list":
        p.rect(x, top, width, h, FIELD)
        for i, item in enumerate(node["items"]):
            row_top = top + 4 + i * U
            if item["active"]:
                p.rect(x + 4, row_top, width - 8, U, ACTIVE, outline=None)
            paint(p, item["row"], x + 8, row_top, width - 16)
    elif kind == "box":
        p.rect(x, top, width, h, BOX)
        _paint_stack(p, node, x + PAD, top + PAD, width - 2 * PAD)
    elif kind == "row":
        gap = 0 if node.get("align") else GAP
        left = x
        for child, w in zip(node["children"], _widths(node["children"], width, gap)):
            paint(p, child, left, top, w)
            left += w + gap
    elif kind == "column":
        _paint_stack(p, node, x, top, width)
    return h


def _paint_stack(p: Painter, node: dict, x: int, top: int, width: int) -> None:
    gap = 0 if node.get("align") else GAP
    for child in node["children"]:
        top += paint(p, child, x, top, width) + gap


def _paint_prop(p: Painter, node: dict, x: int, top: int, width: int) -> None:
    kind, label, value = node["type"], node["label"], node["value"]
    if kind == 'BOOLEAN':
        box = U - 16
        p.rect(x + 4, top + 8, box, box, ACTIVE if value else BUTTON)
        if value:
            p.text(x + 4 + box // 2, top, U, "✓", align="center")
        p.text(x + box + 14, top, U, label, max_width=width - box - 16)
    elif kind == 'ENUM' and node["expand"]:
        items = node["items"]
        w = width // len(items)
        for i, item in enumerate(items):
            p.rect(x + i * w, top, w, U, ACTIVE if item == value else BUTTON)
            p.text(x + i * w + w // 2, top, U, item, align="center", max_width=w - 12)
    elif kind == 'ENUM':
        p.rect(x, top, width, U, BUTTON)
        shown = f"{label}: {value}" if label else value
        p.text(x + 10, top, U, shown, max_width=width - 40)
        p.text(x + width - 12, top, U, "⌄", align="right")
    elif kind in ('INT', 'FLOAT'):
        p.rect(x, top, width, U, NUMBER)
        if "factor" in node:
            p.rect(x, top, max(int(width * node["factor"]), 2), U, ACTIVE)
        p.text(x + 10, top, U, label, max_width=width // 2)
        p.text(x + width - 10, top, U, value, align="right")
    elif not node["emboss"]:  # a list row's name: plain text
        p.text(x + 4, top, U, value, max_width=width - 8, clip="middle")
    else:  # STRING and POINTER: a text field, its name (when shown) to its left
        field_x = x
        if label:
            field_x = x + int(width * 0.4)
            p.text(x + 6, top, U, label, max_width=field_x - x - 12)
        p.rect(field_x, top, x + width - field_x, U, FIELD)
        p.text(field_x + 10, top, U, value, max_width=x + width - field_x - 20, clip="middle")


def _panel_height(panel: dict) -> int:
    return U + PAD + height(panel["tree"], WIDTH - 2 * PAD) + PAD


def _paint_panel(p: Painter, panel: dict, x: int, top: int) -> int:
    h = _panel_height(panel)
    p.rect(x, top, WIDTH, h, PANEL)
    p.rect(x, top, WIDTH, U, HEADER)
    p.text(x + 12, top, U, "▾", size=SMALL, colour=DIM)
    p.text(x + 34, top, U, panel["title"])
    paint(p, panel["tree"], x + PAD, top + U + PAD, WIDTH - 2 * PAD)
    return h


def render(bpy, panels: list[dict], out: Path) -> None:
    """The tab's panels in two columns (the sidebar is one long column), legend underneath."""
    margin, between = 16, 8
    heights = [_panel_height(panel) for panel in panels]
    split = min(range(1, len(panels)), key=lambda k: max(sum(heights[:k]), sum(heights[k:])))
    columns = [panels[:split], panels[split:]]
    icon_buttons = sum(_count_icon_buttons(panel["tree"]) for panel in panels)
    legend_rows = (icon_buttons + 1) // 2
    body = max(sum(_panel_height(q) + between for q in column) for column in columns)
    size = (2 * WIDTH + 3 * margin, margin + body + legend_rows * 30 + 2 * margin)
    p = Painter(*size)
    for c, column in enumerate(columns):
        top = margin
        for panel in column:
            top += _paint_panel(p, panel, margin + c * (WIDTH + margin), top) + between
    top = margin + body + margin // 2
    for i, label in enumerate(p.legend):
        column, row = divmod(i, legend_rows)
        p.text(margin + column * (WIDTH + margin), top + row * 30, 30,
               f"{chr(0x2460 + i)} {label} (a button that shows only an icon)", size=SMALL, colour=DIM)
    p.write(bpy, out)


def _count_icon_buttons(node: dict) -> int:
    if _icon_only(node):
        return 1
    children = node.get("children", [])
    if node["kind"] == "list":
        children = [item["row"] for item in node["items"]]
    return sum(_count_icon_buttons(child) for child in children)


def shrink(source: str, out: str, width: int) -> None:
    """The contact sheet `make demo` renders, scaled down for the README (Blender's own image scaler)."""
    import imbuf

    image = imbuf.load(source)
    w, h = image.size
    image.resize((width, round(h * width / w)), method='BILINEAR')
    imbuf.write(image, filepath=out)


# --- host side -----------------------------------------------------------------------------------

_SNIPPET = r"""
import sys
sys.path.insert(0, DOCS_IMAGES)
import make_images as panel_diagram
bpy.ops.wm.open_mainfile(filepath=BLEND)
# The file keeps the demo clip's absolute path; shown relative to the .blend, as Blender can store it.
settings = bpy.context.scene.threediface
settings.audio_file = bpy.path.relpath(settings.audio_file)
panels = panel_diagram.record_panels(bpy, addon)
panel_diagram.render(bpy, panels, panel_diagram.Path(OUT))
panel_diagram.shrink(SHEET, SHEET_OUT, SHEET_WIDTH)
emit(panels)
"""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blend", type=Path, default=DEMO_BLEND, help="the scene to draw the panels for")
    parser.add_argument("--out", type=Path, default=HERE / "panel.png")
    parser.add_argument("--sheet", type=Path, default=DEMO_SHEET, help="the contact sheet to scale down")
    parser.add_argument("--sheet-out", type=Path, default=HERE / "contact_sheet.png")
    parser.add_argument("--sheet-width", type=int, default=640)
    args = parser.parse_args(argv)
    for needed in (args.blend, args.sheet):
        if not needed.is_file():
            print(f"{needed} is missing: run `make demo` first", file=sys.stderr)
            return 1
    sys.path.insert(0, str(ROOT / "tests" / "blender"))
    from extension_sandbox import run_in_blender

    names = {"DOCS_IMAGES": str(HERE), "BLEND": str(args.blend.resolve()), "OUT": str(args.out.resolve()),
             "SHEET": str(args.sheet.resolve()), "SHEET_OUT": str(args.sheet_out.resolve()),
             "SHEET_WIDTH": args.sheet_width}
    header = "".join(f"{name} = {value!r}\n" for name, value in names.items())
    panels = run_in_blender(header + _SNIPPET, timeout=300)
    for panel in panels:
        print(f"{panel['title']}: {_summary(panel['tree'])}")
    print(f"wrote {args.out} and {args.sheet_out}")
    return 0


def _summary(node: dict) -> str:
    """The texts of a recorded panel, in drawing order (to check the picture against)."""
    kind = node["kind"]
    if kind == "label":
        return repr(node["text"])
    if kind == "operator":
        return f"[{node['text'] or node['label'] + ' (icon)'}]"
    if kind == "prop":
        return f"<{node['label'] or node['name']}={node['value']!r}>"
    if kind == "list":
        return "{" + "; ".join(_summary(item["row"]) for item in node["items"]) + "}"
    if kind == "progress":
        return f"(progress {node['text']!r})"
    return " ".join(_summary(child) for child in node.get("children", []))


if __name__ == "__main__":
    sys.exit(main())
