"""The printed sheet decodes, and prints at true size."""

from __future__ import annotations

import argparse
import io
import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from khepera_hil.commands import markers as markers_command
from vision.markers import MarkerLayout, aruco_dictionary, card_side_mm
from vision.sheet import A4_MM, render_sheet, sheet_markers, write_sheet

DPI = 150
PX_PER_MM = DPI / 25.4


def main(argv: list[str]) -> int:
    """The ``markers`` command alone, parsed and run the way ``khepera_hil.cli`` does."""
    parser = argparse.ArgumentParser(prog="khepera-hil")
    markers_command.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


def detect(page: Image.Image) -> dict[int, np.ndarray]:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(aruco_dictionary(MarkerLayout()), params)
    corners, ids, _ = detector.detectMarkers(np.asarray(page))
    if ids is None:
        return {}
    return {int(i): c.reshape(4, 2) for c, i in zip(corners, ids.ravel(), strict=True)}


def longest_black_run_px(page: Image.Image) -> int:
    """The longest horizontal run of black pixels anywhere on the page."""
    dark = np.asarray(page) < 128
    best = 0
    for row in dark:
        padded = np.concatenate([[False], row, [False]])
        edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
        if len(edges):
            best = max(best, int((edges[1::2] - edges[::2]).max()))
    return best


@pytest.fixture(scope="module")
def pages() -> list[Image.Image]:
    return render_sheet(MarkerLayout(), DPI)


def test_every_marker_decodes_once_at_its_printed_size(pages):
    layout = MarkerLayout()
    sizes = {m.marker_id: m.side_mm for m in sheet_markers(layout)}
    found: dict[int, np.ndarray] = {}
    for page in pages:
        assert page.size == (round(A4_MM[0] * PX_PER_MM), round(A4_MM[1] * PX_PER_MM))
        for mid, corners in detect(page).items():
            assert mid not in found
            found[mid] = corners
    assert set(found) == {layout.robot_id, layout.target_id, *layout.corner_ids}
    for mid, corners in found.items():
        side_px = np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)
        # the detector puts corners about half a pixel inside the black square
        assert np.abs(side_px / PX_PER_MM - sizes[mid]).max() < 1.5 / PX_PER_MM + 0.2, mid


def test_markers_are_printed_upright_with_a_white_quiet_zone(pages):
    layout = MarkerLayout()
    for page in pages:
        grey = np.asarray(page)
        for mid, c in detect(page).items():
            top = (c[0] + c[1]) / 2 - c.mean(axis=0)
            assert top[1] < 0 and abs(top[0]) < 1  # top edge up the page
            side = next(m.side_mm for m in sheet_markers(layout) if m.marker_id == mid)
            quiet_px = (card_side_mm(layout, side) - side) / 2 * PX_PER_MM
            x0, y0 = c.min(axis=0)
            x1 = c.max(axis=0)[0]
            band = grey[round(y0 - quiet_px + 2) : round(y0 - 2), round(x0) : round(x1)]
            assert band.size and band.min() == 255, mid


def test_scale_bar_is_100_mm_at_the_dpi(pages):
    for page in pages:
        assert longest_black_run_px(page) / PX_PER_MM == pytest.approx(100.0, abs=0.2)


def test_pdf_has_a4_pages_at_true_size(tmp_path):
    (pdf,) = write_sheet(tmp_path / "markers.pdf", dpi=DPI)
    data = pdf.read_bytes()
    assert data.startswith(b"%PDF")
    boxes = re.findall(rb"/MediaBox \[ 0 0 ([\d.]+) ([\d.]+) \]", data)
    assert len(boxes) == len(render_sheet(MarkerLayout(), DPI)) >= 1
    for w, h in boxes:  # points: 72 per inch
        assert float(w) / 72 * 25.4 == pytest.approx(210.0, abs=0.3)
        assert float(h) / 72 * 25.4 == pytest.approx(297.0, abs=0.3)
    # the pages are embedded as JPEG: close to the rendered pages, every marker still decodes
    embedded = [Image.open(io.BytesIO(j)) for j in re.findall(rb"\xff\xd8.*?\xff\xd9", data, re.S)]
    rendered = render_sheet(MarkerLayout(), DPI)
    assert len(embedded) == len(rendered)
    for jpeg, page in zip(embedded, rendered, strict=True):
        diff = np.abs(np.asarray(jpeg.convert("L"), int) - np.asarray(page, int))
        assert diff.max() <= 16
        assert set(detect(jpeg.convert("L"))) == set(detect(page))


def test_png_pages_carry_their_dpi(tmp_path):
    written = write_sheet(tmp_path / "m.png", dpi=DPI)
    assert written[0].name == "m.png" and [p.name for p in written[1:]] == [
        f"m-{n}.png" for n in range(2, len(written) + 1)
    ]
    for path in written:
        with Image.open(path) as im:
            assert im.info["dpi"] == pytest.approx((DPI, DPI), abs=0.05)


def test_bigger_markers_from_a_layout_file_flow_onto_more_pages(tmp_path):
    layout = MarkerLayout(corner_side_mm=120.0)
    pages = render_sheet(layout, 100)
    assert len(pages) > len(render_sheet(MarkerLayout(), 100))
    with pytest.raises(ValueError, match="does not fit on A4"):
        render_sheet(MarkerLayout(corner_side_mm=250.0), 100)


def test_markers_command_writes_the_sheet(tmp_path, capsys):
    layout_file = tmp_path / "layout.json"
    layout_file.write_text(json.dumps({"robot_side_mm": 35.0}))
    out = tmp_path / "sheet.pdf"
    code = main(
        [
            "markers",
            "--out",
            str(out),
            "--layout",
            str(layout_file),
            "--arena",
            "800x600",
            "--dpi",
            "100",
        ]
    )
    assert code == 0 and out.exists()
    printed = capsys.readouterr()
    assert str(out) in printed.out and "100 mm" in printed.err
    png = tmp_path / "sheet.png"
    assert main(["markers", "--out", str(png), "--arena", "800x600", "--dpi", "100"]) == 0
    capsys.readouterr()
    assert main(["markers", "--out", str(png), "--dpi", "100", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)  # nothing but the JSON on stdout
    assert report["files"][0] == str(png) and all(Path(f).exists() for f in report["files"])
    assert (report["robot_side_mm"], report["corner_side_mm"], report["dpi"]) == (40, 60, 100)
    labels = [line for m in sheet_markers(MarkerLayout().with_arena("800x600")) for line in m.label]
    assert "60 mm; centre on (800, 600) mm" in labels


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--out", "sheet.jpg"], "must end in .png or .pdf"),
        (["--out", "sheet"], "must end in .png or .pdf"),
        (["--out", "s.png", "--arena", "1000"], "WIDTHxHEIGHT"),
        (["--out", "s.png", "--dpi", "10"], "between 72 and 2400"),
    ],
)
def test_markers_command_rejects_bad_arguments(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        main(["markers", *argv])
    assert e.value.code == 2
    assert message in capsys.readouterr().err


def test_markers_command_reports_a_bad_layout_file(tmp_path):
    bad = tmp_path / "layout.json"
    bad.write_text('{"robot_size": 3}')
    with pytest.raises(ValueError, match="unknown keys"):
        main(["markers", "--out", str(tmp_path / "s.png"), "--layout", str(bad)])
    assert not (tmp_path / "s.png").exists()


def _cut_line_boxes(page: Image.Image) -> list[tuple[int, int, int, int]]:
    """The light-grey cut rectangles on a page, as (x0, y0, x1, y1) pixel boxes."""
    grey = (np.asarray(page) == 190).astype(np.uint8)
    contours, _ = cv2.findContours(grey, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    boxes = [cv2.boundingRect(c) for c in contours]
    return [(x, y, x + w, y + h) for x, y, w, h in boxes if w > 20 and h > 20]


def test_the_forward_arrow_is_inside_the_robot_cards_cut_line(pages):
    layout = MarkerLayout()
    for page in pages:
        found = detect(page)
        if layout.robot_id not in found:
            continue
        c = found[layout.robot_id]
        centre = c.mean(axis=0)
        (box,) = [
            b for b in _cut_line_boxes(page) if b[0] < centre[0] < b[2] and b[1] < centre[1] < b[3]
        ]
        x0, y0, x1, y1 = box
        # the card's centre is the marker's, so centring the card centres the marker
        assert abs((x0 + x1) / 2 - centre[0]) < 2 and abs((y0 + y1) / 2 - centre[1]) < 2
        # the arrow: dark pixels between the cut line's top and the marker's quiet zone
        strip = np.asarray(page)[y0 + 2 : round(c[:, 1].min()) - 2, x0 + 2 : x1 - 2]
        assert (strip < 128).sum() > 20
        above = np.asarray(page)[y0 - round(3 * PX_PER_MM) : y0 - 1, x0:x1]  # the gap above
        assert (above < 128).sum() == 0  # nothing of the card outside its cut line
        return
    pytest.fail("no page shows the robot marker")


def test_board_page_is_a4_with_the_board_at_true_size_and_a_scale_bar():
    from vision.charuco import BoardSpec
    from vision.sheet import render_board_page

    spec = BoardSpec()
    page = render_board_page(spec, DPI)
    assert page.size == (round(297 * PX_PER_MM), round(210 * PX_PER_MM))
    assert longest_black_run_px(page) / PX_PER_MM == pytest.approx(100.0, abs=0.2)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(spec.board()).detectBoard(np.asarray(page))
    assert len(ids) == 24
    pts = corners.reshape(-1, 2)[np.argsort(ids.ravel())]
    # inner corners 0 and 1 are one square apart
    assert np.linalg.norm(pts[1] - pts[0]) / PX_PER_MM == pytest.approx(30.0, abs=0.3)
    label_band = np.asarray(page)[: round(17 * PX_PER_MM)]
    assert (label_band < 128).sum() > 100  # the label line is printed above the board
    with pytest.raises(ValueError, match="does not fit on A4"):
        render_board_page(BoardSpec(square_mm=60.0, marker_mm=40.0), DPI)


def test_markers_take_the_layout_from_the_lab_file(tmp_path, monkeypatch, capsys):
    (tmp_path / "big.json").write_text(json.dumps({"corner_side_mm": 120.0}))
    (tmp_path / "khepera-hil.toml").write_text('[arena]\nlayout = "big.json"\n')
    monkeypatch.chdir(tmp_path)
    assert main(["markers", "--out", "lab.png", "--dpi", "100"]) == 0
    written = capsys.readouterr().out.split()
    assert len(written) == len(render_sheet(MarkerLayout(corner_side_mm=120.0), 100))
    assert len(written) > len(render_sheet(MarkerLayout(), 100))
