"""The scenario: validated, frozen dataclasses, one per TOML table, and their
conversion from and to plain data (``from_dict``, ``to_dict``).

Every key has the paper's value as its default (docs/model.md, "The vehicle").
Unknown keys, wrong types and values out of range raise ``ScenarioError`` with one
line naming the key path and the reason (``toml.load`` adds the file). The format
is documented in docs/scenarios.md.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from typing import Any, Literal

import numpy as np
import tomli_w

from ..core.metrics import PE_IDENTIFIABLE
from ..core.outputs import column_suffix
from ..core.problem import Problem
from ..core.signals import Steering
from ..core.validate import at_most, finite, nonnegative, positive
from ..errors import InvalidField, ScenarioError, SystemDataError
from ..vehicle.model import Vehicle
from .build import problem_batch

Pair = tuple[float, float]
Steps = tuple[tuple[float, float], ...]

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
class Friction:
    """True friction parameter θ_i(t) per axle as (t_start [s], θ [-]) steps.
    A larger θ is a more slippery road: grip goes as μ/θ."""

    theta_1: Steps = ((0.0, 1.2), (5.0, 0.6))
    theta_2: Steps = ((0.0, 0.8), (5.0, 0.4))

    def __post_init__(self) -> None:
        for name in ("theta_1", "theta_2"):
            steps = getattr(self, name)
            finite(self, name)
            if not steps or steps[0][0] != 0.0:
                raise InvalidField(name, "the first step must start at t = 0")
            if any(b[0] <= a[0] for a, b in zip(steps, steps[1:])):
                raise InvalidField(name, "step times must increase")
            if any(v <= 0 for _, v in steps):
                raise InvalidField(name, f"θ must be > 0, got {[v for _, v in steps]}")


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Initial:
    X: Pair = (3.0, -0.4)  # plant [v_y m/s, r rad/s]
    z: Pair = (0.3, 0.3)  # plant bristle deflection, constant over ξ [m]
    X_hat: Pair = (0.0, 0.0)
    z_hat: Pair = (0.0, 0.0)
    theta_hat: Pair = (0.0, 0.0)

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
    L1: tuple[Pair, Pair] | None = None  # an explicit gain instead of q
    rho: float | None = None
    psi: float | None = None
    Gamma: Pair | None = None
    vx_hat_ratio: float | None = None

    def __post_init__(self) -> None:
        if not VARIANT_NAME.fullmatch(self.name):
            raise InvalidField("name", f"must be 1 to 30 letters, digits, spaces or - _ × = . , got {self.name!r}")

    @property
    def slug(self) -> str:
        """The name as a column suffix (``core.outputs.column_suffix``)."""
        return column_suffix(self.name)


VARIANT_NAME = re.compile(r"[\w ×=.,+\-]{1,30}")
VARIANT_GAINS = ("q", "L1", "rho", "psi", "Gamma", "vx_hat_ratio")  # what a variant may set
MAX_VARIANTS = 3  # besides the main observer: four side by side


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Observer:
    q: float = 50.0  # L1 = −(A1 + q I) A2⁻¹ [1/s], used unless L1 is given
    L1: tuple[Pair, Pair] | None = None  # explicit observer gain (2×2)
    rho: float = 20.0  # ϱ, filter gain [1/s]
    psi: float = 50.0  # ψ, forgetting rate of R, Q [1/s]
    Gamma: Pair = (5000.0, 5000.0)  # diagonal of Γ, adaptation gain
    vx_hat_ratio: float = 1.0  # v̂_x / v_x in the observer PDE (speed mismatch)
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
        """The observer ``variant`` is: this one with the gains it sets, and no variants."""
        gains = {f: getattr(variant, f) for f in VARIANT_GAINS if getattr(variant, f) is not None}
        if "q" in gains and "L1" not in gains:  # a variant's q is its gain, not the main's explicit L1
            gains["L1"] = None
        return dataclasses.replace(self, **{"L1": self.L1, **gains}, variant=())


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class SteeringPair:
    front: Steering = Steering(amplitude=(0.05, 0.01), omega=(2.0, 4.0))
    rear: Steering = Steering()
    ramp: float = 0.2  # [s] a steering edit mid-run reaches the plant over this time, C¹ (0: at once)

    def __post_init__(self) -> None:
        nonnegative(self, "ramp")
        at_most(self, "ramp", 10.0)


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Sensors:
    """Sensor realism on Y1, Y2, off by default."""

    noise_Y1: Pair = (0.0, 0.0)  # std of additive Gaussian noise on Y1 [m/s]
    noise_Y2: Pair = (0.0, 0.0)  # std on Y2 [m/s²]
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

    P: Pair = (1.0, 1.0)  # diagonal of P
    gamma: float = 1.0
    alpha: float = 1.0

    def __post_init__(self) -> None:
        positive(self, "P", "gamma")
        nonnegative(self, "alpha")


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Scenario:
    meta: Meta = Meta()
    vehicle: Vehicle = Vehicle()
    friction: Friction = Friction()
    initial: Initial = Initial()
    observer: Observer = Observer()
    steering: SteeringPair = SteeringPair()
    sensors: Sensors = Sensors()
    numerics: Numerics = Numerics()
    run: Run = Run()
    lyapunov: Lyapunov = Lyapunov()
    # the Problem, built and checked once, on construction
    _problem: Problem | None = dataclasses.field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        num, run = self.numerics, self.run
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
        lam_min = self.vehicle.vx / max(self.vehicle.L) * min(1.0, self.observer.vx_hat_ratio)
        segments = num.segments_per_step / (lam_min * num.dt)
        if num.scheme == "characteristics" and segments > MAX_SEGMENTS:
            raise InvalidField(
                "numerics.segments_per_step",
                f"gives {segments:.3g} grid segments per patch "
                f"(at most {MAX_SEGMENTS:g}); use fewer or a larger numerics.dt",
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

    def edit(self, key: str, value: Any, t: float | None = None) -> Scenario:
        """A copy with ``key`` (a dotted path) set to ``value``. For ``friction.theta_i``
        a number with a time t means "θ_i = value from t on"."""
        return self.edits({key: value}, t)

    def edits(self, changes: dict[str, Any], t: float | None = None) -> Scenario:
        """A copy with every change applied, validated once as a whole."""
        data = to_dict(self)
        for key, value in changes.items():
            if key in ("friction.theta_1", "friction.theta_2") and not isinstance(value, (list, tuple)):
                if t is None:
                    raise ScenarioError(f"{key}: a single θ needs the time it starts")
                steps = getattr(self.friction, key.split(".")[1])
                value = [list(s) for s in steps if s[0] < t] + [[float(t), value]]
            *parents, leaf = key.split(".")
            node = data
            for part in parents:
                if part not in node and part in _field_names(_class_at(parents[: parents.index(part)])):
                    node[part] = {}
                if not isinstance(node.get(part), dict):
                    raise ScenarioError(f"{key}: unknown key")
                node = node[part]
            if leaf not in node and leaf not in _field_names(_class_at(parents)):
                raise ScenarioError(f"{key}: unknown key")
            node[leaf] = list(value) if isinstance(value, tuple) else value
        return from_dict(data)

    def value(self, key: str) -> Any:
        node: Any = self
        for part in key.split("."):
            node = getattr(node, part)
        return node

    def dumps(self) -> str:
        """TOML text that ``toml.load``/``toml.loads`` read back to an equal scenario."""
        return tomli_w.dumps(to_dict(self))


def _class_at(parts: list[str]) -> type:
    cls: type = Scenario
    for part in parts:
        cls = _hints(cls)[part]
    return cls


def _fields(cls_or_obj) -> list[dataclasses.Field]:
    """The fields a scenario file can set (not the cached Problem)."""
    return [f for f in dataclasses.fields(cls_or_obj) if f.init]


def _field_names(cls: type) -> set[str]:
    return {f.name for f in _fields(cls)} if dataclasses.is_dataclass(cls) else set()


# --- TOML ↔ dataclasses ---------------------------------------------------------------
def from_dict(data: dict) -> Scenario:
    return _build(Scenario, data, "")


def _hints(cls: type) -> dict[str, Any]:
    names = _field_names(cls)
    return {k: v for k, v in typing.get_type_hints(cls).items() if k in names}


def _build(cls: type, data: Any, path: str):
    if not isinstance(data, dict):
        raise ScenarioError(f"{path.rstrip('.') or 'scenario'}: expected a table, got {_show(data)}")
    hints = _hints(cls)
    kwargs = {}
    for key, value in data.items():
        if key not in hints:
            known = ", ".join(hints)
            raise ScenarioError(f"{path}{key}: unknown key (known here: {known})")
        kwargs[key] = _convert(hints[key], value, f"{path}{key}")
    try:
        return cls(**kwargs)
    except InvalidField as e:
        field = e.field if "." in e.field else f"{path}{e.field}"
        raise ScenarioError(f"{field}: {e.reason}") from None
    except ValueError as e:
        raise ScenarioError(f"{path.rstrip('.') or 'scenario'}: {e}") from None


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) < 60 else text[:57] + "..."


def _convert(tp: Any, value: Any, path: str):
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, path + ".")
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _convert(args[0], value, path)
    if origin is Literal:
        options = typing.get_args(tp)
        if value not in options:
            raise ScenarioError(f"{path}: must be one of {', '.join(map(repr, options))}, got {_show(value)}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list):
            raise ScenarioError(f"{path}: expected a list, got {_show(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ScenarioError(f"{path}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{path}: expected a number, got {_show(value)}")
        if not math.isfinite(value):
            raise ScenarioError(f"{path}: must be finite, got {value}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{path}: expected an integer, got {_show(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{path}: expected a string, got {_show(value)}")
        return value
    raise TypeError(f"no converter for {tp}")  # a programming error, not bad input


def to_dict(obj) -> dict:
    def plain(x):
        if dataclasses.is_dataclass(x):
            return {f.name: plain(getattr(x, f.name)) for f in _fields(x) if getattr(x, f.name) is not None}
        if isinstance(x, (tuple, list)):
            return [plain(v) for v in x]
        return x

    return plain(obj)
