"""The Extended Kohonen Map: a self-organising map whose neurons carry an input and an output.

Each neuron of a ``rows x cols`` grid has a fan-in weight vector (a point of the input space,
e.g. the wheel speeds ``(wl, wr)``) and a fan-out weight vector (a point of the output space,
e.g. the displacement ``(theta_rad, delta_mm)`` over one step). Training follows Ritter and
Schulten: the winner is the neuron whose fan-in is nearest the example's input; the winner and
its grid neighbours (Gaussian neighbourhood) move their fan-in toward the input and their
fan-out toward the output, with learning rates and width decaying exponentially
``eps(t) = eps_i (eps_f / eps_i) ** (t / t_max)``.

The map is naturally invertible. **Forward** mode answers an output for an input: competition
on the fan-in weights, the winner's fan-out is the answer. **Backward** mode answers an input
for a wanted output: competition on the fan-out weights (optionally component by component, as
in the paper: first on the angle, then among the neurons close enough on the angle, on the
distance), the winner's fan-in is the answer — the wheel speeds that produce that displacement.

Every component is normalised internally (mean and standard deviation of the training data,
stored with the map), so wheel units, radians and millimetres weigh alike. Weights are exposed
in the data's own units. Pure NumPy; imports nothing from the project.
"""

from __future__ import annotations

import contextlib
import json
import os
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

FORMAT_VERSION = 1
"""Version of the ``.npz`` model layout written by :meth:`ExtendedKohonenMap.save`."""

MAX_NEURONS = 1024
"""Largest map (e.g. 32 x 32): the neighbourhood tables hold neurons² entries, so a much bigger
map takes gigabytes before training starts; the paper's map has 36 neurons."""

MAX_DIM = 64
"""Most input or output components a map takes."""

DEFAULT_PASSES = 15
"""Default training length in passes over the examples (steps = passes x examples)."""

DEFAULT_TOL_FRACTION = 0.1
"""Default ordered-competition tolerance, as a fraction of each output's standard deviation."""

_BLOCK = 2048
"""Training steps per block (progress is reported and fan-out updates applied per block)."""

ProgressCallback = Callable[[int, int], None]
Init = Literal["random", "grid"]
_ARRAYS = ("fan_in", "fan_out", "in_offset", "in_scale", "out_offset", "out_scale")


class EKMError(Exception):
    """Base class for everything the map refuses."""


class ShapeError(EKMError, ValueError):
    """An array given to the map has the wrong shape or non-finite values."""


class NotFittedError(EKMError, RuntimeError):
    """The map was queried or trained online before :meth:`ExtendedKohonenMap.fit`."""


class ModelFileError(EKMError, ValueError):
    """A model file is missing, corrupt, truncated, or not a model of this format."""


@dataclass(frozen=True)
class Schedule:
    """Training schedule: initial and final learning rates (fan-in, fan-out) and width (cells).

    ``sigma_i=None`` starts the neighbourhood at half the larger grid side.
    """

    eps_in_i: float = 0.5
    eps_in_f: float = 0.02
    eps_out_i: float = 0.5
    eps_out_f: float = 0.02
    sigma_i: float | None = None
    sigma_f: float = 0.2

    def validate(self) -> None:
        """Raise ValueError on rates outside (0, 1] or non-positive widths."""
        for name in ("eps_in_i", "eps_in_f", "eps_out_i", "eps_out_f"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise ValueError(f"schedule {name}={value} must be in (0, 1]")
        for name in ("sigma_i", "sigma_f"):
            value = getattr(self, name)
            if value is not None and not value > 0.0:
                raise ValueError(f"schedule {name}={value} must be > 0")


@dataclass(frozen=True)
class Quality:
    """How good a map is on some examples (quantisation error normalised, RMSE in output units)."""

    quantization_error: float
    topographic_error: float
    forward_rmse: tuple[float, ...]
    n: int


def exponential_decay(start: float, end: float, steps: int) -> np.ndarray:
    """``start * (end / start) ** (t / t_max)`` for t = 0 .. steps - 1 (t_max = steps - 1)."""
    t_max = max(steps - 1, 1)
    return start * (end / start) ** (np.arange(steps) / t_max)


class ExtendedKohonenMap:
    """A ``rows x cols`` Extended Kohonen Map from ``in_dim`` inputs to ``out_dim`` outputs."""

    def __init__(
        self,
        rows: int,
        cols: int,
        in_dim: int,
        out_dim: int,
        *,
        seed: int = 0,
        schedule: Schedule | None = None,
        init: Init = "random",
        input_names: Sequence[str] | None = None,
        output_names: Sequence[str] | None = None,
        input_units: Sequence[str] | None = None,
        output_units: Sequence[str] | None = None,
        online_eps: float = 0.05,
        online_sigma: float = 0.5,
    ) -> None:
        for name, value in (
            ("rows", rows),
            ("cols", cols),
            ("in_dim", in_dim),
            ("out_dim", out_dim),
        ):
            if int(value) != value or value < 1:
                raise ValueError(f"{name}={value} must be a positive integer")
        if rows * cols > MAX_NEURONS or max(in_dim, out_dim) > MAX_DIM:
            raise ValueError(
                f"a {rows}x{cols} map from {in_dim} to {out_dim} components is too big: at most "
                f"{MAX_NEURONS} neurons (rows x cols) and {MAX_DIM} components each way"
            )
        if init not in ("random", "grid"):
            raise ValueError(f"init={init!r} must be 'random' or 'grid'")
        self.rows, self.cols, self.in_dim, self.out_dim = (
            int(rows),
            int(cols),
            int(in_dim),
            int(out_dim),
        )
        self.seed = int(seed)
        self.schedule = schedule or Schedule()
        self.schedule.validate()
        self.init: Init = init
        self.input_names = _names(input_names, in_dim, "x", "input_names")
        self.output_names = _names(output_names, out_dim, "y", "output_names")
        self.input_units = _names(input_units, in_dim, "", "input_units", default="")
        self.output_units = _names(output_units, out_dim, "", "output_units", default="")
        self.online_eps = float(online_eps)
        self.online_sigma = float(online_sigma)
        self.provenance: dict[str, Any] = {}
        """Where the training data came from (the dataset's metadata), saved with the map."""
        self.steps_trained = 0
        self.examples_seen = 0
        self._rng = np.random.default_rng(self.seed)
        self._fan_in = np.zeros((self.size, self.in_dim))
        self._fan_out = np.zeros((self.size, self.out_dim))
        self._in_offset = np.zeros(self.in_dim)
        self._in_scale = np.ones(self.in_dim)
        self._out_offset = np.zeros(self.out_dim)
        self._out_scale = np.ones(self.out_dim)
        self.fitted = False
        self._grid = np.array([(r, c) for r in range(self.rows) for c in range(self.cols)], float)
        diff = self._grid[:, None, :] - self._grid[None, :, :]
        self._grid_d2 = (diff**2).sum(-1).astype(np.intp)

    @classmethod
    def from_weights(
        cls,
        rows: int,
        cols: int,
        fan_in: Any,
        fan_out: Any,
        *,
        in_scale: Any = None,
        out_scale: Any = None,
        in_offset: Any = None,
        out_offset: Any = None,
        **kwargs: Any,
    ) -> ExtendedKohonenMap:
        """A ready map from given weights (data units); no scales means no normalisation."""
        fan_in, fan_out = np.asarray(fan_in, float), np.asarray(fan_out, float)
        if fan_in.ndim != 2 or fan_out.ndim != 2:
            raise ShapeError("fan_in and fan_out must be 2-D (neurons, components)")
        ekm = cls(rows, cols, fan_in.shape[1], fan_out.shape[1], **kwargs)
        if len(fan_in) != ekm.size or len(fan_out) != ekm.size:
            raise ShapeError(
                f"{rows}x{cols} map needs {ekm.size} neurons, got {len(fan_in)} fan-in "
                f"and {len(fan_out)} fan-out rows"
            )
        for name, value, default, dim in (
            ("in_scale", in_scale, 1.0, ekm.in_dim),
            ("out_scale", out_scale, 1.0, ekm.out_dim),
            ("in_offset", in_offset, 0.0, ekm.in_dim),
            ("out_offset", out_offset, 0.0, ekm.out_dim),
        ):
            array = np.broadcast_to(np.asarray(default if value is None else value, float), (dim,))
            if name.endswith("scale") and np.any(array <= 0):
                raise ValueError(f"{name} must be > 0, got {array}")
            setattr(ekm, f"_{name}", array.copy())
        ekm._fan_in, ekm._fan_out = ekm._norm_in(fan_in), ekm._norm_out(fan_out)
        ekm.fitted = True
        return ekm

    # ---- structure -------------------------------------------------------------------------

    @property
    def size(self) -> int:
        """Number of neurons; neuron ``k`` sits at row ``k // cols``, column ``k % cols``."""
        return self.rows * self.cols

    @property
    def fan_in(self) -> np.ndarray:
        """Fan-in weights, (rows*cols, in_dim), in input units (a copy)."""
        return self._in_units(self._fan_in)

    @property
    def fan_out(self) -> np.ndarray:
        """Fan-out weights, (rows*cols, out_dim), in output units (a copy)."""
        return self._out_units(self._fan_out)

    def neuron(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Neuron ``k``'s fan-in and fan-out in their units: the same values as row ``k`` of
        :attr:`fan_in` and :attr:`fan_out`, without scaling the whole map (a step asks for one
        neuron's weights several times)."""
        w_in = self._in_units(self._fan_in[k])
        w_out = self._out_units(self._fan_out[k])
        return w_in, w_out

    @property
    def scales(self) -> dict[str, np.ndarray]:
        """The normalisation: ``(value - offset) / scale`` per input and output component."""
        return {
            "in_offset": self._in_offset.copy(),
            "in_scale": self._in_scale.copy(),
            "out_offset": self._out_offset.copy(),
            "out_scale": self._out_scale.copy(),
        }

    def grid_position(self, neuron: int) -> tuple[int, int]:
        """(row, col) of a neuron index."""
        return divmod(int(neuron), self.cols)

    def grid_edges(self) -> np.ndarray:
        """(k, 2) index pairs of horizontally and vertically adjacent neurons, for drawing."""
        index = np.arange(self.size).reshape(self.rows, self.cols)
        horizontal = np.stack([index[:, :-1].ravel(), index[:, 1:].ravel()], axis=1)
        vertical = np.stack([index[:-1, :].ravel(), index[1:, :].ravel()], axis=1)
        return np.concatenate([horizontal, vertical]).astype(int)

    # ---- training --------------------------------------------------------------------------

    def fit(
        self,
        X: Any,
        Y: Any,
        steps: int | None = None,
        *,
        progress: ProgressCallback | None = None,
    ) -> ExtendedKohonenMap:
        """Train from scratch on examples ``<X[i], Y[i]>`` for ``steps`` single-example updates.

        ``steps=None`` means ``DEFAULT_PASSES`` passes over the examples. The examples are drawn
        in a random order (a fresh permutation each pass) from the map's seed, so the same seed
        and data give the same map.
        """
        X, Y = self._examples(X, Y)
        n = len(X)
        steps = DEFAULT_PASSES * n if steps is None else int(steps)
        if steps < 1:
            raise ValueError(f"steps={steps} must be >= 1")
        self._rng = np.random.default_rng(self.seed)
        self._set_scales(X, Y)
        Xs, Ys = self._norm_in(X), self._norm_out(Y)
        self._initialise(Xs, Ys)
        s = self.schedule
        sigma_i = s.sigma_i if s.sigma_i is not None else max(self.rows, self.cols) / 2.0
        sigma = exponential_decay(sigma_i, min(s.sigma_f, sigma_i), steps)
        eps_in = exponential_decay(s.eps_in_i, s.eps_in_f, steps)
        eps_out = exponential_decay(s.eps_out_i, s.eps_out_f, steps)
        order = np.concatenate([self._rng.permutation(n) for _ in range(-(-steps // n))])[:steps]
        self._train(Xs, Ys, order, eps_in, eps_out, -0.5 / sigma**2, progress)
        self.fitted = True
        self.steps_trained = steps
        self.examples_seen = n
        return self

    def partial_fit(
        self,
        X: Any,
        Y: Any,
        *,
        eps: float | None = None,
        sigma: float | None = None,
        passes: int = 1,
    ) -> ExtendedKohonenMap:
        """Continue training online on new examples with a constant small rate and width.

        Used while the robot runs: each measured displacement nudges the map. The normalisation
        stays the one of :meth:`fit`. ``eps``/``sigma`` default to ``online_eps``/``online_sigma``.
        """
        self._require_fitted()
        X, Y = self._examples(X, Y)
        eps = self.online_eps if eps is None else float(eps)
        sigma = self.online_sigma if sigma is None else float(sigma)
        if not 0.0 < eps <= 1.0 or not sigma > 0.0:
            raise ValueError(f"partial_fit needs 0 < eps <= 1 and sigma > 0, got {eps}, {sigma}")
        if passes < 1:
            raise ValueError(f"passes={passes} must be >= 1")
        steps = passes * len(X)
        order = np.tile(np.arange(len(X)), passes)
        rate = np.full(steps, eps)
        neg_c = np.full(steps, -0.5 / sigma**2)
        self._train(self._norm_in(X), self._norm_out(Y), order, rate, rate, neg_c, None)
        self.steps_trained += steps
        self.examples_seen += len(X)
        return self

    def _train(
        self,
        Xs: np.ndarray,
        Ys: np.ndarray,
        order: np.ndarray,
        eps_in: np.ndarray,
        eps_out: np.ndarray,
        neg_c: np.ndarray,
        progress: ProgressCallback | None,
    ) -> None:
        """The Ritter-Schulten loop on normalised data: winner on fan-in, both fans move.

        Step t: winner w = argmin_j |x_t - in_j|; every neuron j moves
        ``in_j += eps_in(t) h_j (x_t - in_j)`` and ``out_j += eps_out(t) h_j (y_t - out_j)``
        with ``h_j = exp(-d_grid(j, w)^2 / (2 sigma(t)^2))``. The fan-out weights never take
        part in the competition, so given a block's winners their updates are a linear
        recurrence, applied in closed form per block — the same numbers as step by step.
        """
        steps = len(order)
        d2 = self._grid_d2
        d2_col = d2[:, :, None]
        d2_values = np.arange(int(d2.max()) + 1)
        ones = np.ones(self.in_dim)
        fan_in, fan_out = self._fan_in.copy(), self._fan_out.copy()
        for start in range(0, steps, _BLOCK):
            stop = min(start + _BLOCK, steps)
            block = order[start:stop]
            # neighbourhood x rate for every grid distance^2, per step of the block
            table = np.exp(neg_c[start:stop, None] * d2_values) * eps_in[start:stop, None]
            winners: list[int] = []
            for x, row in zip(Xs[block], table, strict=True):
                diff = x - fan_in
                winner = np.dot(diff * diff, ones).argmin()
                winners.append(winner)
                fan_in += row.take(d2_col[winner]) * diff
            gain = np.exp(neg_c[start:stop, None] * d2[winners]) * eps_out[start:stop, None]
            keep_after = np.cumprod((1.0 - gain)[::-1], axis=0)[::-1]  # prod over s >= t
            later = np.vstack([keep_after[1:], np.ones((1, self.size))])  # prod over s > t
            fan_out = keep_after[0][:, None] * fan_out + np.einsum(
                "tm,tm,td->md", gain, later, Ys[block]
            )
            if progress:
                progress(stop, steps)
        self._fan_in, self._fan_out = fan_in, fan_out

    def _set_scales(self, X: np.ndarray, Y: np.ndarray) -> None:
        self._in_offset, self._in_scale = X.mean(0), _safe_std(X)
        self._out_offset, self._out_scale = Y.mean(0), _safe_std(Y)

    def _initialise(self, Xs: np.ndarray, Ys: np.ndarray) -> None:
        """Random weights in the data's range, or a regular fan-in grid over the input range."""
        lo_in, hi_in = Xs.min(0), Xs.max(0)
        if self.init == "random":
            self._fan_in = self._rng.uniform(lo_in, hi_in, (self.size, self.in_dim))
            self._fan_out = self._rng.uniform(Ys.min(0), Ys.max(0), (self.size, self.out_dim))
            return
        fan_in = np.tile((lo_in + hi_in) / 2.0, (self.size, 1))
        frac = self._grid / np.maximum([self.rows - 1, self.cols - 1], 1)
        for axis in range(min(self.in_dim, 2)):
            fan_in[:, axis] = lo_in[axis] + frac[:, axis] * (hi_in[axis] - lo_in[axis])
        if self.in_dim == 1:
            fan_in[:, 0] = np.linspace(lo_in[0], hi_in[0], self.size)
        self._fan_in = fan_in
        nearest = _sq_dist(fan_in, Xs).argmin(1)
        self._fan_out = Ys[nearest].copy()

    # ---- queries ---------------------------------------------------------------------------

    def winner_forward(self, x: Any) -> int | np.ndarray:
        """Index of the neuron whose fan-in is nearest ``x`` (an int, or (n,) ints for (n, d))."""
        self._require_fitted()
        xs, single = self._batch(x, self.in_dim, "x")
        winners = _sq_dist(self._norm_in(xs), self._fan_in).argmin(1)
        return int(winners[0]) if single else winners

    def forward(self, x: Any) -> np.ndarray:
        """The output for input ``x``: the forward winner's fan-out (one vector or a batch)."""
        winners = np.atleast_1d(self.winner_forward(x))
        out = self._out_units(self._fan_out[winners])
        return np.asarray(out[0] if np.ndim(x) == 1 else out)

    def winner_backward(
        self,
        y: Any,
        order: Sequence[int | str] | None = None,
        tol: Any = None,
        among: np.ndarray | None = None,
    ) -> int | np.ndarray:
        """Index of the neuron whose fan-out best matches ``y`` (see :meth:`backward`).

        ``among``: a boolean mask of the neurons that may compete (None: all of them)."""
        self._require_fitted()
        ys, single = self._batch(y, self.out_dim, "y")
        target = self._norm_out(ys)
        alive = np.ones((len(target), self.size), bool)
        if among is not None:
            alive &= np.asarray(among, bool)[None, :]
        if order is None:
            winners = np.where(alive, _sq_dist(target, self._fan_out), np.inf).argmin(1)
        else:
            winners = self._ordered_competition(target, self._order(order), tol, alive)
        return int(winners[0]) if single else winners

    def backward(
        self, y: Any, order: Sequence[int | str] | None = None, tol: Any = None
    ) -> np.ndarray:
        """The input that produces output ``y``: the backward winner's fan-in (as in the paper).

        ``order=None``: plain competition on all output components (normalised distance).
        ``order=(0, 1)`` (indices or output names): compete on component 0, keep the neurons
        whose |error| on it is within ``tol`` of the best one's, then compete among those on
        component 1, and so on; the last component picks the winner. ``tol`` is in the
        components' own units, one value per ordered component (or one for all);
        ``None`` means ``DEFAULT_TOL_FRACTION`` x each component's standard deviation.
        """
        winners = np.atleast_1d(self.winner_backward(y, order, tol))
        out = self._in_units(self._fan_in[winners])
        return np.asarray(out[0] if np.ndim(y) == 1 else out)

    def _ordered_competition(
        self, target: np.ndarray, order: list[int], tol: Any, alive: np.ndarray
    ) -> np.ndarray:
        tols = self._tolerances(order, tol)
        for component, tolerance in zip(order, tols, strict=True):
            err = np.abs(target[:, component, None] - self._fan_out[None, :, component])
            err = np.where(alive, err, np.inf)
            best = err.min(1, keepdims=True)
            alive &= err <= best + tolerance
            last = err
        return np.asarray(np.where(alive, last, np.inf).argmin(1))

    def _order(self, order: Sequence[int | str]) -> list[int]:
        indices = []
        for item in order:
            if isinstance(item, str):
                if item not in self.output_names:
                    raise ValueError(
                        f"order names unknown output {item!r}; outputs are {self.output_names}"
                    )
                indices.append(self.output_names.index(item))
            elif isinstance(item, int | np.integer) and 0 <= item < self.out_dim:
                indices.append(int(item))
            else:
                raise ValueError(
                    f"order entry {item!r} is not an output index 0..{self.out_dim - 1}"
                )
        if not indices or len(set(indices)) != len(indices):
            raise ValueError(f"order={tuple(order)} must name distinct output components")
        return indices

    def _tolerances(self, order: list[int], tol: Any) -> np.ndarray:
        """Tolerances in normalised units, one per ordered component."""
        if tol is None:
            return np.full(len(order), DEFAULT_TOL_FRACTION)
        tols = np.asarray(tol, float)
        if tols.ndim == 0:
            tols = np.full(len(order), float(tols))
        if tols.shape != (len(order),) or not np.all(tols >= 0) or not np.all(np.isfinite(tols)):
            raise ValueError(
                f"tol={tol!r} must be one finite value >= 0 or one per ordered component"
            )
        scaled: np.ndarray = tols / self._out_scale[order]
        return scaled

    # ---- quality ---------------------------------------------------------------------------

    def quantization_error(self, X: Any, Y: Any = None) -> float:
        """Mean normalised distance from each example to its forward winner.

        Input space only, or, with ``Y``, the joint (input, output) space.
        """
        self._require_fitted()
        xs, _ = self._batch(X, self.in_dim, "X")
        xn = self._norm_in(xs)
        winners = _sq_dist(xn, self._fan_in).argmin(1)
        d2 = ((xn - self._fan_in[winners]) ** 2).sum(1)
        if Y is not None:
            ys, _ = self._batch(Y, self.out_dim, "Y")
            if len(ys) != len(xs):
                raise ShapeError(f"X has {len(xs)} rows but Y has {len(ys)}")
            d2 = d2 + ((self._norm_out(ys) - self._fan_out[winners]) ** 2).sum(1)
        return float(np.sqrt(d2).mean())

    def topographic_error(self, X: Any) -> float:
        """Share of inputs whose two nearest neurons are not grid neighbours (8-neighbourhood)."""
        self._require_fitted()
        xs, _ = self._batch(X, self.in_dim, "X")
        if self.size < 2:
            return 0.0
        two = np.argsort(_sq_dist(self._norm_in(xs), self._fan_in), axis=1)[:, :2]
        gap = np.abs(self._grid[two[:, 0]] - self._grid[two[:, 1]]).max(1)
        return float((gap > 1).mean())

    def forward_rmse(self, X: Any, Y: Any) -> np.ndarray:
        """Root-mean-square forward error per output component, in output units."""
        X, Y = self._examples(X, Y)
        return np.asarray(np.sqrt(((self.forward(X) - Y) ** 2).mean(0)))

    def quality(self, X: Any, Y: Any) -> Quality:
        """All three measures on the given examples."""
        X, Y = self._examples(X, Y)
        return Quality(
            quantization_error=self.quantization_error(X),
            topographic_error=self.topographic_error(X),
            forward_rmse=tuple(float(v) for v in self.forward_rmse(X, Y)),
            n=len(X),
        )

    # ---- persistence -----------------------------------------------------------------------

    def metadata(self) -> dict[str, Any]:
        """What :meth:`save` writes besides the weights."""
        return {
            "format": "khepera-hil-ekm",
            "format_version": FORMAT_VERSION,
            "rows": self.rows,
            "cols": self.cols,
            "in_dim": self.in_dim,
            "out_dim": self.out_dim,
            "seed": self.seed,
            "init": self.init,
            "schedule": asdict(self.schedule),
            "steps_trained": self.steps_trained,
            "examples_seen": self.examples_seen,
            "input_names": list(self.input_names),
            "output_names": list(self.output_names),
            "input_units": list(self.input_units),
            "output_units": list(self.output_units),
            "online_eps": self.online_eps,
            "online_sigma": self.online_sigma,
            "normalisation": "(value - offset) / scale, offset = mean, scale = std",
            "provenance": self.provenance,
        }

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the map to ``path`` (.npz, weights in data units + JSON metadata), atomically.

        Missing parent folders are created; ModelFileError if the file cannot be written.
        """
        self._require_fitted()
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        arrays = {
            "fan_in": self.fan_in,
            "fan_out": self.fan_out,
            **self.scales,
            "metadata": np.array(json.dumps(self.metadata())),
        }
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(tmp, "wb") as f:
                np.savez(f, **arrays)  # type: ignore[arg-type]  # numpy's stub reads ** as flags
            os.replace(tmp, path)
        except OSError as e:
            with contextlib.suppress(OSError):
                tmp.unlink(missing_ok=True)
            raise ModelFileError(f"{path}: cannot write model file ({e.strerror or e})") from e
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ExtendedKohonenMap:
        """Read a map written by :meth:`save`; ModelFileError if it is not one."""
        path = Path(path)
        if path.is_file() and not zipfile.is_zipfile(path):
            raise ModelFileError(f"{path}: corrupt or truncated model file (not an .npz archive)")
        try:
            with np.load(path, allow_pickle=False) as data:
                contents = {name: np.array(data[name]) for name in (*_ARRAYS, "metadata")}
        except FileNotFoundError as e:
            raise ModelFileError(f"{path}: no such model file") from e
        except KeyError as e:
            missing = [n for n in (*_ARRAYS, "metadata") if n not in _npz_names(path)]
            raise ModelFileError(f"{path}: not an EKM model (no {', '.join(missing)})") from e
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
            raise ModelFileError(f"{path}: corrupt or truncated model file ({e})") from e
        return cls._from_contents(path, contents)

    @classmethod
    def _from_contents(cls, path: Path, contents: dict[str, np.ndarray]) -> ExtendedKohonenMap:
        try:
            meta = json.loads(str(contents["metadata"]))
            if meta.get("format") != "khepera-hil-ekm":
                raise ModelFileError(f"{path}: not an EKM model file")
            if meta.get("format_version") != FORMAT_VERSION:
                raise ModelFileError(
                    f"{path}: model format version {meta.get('format_version')} is not "
                    f"{FORMAT_VERSION}; retrain or upgrade khepera-hil"
                )
            ekm = cls(
                meta["rows"],
                meta["cols"],
                meta["in_dim"],
                meta["out_dim"],
                seed=meta["seed"],
                schedule=Schedule(**meta["schedule"]),
                init=meta["init"],
                input_names=meta["input_names"],
                output_names=meta["output_names"],
                input_units=meta["input_units"],
                output_units=meta["output_units"],
                online_eps=meta["online_eps"],
                online_sigma=meta["online_sigma"],
            )
            ekm.provenance = dict(meta.get("provenance", {}))
        except ModelFileError:
            raise
        except (json.JSONDecodeError, KeyError, TypeError, ValueError, AttributeError) as e:
            raise ModelFileError(f"{path}: bad model metadata ({type(e).__name__}: {e})") from e
        expected = {
            "fan_in": (ekm.size, ekm.in_dim),
            "fan_out": (ekm.size, ekm.out_dim),
            "in_offset": (ekm.in_dim,),
            "in_scale": (ekm.in_dim,),
            "out_offset": (ekm.out_dim,),
            "out_scale": (ekm.out_dim,),
        }
        for name, shape in expected.items():
            array = contents[name]
            if array.shape != shape or array.dtype.kind != "f" or not np.all(np.isfinite(array)):
                raise ModelFileError(
                    f"{path}: {name} is {array.dtype}{array.shape}, expected finite float{shape}"
                )
        if np.any(contents["in_scale"] <= 0) or np.any(contents["out_scale"] <= 0):
            raise ModelFileError(f"{path}: scales must be > 0")
        ekm._in_offset, ekm._in_scale = contents["in_offset"], contents["in_scale"]
        ekm._out_offset, ekm._out_scale = contents["out_offset"], contents["out_scale"]
        ekm._fan_in = ekm._norm_in(contents["fan_in"])
        ekm._fan_out = ekm._norm_out(contents["fan_out"])
        ekm.steps_trained = int(meta.get("steps_trained", 0))
        ekm.examples_seen = int(meta.get("examples_seen", 0))
        ekm.fitted = True
        return ekm

    # ---- helpers ---------------------------------------------------------------------------

    def _norm_in(self, x: np.ndarray) -> np.ndarray:
        normed: np.ndarray = (x - self._in_offset) / self._in_scale
        return normed

    def _norm_out(self, y: np.ndarray) -> np.ndarray:
        normed: np.ndarray = (y - self._out_offset) / self._out_scale
        return normed

    def _in_units(self, w: np.ndarray) -> np.ndarray:
        """Fan-in weights (rows of them) back in the inputs' units: ``_norm_in`` undone."""
        units: np.ndarray = w * self._in_scale + self._in_offset
        return units

    def _out_units(self, w: np.ndarray) -> np.ndarray:
        """Fan-out weights back in the outputs' units: ``_norm_out`` undone."""
        units: np.ndarray = w * self._out_scale + self._out_offset
        return units

    def _require_fitted(self) -> None:
        if not self.fitted:
            raise NotFittedError("the map is not trained yet: call fit(X, Y) or load a model")

    def _batch(self, a: Any, dim: int, name: str) -> tuple[np.ndarray, bool]:
        """``a`` as an (n, dim) float array, and whether it was a single vector."""
        try:
            arr = np.asarray(a, dtype=float)
        except (TypeError, ValueError) as e:
            raise ShapeError(f"{name} is not an array of numbers ({e})") from e
        single = arr.ndim == 1
        arr = arr[None, :] if single else arr
        if arr.ndim != 2 or arr.shape[1] != dim or arr.shape[0] == 0:
            raise ShapeError(f"{name} has shape {np.shape(a)}, expected ({dim},) or (n, {dim})")
        if not np.all(np.isfinite(arr)):
            raise ShapeError(f"{name} contains NaN or infinite values")
        return arr, single

    def _examples(self, X: Any, Y: Any) -> tuple[np.ndarray, np.ndarray]:
        xs, _ = self._batch(X, self.in_dim, "X")
        ys, _ = self._batch(Y, self.out_dim, "Y")
        if len(xs) != len(ys):
            raise ShapeError(f"X has {len(xs)} examples but Y has {len(ys)}")
        return xs, ys

    def __repr__(self) -> str:
        state = f"trained {self.steps_trained} steps" if self.fitted else "untrained"
        return (
            f"ExtendedKohonenMap({self.rows}x{self.cols}, {self.input_names} -> "
            f"{self.output_names}, seed={self.seed}, {state})"
        )


def _names(
    names: Sequence[str] | None, dim: int, prefix: str, what: str, default: str | None = None
) -> tuple[str, ...]:
    if names is None:
        return tuple(default if default is not None else f"{prefix}{i}" for i in range(dim))
    names = tuple(str(n) for n in names)
    if len(names) != dim:
        raise ValueError(f"{what} has {len(names)} entries, expected {dim}")
    return names


def _npz_names(path: Path) -> set[str]:
    """The array names in an .npz archive."""
    with zipfile.ZipFile(path) as z:
        return {name.removesuffix(".npy") for name in z.namelist()}


def _safe_std(a: np.ndarray) -> np.ndarray:
    """Per-column standard deviation, 1 where a column is constant (nothing to scale)."""
    std = a.std(0)
    return np.where(std > 1e-12 * np.maximum(np.abs(a).max(0), 1.0), std, 1.0)


def _sq_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, m) squared Euclidean distances between rows of ``a`` (n, d) and ``b`` (m, d)."""
    return np.asarray(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))


__all__ = [
    "DEFAULT_PASSES",
    "DEFAULT_TOL_FRACTION",
    "FORMAT_VERSION",
    "EKMError",
    "ExtendedKohonenMap",
    "ModelFileError",
    "NotFittedError",
    "Quality",
    "Schedule",
    "ShapeError",
    "exponential_decay",
]
