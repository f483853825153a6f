"""Dataset provenance: collect writes the dataset's metadata beside the CSV, train copies it
into the model's metadata; a resumed file keeps its first metadata and lists the resumption."""

from __future__ import annotations

import json

import pytest

from khepera_hil.cli import main
from khepera_hil.dataset import DatasetError, metadata_path, read_metadata
from khepera_hil.ekm import ExtendedKohonenMap

COLLECT = ["collect", "--emulator", "open", "--camera-size", "960x540", "--no-record"]


def test_collect_writes_provenance_and_train_copies_it_into_the_model(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    data = tmp_path / "data.csv"
    assert main([*COLLECT, "--n", "6", "--seed", "4", "--out", str(data)]) == 0
    assert metadata_path(data) == tmp_path / "data.meta.json"
    meta = read_metadata(data)
    assert meta["robot"] == "emulator" and meta["world"] == "open" and meta["seed"] == 4
    assert meta["world_pulse_mm"] == 0.08 and meta["pulse_mm"] == 0.08
    assert meta["camera"] == "synthetic 960x540" and meta["khepera_hil_version"]
    assert meta["collect"]["n"] == 6 and meta["created"].startswith("20")
    assert data.read_text().splitlines()[0].startswith("wl,wr,")  # the CSV itself stays plain
    assert main([*COLLECT, "--n", "8", "--seed", "4", "--out", str(data), "--resume"]) == 0
    resumed = read_metadata(data)
    assert resumed["collect"]["n"] == 6 and resumed["resumed"][0]["collect"]["n"] == 8
    assert resumed["resumed"][0]["at_example"] == 6
    model = tmp_path / "m.npz"
    assert main(["train", str(data), "--out", str(model), "--grid", "2x2", "--holdout", "0"]) == 0
    provenance = ExtendedKohonenMap.load(model).provenance
    assert provenance["dataset"] == str(data) and provenance["examples"] == 8
    assert provenance["world"] == "open" and provenance["seed"] == 4


def test_a_corrupt_metadata_file_is_a_clear_error(tmp_path):
    data = tmp_path / "d.csv"
    data.write_text("wl,wr,theta_rad,delta_mm\n1,2,0.1,5\n")
    assert read_metadata(data) == {}
    metadata_path(data).write_text("{not json")
    with pytest.raises(DatasetError, match=r"d\.meta\.json"):
        read_metadata(data)
    metadata_path(data).write_text(json.dumps([1, 2]))
    with pytest.raises(DatasetError, match="JSON object"):
        read_metadata(data)
