"""Tests for khepera_hil/figures.py and the plot-model command: the paper's Figure 4."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from khepera_hil.commands import plot_model
from khepera_hil.ekm import ExtendedKohonenMap, ModelFileError
from khepera_hil.figures import fan_out_arrows, plot_map
from tests.support.command_runner import run_command


def main(argv: list[str]) -> int:
    return run_command(plot_model, argv)


@pytest.fixture(scope="module")
def ekm() -> ExtendedKohonenMap:
    rng = np.random.default_rng(0)
    X = rng.integers(0, 6, (600, 2)).astype(float)
    theta = (X[:, 1] - X[:, 0]) * 8.0 / 53.0
    Y = np.stack([theta, 4.0 * (X[:, 0] + X[:, 1])], axis=1)
    names = {"input_names": ("wl", "wr"), "output_names": ("theta_rad", "delta_mm")}
    return ExtendedKohonenMap(6, 6, 2, 2, seed=0, **names).fit(X, Y)


def colour_share(path, predicate) -> float:
    pixels = np.asarray(Image.open(path).convert("RGB")).astype(int)
    return float(predicate(pixels[..., 0], pixels[..., 1], pixels[..., 2]).mean())


def test_plot_map_draws_neurons_grid_and_arrows(ekm, tmp_path):
    path = plot_map(ekm, tmp_path / "fig4.png", title="test map")
    image = Image.open(path)
    assert image.format == "PNG" and image.width > 800 and image.height > 400
    red = colour_share(path, lambda r, g, b: (r > 150) & (g < 90) & (b < 90))
    dark = colour_share(path, lambda r, g, b: (r < 60) & (g < 60) & (b < 60))
    assert red > 0.002  # the fan-out arrows
    assert dark > 0.002  # the neurons and the text


def test_arrows_grow_with_the_distance(ekm, tmp_path):
    short = ExtendedKohonenMap.from_weights(6, 6, ekm.fan_in, ekm.fan_out * [1.0, 0.0])
    path = plot_map(short, tmp_path / "no_arrows.png")
    assert colour_share(path, lambda r, g, b: (r > 150) & (g < 90) & (b < 90)) < 0.0005


def test_plot_map_needs_two_inputs_and_two_outputs(tmp_path):
    one = ExtendedKohonenMap.from_weights(1, 2, [[0.0], [1.0]], [[0.0], [1.0]])
    with pytest.raises(ValueError, match="2 inputs and 2 outputs"):
        plot_map(one, tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_plot_model_command_writes_the_figure(ekm, tmp_path, capsys):
    model = ekm.save(tmp_path / "model.npz")
    out = tmp_path / "fig4.png"
    assert main(["plot-model", str(model), "--out", str(out)]) == 0
    assert Image.open(out).format == "PNG"
    assert str(out) in capsys.readouterr().out
    assert main(["plot-model", str(model), "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)  # the whole of stdout
    assert report == {"figure": str(out), "model": str(model), "grid": [ekm.rows, ekm.cols]}


def test_plot_model_command_reports_a_bad_model(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"nonsense")
    with pytest.raises(ModelFileError, match=r"bad\.npz: corrupt"):
        main(["plot-model", str(bad), "--out", str(tmp_path / "f.png")])
    assert not (tmp_path / "f.png").exists()


def test_arrows_point_along_theta_from_up_with_length_proportional_to_delta():
    fan_in = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]
    fan_out = [[0.0, 10.0], [np.pi / 2, 20.0], [-np.pi / 2, 20.0], [np.pi, 5.0]]
    ekm = ExtendedKohonenMap.from_weights(1, 4, fan_in, fan_out)
    origins, vectors = fan_out_arrows(ekm)
    np.testing.assert_array_equal(origins, fan_in)
    unit = vectors / np.hypot(*vectors.T)[:, None]
    np.testing.assert_allclose(unit, [[0, 1], [-1, 0], [1, 0], [0, -1]], atol=1e-12)  # CCW = left
    np.testing.assert_allclose(np.hypot(*vectors.T), [0.4, 0.8, 0.8, 0.2])  # cell 1, longest 0.8
