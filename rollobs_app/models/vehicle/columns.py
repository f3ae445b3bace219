"""The one column schema of the vehicle's outputs: every series the CSV export, the
Rerun recording, the dashboard's plot ring and the playback read, with its name,
where it comes from, its label and unit, its colour and its place in a recording.

Order matters twice: the export columns are ``rollobs run --export``'s, in this order
(t first), and within one Rerun entity the series keep the order given here (recording
schema 1: ``theta/front`` holds [θ1, θ̂1], ...). The labels, colours and widths are a
recording's only (the dashboard's charts name their own series).
"""

from __future__ import annotations

from ..base import DARK, FRONT, HAT, HAT_REAR, NORMS_AND_PE, REAR, THIN, Column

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
    *NORMS_AND_PE,
    C("phi_f_1", "phi_f", 0, "phi_f,1", "", "estimator/phi_f", FRONT, export=False),
    C("phi_f_2", "phi_f", 1, "phi_f,2", "", "estimator/phi_f", REAR, export=False),
    C("heading", "pose", 0, "heading ψ", "rad", "vehicle/pose", DARK, export=False),
    C("x", "pose", 1, "x", "m", "vehicle/pose", FRONT, export=False),
    C("y", "pose", 2, "y", "m", "vehicle/pose", REAR, export=False),
)
del C
