"""Realism presets and world files' [realism] tables: what a lab's imperfections are."""

from __future__ import annotations

import re

import pytest

from sim.realism import PRESETS, Realism, realism_from_table, realism_named
from sim.world_config import load_world


def test_none_is_ideal_and_lab_is_what_a_lab_has():
    assert realism_named("none").ideal
    lab = realism_named("lab")
    assert not lab.ideal
    assert lab.camera_fps == 30 and 0.08 <= lab.latency_s <= 0.12 and lab.latency_jitter_s > 0
    assert 0.005 <= lab.drop_rate <= 0.02 and lab.jpeg_quality is not None
    assert 0.01 <= lab.motor_tau_s <= 0.1 and 0.01 <= lab.wheel_gain_spread <= 0.05
    assert lab.baud == 9600 and 0 < lab.firmware_delay_s < 0.01 and lab.estimated_intrinsics
    assert "30 fps" in lab.describe() and "9600 baud" in lab.describe()
    with pytest.raises(ValueError, match=r"unknown realism 'office'.*none, lab"):
        realism_named("office")


def test_latency_jitters_but_frames_keep_their_order():
    lab = PRESETS["lab"]
    lat = [lab.latency_of(0, k) for k in range(300)]
    assert min(lat) < lab.latency_s < max(lat)
    deliveries = [k / lab.camera_fps + d for k, d in enumerate(lat)]
    assert deliveries == sorted(deliveries)
    assert lat == [lab.latency_of(0, k) for k in range(300)]  # seeded: runs repeat
    dropped = sum(lab.dropped(0, k) for k in range(3000))
    assert 10 <= dropped <= 60  # about 1 %


def test_wheel_gains_are_fixed_per_seed_and_a_few_percent():
    lab = PRESETS["lab"]
    assert lab.wheel_gains(0) == lab.wheel_gains(0) != lab.wheel_gains(1)
    assert all(0.85 < g < 1.15 and g != 1.0 for g in lab.wheel_gains(0))
    assert Realism().wheel_gains(0) == (1.0, 1.0)


def test_table_takes_a_preset_and_overrides(tmp_path):
    r = realism_from_table({"preset": "lab", "latency_s": 0.2, "baud": 38400})
    assert r.latency_s == 0.2 and r.baud == 38400 and r.camera_fps == 30
    assert realism_from_table({"motor_tau_s": 0.05}) == Realism(motor_tau_s=0.05)
    world = tmp_path / "w.toml"
    world.write_text('[realism]\npreset = "lab"\njpeg_quality = 60\n')
    config = load_world(world)
    assert config.realism.jpeg_quality == 60 and config.realism.motor_tau_s > 0
    assert load_world().realism.ideal


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"preset": "office"}, "unknown realism 'office'"),
        ({"preset": 3}, "preset must be a name"),
        ({"latency": 0.1}, "unknown key 'latency'"),
        ({"drop_rate": 1.5}, r"drop_rate must be in \[0, 1\), got 1.5"),
        ({"jpeg_quality": 0}, "jpeg_quality must be an integer 1..100 or unset, got 0"),
        ({"latency_s": 0.1}, "need camera_fps"),
        ({"baud": "fast"}, "baud must be one of 9600, .*115200 or unset, got 'fast'"),
    ],
)
def test_bad_tables_say_what_is_wrong(tmp_path, table, message):
    with pytest.raises(ValueError, match=message):
        realism_from_table(table)


def test_a_bad_realism_table_in_a_world_file_names_the_file(tmp_path):
    world = tmp_path / "w.toml"
    world.write_text("[realism]\nmotor_tau_s = -1\n")
    with pytest.raises(
        ValueError, match=r"w.toml: \[realism\]: motor_tau_s must be 0..10 s, got -1$"
    ):
        load_world(world)


@pytest.mark.parametrize(
    ("key", "value", "allowed"),
    [
        ("camera_fps", "inf", r"in \(0, 1000\] frames a second or unset"),
        ("camera_fps", "1e6", r"in \(0, 1000\] frames a second or unset"),
        ("latency_s", "1e9", "0..10 s"),
        ("latency_s", "nan", "0..10 s"),
        ("latency_jitter_s", "5", "0..1 s"),
        ("drop_rate", "-0.1", r"in \[0, 1\)"),
        ("jpeg_quality", "101", "an integer 1..100 or unset"),
        ("exposure_s", "inf", "0..1 s or unset"),
        ("motor_tau_s", "1e300", "0..10 s"),
        ("wheel_gain_spread", "0.5", r"in \[0, 0.3\)"),
        ("baud", "1234", "one of 9600, 19200, 38400, 57600, 115200 or unset"),
        ("baud", "1e9", "one of 9600, 19200, 38400, 57600, 115200 or unset"),
        ("firmware_delay_s", "inf", "0..10 s"),
        ("estimated_intrinsics", "1", "true or false"),
    ],
)
def test_every_realism_field_is_finite_and_bounded(tmp_path, key, value, allowed):
    """Each key of a world file's [realism] table: one line naming the file, key and range."""
    world = tmp_path / "w.toml"
    world.write_text(f'[realism]\npreset = "lab"\n{key} = {value}\n')
    with pytest.raises(ValueError) as e:
        load_world(world)
    message = str(e.value)
    assert "\n" not in message
    assert re.search(rf"w\.toml: \[realism\]: {key} must be {allowed}, got ", message), message
