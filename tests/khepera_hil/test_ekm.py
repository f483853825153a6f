"""Tests for khepera_hil/ekm.py: training, both modes, quality measures, persistence."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from khepera_hil.ekm import (
    MAX_NEURONS,
    ExtendedKohonenMap,
    ModelFileError,
    NotFittedError,
    Schedule,
    ShapeError,
    exponential_decay,
)

AXLE_MM = 53.0
UNIT_MM_S = 8.0


def kinematics(wl: np.ndarray, wr: np.ndarray, dt_s: float = 1.0) -> np.ndarray:
    """Differential drive: (heading change rad, chord length mm) after dt at constant speeds."""
    vl, vr = np.asarray(wl, float) * UNIT_MM_S, np.asarray(wr, float) * UNIT_MM_S
    theta = (vr - vl) * dt_s / AXLE_MM
    arc = (vl + vr) / 2.0 * dt_s
    safe = np.where(np.abs(theta) > 1e-12, theta, 1.0)
    chord = np.where(np.abs(theta) > 1e-12, 2.0 * arc / safe * np.sin(theta / 2.0), arc)
    return np.stack([theta, np.abs(chord)], axis=-1)


def examples(n: int = 1000, seed: int = 1, integer: bool = False, noise: float = 0.0):
    rng = np.random.default_rng(seed)
    X = rng.integers(0, 6, (n, 2)).astype(float) if integer else rng.uniform(0, 5, (n, 2))
    Y = kinematics(X[:, 0], X[:, 1]) * (1.0 + noise * rng.standard_normal((n, 2)))
    return X, Y


@pytest.fixture(scope="module")
def trained() -> tuple[ExtendedKohonenMap, np.ndarray, np.ndarray]:
    X, Y = examples()
    ekm = ExtendedKohonenMap(6, 6, 2, 2, seed=0, output_names=("theta_rad", "delta_mm"))
    return ekm.fit(X, Y), X, Y


def test_forward_approximates_trained_and_held_out_outputs(trained):
    ekm, X, Y = trained
    X_test, Y_test = examples(500, seed=7)
    for xs, ys in ((X, Y), (X_test, Y_test)):
        rmse = ekm.forward_rmse(xs, ys)
        assert np.all(rmse < 0.2 * ys.std(0)), (rmse, ys.std(0))


def test_integer_speeds_are_learned_almost_exactly():
    X, Y = examples(integer=True, noise=0.03)
    ekm = ExtendedKohonenMap(6, 6, 2, 2, seed=0).fit(X, Y)
    grid = np.array([(a, b) for a in range(6) for b in range(6)], float)
    truth = kinematics(grid[:, 0], grid[:, 1])
    err = np.abs(ekm.forward(grid) - truth)
    assert err[:, 0].max() < 0.03 and err[:, 1].max() < 1.5, err.max(0)


@pytest.mark.parametrize("init", ["random", "grid"])
def test_trained_map_is_ordered(init):
    X, Y = examples()
    ekm = ExtendedKohonenMap(6, 6, 2, 2, seed=3, init=init).fit(X, Y)
    assert ekm.topographic_error(X) < 0.05
    assert ekm.quantization_error(X) < 0.25


def test_topographic_error_detects_a_twisted_map():
    ekm = ExtendedKohonenMap.from_weights(1, 3, [[0.0], [2.0], [1.0]], [[0.0], [2.0], [1.0]])
    assert ekm.topographic_error(np.array([[0.4]])) == 1.0  # nearest two: neurons 0 and 2
    assert ekm.topographic_error(np.array([[1.6]])) == 0.0  # neurons 1 and 2: adjacent


def test_backward_of_forward_lands_on_the_target(trained):
    ekm, X, _ = trained
    y = ekm.forward(X[:200])
    assert np.allclose(ekm.forward(ekm.backward(y)), y)


def test_backward_finds_wheel_speeds_that_produce_the_wanted_displacement(trained):
    ekm, _, Y = trained
    wanted = examples(300, seed=11)[1]
    speeds = ekm.backward(wanted)
    achieved = kinematics(speeds[:, 0], speeds[:, 1])
    rmse = np.sqrt(((achieved - wanted) ** 2).mean(0))
    assert np.all(rmse < 0.25 * Y.std(0)), rmse


def test_ordered_backward_toward_the_side_turns_that_way(trained):
    ekm, _, _ = trained
    left = ekm.backward([0.5, 20.0], order=("theta_rad", "delta_mm"), tol=(0.05, 1.0))
    right = ekm.backward([-0.5, 20.0], order=(0, 1), tol=0.05)
    straight = ekm.backward([0.0, 30.0], order=(0, 1), tol=(0.05, 1.0))
    assert left[1] > left[0] + 2 and right[0] > right[1] + 2
    assert abs(straight[0] - straight[1]) < 0.6 and straight.mean() > 3.0


def tiny_map() -> ExtendedKohonenMap:
    fan_in = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]
    fan_out = [[0.0, 10.0], [0.05, 20.0], [0.3, 30.0], [-0.02, 40.0]]
    return ExtendedKohonenMap.from_weights(
        1, 4, fan_in, fan_out, output_names=("theta_rad", "delta_mm")
    )


@pytest.mark.parametrize(
    ("target", "tol", "winner"),
    [
        ((0.0, 38.0), 0.03, 3),  # neurons 0 and 3 within 0.03 of the best angle; 3 is nearer 38
        ((0.0, 38.0), 0.0, 0),  # no tolerance: the angle alone decides
        ((0.0, 38.0), 0.06, 3),  # 0, 1, 3 kept; 3 wins on distance
        ((0.0, 21.0), 0.06, 1),  # 0, 1, 3 kept; 1 wins on distance
        ((0.0, 21.0), 0.049, 0),  # 1 is 0.05 off: out; 0 (11 mm off) beats 3 (19 mm off)
        ((1.0, 10.0), 0.03, 2),  # tolerance is relative to the best match, not to the target
    ],
)
def test_ordered_competition_keeps_neurons_within_tol_of_the_best(target, tol, winner):
    ekm = tiny_map()
    assert ekm.winner_backward(target, order=(0, 1), tol=tol) == winner
    assert np.array_equal(ekm.backward(target, order=(0, 1), tol=tol), ekm.fan_in[winner])


def test_ordered_competition_on_distance_first_and_per_component_tol():
    ekm = tiny_map()
    # distance first: within 12 mm of the best (20 mm off 30 -> 2 is best at 1 mm; 3 at 9 mm)
    assert ekm.winner_backward((-0.02, 31.0), order=("delta_mm", "theta_rad"), tol=(10.0, 0)) == 3
    assert ekm.winner_backward((-0.02, 31.0), order=(1, 0), tol=(5.0, 0.0)) == 2
    assert ekm.winner_backward((0.3, 12.0), order=(1,)) == 0  # only the distance competes


def test_ordered_competition_batch_equals_single_queries():
    ekm = tiny_map()
    targets = np.random.default_rng(0).uniform([-0.1, 0.0], [0.4, 45.0], (50, 2))
    batch = ekm.winner_backward(targets, order=(0, 1), tol=(0.04, 2.0))
    singles = [ekm.winner_backward(t, order=(0, 1), tol=(0.04, 2.0)) for t in targets]
    assert batch.tolist() == singles
    assert ekm.backward(targets, order=(0, 1), tol=(0.04, 2.0)).shape == (50, 2)


def test_plain_backward_uses_per_component_scales():
    fan_in = [[0.0], [1.0]]
    fan_out = [[0.0, 0.0], [0.2, 10.0]]
    raw = ExtendedKohonenMap.from_weights(1, 2, fan_in, fan_out)
    scaled = ExtendedKohonenMap.from_weights(1, 2, fan_in, fan_out, out_scale=(0.1, 100.0))
    target = (0.2, 4.0)  # raw units: 4 mm off vs 6 mm off; scaled: the angle dominates
    assert raw.winner_backward(target) == 0
    assert scaled.winner_backward(target) == 1


def test_bad_order_and_tol_are_refused():
    ekm = tiny_map()
    for order in [(2,), ("speed",), (0, 0), ()]:
        with pytest.raises(ValueError, match="order"):
            ekm.backward((0.0, 1.0), order=order)
    for tol in [-1.0, (0.1,), (0.1, float("nan"))]:
        with pytest.raises(ValueError, match="tol"):
            ekm.backward((0.0, 1.0), order=(0, 1), tol=tol)


def test_a_neurons_weights_are_its_rows_of_the_whole_map_bit_for_bit(trained):
    ekm, _, _ = trained
    for k in range(ekm.size):
        w_in, w_out = ekm.neuron(k)
        assert np.array_equal(w_in, ekm.fan_in[k]) and np.array_equal(w_out, ekm.fan_out[k])


def test_shapes_single_and_batch(trained):
    ekm, X, _ = trained
    assert ekm.forward(X[0]).shape == (2,)
    assert ekm.forward(X[:5]).shape == (5, 2)
    assert isinstance(ekm.winner_forward(X[0]), int)
    assert ekm.winner_forward(X[:5]).shape == (5,)
    assert isinstance(ekm.winner_backward([0.1, 10.0]), int)
    assert ekm.fan_in.shape == (36, 2) and ekm.fan_out.shape == (36, 2)


@pytest.mark.parametrize(
    "bad", [np.zeros(3), np.zeros((4, 3)), np.zeros((0, 2)), [np.nan, 1.0], np.zeros((2, 2, 2))]
)
def test_wrong_shapes_and_values_give_shape_errors(trained, bad):
    ekm, _, _ = trained
    with pytest.raises(ShapeError):
        ekm.forward(bad)
    with pytest.raises(ShapeError):
        ekm.backward(bad)


def test_fit_refuses_mismatched_examples_and_unfitted_maps_refuse_queries():
    ekm = ExtendedKohonenMap(6, 6, 2, 2)
    with pytest.raises(ShapeError, match="10 examples but Y has 9"):
        ekm.fit(np.zeros((10, 2)), np.zeros((9, 2)))
    with pytest.raises(NotFittedError):
        ekm.forward([1.0, 2.0])
    with pytest.raises(NotFittedError):
        ekm.partial_fit([1.0, 2.0], [0.0, 1.0])
    with pytest.raises(ValueError, match="rows"):
        ExtendedKohonenMap(0, 6, 2, 2)
    with pytest.raises(ValueError, match="eps_in_i"):
        ExtendedKohonenMap(6, 6, 2, 2, schedule=Schedule(eps_in_i=1.5))


def test_same_seed_same_map_other_seed_other_map():
    X, Y = examples(300)
    a = ExtendedKohonenMap(6, 6, 2, 2, seed=5).fit(X, Y)
    b = ExtendedKohonenMap(6, 6, 2, 2, seed=5).fit(X, Y)
    c = ExtendedKohonenMap(6, 6, 2, 2, seed=6).fit(X, Y)
    assert np.array_equal(a.fan_in, b.fan_in) and np.array_equal(a.fan_out, b.fan_out)
    assert not np.allclose(a.fan_in, c.fan_in)


def naive_training(ekm, Xs, Ys, eps, sigma):
    """Reference: the textbook loop, both fans updated at every step."""
    W_in, W_out = ekm._fan_in.copy(), ekm._fan_out.copy()
    for x, y in zip(Xs, Ys, strict=True):
        winner = ((x - W_in) ** 2).sum(1).argmin()
        h = np.exp(-ekm._grid_d2[winner] / (2 * sigma**2))[:, None]
        W_in += eps * h * (x - W_in)
        W_out += eps * h * (y - W_out)
    return W_in, W_out


def test_block_training_equals_the_textbook_step_by_step_loop(trained):
    ekm, _, _ = trained
    copy = ExtendedKohonenMap.from_weights(6, 6, ekm.fan_in, ekm.fan_out, **ekm.scales)
    X, Y = examples(2500, seed=4)  # more than one block of steps
    Xs, Ys = copy._norm_in(X), copy._norm_out(Y)
    ref_in, ref_out = naive_training(copy, Xs, Ys, eps=0.3, sigma=1.2)
    copy.partial_fit(X, Y, eps=0.3, sigma=1.2)
    assert np.allclose(copy._fan_in, ref_in, atol=1e-10)
    assert np.allclose(copy._fan_out, ref_out, atol=1e-10)


def test_partial_fit_adapts_to_a_halved_left_wheel(trained):
    ekm, _, _ = trained
    online = ExtendedKohonenMap.from_weights(6, 6, ekm.fan_in, ekm.fan_out, **ekm.scales)
    rng = np.random.default_rng(9)
    X = rng.integers(0, 6, (400, 2)).astype(float)
    Y = kinematics(0.5 * X[:, 0], X[:, 1])  # the left wheel's radius is halved
    before = online.forward_rmse(X, Y)
    online.partial_fit(X[:200], Y[:200], eps=0.1, passes=3)
    after = online.forward_rmse(X[200:], Y[200:])
    assert np.all(after < 0.5 * before), (before, after)
    assert online.steps_trained == 600


def test_partial_fit_accepts_single_examples(trained):
    ekm, X, _ = trained
    online = ExtendedKohonenMap.from_weights(6, 6, ekm.fan_in, ekm.fan_out, **ekm.scales)
    winner = online.winner_forward(X[0])
    target = online.fan_out[winner] + np.array([0.1, 5.0])
    online.partial_fit(X[0], target, eps=0.5)
    moved = online.fan_out[winner] - ekm.fan_out[winner]
    assert np.all(moved * np.array([0.1, 5.0]) > 0)  # toward the new output


def test_save_load_round_trip_is_exact(trained, tmp_path):
    ekm, X, _ = trained
    path = ekm.save(tmp_path / "model.npz")
    back = ExtendedKohonenMap.load(path)
    assert np.array_equal(back.fan_in, ekm.fan_in) and np.array_equal(back.fan_out, ekm.fan_out)
    for key, value in ekm.scales.items():
        assert np.array_equal(back.scales[key], value)
    assert back.metadata() == ekm.metadata()
    assert np.array_equal(back.forward(X), ekm.forward(X))
    y = ekm.forward(X[:50])
    assert np.array_equal(back.backward(y, order=(0, 1)), ekm.backward(y, order=(0, 1)))
    assert not (tmp_path / "model.npz.tmp").exists()


def test_saved_metadata_names_grid_schedule_and_units(tmp_path):
    X, Y = examples(200)
    ekm = ExtendedKohonenMap(
        4,
        5,
        2,
        2,
        seed=3,
        input_names=("wl", "wr"),
        output_names=("theta_rad", "delta_mm"),
        output_units=("rad", "mm"),
    ).fit(X, Y, steps=500)
    with np.load(ekm.save(tmp_path / "m.npz"), allow_pickle=False) as data:
        meta = json.loads(str(data["metadata"]))
    assert (meta["rows"], meta["cols"], meta["seed"], meta["steps_trained"]) == (4, 5, 3, 500)
    assert meta["output_names"] == ["theta_rad", "delta_mm"]
    assert meta["output_units"] == ["rad", "mm"]
    assert meta["schedule"]["sigma_f"] == Schedule().sigma_f


def rewrite(path, **changes):
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    arrays.update(changes)
    for key in [k for k, v in changes.items() if v is None]:
        del arrays[key]
    np.savez(path, **arrays)


def test_bad_model_files_give_model_file_errors(trained, tmp_path):
    ekm, _, _ = trained
    good = ekm.save(tmp_path / "good.npz")
    raw = good.read_bytes()
    cases = {}
    (tmp_path / "garbage.npz").write_bytes(b"not a zip file at all")
    cases["garbage.npz"] = "corrupt"
    (tmp_path / "truncated.npz").write_bytes(raw[: len(raw) // 2])
    cases["truncated.npz"] = "corrupt"
    newer = np.array(json.dumps({**ekm.metadata(), "format_version": 99}))
    other = np.array(json.dumps({"format": "something else"}))
    bigger = np.array(json.dumps({**ekm.metadata(), "rows": 100, "cols": 100}))
    wider = np.array(json.dumps({**ekm.metadata(), "in_dim": 10**6}))
    for name, change, message in [
        ("missing.npz", {"fan_out": None}, "missing"),
        ("shape.npz", {"fan_in": np.zeros((35, 2))}, "fan_in"),
        ("nan.npz", {"fan_out": np.full((36, 2), np.nan)}, "fan_out"),
        ("meta.npz", {"metadata": np.array("{not json")}, "metadata"),
        (
            "version.npz",
            {"metadata": newer},
            "version",
        ),
        (
            "other.npz",
            {"metadata": other},
            "not an EKM",
        ),
        ("scale.npz", {"in_scale": np.array([1.0, 0.0])}, "scales"),
        ("big.npz", {"metadata": bigger}, "too big: at most 1024 neurons"),
        ("wide.npz", {"metadata": wider}, "64 components"),
    ]:
        (tmp_path / name).write_bytes(raw)
        rewrite(tmp_path / name, **change)
        cases[name] = message
    for name, message in cases.items():
        with pytest.raises(ModelFileError, match=message):
            ExtendedKohonenMap.load(tmp_path / name)
    with pytest.raises(ModelFileError, match="no such"):
        ExtendedKohonenMap.load(tmp_path / "absent.npz")
    assert issubclass(ModelFileError, ValueError)
    assert zipfile.is_zipfile(good)


def test_progress_reports_until_done():
    X, Y = examples(300)
    calls = []
    ExtendedKohonenMap(3, 3, 2, 2).fit(X, Y, steps=5000, progress=lambda d, t: calls.append((d, t)))
    assert calls[-1] == (5000, 5000)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls) and len(calls) >= 2


def test_default_steps_are_passes_over_the_examples():
    X, Y = examples(200)
    ekm = ExtendedKohonenMap(3, 3, 2, 2).fit(X, Y)
    assert ekm.steps_trained == 15 * 200


def test_exponential_decay_runs_from_initial_to_final():
    eps = exponential_decay(0.5, 0.02, 101)
    assert eps[0] == pytest.approx(0.5) and eps[-1] == pytest.approx(0.02)
    assert eps[50] == pytest.approx(0.5 * (0.02 / 0.5) ** 0.5)
    assert np.all(np.diff(eps) < 0)


def test_grid_edges_join_grid_neighbours():
    edges = ExtendedKohonenMap(2, 3, 1, 1).grid_edges()
    assert sorted(map(tuple, edges.tolist())) == [
        (0, 1),
        (0, 3),
        (1, 2),
        (1, 4),
        (2, 5),
        (3, 4),
        (4, 5),
    ]


def test_non_numeric_queries_give_shape_errors(trained):
    ekm, _, _ = trained
    with pytest.raises(ShapeError, match="not an array of numbers"):
        ekm.forward(["left", "right"])


def reference_ordered_winner(fan_out, target, order, tols):
    """Brute force, one neuron at a time: filter by tolerance, then the last component decides."""
    alive = list(range(len(fan_out)))
    for component, tol in zip(order, tols, strict=True):
        errors = {j: abs(target[component] - fan_out[j][component]) for j in alive}
        best = min(errors.values())
        last = errors
        alive = [j for j in alive if errors[j] <= best + tol]
    return min(alive, key=lambda j: (last[j], j))


@settings(max_examples=60, deadline=None)
@given(
    fan_out=st.lists(
        st.tuples(st.integers(-5, 5), st.integers(0, 8)), min_size=6, max_size=6
    ),  # coarse values make ties and tolerance edges common
    target=st.tuples(st.integers(-6, 6), st.integers(-1, 9)),
    tols=st.tuples(st.sampled_from([0.0, 0.5, 1.0, 2.5]), st.sampled_from([0.0, 1.0])),
    first=st.sampled_from([0, 1]),
)
def test_ordered_competition_matches_a_brute_force_reference(fan_out, target, tols, first):
    fan_out = [tuple(float(v) for v in f) for f in fan_out]
    ekm = ExtendedKohonenMap.from_weights(2, 3, np.arange(12.0).reshape(6, 2), fan_out)
    order = (first, 1 - first)
    expected = reference_ordered_winner(fan_out, [float(v) for v in target], order, tols)
    assert ekm.winner_backward(np.array(target, float), order=order, tol=tols) == expected


@pytest.mark.parametrize("init", ["random", "grid"])
@pytest.mark.parametrize("in_dim", [1, 3])
def test_other_dimensions_work_too(init, in_dim):
    rng = np.random.default_rng(2)
    X = rng.uniform(-1, 1, (600, in_dim))
    Y = np.stack([np.sin(X.sum(1)), 10.0 * X[:, 0], X[:, -1] ** 2], axis=1)
    ekm = ExtendedKohonenMap(5, 5, in_dim, 3, seed=1, init=init).fit(X, Y)
    bound = 0.2 if in_dim == 1 else 0.8  # 25 neurons quantise a cube coarsely
    assert np.all(ekm.forward_rmse(X, Y) < bound * Y.std(0))
    assert ekm.backward(Y[:4]).shape == (4, in_dim)


def test_save_makes_folders_and_an_unwritable_path_is_a_model_file_error(trained, tmp_path):
    ekm, _, _ = trained
    nested = ekm.save(tmp_path / "models" / "a" / "m.npz")
    assert ExtendedKohonenMap.load(nested).metadata() == ekm.metadata()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(ModelFileError, match=r"file/m\.npz: cannot write"):
        ekm.save(blocker / "m.npz")


def test_a_foreign_npz_names_the_missing_arrays(tmp_path):
    np.savez(tmp_path / "other.npz", weights=np.zeros(3))
    with pytest.raises(ModelFileError, match=r"EKM model \(no fan_in, fan_out, .*metadata\)"):
        ExtendedKohonenMap.load(tmp_path / "other.npz")


def test_a_huge_grid_in_the_metadata_is_refused_before_anything_is_allocated(trained, tmp_path):
    import tracemalloc

    ekm, _, _ = trained
    path = ekm.save(tmp_path / "m.npz")
    rewrite(path, metadata=np.array(json.dumps({**ekm.metadata(), "rows": 1000, "cols": 1000})))
    tracemalloc.start()
    try:
        with pytest.raises(ModelFileError, match=f"{path}: bad model metadata.*1000x1000"):
            ExtendedKohonenMap.load(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 10 * 2**20  # a 1000x1000 map's tables would be terabytes


def test_the_map_size_is_bounded_when_it_is_made():
    assert ExtendedKohonenMap(32, 32, 2, 2).size == MAX_NEURONS
    with pytest.raises(ValueError, match="too big"):
        ExtendedKohonenMap(300, 300, 2, 2)


def test_only_the_neurons_among_the_mask_compete():
    ekm = tiny_map()
    assert ekm.winner_backward((0.0, 38.0), order=(0, 1), tol=0.0) == 0
    among = np.array([False, True, True, True])
    assert ekm.winner_backward((0.0, 38.0), order=(0, 1), tol=0.0, among=among) == 3
    assert ekm.winner_backward((0.0, 10.0), among=among) == 1  # plain competition too
    batch = ekm.winner_backward([(0.0, 38.0), (0.0, 10.0)], order=(0, 1), tol=0.0, among=among)
    assert batch.tolist() == [3, 3]  # heading first: 3 is 0.02 off, 1 is 0.05 off
