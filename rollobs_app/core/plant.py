"""The plant's side of the cascade at one point in time (docs/model.md): the plant
(eq:originalSystemsODE), its exact boundary measurements (eq:Y1, eq:Y2) and the
``Sensor`` that reports them (noise, sample and hold). Each function returns what the
step needs at that point; shapes have the batch axis B first. The observer's side is
``observer``."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import records as rec
from .system import System, mv

Array = np.ndarray


def drive_rest(system: System, T, z: Array, a: Array, v: Array) -> Array | None:
    """Θ Σ(v) 𝒦2[z] + h1(v), the part of the lumped drive that needs no exponential
    fitting (None when the system has neither, as the vehicle)."""
    parts = []
    if T.W3 is not None:
        parts.append(system.apply_source(a, T.functional(T.W3, z)))
    if system.h1 is not None:
        parts.append(system.h1(v))
    return sum(parts[1:], parts[0]) if parts else None


def plant(system: System, T, X: Array, z: Array, U: Array, theta: Array, C: Array | None = None) -> dict:
    """The plant at one point (eq:originalSystemsODE): v (eq:relVel), Σ(v), the source
    a = Θ Σ(v), b = h2(v), and f = dX/dt, with the drive 𝒦1[z] split into C[i, j],
    the part of 𝒦1[z]_i from component j (which relaxes at rate a_j), and the rest."""
    v = system.v(X, U)
    S = system.Sigma(v)
    a = system.source(theta, v, S)
    C = T.contributions(T.W1, z) if C is None else C
    K1z = C.sum(axis=-1)
    rest = drive_rest(system, T, z, a, v)
    f = mv(system.A1, X) + mv(system.G1, K1z if rest is None else K1z + rest)
    return dict(v=v, S=S, a=a, b=system.h2(v), C=C, K1z=K1z, rest=rest, f=f)


def exact_measurements(system: System, pl: dict, U_rate: Array, theta: Array) -> tuple[Array, Array, Array]:
    """Y1 = h2(v) (eq:Y1), Y2 = −Θ phi + dY1/dt (eq:Y2) from the plant point ``pl``,
    with dY1/dt by the chain rule from the true dX/dt and the exact dU/dt; and phi."""
    v, Y1 = pl["v"], pl["b"]
    phi = system.phi(v, Y1, pl["S"])
    Y2 = -theta * phi + system.Y1_rate(v, mv(system.A2, pl["f"]) + mv(system.G2, U_rate))
    return Y1, Y2, phi


@dataclasses.dataclass
class Sensor:
    """The sensor model on Y1, Y2: additive Gaussian noise of std ``std`` (each (B, nz)),
    white (redrawn every Δt, ``tick``) or, with ``sample_rate`` > 0, drawn once per
    sample and held with it. Member b's noise comes from its own generator, seeded with
    its own seed, so a batch member draws exactly what its single run draws.

    The draws come through ``pool``: standard normals drawn ahead from each member's
    generator, in its order, and used from ``pos`` on. Both engines read the same pool,
    so a seed gives the same noise whichever engine steps (and across a switch)."""

    std: tuple[Array, Array]
    sample_rate: float
    generators: list  # one np.random.Generator per member
    noise: tuple[Array, Array]
    held: tuple[Array, Array] | None = None
    sample_k: int = -1
    noisy: bool = False  # any std > 0 (set by ``retune``)
    pool: Array | None = None  # (B, R, nz) standard normals drawn ahead
    pos: Array | None = None  # (B,) the next unused row of each member

    @classmethod
    def new(cls, std: tuple[Array, Array], sample_rate: float, seeds) -> Sensor:
        zero = np.zeros(std[0].shape)
        B, nz = zero.shape
        sensor = cls(
            std,
            sample_rate,
            [np.random.default_rng(s) for s in seeds],
            (zero, zero),
            pool=np.zeros((B, 0, nz)),
            pos=np.zeros(B, dtype=np.int64),
        )
        sensor.retune(std, sample_rate)
        return sensor

    def retune(self, std: tuple[Array, Array], sample_rate: float) -> None:
        """New noise levels and sampling from now on; generators and the held sample stay."""
        self.std, self.sample_rate = std, sample_rate
        self.noisy = bool(np.any(std[0]) or np.any(std[1]))

    def reserve(self, rows: int) -> None:
        """At least ``rows`` unused rows in every member's pool (drawing ahead in blocks)."""
        B, R, nz = self.pool.shape
        if R - int(self.pos.max(initial=0)) >= rows:
            return
        keep = R - self.pos  # each member's unused rows stay first, in order
        size = int(keep.max()) + max(rows, 256)
        self.pool = np.stack(
            [
                np.concatenate([self.pool[b, self.pos[b] :], g.standard_normal((size - keep[b], nz))])
                for b, g in enumerate(self.generators)
            ]
        )
        self.pos = np.zeros(B, dtype=np.int64)

    def record(self) -> rec.Sensor:
        """This sensor as the compiled engine takes it (``records.Sensor``): copies, but for
        the pool and the position in it, which the kernels advance in place."""
        B, nz = self.std[0].shape
        f = rec.floats
        held = self.held if self.held is not None else (np.zeros((B, nz)), np.zeros((B, nz)))
        return rec.Sensor(
            std1=f(self.std[0]),
            std2=f(self.std[1]),
            noise1=f(self.noise[0]),
            noise2=f(self.noise[1]),
            held1=f(held[0]),
            held2=f(held[1]),
            sample_k=np.full(B, self.sample_k, dtype=np.int64),
            has_held=np.full(B, self.held is not None),
            pool=self.pool,
            pos=self.pos,
            rate=float(self.sample_rate),
            noisy=bool(self.noisy),
        )

    def pooled(self, r: rec.Sensor) -> rec.Sensor:
        """The record r with this sensor's pool and position (after ``reserve``)."""
        return r._replace(pool=self.pool, pos=self.pos)

    def take_back(self, r: rec.Sensor) -> None:
        """The state the compiled engine leaves in its record r (exactly)."""
        self.noise = (r.noise1.copy(), r.noise2.copy())
        self.held = (r.held1.copy(), r.held2.copy()) if r.has_held.all() else None
        self.sample_k = int(r.sample_k[0])
        self.pool, self.pos = r.pool, r.pos.copy()

    def tick(self) -> None:
        """The start of a step: white noise is redrawn."""
        if self.noisy and self.sample_rate == 0:
            self._draw()

    def _draw(self) -> None:
        if self.noisy:
            self.reserve(2)
            rows = np.arange(len(self.pos))
            d1, d2 = self.pool[rows, self.pos], self.pool[rows, self.pos + 1]
            self.pos = self.pos + 2
            self.noise = (self.std[0] * d1, self.std[1] * d2)

    def read(self, t: float, Y1: Array, Y2: Array) -> tuple[Array, Array] | None:
        """The measured (Y1, Y2) at time t, or None when they are the exact ones."""
        if self.sample_rate > 0:
            k = math.floor(t * self.sample_rate + 1e-9)
            if k > self.sample_k or self.held is None:
                self.sample_k = k
                self._draw()
                self.held = (Y1 + self.noise[0], Y2 + self.noise[1])
            return self.held
        if self.noisy:
            return Y1 + self.noise[0], Y2 + self.noise[1]
        return None
