"""The one column schema of the vehicle's outputs: every series the CSV export, the
Rerun recording, the dashboard's plot ring and the playback read, with its name,
where it comes from, its label and unit, its colour and its place in a recording.

Order matters twice: ``EXPORT`` is the column order of ``rollobs run --export`` (t
first), and within one Rerun entity the series keep the order given here (recording
schema 1: ``theta/front`` holds [θ1, θ̂1], ...).
"""

from __future__ import annotations

import dataclasses

RGB = tuple[int, int, int]
# the dashboard's palette (its plots and 3D view): front axle (or v_y) blue, rear axle
# (or r) red, the observer's profile ẑ orange
FRONT, REAR = (31, 90, 200), (210, 60, 60)
GREEN, PURPLE = (42, 157, 75), (122, 60, 200)
HAT, HAT_REAR = (240, 120, 30), (176, 90, 0)
# a recording's series colours (recording schema 1)
TRUE = ((31, 119, 180), (44, 160, 44))  # per axle or state: the truth
EST = ((255, 127, 14), (214, 39, 40))  # its estimate
GREY = (120, 120, 120)
DARK = (100, 100, 100)


@dataclasses.dataclass(frozen=True, slots=True)
class Column:
    name: str  # CSV header and plot-ring column
    key: str  # the Trajectory (sample) array it is read from
    index: int | None  # its column in that array; None: the array is the series
    label: str  # the series' name in a recording and a legend
    unit: str  # SI unit ("" if dimensionless)
    entity: str  # the Rerun entity path that holds it
    color: RGB | None = None  # Rerun series colour (None: Rerun's own)
    export: bool = True  # a column of `rollobs run --export` (where the run has it)

    @property
    def title(self) -> str:
        """The label with its unit, as a recording names the series."""
        return f"{self.label} [{self.unit}]" if self.unit else self.label


C = Column
COLUMNS: tuple[Column, ...] = (
    C("vy", "X", 0, "v_y", "m/s", "states/v_y", TRUE[0]),
    C("r", "X", 1, "r", "rad/s", "states/r", TRUE[1]),
    C("vy_hat", "X_hat", 0, "v̂_y", "m/s", "states/v_y", EST[0]),
    C("r_hat", "X_hat", 1, "r̂", "rad/s", "states/r", EST[1]),
    C("delta_1", "U", 0, "δ₁", "rad", "steering"),
    C("delta_2", "U", 1, "δ₂", "rad", "steering"),
    # the exact steering rates of a simulated run (its export is then a log with them)
    C("ddelta_1", "U_rate", 0, "dδ₁/dt", "rad/s", ""),
    C("ddelta_2", "U_rate", 1, "dδ₂/dt", "rad/s", ""),
    C("theta_1", "theta", 0, "θ₁ (true)", "", "theta/front", TRUE[0]),
    C("theta_2", "theta", 1, "θ₂ (true)", "", "theta/rear", TRUE[1]),
    C("theta_hat_1", "theta_hat", 0, "θ̂₁", "", "theta/front", EST[0]),
    C("theta_hat_2", "theta_hat", 1, "θ̂₂", "", "theta/rear", EST[1]),
    C("F_y1", "K1z", 0, "F_y1", "N", "forces/front", TRUE[0]),
    C("F_y2", "K1z", 1, "F_y2", "N", "forces/rear", TRUE[1]),
    C("F_y1_hat", "K1z_hat", 0, "F̂_y1", "N", "forces/front", EST[0]),
    C("F_y2_hat", "K1z_hat", 1, "F̂_y2", "N", "forces/rear", EST[1]),
    C("Y1_1", "Y1", 0, "Y1 front", "m/s", "measurements/Y1"),
    C("Y1_2", "Y1", 1, "Y1 rear", "m/s", "measurements/Y1"),
    C("Y2_1", "Y2", 0, "Y2 front", "m/s²", "measurements/Y2"),
    C("Y2_2", "Y2", 1, "Y2 rear", "m/s²", "measurements/Y2"),
    # on a measured log only (no plant): what the observer predicts the sensors read
    C("Y1_hat_1", "Y1_hat", 0, "Ŷ1 front", "m/s", "measurements/Y1_hat"),
    C("Y1_hat_2", "Y1_hat", 1, "Ŷ1 rear", "m/s", "measurements/Y1_hat"),
    C("Y2_hat_1", "Y2_hat", 0, "Ŷ2 front", "m/s²", "measurements/Y2_hat"),
    C("Y2_hat_2", "Y2_hat", 1, "Ŷ2 rear", "m/s²", "measurements/Y2_hat"),
    C("norm_true", "norm_true", None, "‖(X, z)‖", "", "norms", TRUE[0]),
    C("norm_hat", "norm_hat", None, "‖(X̂, ẑ)‖", "", "norms", EST[0]),
    C("norm_err", "norm_err", None, "‖(X̃, z̃)‖", "", "norms", GREY),
    C("pe_level", "pe_level", None, "pe_level", "", "pe/pe_level"),
    C("lyapunov_V", "lyapunov_V", None, "V", "", "pe/lyapunov_V"),
    C("phi_f_1", "phi_f", 0, "phi_f,1", "", "estimator/phi_f", export=False),
    C("phi_f_2", "phi_f", 1, "phi_f,2", "", "estimator/phi_f", export=False),
    C("heading", "pose", 0, "heading ψ", "rad", "vehicle/pose", DARK, export=False),
    C("x", "pose", 1, "x", "m", "vehicle/pose", TRUE[0], export=False),
    C("y", "pose", 2, "y", "m", "vehicle/pose", TRUE[1], export=False),
)
del C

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
