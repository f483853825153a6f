"""Experiments on the real-time path: a paced pty, the MJPEG camera, the wall clock, lab realism."""

from __future__ import annotations

import json

from khepera_hil import experiments as ex
from khepera_hil.ekm import ExtendedKohonenMap
from khepera_hil.experiments.fig6 import BASELINES


def test_a_short_hil_fig6_run_drives_through_pty_and_mjpeg_at_a_time_scale(tmp_path):
    config = ex.ExperimentConfig(
        hil=True, time_scale=6.0, pairs=1, camera_px=(800, 450), workers=1, max_steps=40
    )
    result = ex.run_fig6(
        tmp_path,
        config,
        conditions={},
        baselines={"analytic": BASELINES["analytic"]},
        ekm=ExtendedKohonenMap(6, 6, 2, 2),  # the analytic baseline steers; the map is unused
    )
    m = result.baselines["analytic"]
    assert m.n == 1 and m.success_15mm == 1.0
    saved = json.loads((tmp_path / "fig6.json").read_text())["settings"]
    assert saved["path"] == "hil" and saved["realism"] == "lab" and saved["time_scale"] == 6.0
    assert m.failures == {} and m.per_seed["0"].success_15mm == 1.0
