"""The printable marker sheet: every marker of a layout at true size on A4 pages, with a scale bar.

Each marker is printed on a card with its white quiet zone and a light cut line, labelled with
its id and purpose; the robot's card shows which edge points forward, inside its cut line
(the card is longer by an arrow strip front and back, so its centre stays the marker's). Every
page carries a 100 mm scale bar to check that the printer did not scale the page. The ChArUco
calibration board gets an A4 page of its own, labelled with its squares and sizes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from PIL import Image, ImageDraw, ImageFont

from vision.markers import MarkerLayout, card_side_mm, marker_image

if TYPE_CHECKING:
    from vision.charuco import BoardSpec

A4_MM = (210.0, 297.0)
MARGIN_MM = 10.0
GAP_MM = 4.0
FONT_MM = 3.2
SCALE_BAR_MM = 100.0
HEADER_MM = 7.0
FOOTER_MM = 12.0
ARROW_MM = 6.0  # the strip for the forward arrow, front and back of the robot's card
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


Font = ImageFont.ImageFont | ImageFont.FreeTypeFont
"""Pillow's scalable font, or its bitmap one without FreeType."""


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
    # per page: (marker, x_mm, y_mm) of each item's top-left
    pages: list[list[tuple[SheetMarker, float, float]]] = [[]]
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
    return _write_pages(path, render_sheet(layout, dpi), dpi)


def render_board_page(spec: BoardSpec, dpi: int = 300) -> Image.Image:
    """The ChArUco board at true size on an A4 page (landscape if it is wider than tall), with
    its label (squares, square and marker sizes, dictionary) and a 100 mm scale bar."""
    if not 72 <= dpi <= 2400:
        raise ValueError(f"dpi must be between 72 and 2400, got {dpi}")
    px = dpi / MM_PER_INCH
    board_w, board_h = spec.squares_x * spec.square_mm, spec.squares_y * spec.square_mm
    page_w, page_h = A4_MM if board_w <= board_h else A4_MM[::-1]
    room_w = page_w - 2 * MARGIN_MM
    room_h = page_h - 2 * MARGIN_MM - HEADER_MM - FOOTER_MM
    if board_w > room_w or board_h > room_h:
        raise ValueError(
            f"a {spec.label} board of {spec.square_mm:g} mm squares ({board_w:g} x {board_h:g} "
            "mm) does not fit on A4; use smaller squares"
        )
    page = Image.new("L", (round(page_w * px), round(page_h * px)), 255)
    draw = ImageDraw.Draw(page)
    font = _font(round(FONT_MM * px))
    label = (
        f"khepera-hil ChArUco board {spec.label} squares, {spec.dictionary}: squares "
        f"{spec.square_mm:g} mm, markers {spec.marker_mm:g} mm  -  print at 100 % "
        "(no fit-to-page), glue flat"
    )
    draw.text((MARGIN_MM * px, MARGIN_MM * px), label, fill=0, font=font)
    board = spec.board().generateImage(
        (round(board_w * px), round(board_h * px)), marginSize=0, borderBits=1
    )
    x0 = (page_w - board_w) / 2
    y0 = MARGIN_MM + HEADER_MM + (room_h - board_h) / 2
    page.paste(Image.fromarray(board), (round(x0 * px), round(y0 * px)))
    _draw_scale_bar(draw, px, font, page_h)
    return page


def write_board_page(path: str | Path, spec: BoardSpec, dpi: int = 300) -> Path:
    """Write :func:`render_board_page` as a one-page PDF or a PNG (with its DPI)."""
    path = Path(path)
    if path.suffix.lower() not in (".png", ".pdf"):
        raise ValueError(f"board must be a .png or .pdf file, got {path.name!r}")
    (written,) = _write_pages(path, [render_board_page(spec, dpi)], dpi)
    return written


def _write_pages(path: Path, pages: list[Image.Image], dpi: int) -> list[Path]:
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".pdf":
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
    return max(card, label_w), _card_h(card, item) + len(item.label) * FONT_MM * 1.3 + 1.0


def _card_h(card_mm: float, item: SheetMarker) -> float:
    """The cut card's height: the square card, plus the arrow strips front and back."""
    return card_mm + (2 * ARROW_MM if item.forward_arrow else 0.0)


def _draw_item(
    page: Image.Image,
    draw: ImageDraw.ImageDraw,
    layout: MarkerLayout,
    item: SheetMarker,
    x_mm: float,
    y_mm: float,
    px: float,
    font: Font,
) -> None:
    """A card (cut line, quiet zone, marker) with its label below; the robot's card has the
    forward arrow in a strip inside its cut line, above the quiet zone."""
    card = card_side_mm(layout, item.side_mm)
    card_h = _card_h(card, item)
    x0, y0 = round(x_mm * px), round(y_mm * px)
    side_px = round(card * px)
    draw.rectangle([x0, y0, x0 + side_px - 1, y0 + round(card_h * px) - 1], outline=190, width=1)
    if item.forward_arrow:
        cx = (x_mm + card / 2) * px
        tip, base = (y_mm + 1.0) * px, (y_mm + ARROW_MM - 1.0) * px
        half = 2.0 * px
        draw.polygon([(cx, tip), (cx - half, base), (cx + half, base)], fill=0)
        draw.text((cx + half + 1.5 * px, tip), "forward", fill=0, font=font)
    top_mm = y_mm + (card_h - card) / 2
    marker_px = round(item.side_mm * px)
    offset = (side_px - marker_px) // 2
    marker = Image.fromarray(marker_image(layout, item.marker_id, marker_px))
    page.paste(marker, (x0 + offset, round(top_mm * px) + offset))
    for i, line in enumerate(item.label):
        draw.text((x0, (y_mm + card_h + 1.0 + i * FONT_MM * 1.3) * px), line, fill=0, font=font)


def _draw_scale_bar(
    draw: ImageDraw.ImageDraw, px: float, font: Font, page_h_mm: float = A4_MM[1]
) -> None:
    """A 100 mm bar with 10 mm ticks at the foot of the page."""
    x0 = round(MARGIN_MM * px)
    length = round(SCALE_BAR_MM * px)
    y = round((page_h_mm - MARGIN_MM - FOOTER_MM + 6.0) * px)
    bar_h = max(2, round(2.0 * px))
    draw.rectangle([x0, y, x0 + length - 1, y + bar_h - 1], fill=0)
    tick_w = max(1, round(0.3 * px))
    for i in range(11):
        tx = min(x0 + round(i * 10.0 * px), x0 + length - tick_w)
        draw.rectangle([tx, y - round(2.0 * px), tx + tick_w - 1, y], fill=0)
    note = "100 mm: measure this bar; if it is not 100 mm, print again at 100 % scale"
    draw.text((x0, y + bar_h + round(1.5 * px)), note, fill=0, font=font)


def _font(size_px: int) -> Font:
    try:
        return ImageFont.load_default(size=size_px)
    except (TypeError, OSError):  # Pillow without FreeType: the small bitmap font
        return ImageFont.load_default()
