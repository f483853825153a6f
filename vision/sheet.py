"""The printable marker sheet: every marker of a layout at true size on A4 pages, with a scale bar.

Each marker is printed on a card with its white quiet zone and a light cut line, labelled with
its id and purpose; the robot's card shows which edge points forward. Every page carries a
100 mm scale bar to check that the printer did not scale the page.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from PIL import Image, ImageDraw, ImageFont

from vision.markers import MarkerLayout, card_side_mm, marker_image

A4_MM = (210.0, 297.0)
MARGIN_MM = 10.0
GAP_MM = 4.0
FONT_MM = 3.2
SCALE_BAR_MM = 100.0
HEADER_MM = 7.0
FOOTER_MM = 12.0
ARROW_MM = 8.0
MM_PER_INCH = 25.4
PDF_JPEG_QUALITY = 95
CORNER_NAMES = ("lower-left", "lower-right", "upper-right", "upper-left")


@dataclass(frozen=True)
class SheetMarker:
    """One marker to print: its id, printed side (black border included) and label lines."""

    marker_id: int
    side_mm: float
    label: tuple[str, ...]
    forward_arrow: bool = False


def sheet_markers(layout: MarkerLayout) -> list[SheetMarker]:
    """What goes on the sheet: the four corner markers, the robot marker, the target marker."""
    corners = [
        SheetMarker(
            mid,
            layout.corner_side_mm,
            (
                f"id {mid}  CORNER {name}",
                f"{layout.corner_side_mm:g} mm; centre on ({pos.x_mm:g}, {pos.y_mm:g}) mm",
            ),
        )
        for (mid, pos), name in zip(layout.corner_positions().items(), CORNER_NAMES, strict=True)
    ]
    robot = SheetMarker(
        layout.robot_id,
        layout.robot_side_mm,
        (
            f"id {layout.robot_id}  ROBOT top, {layout.robot_side_mm:g} mm",
            f"{layout.robot_height_mm:g} mm above floor, over axle",
        ),
        forward_arrow=True,
    )
    target = SheetMarker(
        layout.target_id,
        layout.target_side_mm,
        (f"id {layout.target_id}  TARGET (floor)", f"{layout.target_side_mm:g} mm"),
    )
    return [*corners, robot, target]


def render_sheet(layout: MarkerLayout | None = None, dpi: int = 300) -> list[Image.Image]:
    """The sheet as A4 pages (greyscale images at ``dpi``), markers packed in rows."""
    layout = layout or MarkerLayout()
    if not 72 <= dpi <= 2400:
        raise ValueError(f"dpi must be between 72 and 2400, got {dpi}")
    px = dpi / MM_PER_INCH
    font = _font(round(FONT_MM * px))
    pages = [[]]  # per page: (marker, x_mm, y_mm) of each item's top-left
    x, y, row_h = MARGIN_MM, MARGIN_MM + HEADER_MM, 0.0
    right, bottom = A4_MM[0] - MARGIN_MM, A4_MM[1] - MARGIN_MM - FOOTER_MM
    for item in sheet_markers(layout):
        w, h = _item_size(layout, item)
        if w > right - MARGIN_MM or h > bottom - MARGIN_MM - HEADER_MM:
            raise ValueError(f"marker id {item.marker_id} ({item.side_mm:g} mm) does not fit on A4")
        if x + w > right:
            x, y, row_h = MARGIN_MM, y + row_h + GAP_MM, 0.0
        if y + h > bottom:
            pages.append([])
            x, y, row_h = MARGIN_MM, MARGIN_MM + HEADER_MM, 0.0
        pages[-1].append((item, x, y))
        x, row_h = x + w + GAP_MM, max(row_h, h)
    images = []
    for n, items in enumerate(pages, start=1):
        page = Image.new("L", (round(A4_MM[0] * px), round(A4_MM[1] * px)), 255)
        draw = ImageDraw.Draw(page)
        header = (
            f"khepera-hil markers  {layout.dictionary}  arena {layout.arena_w_mm:g} x "
            f"{layout.arena_h_mm:g} mm  -  print at 100 % (no fit-to-page)  -  "
            f"page {n}/{len(pages)}"
        )
        draw.text((MARGIN_MM * px, MARGIN_MM * px), header, fill=0, font=font)
        for item, ix, iy in items:
            _draw_item(page, draw, layout, item, ix, iy, px, font)
        _draw_scale_bar(draw, px, font)
        images.append(page)
    return images


def write_sheet(path: str | Path, layout: MarkerLayout | None = None, dpi: int = 300) -> list[Path]:
    """Write the sheet: one multi-page PDF, or PNG pages (``NAME.png``, ``NAME-2.png``, ...)."""
    path = Path(path)
    kind = path.suffix.lower()
    if kind not in (".png", ".pdf"):
        raise ValueError(f"marker sheet must be a .png or .pdf file, got {path.name!r}")
    pages = render_sheet(layout, dpi)
    path.parent.mkdir(parents=True, exist_ok=True)
    if kind == ".pdf":
        # Pillow embeds the pages as JPEG: at quality 95 no pixel is off by more than 9 levels
        pages[0].save(
            path,
            "PDF",
            save_all=True,
            append_images=pages[1:],
            resolution=float(dpi),
            quality=PDF_JPEG_QUALITY,
        )
        return [path]
    written = []
    for n, page in enumerate(pages, start=1):
        out = path if n == 1 else path.with_name(f"{path.stem}-{n}{path.suffix}")
        page.save(out, "PNG", dpi=(dpi, dpi))
        written.append(out)
    return written


def _item_size(layout: MarkerLayout, item: SheetMarker) -> tuple[float, float]:
    card = card_side_mm(layout, item.side_mm)
    label_w = max(len(line) for line in item.label) * FONT_MM * 0.55
    arrow = ARROW_MM if item.forward_arrow else 0.0
    return max(card, label_w), arrow + card + len(item.label) * FONT_MM * 1.3 + 1.0


def _draw_item(
    page: Image.Image,
    draw: ImageDraw.ImageDraw,
    layout: MarkerLayout,
    item: SheetMarker,
    x_mm: float,
    y_mm: float,
    px: float,
    font: ImageFont.ImageFont,
) -> None:
    """A card (quiet zone, cut line, marker) with its label below and, for the robot, an arrow."""
    card = card_side_mm(layout, item.side_mm)
    if item.forward_arrow:
        cx = (x_mm + card / 2) * px
        tip, base = (y_mm + 0.5) * px, (y_mm + ARROW_MM - 2.0) * px
        half = 2.5 * px
        draw.polygon([(cx, tip), (cx - half, base), (cx + half, base)], fill=0)
        draw.text((cx + half + 1.5 * px, tip), "forward", fill=0, font=font)
        y_mm += ARROW_MM
    x0, y0 = round(x_mm * px), round(y_mm * px)
    side_px = round(card * px)
    draw.rectangle([x0, y0, x0 + side_px - 1, y0 + side_px - 1], outline=190, width=1)
    marker_px = round(item.side_mm * px)
    offset = (side_px - marker_px) // 2
    marker = Image.fromarray(marker_image(layout, item.marker_id, marker_px))
    page.paste(marker, (x0 + offset, y0 + offset))
    for i, line in enumerate(item.label):
        draw.text((x0, (y_mm + card + 1.0 + i * FONT_MM * 1.3) * px), line, fill=0, font=font)


def _draw_scale_bar(draw: ImageDraw.ImageDraw, px: float, font: ImageFont.ImageFont) -> None:
    """A 100 mm bar with 10 mm ticks at the foot of the page."""
    x0 = round(MARGIN_MM * px)
    length = round(SCALE_BAR_MM * px)
    y = round((A4_MM[1] - MARGIN_MM - FOOTER_MM + 6.0) * px)
    bar_h = max(2, round(2.0 * px))
    draw.rectangle([x0, y, x0 + length - 1, y + bar_h - 1], fill=0)
    tick_w = max(1, round(0.3 * px))
    for i in range(11):
        tx = min(x0 + round(i * 10.0 * px), x0 + length - tick_w)
        draw.rectangle([tx, y - round(2.0 * px), tx + tick_w - 1, y], fill=0)
    note = "100 mm: measure this bar; if it is not 100 mm, print again at 100 % scale"
    draw.text((x0, y + bar_h + round(1.5 * px)), note, fill=0, font=font)


def _font(size_px: int) -> ImageFont.ImageFont:
    try:
        return ImageFont.load_default(size=size_px)
    except (TypeError, OSError):  # Pillow without FreeType: the small bitmap font
        return ImageFont.load_default()
