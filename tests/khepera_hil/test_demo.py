"""``khepera-hil demo``: the whole pipeline, small, through the real command line."""

from __future__ import annotations

import json

from khepera_hil.cli import main
from khepera_hil.inspect_rrd import read_recording, summarize


def test_small_demo_writes_every_result_and_readable_recordings(tmp_path, capsys):
    out = tmp_path / "demo"
    argv = ["demo", "--out", str(out), "--examples", "80", "--pairs", "1", "--starts", "1"]
    assert main([*argv, "--json"]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)  # --json: the whole of stdout is one object
    printed = captured.err  # and the summary for a person goes to stderr
    assert result["fig6"] == json.loads((out / "fig6.json").read_text())
    assert result["model"]["examples"] == 80 and result["fig4"] == str(out / "fig4.png")
    for name in ("examples.csv", "model.npz", "fig4.png", "fig6.png", "fig6.json", "fig7.png"):
        assert (out / name).stat().st_size > 0, name
        assert name in printed
    fig6 = json.loads((out / "fig6.json").read_text())
    assert set(fig6["conditions"]) >= {"camera", "blind", "halved_camera", "halved_adapt_every_5"}
    assert fig6["models"]["seed0"]["examples"] == 80 and fig6["seeds"] == [0]

    recordings = sorted((out / "recordings").glob("*.rrd"))
    assert {p.stem for p in recordings} >= {"collect", "fig6-camera", "fig7-obstacles"}
    assert "rerun " in printed and "khepera-hil inspect" in printed
    camera = fig6["conditions"]["camera"]
    summary = summarize(read_recording(out / "recordings" / "fig6-camera.rrd"))
    assert summary.complete
    assert summary.steps >= camera["median_steps"]
    assert abs(summary.final_distance_mm - camera["median_error_mm"]) < 2.0
    assert summary.commands_by_letter["D"] >= camera["median_steps"]
    assert summary.camera_frames >= camera["median_steps"]
