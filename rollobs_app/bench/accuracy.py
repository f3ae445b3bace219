"""``rollobs bench`` section 1 (``accuracy``): the default scheme and the paper's upwind
scheme at several resolutions on the paper run. Max and RMS error of v_y, r, θ̂1, θ̂2
over the run on the 1 kHz output grid against a converged reference (cached), wall
time, real-time factor; the row standing for the paper's setting; the closing ratios.

Also what the other sections use of the paper run: ``paper_base`` (the scenario,
shortened under ``--quick``) and ``default_cache_dir`` (where the reference is cached).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..scenario.schema import Numerics
from .registry import QUICK_DURATION, Context, Table, Timing, section

VARIABLES = ("v_y", "r", "theta_hat_1", "theta_hat_2")
VARIABLES_COLS = ["v_y", "r", "θ̂1", "θ̂2"]
_CORE_LAYERS = ("core", "vehicle", "scenario")  # the code the accuracy reference depends on


# --- the paper run at several resolutions -----------------------------------------------------
@dataclasses.dataclass(frozen=True, slots=True)
class Resolution:
    scheme: str  # "characteristics" | "upwind"
    dt: float
    dxi: float | None = None  # upwind
    segments: int | None = None  # characteristics
    engine: str = "auto"  # numerics.engine: "auto" is the compiled engine on the vehicle
    label: str = dataclasses.field(default="", compare=False)

    def edits(self) -> dict[str, Any]:
        e: dict[str, Any] = {"numerics.scheme": self.scheme, "numerics.dt": self.dt, "numerics.engine": self.engine}
        if self.dxi is not None:
            e["numerics.dxi"] = self.dxi
        if self.segments is not None:
            e["numerics.segments_per_step"] = self.segments
        return e

    def describe(self) -> str:
        on = "" if self.engine == "auto" else f" on {self.engine}"
        if self.scheme == "upwind":
            return f"upwind Δξ={self.dxi:g} Δt={self.dt:g}{on}"
        return f"characteristics Δt={self.dt:g} m={self.segments}{on}"

    @property
    def engine_name(self) -> str:
        return "NumPy" if self.engine == "numpy" else "numba"


PAPER = Resolution("upwind", 1e-5, dxi=0.02, label="paper's setting (stands for Δt = 1e-6)")
DEFAULT = Resolution("characteristics", Numerics().dt, segments=Numerics().segments_per_step, label="default")
DEFAULT_NUMPY = dataclasses.replace(DEFAULT, engine="numpy", label="default on NumPy")
REFERENCE = Resolution("characteristics", 1.25e-4, segments=32, label="reference")
REFERENCE_COARSE = Resolution("characteristics", 2.5e-4, segments=32)


def resolutions(quick: bool) -> list[Resolution]:
    if quick:
        return [
            DEFAULT,
            DEFAULT_NUMPY,
            Resolution("characteristics", 1e-3, segments=32),
            Resolution("upwind", 1e-4, dxi=0.04),
            PAPER,
        ]
    return [
        DEFAULT,
        DEFAULT_NUMPY,
        Resolution("characteristics", 1e-3, segments=32),
        Resolution("characteristics", 5e-4, segments=32),
        REFERENCE_COARSE,
        Resolution("upwind", 1e-4, dxi=0.04),
        Resolution("upwind", 5e-5, dxi=0.02),
        PAPER,
    ]


def reference_pair(quick: bool) -> tuple[Resolution, Resolution]:
    """(reference, the next coarser refinement for its error estimate)."""
    if quick:
        return Resolution("characteristics", 2.5e-4, segments=32), Resolution("characteristics", 5e-4, segments=32)
    return REFERENCE, REFERENCE_COARSE


def paper_base(ctx: Context):
    from ..scenario import load

    sc = load(ctx.paper_scenario)
    if ctx.quick:
        sc = sc.edit("run.duration", QUICK_DURATION)
    return sc


def run_resolution(base, res: Resolution):
    from ..scenario import simulate_scenario

    sc = _edits(base, res.edits())
    return lambda: simulate_scenario(sc)


def _edits(sc, changes: dict):
    edits = getattr(sc, "edits", None)
    if edits is not None:
        return edits(changes)
    for k, v in changes.items():
        sc = sc.edit(k, v)
    return sc


def series_of(traj) -> dict[str, np.ndarray]:
    return dict(
        t=np.asarray(traj.t),
        v_y=traj.X[:, 0],
        r=traj.X[:, 1],
        theta_hat_1=traj.theta_hat[:, 0],
        theta_hat_2=traj.theta_hat[:, 1],
    )


def errors(s: dict[str, np.ndarray], ref: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    if s["t"].shape != ref["t"].shape or np.max(np.abs(s["t"] - ref["t"])) > 1e-9:
        raise ValueError("a run and the reference are not on the same output grid")
    out = {}
    for v in VARIABLES:
        e = s[v] - ref[v]
        out[v] = dict(max=float(np.max(np.abs(e))), rms=float(np.sqrt(np.mean(e**2))))
    return out


def _core_hash() -> str:
    h = hashlib.sha256()
    package = Path(__file__).resolve().parent.parent
    for layer in _CORE_LAYERS:
        for p in sorted((package / layer).glob("*.py")):
            h.update(p.read_bytes())
    return h.hexdigest()


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rollobs"


def reference(ctx: Context, base) -> tuple[dict[str, np.ndarray], dict]:
    """The converged reference of the run: the default scheme refined (``reference_pair``),
    cached under ``ctx.cache_dir`` by a hash of the scenario text, the refinement, the
    package version and the core's sources (an optimised core recomputes it)."""
    ref_res, _ = reference_pair(ctx.quick)
    sc = _edits(base, ref_res.edits())
    key = hashlib.sha256("\n".join([sc.dumps(), ref_res.describe(), __version__, _core_hash()]).encode()).hexdigest()[
        :16
    ]
    path = ctx.cache_dir / f"reference-{key}.npz"
    info = dict(
        how=f"default scheme refined to {ref_res.describe()} (output every {sc.output_every} steps, on the 1 kHz grid)",
        cache=str(path),
    )
    if path.exists() and not ctx.refresh_reference:
        with np.load(path) as f:
            data = {k: f[k] for k in f.files if k != "wall"}
            info.update(cached=True, wall=float(f["wall"]))
        ctx.log(f"  reference from cache {path}")
        return data, info
    ctx.log(f"  computing the reference ({ref_res.describe()}) ...")
    (traj,), tm = ctx.timed(lambda: (run_resolution(base, ref_res)(),), repeats=1)
    data = series_of(traj)
    try:
        ctx.cache_dir.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, wall=tm.median, **data)
        os.replace(tmp, path)
    except OSError as e:
        ctx.log(f"  (reference not cached: {e})")
    info.update(cached=False, wall=tm.median)
    return data, info


@section("accuracy", order=10)
def accuracy(ctx: Context) -> list[Table]:
    base = paper_base(ctx)
    ctx.log("accuracy against cost on the paper run")
    ref, info = reference(ctx, base)
    ref_res, coarse_res = reference_pair(ctx.quick)
    measured: dict[Resolution, tuple[dict, Timing]] = {}
    for res in resolutions(ctx.quick) + ([coarse_res] if coarse_res not in resolutions(ctx.quick) else []):
        traj, tm = ctx.timed(run_resolution(base, res), label=res.describe())
        measured[res] = (series_of(traj), tm)
    # the reference's own error: Richardson, from the next coarser refinement, with the
    # order observed over three refinements (capped at the scheme's 2; at least 1)
    coarse = measured[coarse_res][0]
    coarser_res = Resolution("characteristics", coarse_res.dt * 2, segments=32)
    d1 = {v: float(np.max(np.abs(coarse[v] - ref[v]))) for v in VARIABLES}
    order = {}
    if coarser_res in measured:
        for v in VARIABLES:
            d2 = float(np.max(np.abs(measured[coarser_res][0][v] - coarse[v])))
            order[v] = float(np.log2(d2 / d1[v])) if d1[v] > 0 and d2 > 0 else 2.0
    p = {v: min(2.0, max(1.0, order.get(v, 2.0))) for v in VARIABLES}
    ref_err = {v: d1[v] / (2 ** p[v] - 1) for v in VARIABLES}

    duration = float(base.run.duration)
    cols = (
        ["scheme", "engine", "resolution", "steps"]
        + [f"max {v}" for v in VARIABLES]
        + [f"RMS {v}" for v in VARIABLES]
        + ["wall [s]", "CPU [s]", "n", "spread [s]", "real-time factor"]
    )
    rows = []
    errs: dict[Resolution, dict] = {}
    for res in resolutions(ctx.quick):
        s, tm = measured[res]
        e = errs[res] = errors(s, ref)
        name = "default (characteristics)" if res.scheme == "characteristics" else "paper (upwind)"
        note = (
            " ← default"
            if res in (DEFAULT, DEFAULT_NUMPY)
            else " ← paper's setting, stands for Δt = 1e-6"
            if res == PAPER
            else ""
        )
        reso = (
            f"Δt={res.dt:g}, m={res.segments}"
            if res.scheme == "characteristics"
            else f"Δξ={res.dxi:g}, Δt={res.dt:g}, CFL={max(_lambda(base)) * res.dt / res.dxi:.2g}"
        ) + note
        row = {"scheme": name, "engine": res.engine_name, "resolution": reso, "steps": round(duration / res.dt)}
        row.update({f"max {v}": e[v]["max"] for v in VARIABLES})
        row.update({f"RMS {v}": e[v]["rms"] for v in VARIABLES})
        row.update(
            {
                "wall [s]": tm.median,
                "CPU [s]": tm.cpu_median,
                "n": tm.n,
                "spread [s]": tm.spread(),
                "real-time factor": duration / tm.median,
                "timing": tm.to_json(),
                "role": res.label,
            }
        )
        rows.append(row)
    # the paper's Δt = 1e-6: the upwind error is affine in Δt at fixed Δξ (its numerical
    # diffusion λΔξ(1 − CFL)/2 and Euler's error), so two Δt give it sample by sample
    partner = Resolution("upwind", 5e-5, dxi=0.02)
    if partner in measured:
        s1, s2 = measured[PAPER][0], measured[partner][0]
        w = (1e-6 - PAPER.dt) / (partner.dt - PAPER.dt)
        extra = {v: (s1[v] - ref[v]) + w * ((s2[v] - ref[v]) - (s1[v] - ref[v])) for v in VARIABLES}
        row = {
            "scheme": "paper (upwind)",
            "engine": "—",
            "resolution": "Δξ=0.02, Δt=1e-6 (extrapolated from Δt = 1e-5 and 5e-5, linear in Δt; not run: ~10 min)",
            "steps": round(duration / 1e-6),
        }
        row.update({f"max {v}": float(np.max(np.abs(extra[v]))) for v in VARIABLES})
        row.update({f"RMS {v}": float(np.sqrt(np.mean(extra[v] ** 2))) for v in VARIABLES})
        row.update(
            {
                "wall [s]": None,
                "CPU [s]": None,
                "n": 0,
                "spread [s]": "—",
                "real-time factor": None,
                "role": "paper's Δt = 1e-6, extrapolated",
            }
        )
        rows.append(row)
        paper_1e6 = row
    else:
        paper_1e6 = None

    ratio_cols = ["ratio"] + VARIABLES_COLS
    e_def, e_pap = errs[DEFAULT], errs[PAPER]
    t_def, t_pap = measured[DEFAULT][1].median, measured[PAPER][1].median
    c_def, c_pap = measured[DEFAULT][1].cpu_median, measured[PAPER][1].cpu_median
    ratios = [
        {
            "ratio": "max error, paper's setting / default",
            **{c: e_pap[v]["max"] / e_def[v]["max"] for c, v in zip(VARIABLES_COLS, VARIABLES)},
        },
        {
            "ratio": "RMS error, paper's setting / default",
            **{c: e_pap[v]["rms"] / e_def[v]["rms"] for c, v in zip(VARIABLES_COLS, VARIABLES)},
        },
        {"ratio": "wall time, paper's setting / default", **{c: t_pap / t_def for c in VARIABLES_COLS}},
        {"ratio": "CPU time, paper's setting / default", **{c: c_pap / c_def for c in VARIABLES_COLS}},
    ]
    notes = [
        f"Errors over the {duration:g} s run on the {base.run.output_rate:g} Hz output grid against a converged "
        f"reference: {info['how']}; {'read from the cache' if info['cached'] else 'computed now'} ({info['cache']}, "
        f"{info['wall']:.3g} s to compute).",
        "Reference's own estimated max error (Richardson: max |ref − next coarser| / (2^p − 1), p the order observed "
        "over three refinements, capped to [1, 2]): "
        + ", ".join(f"{v} {ref_err[v]:.1e} (p={p[v]:.2g})" for v in VARIABLES)
        + ".",
        "The paper's setting is upwind with Δξ = 0.02 and Δt = 1e-5 s standing for the paper's Δt = 1e-6 s "
        "(10^7 steps, ~10 min per run here); its errors are within a few percent of those at 1e-6 (see the "
        "extrapolated row"
        + (
            ": max error ratio 1e-5/1e-6 "
            + ", ".join(
                f"{v} {rows[[r['role'] for r in rows].index(PAPER.label)][f'max {v}'] / paper_1e6[f'max {v}']:.3f}"
                for v in VARIABLES
            )
            if paper_1e6
            else ""
        )
        + ").",
        "Wall time: `simulate_scenario` (problem set-up, stepping, 1 kHz Trajectory) in this process; median of n "
        "runs, spread min–max of wall. n is 3 for rows under 20 s, 2 under 60 s, else 1. CPU = process CPU time (less "
        "disturbed by other work on the shared cores than wall). Real-time factor = simulated s / wall s.",
    ]
    tn, tc = measured[DEFAULT_NUMPY][1], measured[DEFAULT][1]
    sn, sc_ = measured[DEFAULT_NUMPY][0], measured[DEFAULT][0]
    parity = max(float(np.max(np.abs(sn[v] - sc_[v])) / np.max(np.abs(sn[v]))) for v in VARIABLES)
    engines = [
        {
            "numerics": DEFAULT.describe(),
            "NumPy wall [s]": tn.median,
            "numba wall [s]": tc.median,
            "numba over NumPy (wall)": tn.median / tc.median,
            "numba over NumPy (CPU)": tn.cpu_median / tc.cpu_median,
            "wall per 10 s simulated, numba [s]": tc.median * 10.0 / duration,
            "max |numba − NumPy| / max |NumPy|": parity,
        }
    ]
    return [
        Table(key="accuracy", title="1. Accuracy against cost on the paper run", columns=cols, rows=rows, notes=notes),
        Table(
            key="engines",
            title="1d. The engines side by side (paper run, default numerics, this process)",
            columns=list(engines[0]),
            rows=engines,
            notes=[
                "The same runs as the two default rows of table 1 (medians of n, same process, alternating "
                "sizes). Parity: over v_y, r, θ̂1, θ̂2 on the 1 kHz grid; tests/test_compiled.py checks "
                "every series of every bundled scenario to 1e-10."
            ],
        ),
        Table(
            key="accuracy_ratios",
            title="1b. The ratios that matter (paper's setting over default)",
            columns=ratio_cols,
            rows=ratios,
            notes=[
                f"default wall {t_def:.3g} s (n={measured[DEFAULT][1].n}), paper's setting wall "
                f"{t_pap:.3g} s (n={measured[PAPER][1].n})"
            ],
        ),
        Table(
            key="reference",
            title="1c. Reference",
            columns=["variable", "estimated max error", "observed order"],
            rows=[
                {"variable": v, "estimated max error": ref_err[v], "observed order": order.get(v)} for v in VARIABLES
            ],
            notes=[info["how"]],
        ),
    ]


def _lambda(base) -> tuple[float, ...]:
    return tuple(float(x) for x in np.ravel(base.problem().system.Lambda))
