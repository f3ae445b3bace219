"""One run of a ``System`` of the paper's class: its inputs, schedules, initial state,
gains and numerics, checked once on construction; and ``Event``, a timed change."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

from ..errors import InvalidField, SystemDataError
from .measured import Measured
from .signals import Schedule, SteeringBank
from .system import System, check_hurwitz
from .transport import Characteristics, Upwind

Array = np.ndarray
Scheme = Literal["characteristics", "upwind"]
Engine = Literal["auto", "numpy", "numba"]


def upwind_cfl(Lambda_max: float, dt: float, dxi: float) -> float:
    """The upwind scheme's Courant number λ·Δt/Δξ; it must not exceed 1."""
    return Lambda_max * dt / dxi


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Problem:
    """Everything one run needs, for a ``System`` of the paper's class. Arrays may
    carry the system's batch axis B. Built by ``scenario.problem_batch`` from scenarios."""

    system: System  # the plant's
    inputs: Callable[[float], tuple[Array, Array]]  # t → U, dU/dt, each (B, nU)
    theta: Schedule  # true θ(t), (B, nz)
    X0: Array  # (nX,)
    z0: Array  # (nz,) constant initial profile
    X_hat0: Array
    z_hat0: Array
    theta_hat0: Array
    L1: Array  # (nX, nz); A1 + L1 A2 must be Hurwitz
    rho: Array | float  # ϱ > 0
    psi: Array | float  # ψ > 0
    Gamma: Array  # (nz, nz) symmetric positive definite
    Lambda_hat: Array | None = None  # observer's transport speeds (None: the plant's)
    scheme: Scheme = "characteristics"
    dt: float = 1e-3  # [s]
    segments_per_step: int = 32  # characteristics: segments entering per step
    substep_tol: float = 1e-5  # characteristics: local error per substep that sets the substeps
    dxi: float = 0.02  # upwind: grid step in ξ
    noise_Y1: Array | float = 0.0  # std of additive Gaussian noise on Y1
    noise_Y2: Array | float = 0.0
    sample_rate: float = 0.0  # [Hz]; > 0: sample and hold the measurements
    seeds: tuple[int, ...] = (0,)  # the sensor noise's seed, one per batch member
    xi_out: Array = dataclasses.field(default_factory=lambda: np.linspace(0.0, 1.0, 51))
    pe_window: float = 1.0  # [s]
    P: Array | None = None  # Lyapunov weight on X̃ (None: I)
    gamma_V: float = 1.0
    alpha_V: float = 1.0
    engine: Engine = "auto"  # numba where the problem allows it (core.compiled), else NumPy
    measured: Measured | None = None  # a log of U, Y1, Y2: no plant, the observer runs on it
    # the model the estimator and the observer run (its A1, A2, G1, G2, Λ, Σ, K1..K3, h1,
    # h2), when it is not the plant's: a model error (docs/model-error.md); None: the plant's
    observer_system: System | None = None

    def __post_init__(self) -> None:
        obs = self.observer_system
        if obs is not None and (obs.batch, obs.nX, obs.nz, obs.nU) != (self.system.batch, *self.sizes):
            raise InvalidField(
                "observer_system", f"must have the plant's batch and sizes {(self.system.batch, *self.sizes)}"
            )
        try:
            check_hurwitz(self.observed, np.asarray(self.L1))
        except SystemDataError as e:
            raise InvalidField("L1", str(e)) from None
        for name in ("rho", "psi"):
            if np.any(np.asarray(getattr(self, name)) <= 0):
                raise InvalidField(name, "must be positive")
        G = np.asarray(self.Gamma)
        if not np.allclose(G, np.swapaxes(G, -1, -2)) or np.any(np.linalg.eigvalsh(G) <= 0):
            raise InvalidField("Gamma", "must be symmetric positive definite")
        if self.scheme == "characteristics" and not (self.system.sigma_diagonal and self.observed.sigma_diagonal):
            raise InvalidField("scheme", "the characteristics scheme needs a diagonal Sigma; use 'upwind'")
        if self.measured is not None and self.measured.batch != self.batch:
            raise InvalidField(
                "measured", f"the log is read by {self.measured.batch} members, the batch has {self.batch}"
            )
        if len(self.seeds) != self.batch:
            raise InvalidField("seeds", f"one seed per batch member: {self.batch}, got {len(self.seeds)}")
        if self.engine not in ("auto", "numpy", "numba"):
            raise InvalidField("engine", f"must be 'auto', 'numpy' or 'numba', got {self.engine!r}")
        if self.engine == "numba" and self.not_compiled():
            raise InvalidField(
                "engine", f"'numba' cannot run this problem: {self.not_compiled()}; use 'auto' or 'numpy'"
            )
        if self.scheme == "upwind":
            lam = max(float(np.max(self.system.Lambda)), float(np.max(self.lambda_hat)))
            cfl = upwind_cfl(lam, self.dt, self.dxi)
            if cfl > 1.0:
                raise InvalidField(
                    "dt", f"upwind CFL number λ·dt/dxi = {cfl:.3g} exceeds 1; use dt ≤ {self.dxi / lam:.3g} s"
                )

    def not_compiled(self) -> str | None:
        """Why the compiled engine cannot run this problem (None: it can)."""
        sys_ = self.system
        if sys_.compiled is None:
            return "its System has no compiled form (System.compiled)"
        if self.measured is None and not isinstance(self.inputs, SteeringBank):
            return "its inputs are a Python callable, not a SteeringBank"
        if sys_.pose is not None and sys_.compiled.pose is None:
            return "its pose has no compiled form"
        if sys_.nz > 2:
            return f"it has {sys_.nz} transport components (the compiled engine takes 1 or 2)"
        if self.observer_system is not None:
            return "its observer runs a model of its own, not the plant's ([observer.model])"
        return None

    def on_log(self, measured: Measured) -> Problem:
        """This problem with the log ``measured`` in place of its plant (docs/logs.md):
        the log's steering, no sensor model (the log holds what the sensors gave). Every
        member of a batch (the observer variants) reads the same log."""
        if measured.batch != self.batch:
            measured = dataclasses.replace(measured, batch=self.batch)
        return dataclasses.replace(
            self, measured=measured, inputs=measured.inputs, noise_Y1=0.0, noise_Y2=0.0, sample_rate=0.0
        )

    @property
    def batch(self) -> int:
        return self.system.batch or 1

    @property
    def sizes(self) -> tuple[int, int, int]:
        return self.system.nX, self.system.nz, self.system.nU

    @property
    def observed(self) -> System:
        """The model the estimator and the observer run: ``observer_system``, else the plant's."""
        return self.system if self.observer_system is None else self.observer_system

    @property
    def lambda_hat(self) -> Array:
        return self.system.Lambda if self.Lambda_hat is None else np.asarray(self.Lambda_hat)

    @property
    def vartheta(self) -> float:
        """ϑ of the ϑ-method for the estimator and the observer ODE: ½ (trapezoidal,
        order 2) with the characteristics scheme, 0 (explicit Euler) with upwind."""
        return 0.5 if self.scheme == "characteristics" else 0.0

    def transport(self, Lambda: Array, system: System | None = None):
        """The grid of a transport at the speeds ``Lambda``, with the force kernels of
        ``system`` (None: the plant's)."""
        sys_ = self.system if system is None else system
        common = dict(
            K1=sys_.K1,
            K2=sys_.K2,
            K3=sys_.K3,
            batched=sys_.batch is not None,
            xi_out=np.asarray(self.xi_out, float),
            alpha=self.alpha_V,
        )
        if self.scheme == "characteristics":
            return Characteristics(Lambda, self.dt, self.segments_per_step, **common)
        return Upwind(Lambda, self.dt, self.dxi, sigma_diagonal=sys_.sigma_diagonal, **common)


@dataclasses.dataclass(frozen=True, slots=True)
class Event:
    """A parameter change at a step boundary: ``key`` is a scenario key path."""

    t: float
    step: int
    key: str
    value: Any
