"""The numerics the dashboard asks for when its Discretisation controls change: which
time step goes with the chosen scheme. Pure functions (no viser, no threads).

* characteristics: the loaded scenario's own ``numerics.dt`` when it runs that
  scheme, else the default ``Numerics().dt``;
* upwind: the largest dt = dt_own / k (k = 1, 2, …, dt_own the loaded scenario's own
  dt: every output sample stays on the time grid) whose Courant number, by the
  core's own ``upwind_cfl``, is at most 1 (the core refuses more).

Switching back and forth therefore always lands on the same dt for the same
controls, and a scenario's own dt comes back when its own scheme does.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..core.problem import upwind_cfl
from ..scenario.schema import Numerics

DEFAULT_DT = Numerics().dt


def characteristics_dt(own: Numerics) -> float:
    """dt for the characteristics scheme: ``own.dt`` if ``own`` (the loaded scenario's
    numerics) is a characteristics setting, else the default."""
    return float(own.dt) if own.scheme == "characteristics" else DEFAULT_DT


def upwind_dt(dt_own: float, Lambda_max: float, dxi: float) -> float:
    """The largest ``dt_own / k`` (k a positive integer) with
    ``upwind_cfl(Lambda_max, dt, dxi) <= 1``."""
    # the Courant number is linear in dt: k = ⌈cfl(dt_own)⌉, then rounding's last word
    k = max(1, math.ceil(upwind_cfl(Lambda_max, dt_own, dxi) - 1e-12))
    while upwind_cfl(Lambda_max, dt_own / k, dxi) > 1.0:
        k += 1
    return dt_own / k


def lambda_max(scenario) -> float:
    """The fastest transport speed of a scenario's problem, plant or observer (the one
    the core's upwind CFL check uses)."""
    p = scenario.problem()
    return max(float(np.max(p.system.Lambda)), float(np.max(p.lambda_hat)))


def switched(
    scheme: str, current: Numerics, own: Numerics, *, segments: int, dxi: float, Lambda_max: float
) -> dict[str, Any]:
    """The ``numerics`` table (for ``Scenario.edit("numerics", ...)``) after the controls
    chose ``scheme`` with ``segments`` (characteristics) or ``dxi`` (upwind).
    ``current``: the run's numerics (the other scheme's setting is kept from it);
    ``own``: the loaded scenario's; ``Lambda_max``: ``lambda_max`` of the scenario."""
    if scheme == "characteristics":
        return {
            "scheme": scheme,
            "dt": characteristics_dt(own),
            "segments_per_step": int(segments),
            "dxi": current.dxi,
            "substep_tol": current.substep_tol,
        }
    if scheme == "upwind":
        return {
            "scheme": scheme,
            "dt": upwind_dt(float(own.dt), Lambda_max, float(dxi)),
            "segments_per_step": current.segments_per_step,
            "dxi": float(dxi),
            "substep_tol": current.substep_tol,
        }
    raise ValueError(f"unknown scheme {scheme!r}")
