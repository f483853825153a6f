"""The experiments end to end on the emulator (camera and tracker in the loop), kept small."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, replace

import numpy as np
import pytest

from khepera_hil import experiments as ex
from khepera_hil import runners
from khepera_hil.cli import main
from khepera_hil.control import EkmSteering, GotoConfig, goto
from khepera_hil.ekm import ExtendedKohonenMap
from khepera_hil.robot import Point, Pose
from khepera_hil.sweep import parse_vary
from khepera_hil.trials import FollowTrial, Trial, read_rows

SMALL = ex.ExperimentConfig(examples=250, camera_px=(800, 450), workers=1)
KEYS = {
    "success_15mm",
    "success_30mm",
    "median_steps",
    "path_ratio",
    "median_error_mm",
    "p90_error_mm",
    "n",
}


@pytest.fixture(scope="module")
def fig6(tmp_path_factory):
    out = tmp_path_factory.mktemp("fig6")
    conditions = {n: ex.CONDITIONS[n] for n in ("camera", "blind", "halved_adapt_every_5")}
    result = ex.run_fig6(
        out,
        replace(SMALL, pairs=4, seed=1),
        conditions=conditions,
        baselines={"analytic": ex.BASELINES["analytic"]},
    )
    return out, result


def test_the_analytic_baseline_starts_beside_the_training_and_the_longest_go_first():
    from khepera_hil.experiments import fig6 as f6
    from khepera_hil.experiments.sweep import units

    unit = units(SMALL, ex.Sweep())[0]
    named = {**ex.CONDITIONS, **ex.BASELINES}
    train, analytic = f6._unit_job(unit, named, None, None)
    assert train.fn is f6.train_map and analytic.key == (unit.name, "analytic")
    assert analytic.args[2] is None  # no map: it need not wait for one
    ekm = ExtendedKohonenMap(2, 2, 2, 2, seed=0)
    assert train.then is not None
    driven = sorted(train.then(f6.TrainedMap(ekm, {"quality": {}}, "")), key=lambda j: -j.priority)
    assert {j.key[1] for j in driven} == set(named) - {"analytic"}
    assert driven[0].key[1] == "halved_every_2" and driven[-1].key[1] == "blind"
    assert train.priority > sum(j.priority for j in driven)  # what waits on it


def test_pairs_respect_walls_and_distances():
    pairs = ex.make_pairs(200, 3, (1000.0, 750.0))
    assert pairs == ex.make_pairs(200, 3, (1000.0, 750.0))
    for start, target in pairs:
        for p in (start.point, target):
            assert 100 <= p.x_mm <= 900 and 100 <= p.y_mm <= 650
        assert 150 <= start.point.distance_to(target) <= 600
    headings = [s.theta_rad for s, _ in pairs]
    assert min(headings) < -2.8 and max(headings) > 2.8  # random headings all round


def test_fig6_writes_the_schema_and_the_camera_gets_there(fig6):
    out, _ = fig6
    stored = json.loads((out / "fig6.json").read_text())
    assert stored["seeds"] == [1] and stored["trials"] == "fig6_trials.csv"
    assert set(stored["conditions"]) == {"camera", "blind", "halved_adapt_every_5"}
    for group in ("conditions", "baselines"):
        for m in stored[group].values():
            assert set(m) >= KEYS | {"success_15mm_ci95", "success_30mm_ci95", "per_seed"}
            assert m["n"] == 4 and set(m["per_seed"]) == {"1"}
            low, high = m["success_15mm_ci95"]
            assert low <= m["success_15mm"] <= high
    camera = stored["conditions"]["camera"]
    assert camera["success_15mm"] >= 0.75 and camera["median_error_mm"] < 10.0
    assert 1.0 <= camera["path_ratio"] < 1.3
    assert stored["models"]["seed1"]["examples"] == 250
    with open(out / "fig6_trials.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 * 4 and {r["seed"] for r in rows} == {"1"}
    for name in ("fig6.png", "fig6_success.png", "fig6_error.png"):
        assert (out / name).stat().st_size > 10_000
    assert (out / "model.npz").exists() and (out / "examples.csv").exists()


def test_adaptation_switches_on_for_the_halved_wheel(fig6):
    _, result = fig6
    adapted = result.conditions["halved_adapt_every_5"]
    assert adapted.adaptations >= 1 and adapted.online_examples >= 3
    assert result.conditions["camera"].adaptations == 0


def test_goto_modes_on_the_emulator(fig6):
    from khepera_hil.ekm import ExtendedKohonenMap

    out, _ = fig6
    ekm = ExtendedKohonenMap.load(out / "model.npz")
    config = replace(SMALL, camera_px=(800, 450))
    start, target = Pose(250.0, 250.0, 0.4), Point(600.0, 450.0)
    with ex.emulated(ex.fig6_world(2), config) as rig:
        for mode, within in (("camera", 15.0), ("every:3", 30.0), ("blind", 60.0)):
            rig.world.target = target
            ex.teleport(rig, start)
            result = goto(rig, EkmSteering(ekm), target, GotoConfig(mode=mode))
            assert result.arrived, mode
            assert rig.world.pose().point.distance_to(target) < within, mode
            assert rig.world.velocity() == (0.0, 0.0)


def test_fig4_and_fig7_reuse_the_model(fig6, tmp_path):
    out, _ = fig6
    path = ex.run_fig4(tmp_path, model=out / "model.npz")
    assert path.name == "fig4.png" and path.stat().st_size > 10_000
    result = ex.run_fig7(tmp_path, SMALL, starts=3, model=out / "model.npz", max_steps=150)
    o = result.obstacles
    assert o.n == 3 and o.reach_share >= 2 / 3
    assert result.obstacles_without_avoidance is not None
    assert result.moving_lamp.steps == 300
    assert math.isfinite(result.moving_lamp.mean_distance_mm)
    assert json.loads((tmp_path / "fig7.json").read_text())["obstacles"] == asdict(o)
    assert (tmp_path / "fig7.png").exists()
    rows = read_rows(tmp_path / "fig7_trials.csv", FollowTrial)
    assert [(r.part, r.start) for r in rows] == [
        *(("obstacles", i) for i in range(3)),
        *(("obstacles_without_avoidance", i) for i in range(3)),
    ]
    assert o.reach_share == pytest.approx(np.mean([r.reached for r in rows[:3]]))
    assert result.avoidance is not None and result.avoidance.starts == 3


def test_fig7_over_seeds_pools_the_starts_of_every_seed(fig6, tmp_path):
    model = fig6[0] / "model.npz"
    sweep = ex.Sweep(seeds=(0, 5))
    result = ex.run_fig7(
        tmp_path, SMALL, sweep=sweep, starts=2, model=model, max_steps=60, avoid_proximity=0
    )
    rows = read_rows(tmp_path / "fig7_trials.csv", FollowTrial)
    assert sorted((r.seed, r.start) for r in rows) == [(0, 0), (0, 1), (5, 0), (5, 1)]
    o = result.obstacles
    assert o.n == 4 and set(o.per_seed) == {"0", "5"}
    assert o.reach_share == pytest.approx(np.mean(list(o.per_seed.values())))
    assert set(result.moving_lamp.per_seed) == {"seed0", "seed5"}
    assert result.obstacles_without_avoidance is None and result.seeds == [0, 5]


def test_shadowed_starts_cannot_see_the_lamp():
    world = ex.fig7_world(0)
    scene = world.scene()
    lamp = world.lamps[0]
    import numpy as np

    for s in ex.shadowed_starts(world, 10, 4):
        assert scene.blocked(np.array([s.x_mm, s.y_mm]), np.array([lamp.x_mm, lamp.y_mm]))
        assert scene.clearance_mm(s.x_mm, s.y_mm) >= 60.0


@pytest.mark.parametrize(
    "argv, message",
    [
        (["experiment", "fig9", "--out", "x"], "invalid choice"),
        (["experiment", "fig6", "--out", "x", "--pairs", "0"], "must be >= 1"),
        (["experiment", "fig6", "--out", "x", "--camera-size", "big"], "WIDTHxHEIGHT"),
        (["experiment", "fig6", "--out", "x", "--model", "m.npz"], "does not exist"),
        (["experiment", "fig6", "--out", "x", "--time-scale", "4"], "add --hil"),
        (["experiment", "fig6", "--out", "x", "--conditions", "camera,fast"], "unknown fast"),
        (["experiment", "fig7", "--out", "x", "--conditions", "camera"], "picks fig6"),
        (["experiment", "fig6", "--out", "x", "--hil", "--realism", "office"], "invalid choice"),
        (["experiment", "fig7", "--out", "x", "--model", "missing.npz"], "does not exist"),
        (["goto", "--model", "m.npz", "--emulator"], "--target"),
        (["goto", "--model", "m.npz", "--target", "1;2", "--emulator"], "X,Y"),
        (
            ["goto", "--model", "m.npz", "--target", "1,2", "--mode", "every:0", "--emulator"],
            "mode must be",
        ),
        (["goto", "--model", "m.npz", "--target", "1,2"], "say which robot"),
        (["goto", "--target", "1,2", "--emulator", "--no-record"], "--model is required"),
        (["follow-light", "--model", "m.npz", "--delta", "-3", "--emulator"], "must be positive"),
        (["collect", "--out", "d.csv", "--speeds", "5:0", "--emulator"], "LOW <= HIGH"),
        (["experiment", "fig4", "--out", "x", "--record-dir", "r", "--no-record"], "not both"),
        (["goto", "--analytic", "--target", "5000,50", "--emulator", "--no-record"], "outside"),
    ],
)
def test_command_argument_errors(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert message in capsys.readouterr().err


def test_collect_refuses_to_overwrite_without_resume(tmp_path, capsys):
    out = tmp_path / "d.csv"
    out.write_text("wl,wr\n")
    with pytest.raises(SystemExit):
        main(["collect", "--out", str(out), "--emulator", "--no-record"])
    assert "--resume" in capsys.readouterr().err


def test_collect_train_goto_from_the_command_line(tmp_path, capsys):
    data, model = tmp_path / "d.csv", tmp_path / "m.npz"
    robot = ["--emulator", "--camera-size", "800x450", "--no-record"]
    assert main(["collect", "--n", "120", "--out", str(data), *robot]) == 0
    first = data.read_text().splitlines()
    printed = capsys.readouterr()
    assert "collected: 120/120 example" in printed.err and "120 examples" in printed.out
    assert main(["collect", "--n", "150", "--out", str(data), "--resume", *robot]) == 0
    lines = data.read_text().splitlines()
    assert len(lines) == 151 and lines[:121] == first and len(set(lines)) == 151
    assert "150 examples" in capsys.readouterr().out
    with open(data) as f:
        rows = list(csv.DictReader(f))
    for end, wall_mm in (("start", 100.0), ("end", 100.0 - 45.0)):  # at most 40 mm per example
        xy = np.array([[float(r[f"x_{end}_mm"]), float(r[f"y_{end}_mm"])] for r in rows])
        inner = np.minimum(xy, np.array([1000.0, 750.0]) - xy).min()
        assert inner > wall_mm, end  # kept in the arena, away from the walls
    assert main(["train", str(data), "--out", str(model)]) == 0
    capsys.readouterr()
    code = main(["goto", "--model", str(model), "--target-marker", "--json", *robot])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["reason"] == "arrived"
    assert summary["camera_distance_mm"] < 15.0
    assert main(["follow-light", "--model", str(model), "--max-steps", "5", *robot]) == 0
    assert "after 5 steps" in capsys.readouterr().out
    light = ["--duration", "6", "--dt", "2", "--delta", "10", "--json"]
    assert main(["follow-light", "--model", str(model), *light, *robot]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["reason"] == "duration" and summary["steps"] == 3


def test_goto_and_follow_light_record_the_map_they_steer_with(fig6, tmp_path, capsys):
    from khepera_hil.ekm import ExtendedKohonenMap
    from khepera_hil.inspect_rrd import read_recording

    model = fig6[0] / "model.npz"
    fan_in = ExtendedKohonenMap.load(model).fan_in
    robot = ["--model", str(model), "--emulator", "--camera-size", "640x480"]
    runs = {
        "goto": ["goto", "--target", "600,400", "--max-steps", "4", *robot],
        "follow-light": ["follow-light", "--max-steps", "3", *robot],
    }
    for name, argv in runs.items():
        path = tmp_path / f"{name}.rrd"
        main([*argv, "--rrd", str(path)])
        data = read_recording(path)
        neurons = data.series["ekm/map/input/neurons"]
        assert np.allclose(neurons.column("Points2D:positions")[0], fan_in), name
        assert list(neurons.steps) == [0], name
    steps, _ = data.poses("camera")  # light following needs no camera; it is recorded
    assert list(steps) == [0, 1, 2, 2]  # and a last fix, for the final distance to the lamp


def test_experiment_command_records_its_runs_and_inspect_reads_one(fig6, tmp_path, capsys):
    model = fig6[0] / "model.npz"
    out = tmp_path / "fig7"
    argv = ["experiment", "fig7", "--out", str(out), "--starts", "1", "--model", str(model)]
    assert main([*argv, "--camera-size", "640x480"]) == 0
    printed = capsys.readouterr().out
    recordings = out / "recordings"
    names = {p.stem for p in recordings.glob("*.rrd")}
    assert names == {"fig7-obstacles", "fig7-obstacles-no-avoid", "fig7-moving-lamp"}
    assert f"recordings: 3 files in {recordings}/" in printed
    assert "khepera-hil inspect " in printed

    assert main(["inspect", str(recordings / "fig7-moving-lamp.rrd"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    moving = json.loads((out / "fig7.json").read_text())["moving_lamp"]
    assert summary["complete"] and summary["run_name"] == "fig7-moving-lamp"
    assert summary["last_step"] - summary["first_step"] + 1 == moving["steps"]
    assert {"ekm/map/input", "sensors/ambient", "world/robot/truth"} <= set(summary["entities"])

    elsewhere, quiet = tmp_path / "rec", tmp_path / "quiet"
    assert (
        main(
            [
                "experiment",
                "fig4",
                "--out",
                str(tmp_path / "fig4"),
                "--examples",
                "20",
                "--camera-size",
                "640x480",
                "--record-dir",
                str(elsewhere),
            ]
        )
        == 0
    )
    assert [p.name for p in elsewhere.glob("*.rrd")] == ["collect.rrd"]
    assert f"recordings: 1 file in {elsewhere}/" in capsys.readouterr().out
    assert (
        main(
            [
                "experiment",
                "fig4",
                "--out",
                str(quiet),
                "--examples",
                "20",
                "--camera-size",
                "640x480",
                "--no-record",
            ]
        )
        == 0
    )
    assert not (quiet / "recordings").exists() and "recordings" not in capsys.readouterr().out


def test_goto_adapts_a_map_to_a_halved_wheel_and_saves_it(fig6, tmp_path, capsys):
    from khepera_hil.ekm import ExtendedKohonenMap

    world = tmp_path / "halved.toml"
    world.write_text(HALVED_WORLD)
    model, adapted = fig6[0] / "model.npz", tmp_path / "adapted.npz"
    argv = ["goto", "--model", str(model), "--target", "650,375", "--mode", "every:5", "--adapt"]
    argv += ["--save-model", str(adapted), "--emulator", str(world), "--camera-size", "640x480"]
    code = main([*argv, "--no-record", "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["reason"] == "arrived" and summary["camera_distance_mm"] < 15.0
    assert summary["adapt_switches"] >= 1 and summary["learned"] >= 3
    before, after = ExtendedKohonenMap.load(model), ExtendedKohonenMap.load(adapted)
    turned_more = after.fan_out[:, 0] - before.fan_out[:, 0]  # the halved left wheel turns left
    assert turned_more.max() > 0.15 and turned_more.min() > -0.02


HALVED_WORLD = """
[arena]
width_mm = 1000
height_mm = 750

[robot]
wheel_factor = [0.5, 1.0]

[start]
x_mm = 200
y_mm = 375
theta_deg = 0
"""


TINY = replace(SMALL, pairs=2, examples=40, max_steps=60)
TWO = {n: ex.CONDITIONS[n] for n in ("camera", "halved_adapt_every_5")}


def _rows(out):
    return read_rows(out / "fig6_trials.csv", Trial)


def test_a_seed_sweep_pools_what_each_seed_gives_alone(fig6, tmp_path):
    ekm = ExtendedKohonenMap.load(fig6[0] / "model.npz")
    kw = {"conditions": TWO, "baselines": {}, "ekm": ekm}
    swept = ex.run_fig6(tmp_path / "both", TINY, sweep=ex.Sweep(seeds=(1, 2)), **kw)
    alone = {s: ex.run_fig6(tmp_path / f"s{s}", replace(TINY, seed=s), **kw) for s in (1, 2)}
    assert _rows(tmp_path / "both") == _rows(tmp_path / "s1") + _rows(tmp_path / "s2")
    for name, pooled in swept.conditions.items():
        per_seed = [alone[s].conditions[name] for s in (1, 2)]
        assert pooled.success_15mm == pytest.approx(np.mean([m.success_15mm for m in per_seed]))
        assert pooled.success_30mm == pytest.approx(np.mean([m.success_30mm for m in per_seed]))
        assert pooled.per_seed["2"].success_15mm == per_seed[1].success_15mm
        assert pooled.n == 4
    assert swept.seeds == [1, 2] and swept.comparisons == []  # halved_every_5 was not run


def test_local_and_dask_runs_give_identical_trials(tmp_path):
    from distributed import LocalCluster

    sweep = ex.Sweep(seeds=(0, 1))
    kw = {"conditions": {"camera": ex.CONDITIONS["camera"]}, "baselines": {}}
    local = ex.run_fig6(tmp_path / "local", TINY, sweep=sweep, **kw)
    with LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
    ) as cluster:
        dask = ex.run_fig6(tmp_path / "dask", TINY, sweep=replace(sweep, dask=cluster), **kw)
    rows = _rows(tmp_path / "local")
    assert len(rows) == 2 * 2 and rows == _rows(tmp_path / "dask")
    assert local.conditions == dask.conditions
    for seed in (0, 1):
        maps = [
            ExtendedKohonenMap.load(d / "models" / f"seed{seed}" / "model.npz")
            for d in (tmp_path / "local", tmp_path / "dask")
        ]
        assert np.array_equal(maps[0].fan_out, maps[1].fan_out)


def test_a_vary_sweep_writes_a_row_per_value_per_seed(fig6, tmp_path):
    ekm = ExtendedKohonenMap.load(fig6[0] / "model.npz")
    sweep = ex.Sweep(seeds=(0, 3), vary=parse_vary("wheel_factor=0.5,0.8"))
    halved = {"halved_camera": ex.CONDITIONS["halved_camera"]}
    result = ex.run_fig6(
        tmp_path, replace(TINY, pairs=1), sweep=sweep, conditions=halved, baselines={}, ekm=ekm
    )
    rows = _rows(tmp_path)
    assert sorted((r.value, r.seed) for r in rows) == [
        ("0.5", 0),
        ("0.5", 3),
        ("0.8", 0),
        ("0.8", 3),
    ]
    assert {r.vary for r in rows} == {"wheel_factor"}
    assert result.vary is not None and result.vary.values == ["0.5", "0.8"]
    assert set(result.vary.by_value["0.8"].conditions["halved_camera"].per_seed) == {"0", "3"}
    assert result.conditions == {}
    assert (tmp_path / "fig6_vary_wheel_factor.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--seeds", "3-1"], "runs backwards"),
        (["--seeds", "0-2", "--seed", "4"], "not both"),
        (["--vary", "speed=1,2"], "NAME=V1"),
        (["--vary", "examples=5"], "must be >= 10"),
    ],
)
def test_sweep_argument_errors(argv, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        main(["experiment", "fig6", "--out", str(tmp_path), *argv])
    assert e.value.code == 2 and message in capsys.readouterr().err


def test_fig4_refuses_sweeps(capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        main(["experiment", "fig4", "--out", str(tmp_path), "--seeds", "0-1"])
    assert e.value.code == 2 and "fig6 and fig7" in capsys.readouterr().err


def test_an_unreachable_dask_scheduler_is_one_line(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(runners, "DASK_CONNECT_TIMEOUT_S", 1.0)  # the suite need not wait 10 s
    argv = ["experiment", "fig6", "--out", str(tmp_path), "--dask", "tcp://127.0.0.1:9"]
    with pytest.raises(SystemExit) as e:
        main([*argv, "--pairs", "1", "--examples", "10", "--conditions", "camera"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in err
    assert "Traceback" not in err and not (tmp_path / "fig6.json").exists()
