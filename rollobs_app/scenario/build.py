"""Scenarios → one ``Problem`` of the core, with a leading batch axis over them."""

from __future__ import annotations

import numpy as np

from ..core.problem import Problem
from ..core.signals import Schedule, SteeringBank
from ..core.system import observer_gain_from_q
from ..errors import ScenarioError

# keys one batched Problem holds once, for every member: they must agree
SHARED_KEYS = (
    "numerics",
    "run.duration",
    "run.output_rate",
    "run.profile_points",
    "run.pe_window",
    "sensors.sample_rate",
    "lyapunov.gamma",
    "lyapunov.alpha",
)


def problem_batch(scenarios: list) -> Problem:
    """One ``Problem`` whose system carries a leading batch axis over the scenarios
    (``schema.Scenario`` objects; this module does not import the schema, which calls it).
    The keys of ``SHARED_KEYS`` (time grid, scheme, outputs, sampling, the Lyapunov
    functional's γ and α) must be equal across the batch: ``ScenarioError`` names the
    first that is not. Each member keeps its own noise seed."""
    first = scenarios[0]
    for s in scenarios[1:]:
        for key in SHARED_KEYS:
            if s.value(key) != first.value(key):
                raise ScenarioError(f"{key}: must be the same for every run of a batch")
    model = first.model.model
    if any(s.model != first.model for s in scenarios):
        raise ScenarioError("model.name: must be the same for every run of a batch")
    system = model.system([s.plant for s in scenarios])
    # the observer's own model ([observer.model]), where a member's is not the plant's
    wrong = any(s.observed != s.plant for s in scenarios)
    observed = model.system([s.observed for s in scenarios]) if wrong else None
    L1 = []
    for s in scenarios:  # a gain from q is designed on the observer's model
        if s.observer.L1 is not None:
            L1.append(np.array(s.observer.L1, dtype=float))
        else:
            L1.append(observer_gain_from_q(model.system([s.observed]), s.observer.q)[0])
    num, run = first.numerics, first.run
    ob = lambda name: np.array([getattr(s.observer, name) for s in scenarios])  # noqa: E731
    ini = lambda name: np.array([getattr(s.initial, name) for s in scenarios], dtype=float)  # noqa: E731
    return Problem(
        system=system,
        observer_system=observed,
        inputs=SteeringBank([s.steering.signals for s in scenarios], ramp=[s.steering.ramp for s in scenarios]),
        theta=Schedule([s.friction.schedules for s in scenarios]),
        X0=ini("X"),
        z0=ini("z"),
        X_hat0=ini("X_hat"),
        z_hat0=ini("z_hat"),
        theta_hat0=ini("theta_hat"),
        L1=np.array(L1),
        rho=ob("rho")[:, None],
        psi=ob("psi")[:, None],
        Gamma=ob("Gamma")[:, :, None] * np.eye(system.nz),
        Lambda_hat=(system if observed is None else observed).Lambda * ob("vx_hat_ratio")[:, None],
        scheme=num.scheme,
        dt=num.dt,
        segments_per_step=num.segments_per_step,
        dxi=num.dxi,
        substep_tol=num.substep_tol,
        engine=num.engine,
        noise_Y1=np.array([s.sensors.noise_Y1 for s in scenarios]),
        noise_Y2=np.array([s.sensors.noise_Y2 for s in scenarios]),
        sample_rate=first.sensors.sample_rate,
        seeds=tuple(s.run.seed for s in scenarios),
        xi_out=np.linspace(0.0, 1.0, run.profile_points),
        pe_window=run.pe_window,
        P=np.array([np.diag(s.lyapunov.P) for s in scenarios]),
        gamma_V=first.lyapunov.gamma,
        alpha_V=first.lyapunov.alpha,
    )
