"""The scenario: validated, frozen dataclasses, one per TOML table, and their
conversion from and to plain data (``from_dict``, ``to_dict``, through ``convert``).

``[model] name`` chooses the model (``models``, the paper's single-track vehicle by
default), or ``[model] path`` a model file's that the command line loaded
(``models.files``, docs/models.md). The model gives the table of its parameters (``[vehicle]`` for the vehicle),
``[friction]`` (one θ schedule per patch) and ``[steering]`` (one signal per input),
and the defaults of the tables sized by it. Every key of the default model has the
paper's value as its default (docs/model.md, "The vehicle"). Unknown keys, wrong types,
sizes and values out of range raise ``ScenarioError`` with one line naming the key path
and the reason (``toml.load`` adds the file). The format is in docs/scenarios.md.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any, Literal

import numpy as np
import tomli_w

from ..core.metrics import PE_IDENTIFIABLE
from ..core.outputs import column_suffix
from ..core.problem import Problem
from ..core.validate import at_most, finite, nonnegative, positive
from ..errors import InvalidField, ScenarioError, SystemDataError
from ..models import DEFAULT, MODELS, Model, files, model
from ..models.base import FrictionTable, InputsTable
from .build import problem_batch
from .convert import build, field_names, hints, inner, merged, overridden, partial, plain, show, unknown

Vec = tuple[float, ...]  # one value per state, per patch, ...: the model says how many
Mat = tuple[Vec, ...]

# sections whose keys set the time grid or the outputs: they cannot change mid-run
# (a live edit restarts the run; a recorded or scripted event is refused)
RESTART_SECTIONS = ("numerics", "run")

MAX_SAMPLES = 5e5  # a Trajectory keeps every sample (profiles included: ~2 kB each)
MAX_STEPS = 1e9
PROBLEM_KEYS = {
    "L1": "observer.L1",
    "rho": "observer.rho",
    "psi": "observer.psi",
    "Gamma": "observer.Gamma",
    "dt": "numerics.dt",
    "scheme": "numerics.scheme",
    "engine": "numerics.engine",
}  # Problem field → scenario key
MAX_SEGMENTS = 2e5


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Meta:
    name: str = "custom"
    description: str = ""


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class ModelChoice:
    """``[model]``: which model of the class the scenario runs: a bundled one by ``name``
    (``models.MODELS``), or the model of the model file at ``path`` (docs/models.md),
    which the command line must have loaded (``models.files``: a scenario never runs
    code). With a path, ``name`` is the file's model's (the default's name means unset)."""

    name: str = DEFAULT
    path: str | None = None  # a model file, resolved (a file's is relative to the file)

    def __post_init__(self) -> None:
        if self.path is None:
            model(self.name)
            return
        m, where = files.find(self.path, None if self.name == DEFAULT else self.name)
        if self.name not in (DEFAULT, m.name):
            raise InvalidField("name", f"{self.name!r} is not the model of {self.path} ({m.name!r})")
        object.__setattr__(self, "name", m.name)
        object.__setattr__(self, "path", where)

    @property
    def model(self) -> Model:
        return model(self.name) if self.path is None else files.find(self.path, self.name)[0]


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Initial:
    X: Vec = (3.0, -0.4)  # plant's lumped state (the vehicle's [v_y m/s, r rad/s])
    z: Vec = (0.3, 0.3)  # plant's profiles, constant over ξ (the vehicle's bristle deflection [m])
    X_hat: Vec = (0.0, 0.0)
    z_hat: Vec = (0.0, 0.0)
    theta_hat: Vec = (0.0, 0.0)

    def __post_init__(self) -> None:
        finite(self, "X", "z", "X_hat", "z_hat", "theta_hat")
        for name in ("X", "z", "X_hat", "z_hat", "theta_hat"):
            if max(abs(v) for v in getattr(self, name)) > 1e3:
                raise InvalidField(name, f"must be within ±1000, got {getattr(self, name)}")


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class ObserverVariant:
    """Another observer on the same plant and measurements (``[[observer.variant]]``):
    its name, and the gains it sets; an unset gain is the main observer's."""

    name: str
    q: float | None = None
    L1: Mat | None = None  # an explicit gain instead of q
    rho: float | None = None
    psi: float | None = None
    Gamma: Vec | None = None
    vx_hat_ratio: float | None = None
    model: Any = None  # its own model error: keys of the model's table over the main observer's ``model``

    def __post_init__(self) -> None:
        if not VARIANT_NAME.fullmatch(self.name):
            raise InvalidField(
                "name", f"must be 1 to 30 letters, digits, spaces or - _ × ÷ = . , + %, got {self.name!r}"
            )

    @property
    def slug(self) -> str:
        """The name as a column suffix (``core.outputs.column_suffix``)."""
        return column_suffix(self.name)


VARIANT_NAME = re.compile(r"[\w ×÷=.,+%\-]{1,30}")
VARIANT_GAINS = ("q", "L1", "rho", "psi", "Gamma", "vx_hat_ratio")  # the gains a variant may set (and its ``model``)
MAX_VARIANTS = 3  # besides the main observer: four side by side


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Observer:
    q: float = 50.0  # L1 = −(A1 + q I) A2⁻¹ [1/s], used unless L1 is given
    L1: Mat | None = None  # explicit observer gain (nX × nz)
    rho: float = 20.0  # ϱ, filter gain [1/s]
    psi: float = 50.0  # ψ, forgetting rate of R, Q [1/s]
    Gamma: Vec = (5000.0, 5000.0)  # diagonal of Γ, adaptation gain
    vx_hat_ratio: float = 1.0  # the observer's transport speeds Λ̂ / Λ (the vehicle's v̂_x / v_x)
    # [observer.model]: keys of the model's table (a ``convert.partial`` of it) the observer
    # takes in place of the plant's, its model error (docs/model-error.md); None: none
    model: Any = None
    variant: tuple[ObserverVariant, ...] = ()  # other observers beside this one (docs/scenarios.md)

    def __post_init__(self) -> None:
        if len(self.variant) > MAX_VARIANTS:
            raise InvalidField("variant", f"at most {MAX_VARIANTS} besides the main observer, got {len(self.variant)}")
        slugs = [v.slug for v in self.variant]
        for i, v in enumerate(self.variant):
            where = f"observer.variant[{i}]"  # (a path with a dot is the whole path: the observer's is fixed)
            if not v.slug or slugs.index(v.slug) != i:
                raise InvalidField(f"{where}.name", f"{v.name!r} is not a name of its own among the variants")
            try:
                self.of(v)
            except InvalidField as e:
                raise InvalidField(f"{where}.{e.field}", e.reason) from None
        positive(self, "q", "rho", "psi", "Gamma", "vx_hat_ratio")
        at_most(self, "Gamma", 1e12)
        for name, limit in (("q", 1e6), ("rho", 1e6), ("psi", 1e6), ("vx_hat_ratio", 10.0)):
            at_most(self, name, limit)
        for name in ("q", "rho", "psi", "vx_hat_ratio"):
            if getattr(self, name) < 1e-3:
                raise InvalidField(name, f"must be ≥ 0.001, got {getattr(self, name):g}")
        if self.L1 is not None:
            finite(self, "L1")

    def of(self, variant: ObserverVariant) -> Observer:
        """The observer ``variant`` is: this one with the gains it sets and its model's keys
        over this one's ``model``, and no variants."""
        gains = {f: getattr(variant, f) for f in VARIANT_GAINS if getattr(variant, f) is not None}
        if "q" in gains and "L1" not in gains:  # a variant's q is its gain, not the main's explicit L1
            gains["L1"] = None
        if variant.model is not None:
            gains["model"] = variant.model if self.model is None else overridden(self.model, variant.model)
        return dataclasses.replace(self, **{"L1": self.L1, **gains}, variant=())


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Sensors:
    """Sensor realism on Y1, Y2, off by default."""

    noise_Y1: Vec = (0.0, 0.0)  # std of additive Gaussian noise on Y1, per patch [m/s]
    noise_Y2: Vec = (0.0, 0.0)  # std on Y2 [m/s²]
    sample_rate: float = 0.0  # [Hz]; 0: continuous, else sample and hold

    def __post_init__(self) -> None:
        nonnegative(self, "noise_Y1", "noise_Y2", "sample_rate")
        for name in ("noise_Y1", "noise_Y2", "sample_rate"):
            at_most(self, name, 1e6)


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Numerics:
    scheme: Literal["characteristics", "upwind"] = "characteristics"
    dt: float = 5e-4  # time step [s]
    segments_per_step: int = 16  # characteristics: grid segments entering per step (powers of two allow substeps)
    dxi: float = 0.02  # upwind: grid step in ξ
    substep_tol: float = 1e-5  # characteristics: local error (relative) that triggers substeps
    engine: Literal["auto", "numpy", "numba"] = "auto"  # auto: compiled (numba) where possible, else NumPy

    def __post_init__(self) -> None:
        positive(self, "dt", "segments_per_step", "dxi", "substep_tol")
        at_most(self, "dt", 0.01)
        if self.dt < 1e-7:
            raise InvalidField("dt", f"must be ≥ 1e-07 s, got {self.dt:g}")
        if self.dxi < 1e-4:
            raise InvalidField("dxi", f"must be ≥ 1e-04, got {self.dxi:g}")
        at_most(self, "dxi", 0.5)
        at_most(self, "segments_per_step", 1000)
        if abs(1 / self.dxi - round(1 / self.dxi)) > 1e-9 / self.dxi:
            raise InvalidField("dxi", f"1/dxi must be an integer, got dxi = {self.dxi}")


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Run:
    duration: float = 10.0  # [s]
    output_rate: float = 1000.0  # Trajectory samples per second [Hz]
    record_rate: float = 100.0  # Rerun recording rate [Hz]
    seed: int = 0
    profile_points: int = 51  # output grid of z(ξ), ẑ(ξ)
    pe_window: float = 1.0  # T_w of pe_level [s]
    pe_threshold: float = PE_IDENTIFIABLE  # below it over a window, θ is said not identifiable

    def __post_init__(self) -> None:
        positive(self, "duration", "output_rate", "record_rate", "profile_points", "pe_window")
        nonnegative(self, "seed", "pe_threshold")
        at_most(self, "pe_threshold", 1.0)
        at_most(self, "duration", 86400.0)
        at_most(self, "profile_points", 1001)
        at_most(self, "pe_window", 60.0)
        if self.profile_points < 2:
            raise InvalidField("profile_points", "must be ≥ 2")


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Lyapunov:
    """V = ½ X̃ᵀ P X̃ + (γ/2) ∫ e^{−αξ} |z̃|² dξ (eq:LyapReg)."""

    P: Vec = (1.0, 1.0)  # diagonal of P
    gamma: float = 1.0
    alpha: float = 1.0

    def __post_init__(self) -> None:
        positive(self, "P", "gamma")
        nonnegative(self, "alpha")


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Scenario:
    meta: Meta = Meta()
    model: ModelChoice = ModelChoice()
    plant: Any = MODELS[DEFAULT].params()  # the model's parameters (``Model.params``), at ``[<Model.section>]``
    friction: FrictionTable = MODELS[DEFAULT].friction()  # the model's ``Model.friction``
    initial: Initial = Initial()
    observer: Observer = Observer()
    steering: InputsTable = MODELS[DEFAULT].inputs()  # the model's ``Model.inputs``
    sensors: Sensors = Sensors()
    numerics: Numerics = Numerics()
    run: Run = Run()
    lyapunov: Lyapunov = Lyapunov()
    # the Problem, built and checked once, on construction
    _problem: Problem | None = dataclasses.field(default=None, init=False, repr=False, compare=False)
    # the observer's model: ``plant`` with ``observer.model`` over it
    _observed: Any = dataclasses.field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._check_model()
        num, run = self.numerics, self.run
        object.__setattr__(self, "_observed", self._observer_model(self.observer, "observer"))
        for i, (v, ob) in enumerate(zip(self.observer.variant, map(self.observer.of, self.observer.variant))):
            where = f"observer.variant[{i}]"
            if v.model is not None and self._observer_model(ob, where) != self.plant and num.engine == "numba":
                raise InvalidField(
                    "numerics.engine",
                    f"'numba' cannot run this problem: {where} runs a model of its own, not the plant's "
                    "([observer.model]); use 'auto' or 'numpy'",
                )
        steps = 1.0 / (run.output_rate * num.dt)
        if run.output_rate * num.dt > 1 + 1e-9 or abs(steps - round(steps)) > 1e-6 * steps:
            raise InvalidField(
                "run.output_rate",
                f"the output period must be a multiple of numerics.dt = {num.dt:g} s, got {run.output_rate:g} Hz",
            )
        if self.steps > MAX_STEPS:
            raise InvalidField(
                "run.duration", f"{self.steps:.3g} time steps of numerics.dt is too many (at most {MAX_STEPS:g})"
            )
        if run.record_rate * num.dt > 1 + 1e-9:
            raise InvalidField("run.record_rate", f"must be at most 1/numerics.dt = {1 / num.dt:g} Hz")
        samples = run.duration * run.output_rate
        if samples > MAX_SAMPLES:
            raise InvalidField(
                "run.output_rate",
                f"{samples:.3g} samples over run.duration is too many "
                f"(at most {MAX_SAMPLES:g}); lower the rate or the duration",
            )
        if self.observer.L1 is not None and np.max(np.abs(self.observer.L1)) > 1e8:
            raise InvalidField("observer.L1", "entries must be within ±1e8")
        try:  # what only the assembled problem can tell: Hurwitz L1, the upwind CFL limit, ...
            object.__setattr__(self, "_problem", problem_batch([self]))
        except InvalidField as e:
            raise InvalidField(PROBLEM_KEYS.get(e.field, "scenario"), e.reason) from None
        except (SystemDataError, ValueError) as e:
            raise InvalidField("scenario", str(e)) from None
        lam_min = min(float(np.min(self._problem.system.Lambda)), float(np.min(self._problem.lambda_hat)))
        segments = num.segments_per_step / (lam_min * num.dt)
        if num.scheme == "characteristics" and segments > MAX_SEGMENTS:
            raise InvalidField(
                "numerics.segments_per_step",
                f"gives {segments:.3g} grid segments per patch "
                f"(at most {MAX_SEGMENTS:g}); use fewer or a larger numerics.dt",
            )

    def _observer_model(self, ob: Observer, where: str) -> Any:
        """The parameters of the model ``ob`` runs: the plant's, with ``ob.model`` over them."""
        try:
            return overridden(self.plant, ob.model)
        except InvalidField as e:
            raise InvalidField(f"{where}.model.{e.field}", e.reason) from None

    @property
    def observed(self) -> Any:
        """The parameters of the model the observer runs (``[observer.model]`` over the
        plant's; the plant's own object when there is no override): the plant's table."""
        return self._observed

    def _check_model(self) -> None:
        """The model's tables are the model's, and every sized key has its size."""
        m = self.model.model
        for name, cls in (("plant", m.params), ("friction", m.friction), ("steering", m.inputs)):
            if not isinstance(getattr(self, name), cls):
                key = m.section if name == "plant" else name
                raise InvalidField(f"{key}", f"must be the {m.name} model's table ({cls.__name__})")
        nX, nz, _ = m.sizes
        sized = {
            "initial.X": nX,
            "initial.X_hat": nX,
            "initial.z": nz,
            "initial.z_hat": nz,
            "initial.theta_hat": nz,
            "observer.Gamma": nz,
            "sensors.noise_Y1": nz,
            "sensors.noise_Y2": nz,
            "lyapunov.P": nX,
        }
        gains = [("observer", self.observer)] + [
            (f"observer.variant[{i}]", v) for i, v in enumerate(self.observer.variant)
        ]
        for where, ob in gains[1:]:
            if ob.Gamma is not None:
                sized[f"{where}.Gamma"] = nz
        for key, n in sized.items():
            table, _, leaf = key.rpartition(".")
            value = getattr(self.value(table) if "[" not in table else dict(gains)[table], leaf)
            if len(value) != n:
                raise InvalidField(key, f"the {m.name} model needs {n} value(s), got {len(value)}")
        for where, ob in gains:
            if ob.L1 is not None and (len(ob.L1) != nX or any(len(row) != nz for row in ob.L1)):
                raise InvalidField(f"{where}.L1", f"the {m.name} model needs {nX} rows of {nz}")

    @property
    def output_every(self) -> int:
        return round(1.0 / (self.run.output_rate * self.numerics.dt))

    @property
    def steps(self) -> int:
        return round(self.run.duration / self.numerics.dt)

    def problem(self) -> Problem:
        return self._problem

    def variants(self) -> list[tuple[ObserverVariant, Scenario]]:
        """Each observer variant with its scenario: this one with that observer, and none
        beside it (the same plant, steering, sensors and seed: the same measurements)."""
        return [(v, dataclasses.replace(self, observer=self.observer.of(v))) for v in self.observer.variant]

    @property
    def main(self) -> Scenario:
        """This scenario without its observer variants."""
        return (
            dataclasses.replace(self, observer=dataclasses.replace(self.observer, variant=()))
            if self.observer.variant
            else self
        )

    def __reduce__(self):
        """Pickled as its plain data (the cached Problem holds closures): rebuilt and
        checked again on unpickling."""
        return from_dict, (to_dict(self),)

    @property
    def section(self) -> str:
        """The TOML table of the model's parameters (``plant``'s key)."""
        return self.model.model.section

    def edit(self, key: str, value: Any, t: float | None = None) -> Scenario:
        """A copy with ``key`` (a dotted path) set to ``value``. For ``friction.theta_i``
        a number with a time t means "θ_i = value from t on"."""
        return self.edits({key: value}, t)

    def edits(self, changes: dict[str, Any], t: float | None = None) -> Scenario:
        """A copy with every change applied, validated once as a whole."""
        data = to_dict(self)
        for key, value in changes.items():
            if key.startswith("friction.theta_") and not isinstance(value, (list, tuple)):
                if t is None:
                    raise ScenarioError(f"{key}: a single θ needs the time it starts")
                steps = getattr(self.friction, key.split(".")[1], None)
                if steps is None:
                    raise ScenarioError(f"{key}: unknown key")
                value = [list(s) for s in steps if s[0] < t] + [[float(t), value]]
            *parents, leaf = key.split(".")
            node = data
            for part in parents:
                if part not in node and part in field_names(self._class_at(parents[: parents.index(part)])):
                    node[part] = {}
                if not isinstance(node.get(part), dict):
                    raise ScenarioError(f"{key}: unknown key")
                node = node[part]
            if leaf not in node and leaf not in field_names(self._class_at(parents)):
                raise ScenarioError(f"{key}: {unknown(leaf, list(hints(self._class_at(parents))))}")
            node[leaf] = list(value) if isinstance(value, tuple) else value
        return from_dict(data)

    def value(self, key: str) -> Any:
        """The value at a key path; under ``observer.model`` the observer's (its override,
        else the plant's)."""
        node: Any = self
        parts = key.split(".")
        if parts[:2] == ["observer", "model"] and len(parts) > 2:
            node, parts = self.observed, parts[2:]
        for part in parts:
            node = getattr(node, "plant" if node is self and part == self.section else part)
        return node

    def _class_at(self, parts: list[str]) -> type:
        """The dataclass at the key path ``parts`` of this scenario's model."""
        cls: type = Scenario
        types = model_tables(self.model.model)
        for i, part in enumerate(parts):
            key = "plant" if i == 0 and part == self.section else part
            cls, types = hints(cls, types)[key], inner(types, key)
        return cls

    def dumps(self) -> str:
        """TOML text that ``toml.load``/``toml.loads`` read back to an equal scenario."""
        return tomli_w.dumps(to_dict(self))


def model_tables(m: Model) -> dict[str, type]:
    """The model's tables, in place of the scenario's declared ones (``[observer.model]``
    and a variant's ``model``: some keys of its parameters' table)."""
    over = partial(m.params)
    return {
        "plant": m.params,
        "friction": m.friction,
        "steering": m.inputs,
        "observer.model": over,
        "observer.variant.model": over,
    }


def from_dict(data: dict) -> Scenario:
    """The scenario that ``data`` (a TOML file's tables) describes: ``[model] name``
    chooses the model, whose defaults lie under the file's own values."""
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario: expected a table, got {show(data)}")
    choice = build(ModelChoice, data.get("model", {}), "model.")
    m = choice.model
    if "plant" in data and m.section != "plant":
        raise ScenarioError(f"plant: unknown key (the {m.name} model's parameters are [{m.section}])")
    base = {m.section: {}, "friction": {}, "steering": {}, **m.defaults}  # the model's tables, at its defaults
    return build(Scenario, merged(base, data), "", model_tables(m), {"plant": m.section})


def default(name: str) -> Scenario:
    """The default scenario of the model called ``name``."""
    return from_dict({"model": {"name": name}})


def to_dict(obj) -> dict:
    """Plain data (as a TOML file holds it) of a scenario or any of its tables."""
    return plain(obj, {"plant": obj.section} if isinstance(obj, Scenario) else None)
