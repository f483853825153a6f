"""Marker layouts: the defaults, and every bad layout file refused naming the file and the key."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vision.markers import MAX_ARENA_MM, MarkerLayout, parse_arena


def _write(tmp_path: Path, data: object) -> Path:
    path = tmp_path / "layout.json"
    path.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return path


def test_a_layout_file_round_trips(tmp_path):
    layout = MarkerLayout(robot_id=3, corner_ids=(20, 21, 22, 23), robot_height_mm=45.0)
    assert MarkerLayout.load(_write(tmp_path, layout.to_json())) == layout


@pytest.mark.parametrize(
    ("data", "words"),
    [
        ('{"robot_height_mm": NaN}', ["robot_height_mm", "<= 500", "nan"]),
        ('{"arena_w_mm": Infinity}', ["arena_w_mm", "inf"]),
        ({"robot_id": 10}, ["robot_id 10", "corner_ids", "different"]),
        ({"target_id": 0}, ["target_id 0", "different"]),
        ({"corner_ids": [10, 11, 12, 12]}, ["corner_ids", "different"]),
        ({"robot_height_mm": 5000}, ["robot_height_mm", "0 <= robot_height_mm <= 500", "5000"]),
        ({"robot_height_mm": -1}, ["robot_height_mm", "-1"]),
        ({"arena_w_mm": 1e9}, ["arena_w_mm", f"<= {MAX_ARENA_MM:g}"]),
        ({"corner_side_mm": 0}, ["corner_side_mm", "0 < corner_side_mm"]),
        ({"corner_ids": 5}, ["corner_ids", "list of 4", "5"]),
        ({"corner_ids": [10, 11, 12]}, ["corner_ids", "list of 4"]),
        ({"corner_ids": ["a", 11, 12, 13]}, ["corner_ids", "'a'", "not a marker id"]),
        ({"robot_id": 60}, ["robot_id", "60", "DICT_4X4_50 (0..49)"]),
        ({"robot_id": True}, ["robot_id", "True"]),
        ({"robot_side_mm": "40"}, ["robot_side_mm", "'40'"]),
        ({"dictionary": 4}, ["dictionary", "DICT_4X4_50"]),
        ({"colour": "red"}, ["unknown keys", "colour"]),
        ([1, 2], ["JSON object"]),
        ("{not json", ["cannot read"]),
    ],
)
def test_a_bad_layout_file_names_the_file_and_the_key(tmp_path, data, words):
    path = _write(tmp_path, data)
    with pytest.raises(ValueError) as e:
        MarkerLayout.load(path)
    message = str(e.value)
    assert str(path) in message and "\n" not in message
    for word in words:
        assert word in message


def test_arena_options_are_bounded():
    assert parse_arena("1200x800") == (1200.0, 800.0)
    with pytest.raises(ValueError, match=r"within 0\.\.10000 mm"):
        parse_arena("1000000000x750")
    with pytest.raises(ValueError, match="within"):
        parse_arena("0x750")
