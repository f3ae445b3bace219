"""The one column schema of the vehicle's outputs: every series the CSV export, the
Rerun recording, the dashboard's plot ring and the playback read, with its name,
where it comes from, its label and unit, its colour and its place in a recording.

Order matters twice: ``EXPORT`` is the column order of ``rollobs run --export`` (t
first), and within one Rerun entity the series keep the order given here (recording
schema 1: ``theta/front`` holds [θ1, θ̂1], ...). The labels, colours and widths are a
recording's only (the dashboard's charts name their own series).
"""

from __future__ import annotations

import dataclasses

RGB = tuple[int, int, int]
# one palette, the dashboard's (its plots and 3D view) and a recording's: the front axle
# (or v_y) blue, the rear axle (or r) red, the observer's profile ẑ and predictions orange
FRONT, REAR = (31, 90, 200), (210, 60, 60)
GREEN, PURPLE = (42, 157, 75), (122, 60, 200)
HAT, HAT_REAR = (240, 120, 30), (176, 90, 0)
GREY = (120, 120, 120)
DARK = (100, 100, 100)
VARIANTS = ((190, 40, 160), (140, 86, 75), (0, 150, 136))  # the observer variants' (magenta, brown, teal)
# a recording's line widths: Rerun draws no dashes, so the truth is thin and the
# estimate thick where the dashboard draws the truth dashed (in the same colour)
THIN, THICK = 1.0, 2.5


@dataclasses.dataclass(frozen=True, slots=True)
class Column:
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


C = Column
COLUMNS: tuple[Column, ...] = (
    C("vy", "X", 0, "v_y true", "m/s", "states/v_y", FRONT, width=THIN),
    C("r", "X", 1, "r true", "rad/s", "states/r", REAR, width=THIN),
    C("vy_hat", "X_hat", 0, "v_y estimate", "m/s", "states/v_y", FRONT),
    C("r_hat", "X_hat", 1, "r estimate", "rad/s", "states/r", REAR),
    C("delta_1", "U", 0, "δ₁", "rad", "steering", FRONT),
    C("delta_2", "U", 1, "δ₂", "rad", "steering", REAR),
    # the exact steering rates of a simulated run (its export is then a log with them)
    C("ddelta_1", "U_rate", 0, "dδ₁/dt", "rad/s", ""),
    C("ddelta_2", "U_rate", 1, "dδ₂/dt", "rad/s", ""),
    C("theta_1", "theta", 0, "θ₁ true", "", "theta/front", FRONT, width=THIN),
    C("theta_2", "theta", 1, "θ₂ true", "", "theta/rear", REAR, width=THIN),
    C("theta_hat_1", "theta_hat", 0, "θ₁ estimate", "", "theta/front", FRONT),
    C("theta_hat_2", "theta_hat", 1, "θ₂ estimate", "", "theta/rear", REAR),
    C("F_y1", "K1z", 0, "F_y1 true", "N", "forces/front", FRONT, width=THIN),
    C("F_y2", "K1z", 1, "F_y2 true", "N", "forces/rear", REAR, width=THIN),
    C("F_y1_hat", "K1z_hat", 0, "F_y1 estimate", "N", "forces/front", FRONT),
    C("F_y2_hat", "K1z_hat", 1, "F_y2 estimate", "N", "forces/rear", REAR),
    C("Y1_1", "Y1", 0, "Y1 front", "m/s", "measurements/Y1", FRONT),
    C("Y1_2", "Y1", 1, "Y1 rear", "m/s", "measurements/Y1", REAR),
    C("Y2_1", "Y2", 0, "Y2 front", "m/s²", "measurements/Y2", FRONT),
    C("Y2_2", "Y2", 1, "Y2 rear", "m/s²", "measurements/Y2", REAR),
    # on a measured log only (no plant): what the observer predicts the sensors read
    C("Y1_hat_1", "Y1_hat", 0, "Y1 predicted front", "m/s", "measurements/Y1/predicted", HAT),
    C("Y1_hat_2", "Y1_hat", 1, "Y1 predicted rear", "m/s", "measurements/Y1/predicted", HAT_REAR),
    C("Y2_hat_1", "Y2_hat", 0, "Y2 predicted front", "m/s²", "measurements/Y2/predicted", HAT),
    C("Y2_hat_2", "Y2_hat", 1, "Y2 predicted rear", "m/s²", "measurements/Y2/predicted", HAT_REAR),
    C("norm_true", "norm_true", None, "‖(X, z)‖ true", "", "norms", GREY, width=THIN),
    C("norm_hat", "norm_hat", None, "‖(X, z)‖ estimate", "", "norms", HAT),
    C("norm_err", "norm_err", None, "‖(X, z)‖ of the observer error", "", "norms", PURPLE),
    C("pe_level", "pe_level", None, "PE level", "", "pe/pe_level", GREEN),
    C("lyapunov_V", "lyapunov_V", None, "V", "", "pe/lyapunov_V", PURPLE),
    C("phi_f_1", "phi_f", 0, "phi_f,1", "", "estimator/phi_f", FRONT, export=False),
    C("phi_f_2", "phi_f", 1, "phi_f,2", "", "estimator/phi_f", REAR, export=False),
    C("heading", "pose", 0, "heading ψ", "rad", "vehicle/pose", DARK, export=False),
    C("x", "pose", 1, "x", "m", "vehicle/pose", FRONT, export=False),
    C("y", "pose", 2, "y", "m", "vehicle/pose", REAR, export=False),
)
del C

# entities whose series a recording also holds as log₁₀ (at "<entity>_log10"), drawn
# in its views as the dashboard draws them: the error norms and V span decades
LOG10 = ("norms", "pe/lyapunov_V")
# the data keys only a plant gives, and those only a run on a measured log gives (what
# the observer predicts the sensors read): a run has the one or the other
PLANT_ONLY = ("X", "theta", "K1z", "norm_true", "norm_err", "lyapunov_V", "pose", "z")
LOG_ONLY = ("Y1_hat", "Y2_hat")

BY_NAME = {c.name: c for c in COLUMNS}
EXPORT = tuple(c for c in COLUMNS if c.export)
# series name → (array, column) for ``Trajectory.series``: the export's columns after t
SERIES = {c.name: (c.key, c.index) for c in EXPORT}


def entities() -> dict[str, tuple[Column, ...]]:
    """Rerun entity → its columns, in schema order (a column without one is not recorded)."""
    out: dict[str, list[Column]] = {}
    for c in COLUMNS:
        if c.entity:
            out.setdefault(c.entity, []).append(c)
    return {e: tuple(cs) for e, cs in out.items()}
