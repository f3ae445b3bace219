"""What a model of the paper's class gives the layers above it (docs/architecture.md,
"Models"): ``Model``, its output ``Column``s, its contact ``Patch``es, and the two
scenario tables whose fields it names (``FrictionTable``: one θ schedule per patch;
``InputsTable``: one input signal per input).

A model is a package under ``rollobs_app/models/`` that builds one ``Model``. The
scenario, the recordings, the sweep, the dashboard and the command line read what
they need of a system from it, and name no state, input or patch of their own.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import numpy as np

from ..core.signals import Steering
from ..core.system import System
from ..core.validate import at_most, finite, nonnegative
from ..errors import InvalidField

RGB = tuple[int, int, int]
Steps = tuple[tuple[float, float], ...]

# one palette, the dashboard's (its plots and 3D view) and a recording's: the first
# patch (or state) blue, the second red, the observer's profile ẑ and predictions orange
FRONT, REAR = (31, 90, 200), (210, 60, 60)
GREEN, PURPLE = (42, 157, 75), (122, 60, 200)
HAT, HAT_REAR = (240, 120, 30), (176, 90, 0)
GREY = (120, 120, 120)
DARK = (100, 100, 100)
PALETTE = (FRONT, REAR, GREEN, PURPLE, HAT, HAT_REAR)  # what a model draws its patches and states in
# the observer variants' (amber, teal, magenta), drawn in the θ̂ and error charts only: apart
# from the patches' blue and red and from the errors' purple and green
VARIANTS = ((230, 140, 0), (0, 150, 136), (190, 40, 160))
# a recording's line widths: Rerun draws no dashes, so the truth is thin and the
# estimate thick where the dashboard draws the truth dashed (in the same colour)
THIN, THICK = 1.0, 2.5

# entities whose series a recording also holds as log₁₀ (at "<entity>_log10"), drawn
# in its views as the dashboard draws them: the error norms and V span decades
LOG10 = ("norms", "pe/lyapunov_V")
# the data keys only a plant gives, and those only a run on a measured log gives (what
# the observer predicts the sensors read): a run has the one or the other
PLANT_ONLY = ("X", "theta", "K1z", "norm_true", "norm_err", "lyapunov_V", "pose", "z")
LOG_ONLY = ("Y1_hat", "Y2_hat")


@dataclasses.dataclass(frozen=True, slots=True)
class Column:
    """One output series: the CSV export's column, the Rerun recording's series, the
    dashboard's plot ring column. Within one Rerun entity the series keep the order of
    the model's ``columns``; ``export`` columns are ``rollobs run --export``'s (t first)."""

    name: str  # CSV header and plot-ring column
    key: str  # the Trajectory (sample) array it is read from
    index: int | None  # its column in that array; None: the array is the series
    label: str  # the series' name in a recording (no combining marks: Rerun's font draws θ̂ as θ)
    unit: str  # SI unit ("" if dimensionless)
    entity: str  # the Rerun entity path that holds it ("": not recorded)
    color: RGB | None = None  # Rerun series colour (None: Rerun's own)
    export: bool = True  # a column of `rollobs run --export` (where the run has it)
    width: float = THICK  # Rerun line width [ui points]

    @property
    def title(self) -> str:
        """The label with its unit, as a recording names the series."""
        return f"{self.label} [{self.unit}]" if self.unit else self.label


# the series every model has, in the column order of every model's export: the norms of
# docs/model.md §4, the PE level and the Lyapunov functional
NORMS_AND_PE = (
    Column("norm_true", "norm_true", None, "‖(X, z)‖ true", "", "norms", GREY, width=THIN),
    Column("norm_hat", "norm_hat", None, "‖(X, z)‖ estimate", "", "norms", HAT),
    Column("norm_err", "norm_err", None, "‖(X, z)‖ of the observer error", "", "norms", PURPLE),
    Column("pe_level", "pe_level", None, "PE level", "", "pe/pe_level", GREEN),
    Column("lyapunov_V", "lyapunov_V", None, "V", "", "pe/lyapunov_V", PURPLE),
)


@dataclasses.dataclass(frozen=True, slots=True)
class Patch:
    """One transport component z_i: a contact patch, as the recording and the 3D view draw it."""

    name: str  # entity path part and label ("front")
    sub: str  # its index as a subscript ("₁")
    color: RGB
    hat_color: RGB  # the observer's ẑ_i
    z_scale: float  # a recording draws the deflection ×z_scale against the patch at 1:1
    y_tick: float  # [mm] the deflection axis' ticks at ±y_tick


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class FrictionTable:
    """``[friction]``: the true θ_i(t) per patch, each as (t_start [s], θ [-]) steps.
    A model's table has one field per patch, ``theta_1`` … ``theta_nz``, in order."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            steps = getattr(self, f.name)
            finite(self, f.name)
            if not steps or steps[0][0] != 0.0:
                raise InvalidField(f.name, "the first step must start at t = 0")
            if any(b[0] <= a[0] for a, b in zip(steps, steps[1:])):
                raise InvalidField(f.name, "step times must increase")
            if any(v <= 0 for _, v in steps):
                raise InvalidField(f.name, f"θ must be > 0, got {[v for _, v in steps]}")

    @property
    def schedules(self) -> tuple[Steps, ...]:
        return tuple(getattr(self, f.name) for f in dataclasses.fields(self))


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class InputsTable:
    """``[steering]``: one input signal U_k(t) per input (a model's table names them, in
    order), and the ramp over which an edit mid-run reaches the plant."""

    ramp: float = 0.2  # [s] an input edit mid-run reaches the plant over this time, C¹ (0: at once)

    def __post_init__(self) -> None:
        nonnegative(self, "ramp")
        at_most(self, "ramp", 10.0)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls) if f.name != "ramp")

    @property
    def signals(self) -> tuple[Steering, ...]:
        return tuple(getattr(self, n) for n in self.names())


Range = tuple[float, float, float]  # a slider's (lo, hi, step)


@dataclasses.dataclass(frozen=True, slots=True)
class Controls:
    """The dashboard's words and ranges for a model's controls: its first input's signal
    (sines on an offset, or the scenario's own), the observer's transport-speed
    mismatch, and what the frozen warning says has stopped exciting the friction."""

    theta: Range = (0.1, 4.0, 0.01)  # the friction sliders' θ_i, from grippy to slippery
    input_folder: str = "Input"
    input_unit: str = ""
    amplitude: Range = (0.0, 1.0, 0.01)
    omega: Range = (0.2, 12.0, 0.1)  # [rad/s]
    offset: Range = (-1.0, 1.0, 0.01)
    offset_label: str = "Offset"
    offset_hint: str = "A constant added to the signal"
    speed_ratio: str = "Transport speed mismatch Λ̂/Λ"
    unexcited: str = "the input no longer excites the contact"
    # the parameters of the model's table whose error the Model error folder sets (for
    # the observer alone, as a percentage off the plant's: ``observer.model_error.KEY``)
    model_error: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True, slots=True)
class Scene:
    """A model's 3D view in the dashboard. ``make(scene, params)`` adds its nodes to a
    viser scene (the model's package holds that code; nothing of rollobs below the
    dashboard imports viser) and returns an object whose ``update(snap)`` moves them from
    a snapshot of the run: its newest row's ``value(name)``, the profiles ``z`` and
    ``z_hat`` on ``xi``, ``truth`` (false on a log), and the recent ``path``."""

    make: Callable[[Any, Any], Any]
    camera: tuple[tuple[float, float, float], ...]  # position, look at, up
    deflection_scale: float  # the drawn bristle deflection per metre of z
    key: Callable[[Callable[[str], float]], str]  # value(name) → the view's key, in words
    hint: str  # the reset-view button's hint


@dataclasses.dataclass(frozen=True)
class Model:
    """A system of the paper's class as the application runs it (module doc).

    ``defaults`` is plain scenario data (as a TOML file holds it) for the generic tables
    whose sizes are the model's (``[initial]``, ``[observer]``, ``[sensors]``,
    ``[lyapunov]``); a file's own values go over it. An empty table means the dataclass
    defaults, which are the default model's."""

    name: str  # [model] name
    title: str  # one line: what it is
    section: str  # the TOML table of its parameters
    params: type  # that table's dataclass
    friction: type[FrictionTable]
    inputs: type[InputsTable]
    system: Callable[[list], System]  # a list of params → one System with a leading batch axis
    columns: tuple[Column, ...]
    patches: tuple[Patch, ...]
    patch_lengths: Callable[[Any], tuple[float, ...]]  # params → each patch's length [m]
    views: dict[str, str]  # the recording's views of "states", "inputs", "forces": what they show, with units
    defaults: dict = dataclasses.field(default_factory=dict)
    scene: Scene | None = None  # the dashboard's 3D view (None: plots only)
    controls: Controls = Controls()  # the dashboard's words and ranges for its controls

    @property
    def series(self) -> dict[str, tuple[str, int | None]]:
        """Series name → (array, column) for ``Trajectory.series``: the export's columns after t."""
        return {c.name: (c.key, c.index) for c in self.columns if c.export}

    @property
    def export(self) -> tuple[Column, ...]:
        return tuple(c for c in self.columns if c.export)

    @property
    def by_name(self) -> dict[str, Column]:
        return {c.name: c for c in self.columns}

    def entities(self) -> dict[str, tuple[Column, ...]]:
        """Rerun entity → its columns, in the model's order (a column without one is not recorded)."""
        out: dict[str, list[Column]] = {}
        for c in self.columns:
            if c.entity:
                out.setdefault(c.entity, []).append(c)
        return {e: tuple(cs) for e, cs in out.items()}

    @functools.cached_property
    def sizes(self) -> tuple[int, int, int]:
        """(nX, nz, nU) of its default parameters."""
        s = self.system([self.params()])
        return s.nX, s.nz, s.nU


def stack(params: list, name: str, n: int) -> np.ndarray:
    """Field ``name`` of every member as (B, n) floats (a scalar is repeated)."""
    return np.array([np.broadcast_to(np.asarray(getattr(p, name), float), (n,)) for p in params])
