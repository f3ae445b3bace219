"""A tuning map: a sweep over two keys of a scenario (``MAP_KEYS``) on a grid, each
cell one figure of merit (``MAP_METRICS``) taken from the sweep's own rows, so that
the map's export is the ``rollobs sweep`` table of the same grid (the dashboard's Map
tab: docs/dashboard.md)."""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable, Sequence

import numpy as np

from ..core.metrics import CONVERGENCE_TOL
from ..errors import ScenarioError
from ..scenario import Scenario, apply_variation
from ..scenario.runs import MODEL_ERROR, model_error, split_key
from .plan import Vary, spaced
from .run import Executor, sweep


@dataclasses.dataclass(frozen=True, slots=True)
class MapKey:
    key: str  # a sweep key path (``apply_variation``)
    label: str  # as the page names it, with its unit
    log: bool  # spaced geometrically by default


MAP_KEYS = {
    k.key: k
    for k in (
        MapKey("observer.q", "q [1/s]", True),
        MapKey("observer.rho", "ϱ [1/s]", True),
        MapKey("observer.psi", "ψ [1/s]", True),
        MapKey("observer.Gamma", "Γ (every patch)", True),
        MapKey("sensors.noise_Y1", "noise on Y1 (every patch)", False),
        MapKey("sensors.noise_Y2", "noise on Y2 (every patch)", False),
    )
}


_AMPLITUDE = re.compile(r"steering\.(\w+)\.amplitude\[0\]")


def map_key(key: str) -> MapKey:
    """The map key ``key``: one of ``MAP_KEYS``, an input's first sine amplitude, or a
    parameter's error in the observer's model (``observer.model_error.KEY``)."""
    if key.startswith(MODEL_ERROR):
        return MapKey(key, f"{key[len(MODEL_ERROR) :]} of the observer's model, fraction off the plant's", False)
    m = _AMPLITUDE.fullmatch(key)
    return MapKey(key, f"amplitude of {m[1]}, first sine", False) if m else MAP_KEYS[key]


def map_keys(scenario: Scenario) -> dict[str, MapKey]:
    """The keys a tuning map of ``scenario`` offers: ``MAP_KEYS``, its first input's
    amplitude, and the error of each parameter its model's controls name (``Controls.model_error``)."""
    amplitude = map_key(f"steering.{scenario.steering.names()[0]}.amplitude[0]")
    errors = (map_key(MODEL_ERROR + name) for name in scenario.model.model.controls.model_error)
    return MAP_KEYS | {k.key: k for k in (amplitude, *errors)}


@dataclasses.dataclass(frozen=True, slots=True)
class MapMetric:
    name: str
    label: str
    log: bool  # coloured on a log scale
    seeds: bool = False  # a mean over runs with K noise seeds (the sensors' noise matters)


MAP_METRICS = {
    m.name: m
    for m in (
        MapMetric(
            "t_conv", f"θ̂ convergence time after the last friction change, within {CONVERGENCE_TOL:.0%} [s]", False
        ),
        MapMetric("rms_norm_err", "RMS ‖(X̃, z̃)‖ over the run", True),
        MapMetric("theta_hat_relerr_final", "final ‖θ̂ − θ‖ / ‖θ‖", True),
        MapMetric(
            "rms_theta_hat_err_last_1s", "RMS ‖θ̂ − θ‖ over the last second, mean over K noise seeds", True, seeds=True
        ),
    )
}
DEFAULT_SEEDS = 4  # K, for a metric over noise seeds


def current(scenario: Scenario, key: str) -> float:
    """The scenario's value of a map key (the first component of a pair)."""
    if key.startswith(MODEL_ERROR):
        return model_error(scenario, key)
    name, index = split_key(key)
    v = scenario.value(name)
    if isinstance(v, (tuple, list)):
        v = v[index or 0]
    return float(v)


def default_range(scenario: Scenario, key: str) -> tuple[float, float, bool]:
    """(from, to, log) of a map axis by default: a decade either side of the current
    value (log keys), or from 0 to twice it (linear; to 0.1 if it is 0); a model error
    from −20 % to +20 %."""
    if key.startswith(MODEL_ERROR):
        return -0.2, 0.2, False
    v = current(scenario, key)
    if map_key(key).log and v > 0:
        return float(f"{v / 10:.3g}"), float(f"{v * 10:.3g}"), True
    return 0.0, float(f"{2 * v:.3g}") if v > 0 else 0.1, False


def axis(scenario: Scenario, key: str, lo: float, hi: float, n: int, log: bool) -> Vary:
    """The values of one map axis; ``ScenarioError`` names what is wrong."""
    label = map_key(key).label
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo >= hi:
        raise ScenarioError(f"{label}: the range needs from < to, got {lo:g} … {hi:g}")
    if log and lo <= 0:
        raise ScenarioError(f"{label}: a log range needs from > 0, got {lo:g}")
    if not 2 <= n <= 64:
        raise ScenarioError(f"{label}: the grid needs 2 to 64 points, got {n}")
    v = Vary(key, rounded(spaced(lo, hi, n, log)))
    for x in (v.values[0], v.values[-1]):  # each end checked now, not in a worker
        apply_variation(scenario, {key: x})
    return v


def rounded(values: Sequence[float]) -> tuple[float, ...]:
    """The values to the fewest significant digits (3 at least) that keep them apart: a
    map's cells are runs of the numbers its labels show, and a cell applied to the live
    run sets those (ψ = 11.6, not 11.5506485004)."""
    for digits in range(3, 13):
        out = tuple(float(f"{v:.{digits}g}") for v in values)
        if len(set(out)) == len(out):
            return out
    return tuple(values)


def metric_values(rows: Sequence[dict], metric: str) -> np.ndarray:
    """Each row's figure of merit (``t_conv``: its last phase's convergence time, counted
    from the last change of θ); NaN where the run did not finish or θ̂ did not converge
    in the last phase."""
    out = np.full(len(rows), math.nan)
    for i, r in enumerate(rows):
        if r["status"] != "finished":
            continue
        if metric == "t_conv":
            last = max(int(c.rsplit("_", 1)[1]) for c in r if c.startswith("t_conv_since_change_"))
            out[i] = r[f"t_conv_since_change_{last}"]
        else:
            out[i] = r[metric]
    return out


@dataclasses.dataclass(frozen=True)
class TuningMap:
    """A computed map: cell (j, i) is ``x.values[i]``, ``y.values[j]``; ``rows`` are the
    sweep's (y outer, x fastest), ``values`` (ny, nx) the metric (NaN: no value)."""

    x: Vary
    y: Vary
    metric: str
    rows: list[dict]
    values: np.ndarray
    seeds: Vary | None = None  # run.seed, fastest in ``rows``, for a metric over noise seeds

    @property
    def keys(self) -> list[str]:
        return [self.y.key, self.x.key] + ([self.seeds.key] if self.seeds is not None else [])

    def best(self) -> tuple[int, int] | None:
        """(i, j) of the smallest value, None if no cell has one."""
        v = self.values
        if not np.any(np.isfinite(v)):
            return None
        j, i = np.unravel_index(np.nanargmin(v), v.shape)
        return int(i), int(j)


def check_keys(x: Vary, y: Vary) -> None:
    if x.key == y.key:
        raise ScenarioError(f"the map needs two different keys, got {map_key(x.key).label} twice")


def seed_axis(base: Scenario, k: int) -> Vary:
    """K noise seeds from the scenario's own on: ``--vary run.seed=S:S+K-1:lin:K``."""
    if not 2 <= k <= 32:
        raise ScenarioError(f"noise seeds: 2 to 32, got {k}")
    s = base.run.seed
    return Vary("run.seed", spaced(s, s + k - 1, k, False))


def compute_map(
    base: Scenario,
    x: Vary,
    y: Vary,
    metric: str,
    *,
    seeds: int = DEFAULT_SEEDS,
    executor: Executor | None = None,
    progress: Callable[[float], None] | None = None,
) -> TuningMap:
    """The map of ``metric`` over the grid ``x`` × ``y`` of ``base`` (its duration the
    horizon), one batch per grid row; a metric over noise seeds is the mean over
    ``seeds`` runs per cell (no value if one of them has none)."""
    check_keys(x, y)
    s = seed_axis(base, seeds) if MAP_METRICS[metric].seeds else None
    grid, k = ([y, x], 1) if s is None else ([y, x, s], len(s.values))
    rows = sweep(base, grid, batch_size=len(x.values) * k, executor=executor, progress=progress)
    values = metric_values(rows, metric).reshape(len(y.values), len(x.values), k).mean(axis=2)
    return TuningMap(x, y, metric, rows, values, s)
