"""Running scenarios through the core's one loop: a single run with timed edits
(``simulate_scenario``), and B variations of one scenario stepped together
(``simulate_batch``).

A batch builds ONE ``Problem`` with a leading batch axis B (``problem_batch``) and ONE
``Simulation``, so a step costs the same few NumPy calls whether B is 1 or 256. Any
scenario value may vary between members (gains, θ schedules, steering, initial
conditions, vehicle parameters, seeds) except the keys of ``build.SHARED_KEYS``.

Equality with single runs: every array operation of the core acts member by member,
each member draws its sensor noise from its own generator (seeded with its
``run.seed``), and each member takes the substeps it would take alone; so a member of
a batch gives its single run's numbers to rounding.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from ..core.driver import run
from ..core.measured import Measured
from ..core.outputs import Trajectory
from ..core.problem import Event, Problem
from ..core.simulation import Simulation
from ..errors import ScenarioError
from .build import problem_batch
from .schema import RESTART_SECTIONS, Scenario

Variation = dict[str, Any]


def check_events(events: Sequence[Event], source: str = "events") -> None:
    """Timed edits can change any key but those of ``RESTART_SECTIONS`` (they set the
    time grid or the outputs): one line naming the first such edit."""
    for ev in events:
        if ev.key.split(".")[0] in RESTART_SECTIONS:
            raise ScenarioError(
                f"{source}: {ev.key} at t = {ev.t:.4g} s cannot change mid-run "
                f"(the {ev.key.split('.')[0]} keys are fixed for a run)"
            )


def simulate_scenario(
    scenario: Scenario,
    events: Sequence[Event] = (),
    progress=None,
    sinks=(),
    report: Callable[[str], None] | None = None,
) -> Trajectory:
    """Run a scenario (with timed scenario edits) to its duration; the Trajectory, with
    its observer variants' runs in ``.variants`` (sinks see the main observer's).
    ``report`` hears "compiling (first run only)…" if the compiled engine compiles."""
    check_events(events)
    sim = Simulation(observers(scenario), report=report)
    state = {"scenario": scenario}

    def apply(event: Event) -> None:
        state["scenario"] = state["scenario"].edit(event.key, event.value, t=event.t)
        sim.retune(observers(state["scenario"]))

    traj, *others = run(
        sim,
        scenario.run.duration,
        output_every=scenario.output_every,
        sinks=sinks,
        events=events,
        apply_event=apply,
        progress=progress,
        scenario=scenario,
    )
    traj.data["U_rate"] = steering_rates(scenario, events, traj.t)
    return _with_variants(scenario, traj, others)


def _with_variants(scenario: Scenario, traj: Trajectory, others: Sequence[Trajectory]) -> Trajectory:
    """``traj`` (the main observer's) with the variants' runs ``others`` in ``.variants``."""
    for (variant, vs), tr in zip(scenario.variants(), others):
        tr.scenario = vs
        traj.variants[variant.name] = tr
    return traj


def observers(scenario: Scenario) -> Problem:
    """The problem of a run of ``scenario``: its observer, and its observer variants
    beside it, a batch on one plant (member 0 the main observer; the members share the
    plant, the steering, the sensors and the seed, so they see the same measurements)."""
    if not scenario.observer.variant:
        return scenario.problem()
    return problem_batch([scenario.main, *(vs for _, vs in scenario.variants())])


def steering_rates(scenario: Scenario, events: Sequence[Event], t: np.ndarray) -> np.ndarray:
    """dU/dt at the sample times ``t`` of a run of ``scenario`` with ``events``, exactly,
    from its steering signal and its edits (a sample at an edit's step, taken before the
    edit, has the signal before it; each edit ramps as in the run, ``Simulation.retune``):
    ``rollobs run --export``'s ddelta columns."""
    pending = sorted((e for e in events if e.key.startswith("steering")), key=lambda e: e.step)
    sc, inputs = scenario, scenario.problem().inputs
    dt = scenario.numerics.dt
    steps = np.round(np.asarray(t) / dt)
    out = []
    for ti, n in zip(t, steps):
        while pending and pending[0].step < n:
            e = pending.pop(0)
            sc = sc.edit(e.key, e.value, t=e.t)
            inputs = sc.problem().inputs.edited_from(inputs, e.step * dt)
        out.append(inputs(float(ti))[1][0])
    return np.array(out).reshape(len(out), -1)


def warm_engine(batch: bool = False, report: Callable[[str], None] | None = None) -> None:
    """Compile the compiled engine's kernels into numba's on-disk cache (or load them):
    the single-run kernel, and with ``batch`` the parallel one of batches and sweeps."""
    from .library import resolve
    from .toml import load

    paper = load(resolve("paper_mu_split"))
    Simulation(paper.problem(), engine="numba", report=report)
    if batch:
        Simulation(problem_batch([paper, paper]), engine="numba", report=report)


_INDEXED = re.compile(r"^(?P<key>[A-Za-z_][\w.]*?)(?:\[(?P<index>\d+)\])?$")


def apply_variation(base: Scenario, variation: Variation) -> Scenario:
    """``base`` with every ``key: value`` of ``variation`` set (validated once).

    A key is a scenario key path (``observer.rho``). ``KEY[i]`` sets element i of a
    list value: component i of a pair (``observer.Gamma[0]``), the amplitude of sine
    i (``steering.front.amplitude[1]``), or the θ of step i of a friction schedule
    (``friction.theta_1[1]``: θ1 after the jump). A plain number for a list value sets
    every element (both components of Γ); for a friction schedule it means a
    constant θ over the whole run.

    ``observer.model_error.KEY`` (a sweep's key, not a scenario's) sets the observer's
    ``observer.model.KEY`` to the plant's value × (1 + the value): 0.2 is an observer
    whose KEY is 20 % above the plant's (docs/model-error.md).
    """
    changes: dict[str, Any] = {}
    for raw_key, value in variation.items():
        key, index = split_key(raw_key)
        if key.startswith(MODEL_ERROR):
            key, value = _model_error(base, key[len(MODEL_ERROR) :], index, value, raw_key)
        current = changes.get(key, _value(base, key, raw_key))
        changes[key] = _set(key, current, index, value, raw_key)
    return base.edits(changes)


MODEL_ERROR = "observer.model_error."


def varied_key(key: str) -> str:
    """The scenario key that a variation's ``key`` (no index) sets: ``observer.model_error.K``
    sets ``observer.model.K``, any other key itself."""
    return f"observer.model.{key[len(MODEL_ERROR) :]}" if key.startswith(MODEL_ERROR) else key


def model_error(scenario: Scenario, raw_key: str) -> float:
    """The value of ``observer.model_error.KEY[i]`` that ``scenario`` has: its observer's
    KEY (component i, else the first) over the plant's, minus 1."""
    key, index = split_key(raw_key)
    name = key[len(MODEL_ERROR) :]
    mine, truth = (_value(scenario, k, raw_key) for k in (varied_key(key), f"{scenario.section}.{name}"))
    if isinstance(truth, (tuple, list)):
        mine, truth = mine[index or 0], truth[index or 0]
    return mine / truth - 1.0


def _model_error(base: Scenario, name: str, index: int | None, error: Any, raw_key: str) -> tuple[str, Any]:
    """``observer.model_error.NAME[index] = error`` as the key and value it sets:
    ``observer.model.NAME``, the plant's NAME (or its element ``index``) × (1 + error)."""
    truth = _value(base, f"{base.section}.{name}", raw_key)
    numbers = truth if isinstance(truth, (tuple, list)) else (truth,)
    if isinstance(error, bool) or not isinstance(error, (int, float)) or not all(isinstance(x, float) for x in numbers):
        raise ScenarioError(f"{raw_key}: a model error is a number, of a number of the {base.section} table")
    key = varied_key(MODEL_ERROR + name)
    if isinstance(truth, (tuple, list)) and index is None:
        return key, [x * (1.0 + error) for x in truth]
    if index is not None and index >= len(numbers):
        raise ScenarioError(f"{raw_key}: index {index} out of range (the value has {len(numbers)} entries)")
    return key, numbers[index or 0] * (1.0 + error)


def split_key(raw_key: str) -> tuple[str, int | None]:
    m = _INDEXED.match(raw_key.strip())
    if m is None:
        raise ScenarioError(f"{raw_key}: not a scenario key path (e.g. observer.Gamma or observer.Gamma[0])")
    return m["key"], None if m["index"] is None else int(m["index"])


def _value(base: Scenario, key: str, raw_key: str) -> Any:
    try:
        return base.value(key)
    except AttributeError:
        raise ScenarioError(f"{raw_key}: unknown key") from None


def _set(key: str, current: Any, index: int | None, value: Any, raw_key: str) -> Any:
    is_steps = key.startswith("friction.theta_")
    if isinstance(current, (tuple, list)):
        items = [list(v) if isinstance(v, (tuple, list)) else v for v in current]
        if isinstance(value, (tuple, list)):
            if index is not None:
                raise ScenarioError(f"{raw_key}: an indexed key takes one number")
            return list(value)
        if index is None:
            return [[0.0, value]] if is_steps else [value] * len(items)
        if index >= len(items):
            raise ScenarioError(f"{raw_key}: index {index} out of range (the value has {len(items)} entries)")
        if is_steps:
            items[index][1] = value
        else:
            items[index] = value
        return items
    if index is not None:
        raise ScenarioError(f"{raw_key}: not a list, it cannot be indexed")
    if isinstance(current, int) and not isinstance(current, bool):
        if not float(value).is_integer():
            raise ScenarioError(f"{raw_key}: expected an integer, got {value!r}")
        return int(value)
    return value


def members(base: Scenario, variations: Sequence[Variation | Scenario]) -> list[Scenario]:
    return [v if isinstance(v, Scenario) else apply_variation(base, v) for v in variations]


# the keys a run on a log does not use: the plant's (there is none) and the sensor's
# (the log holds what the sensors gave)
NOT_ON_A_LOG = ("friction", "initial.X", "initial.z", "steering", "sensors")


def estimate_log(
    scenario: Scenario, measured: Measured, progress=None, sinks=(), report: Callable[[str], None] | None = None
) -> Trajectory:
    """The estimator and the adaptive observer of ``scenario`` (its vehicle, gains and
    numerics) run on ``measured`` instead of a simulated plant, over the whole log,
    sampled at the scenario's output rate, on its engine, with its observer
    variants beside it on the same log (in ``.variants``). The Trajectory has no truth
    series; ``sinks`` (a recording) get samples as in ``simulate_scenario``, and ``report``
    hears "compiling (first run only)…"."""
    traj, *others = run(
        Simulation(observers(scenario).on_log(measured), report=report),
        measured.duration,
        output_every=scenario.output_every,
        progress=progress,
        sinks=sinks,
        scenario=scenario,
    )
    return _with_variants(scenario, traj, others)


def unused_on_a_log(scenario: Scenario) -> list[str]:
    """The keys of ``scenario`` a run on a log ignores that differ from their defaults."""
    default = Scenario()
    return [key for key in NOT_ON_A_LOG if scenario.value(key) != default.value(key)]


def simulate_batch(
    base: Scenario,
    variations: Sequence[Variation | Scenario],
    *,
    fields: Iterable[str] | None = None,
    block: int = 16,
    progress: Callable[[float], None] | None = None,
    report: Callable[[str], None] | None = None,
) -> list[Trajectory]:
    """Run every variation of ``base`` (dicts of key path → value, see
    ``apply_variation``, or whole Scenarios) together to the duration, sampled at the
    output rate. One Trajectory per variation, in order.

    On the compiled engine the members run in parallel on the machine's cores.
    ``fields`` keeps only the named outputs (e.g. ``("X", "X_hat", "theta",
    "theta_hat", "norm_err")``): a batch of 256 with the profiles z, ẑ at 1 kHz
    would need gigabytes. Samples are derived ``block`` rows at a time, so the raw
    profiles never pile up. With ``fields=None`` the Trajectories hold everything a
    single run's do.
    """
    if not variations:
        raise ScenarioError("a batch needs at least one variation")
    scenarios = members(base, variations)
    sim = Simulation(problem_batch(scenarios), report=report)
    first = scenarios[0]
    return run(
        sim,
        first.run.duration,
        output_every=first.output_every,
        fields=fields,
        block=block,
        progress=progress,
        scenarios=scenarios,
    )
