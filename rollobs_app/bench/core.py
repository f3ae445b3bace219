"""``rollobs bench``: accuracy against cost on the paper run, and batched runs.

Prints Markdown tables (ready for the README) and, with ``--json FILE``, the same
figures machine-readable. Timings are medians of several runs; each row states the
count and the spread (min–max). Performance is shown here, never in timed unit tests.

Sections (the registry, ``section``) run in their ``order``:

* 10 ``accuracy`` — the default scheme and the paper's upwind scheme at several
  resolutions: max and RMS error of v_y, r, θ̂1, θ̂2 over the run on the 1 kHz
  output grid against a converged reference, wall time, real-time factor; the row
  standing for the paper's setting; the closing ratios.
* 20 ``batch`` — ``simulate_batch`` at B = 1, 8, 64, 256: wall time, cost per run.
* 30 ``recording`` — HOOK for the recording issue (``.rrd`` overhead and size).
* 40 ``dashboard`` — HOOK for the dashboard issue (real-time factor with browsers,
  slider latency).
* 90 ``targets`` — the issue's targets, met or missed, from the figures above.

Adding a section (the recording and dashboard engineers): in your own module write

    from .bench import Table, section

    @section("recording", order=30)
    def recording_rows(ctx) -> Table:
        wall = ctx.timed(lambda: ..., label="...")   # medians, count, spread
        return Table(key="recording", title="3. Recording", columns=[...], rows=[{...}], notes=[...])

and list the module in ``PLUGINS`` below (it is imported only by the bench; a module
that fails to import is reported as a note, not a crash). ``ctx.quick`` asks for a
cheap smoke version; ``ctx.results`` holds the tables of earlier sections (e.g. the
default row's wall time for an overhead ratio) and ``ctx.paper_scenario`` the paper
scenario's path. A section returning several Tables may return a list.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import importlib
import importlib.util
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__

# modules that may register extra sections (imported if present)
PLUGINS = ("rollobs_app.recording", "rollobs_app.dashboard", "rollobs_app.bench_recording",
           "rollobs_app.bench_dashboard")
VARIABLES = ("v_y", "r", "theta_hat_1", "theta_hat_2")
QUICK_DURATION = 0.2  # [s] of the paper run in --quick
_CORE_LAYERS = ("core", "vehicle", "scenario")  # the code the accuracy reference depends on


# --- the registry ----------------------------------------------------------------------------
@dataclasses.dataclass(slots=True, kw_only=True)
class Table:
    key: str
    title: str
    columns: list[str]
    rows: list[dict[str, Any]]
    notes: list[str] = dataclasses.field(default_factory=list)

    def to_json(self) -> dict:
        return dict(key=self.key, title=self.title, columns=self.columns, rows=self.rows, notes=self.notes)


@dataclasses.dataclass(slots=True)
class _Section:
    name: str
    order: int
    func: Callable[["Context"], "Table | list[Table]"]


_SECTIONS: dict[str, _Section] = {}


def section(name: str, order: int = 50):
    """Register ``func(ctx) -> Table | list[Table]`` as the bench section ``name``."""

    def deco(func):
        _SECTIONS[name] = _Section(name, order, func)
        return func

    return deco


def load_plugins() -> list[str]:
    notes = []
    for mod in PLUGINS:
        try:
            if importlib.util.find_spec(mod) is None:
                continue
            importlib.import_module(mod)
        except Exception as e:  # a broken plugin must not take the bench down
            notes.append(f"{mod}: not loaded ({type(e).__name__}: {e})")
    return notes


# --- timing ----------------------------------------------------------------------------------
@dataclasses.dataclass(slots=True)
class Timing:
    runs: list[float]  # wall [s]
    cpu: list[float] = dataclasses.field(default_factory=list)  # CPU time of this process (+ children) [s]

    @property
    def median(self) -> float:
        return statistics.median(self.runs)

    @property
    def cpu_median(self) -> float | None:
        return statistics.median(self.cpu) if self.cpu else None

    @property
    def n(self) -> int:
        return len(self.runs)

    def spread(self, fmt: str = "{:.3g}") -> str:
        return f"{fmt.format(min(self.runs))}–{fmt.format(max(self.runs))}" if self.n > 1 else "—"

    def to_json(self) -> dict:
        return dict(median=self.median, min=min(self.runs), max=max(self.runs), n=self.n, runs=self.runs,
                    cpu_median=self.cpu_median, cpu=self.cpu)


def repeats_for(first: float, quick: bool) -> int:
    """How many runs a row gets, from its first run's wall time: 3 if under 20 s,
    2 if under 60 s, else 1 (--quick: at most 2, under 2 s)."""
    if quick:
        return 2 if first < 2.0 else 1
    return 3 if first < 20.0 else 2 if first < 60.0 else 1


@dataclasses.dataclass(slots=True, kw_only=True)
class Context:
    quick: bool
    cache_dir: Path
    paper_scenario: Path
    log: Callable[[str], None]
    refresh_reference: bool = False
    results: dict[str, list[Table]] = dataclasses.field(default_factory=dict)

    def timed(self, fn: Callable[[], Any], label: str = "", repeats: int | None = None) -> tuple[Any, Timing]:
        """Run ``fn`` several times (``repeats_for`` its first wall time unless given);
        the first result and the Timing."""
        runs, cpu = [], []

        def once():
            c0, t0 = _cpu(), time.perf_counter()
            out = fn()
            runs.append(time.perf_counter() - t0)
            cpu.append(_cpu() - c0)
            return out

        result = once()
        n = repeats if repeats is not None else repeats_for(runs[0], self.quick)
        for _ in range(n - 1):
            once()
        tm = Timing(runs, cpu)
        if label:
            self.log(f"  {label}: {tm.median:.3g} s wall, {tm.cpu_median:.3g} s CPU (median of {tm.n})")
        return result, tm


def _cpu() -> float:
    """CPU seconds of this process and its finished children: less disturbed than wall
    time when other work shares the cores."""
    import resource

    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


# --- the paper run at several resolutions -----------------------------------------------------
@dataclasses.dataclass(frozen=True, slots=True)
class Resolution:
    scheme: str  # "characteristics" | "upwind"
    dt: float
    dxi: float | None = None  # upwind
    segments: int | None = None  # characteristics
    label: str = dataclasses.field(default="", compare=False)

    def edits(self) -> dict[str, Any]:
        e: dict[str, Any] = {"numerics.scheme": self.scheme, "numerics.dt": self.dt}
        if self.dxi is not None:
            e["numerics.dxi"] = self.dxi
        if self.segments is not None:
            e["numerics.segments_per_step"] = self.segments
        return e

    def describe(self) -> str:
        if self.scheme == "upwind":
            return f"upwind Δξ={self.dxi:g} Δt={self.dt:g}"
        return f"characteristics Δt={self.dt:g} m={self.segments}"


PAPER = Resolution("upwind", 1e-5, dxi=0.02, label="paper's setting (stands for Δt = 1e-6)")
DEFAULT = Resolution("characteristics", 1e-3, segments=32, label="default")
REFERENCE = Resolution("characteristics", 1.25e-4, segments=32, label="reference")
REFERENCE_COARSE = Resolution("characteristics", 2.5e-4, segments=32)


def resolutions(quick: bool) -> list[Resolution]:
    if quick:
        return [DEFAULT, Resolution("characteristics", 5e-4, segments=32),
                Resolution("upwind", 1e-4, dxi=0.04), PAPER]
    return [DEFAULT, Resolution("characteristics", 5e-4, segments=32), REFERENCE_COARSE,
            Resolution("upwind", 1e-4, dxi=0.04), Resolution("upwind", 5e-5, dxi=0.02),
            PAPER]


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
    return dict(t=np.asarray(traj.t), v_y=traj.X[:, 0], r=traj.X[:, 1],
                theta_hat_1=traj.theta_hat[:, 0], theta_hat_2=traj.theta_hat[:, 1])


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
    key = hashlib.sha256("\n".join([sc.dumps(), ref_res.describe(), __version__, _core_hash()]).encode()).hexdigest()[:16]
    path = ctx.cache_dir / f"reference-{key}.npz"
    info = dict(how=f"default scheme refined to {ref_res.describe()} (output every "
                    f"{sc.output_every} steps, on the 1 kHz grid)", cache=str(path))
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


def _fmt(x: float | None) -> str:
    if x is None:
        return "—"
    if isinstance(x, str):
        return x
    if x == 0:
        return "0"
    return f"{x:.2e}" if abs(x) < 1e-2 or abs(x) >= 1e4 else f"{x:.3g}"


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
    cols = ["scheme", "resolution", "steps"] + [f"max {v}" for v in VARIABLES] + [f"RMS {v}" for v in VARIABLES] + \
        ["wall [s]", "CPU [s]", "n", "spread [s]", "real-time factor"]
    rows = []
    errs: dict[Resolution, dict] = {}
    for res in resolutions(ctx.quick):
        s, tm = measured[res]
        e = errs[res] = errors(s, ref)
        name = "default (characteristics)" if res.scheme == "characteristics" else "paper (upwind)"
        note = " ← default" if res == DEFAULT else " ← paper's setting, stands for Δt = 1e-6" if res == PAPER else ""
        reso = (f"Δt={res.dt:g}, m={res.segments}" if res.scheme == "characteristics"
                else f"Δξ={res.dxi:g}, Δt={res.dt:g}, CFL={max(_lambda(base)) * res.dt / res.dxi:.2g}") + note
        row = {"scheme": name, "resolution": reso, "steps": round(duration / res.dt)}
        row.update({f"max {v}": e[v]["max"] for v in VARIABLES})
        row.update({f"RMS {v}": e[v]["rms"] for v in VARIABLES})
        row.update({"wall [s]": tm.median, "CPU [s]": tm.cpu_median, "n": tm.n, "spread [s]": tm.spread(), "real-time factor": duration / tm.median,
                    "timing": tm.to_json(), "role": res.label})
        rows.append(row)
    # the paper's Δt = 1e-6: the upwind error is affine in Δt at fixed Δξ (its numerical
    # diffusion λΔξ(1 − CFL)/2 and Euler's error), so two Δt give it sample by sample
    partner = Resolution("upwind", 5e-5, dxi=0.02)
    if partner in measured:
        s1, s2 = measured[PAPER][0], measured[partner][0]
        w = (1e-6 - PAPER.dt) / (partner.dt - PAPER.dt)
        extra = {v: (s1[v] - ref[v]) + w * ((s2[v] - ref[v]) - (s1[v] - ref[v])) for v in VARIABLES}
        row = {"scheme": "paper (upwind)", "resolution": "Δξ=0.02, Δt=1e-6 (extrapolated from Δt = 1e-5 and 5e-5, "
               "linear in Δt; not run: ~10 min)", "steps": round(duration / 1e-6)}
        row.update({f"max {v}": float(np.max(np.abs(extra[v]))) for v in VARIABLES})
        row.update({f"RMS {v}": float(np.sqrt(np.mean(extra[v] ** 2))) for v in VARIABLES})
        row.update({"wall [s]": None, "CPU [s]": None, "n": 0, "spread [s]": "—", "real-time factor": None,
                    "role": "paper's Δt = 1e-6, extrapolated"})
        rows.append(row)
        paper_1e6 = row
    else:
        paper_1e6 = None

    ratio_cols = ["ratio"] + VARIABLES_COLS
    e_def, e_pap = errs[DEFAULT], errs[PAPER]
    t_def, t_pap = measured[DEFAULT][1].median, measured[PAPER][1].median
    c_def, c_pap = measured[DEFAULT][1].cpu_median, measured[PAPER][1].cpu_median
    ratios = [
        {"ratio": "max error, paper's setting / default", **{c: e_pap[v]["max"] / e_def[v]["max"]
                                                            for c, v in zip(VARIABLES_COLS, VARIABLES)}},
        {"ratio": "RMS error, paper's setting / default", **{c: e_pap[v]["rms"] / e_def[v]["rms"]
                                                            for c, v in zip(VARIABLES_COLS, VARIABLES)}},
        {"ratio": "wall time, paper's setting / default", **{c: t_pap / t_def for c in VARIABLES_COLS}},
        {"ratio": "CPU time, paper's setting / default", **{c: c_pap / c_def for c in VARIABLES_COLS}},
    ]
    notes = [
        f"Errors over the {duration:g} s run on the {base.run.output_rate:g} Hz output grid against a converged "
        f"reference: {info['how']}; {'read from the cache' if info['cached'] else 'computed now'} ({info['cache']}, "
        f"{info['wall']:.3g} s to compute).",
        "Reference's own estimated max error (Richardson: max |ref − next coarser| / (2^p − 1), p the order observed "
        "over three refinements, capped to [1, 2]): " + ", ".join(
            f"{v} {ref_err[v]:.1e} (p={p[v]:.2g})" for v in VARIABLES) + ".",
        "The paper's setting is upwind with Δξ = 0.02 and Δt = 1e-5 s standing for the paper's Δt = 1e-6 s "
        "(10^7 steps, ~10 min per run here); its errors are within a few percent of those at 1e-6 (see the "
        "extrapolated row" + (": max error ratio 1e-5/1e-6 " + ", ".join(
            f"{v} {rows[[r['role'] for r in rows].index(PAPER.label)][f'max {v}'] / paper_1e6[f'max {v}']:.3f}"
            for v in VARIABLES) if paper_1e6 else "") + ").",
        "Wall time: `simulate_scenario` (problem set-up, stepping, 1 kHz Trajectory) in this process; median of n "
        "runs, spread min–max of wall. n is 3 for rows under 20 s, 2 under 60 s, else 1. CPU = process CPU time (less "
        "disturbed by other work on the shared cores than wall). Real-time factor = simulated s / wall s.",
    ]
    return [Table(key="accuracy", title="1. Accuracy against cost on the paper run", columns=cols, rows=rows,
                  notes=notes),
            Table(key="accuracy_ratios", title="1b. The ratios that matter (paper's setting over default)",
                  columns=ratio_cols, rows=ratios,
                  notes=[f"default wall {t_def:.3g} s (n={measured[DEFAULT][1].n}), paper's setting wall "
                         f"{t_pap:.3g} s (n={measured[PAPER][1].n})"]),
            Table(key="reference", title="1c. Reference", columns=["variable", "estimated max error", "observed order"],
                  rows=[{"variable": v, "estimated max error": ref_err[v], "observed order": order.get(v)}
                        for v in VARIABLES], notes=[info["how"]])]


VARIABLES_COLS = ["v_y", "r", "θ̂1", "θ̂2"]


def _lambda(base) -> tuple[float, ...]:
    return tuple(float(x) for x in np.ravel(base.problem().system.Lambda))


# --- batched runs -----------------------------------------------------------------------------
def batch_sizes(quick: bool) -> list[int]:
    return [1, 8] if quick else [1, 8, 64, 256]


def batch_duration(quick: bool) -> float:
    return 0.2 if quick else 2.0  # the first 2 s: the initial transient and θ̂'s first convergence


@section("batch", order=20)
def batch(ctx: Context) -> Table:
    from ..scenario import simulate_batch
    from ..sweep import SWEEP_FIELDS

    base = paper_base(ctx).edit("run.duration", batch_duration(ctx.quick))
    ctx.log("batched runs")
    rows = []
    for B in batch_sizes(ctx.quick):
        gammas = np.geomspace(2000.0, 20000.0, B) if B > 1 else np.array([5000.0])
        variations = [{"observer.Gamma": [float(g), float(g)]} for g in gammas]
        _, tm = ctx.timed(lambda: simulate_batch(base, variations, fields=SWEEP_FIELDS), label=f"B = {B}")
        rows.append({"B": B, "wall [s]": tm.median, "CPU [s]": tm.cpu_median, "n": tm.n, "spread [s]": tm.spread(),
                     "per run [s]": tm.median / B, "timing": tm.to_json()})
    w1, c1 = rows[0]["wall [s]"], rows[0]["CPU [s]"]
    for r in rows:
        r["wall / wall(B=1)"] = r["wall [s]"] / w1
        r["CPU / CPU(B=1)"] = r["CPU [s]"] / c1
        r["speed-up per run"] = w1 / r["per run [s]"]
    return Table(key="batch", title="2. Batched runs (simulate_batch, one Simulation for the whole batch)",
                 columns=["B", "wall [s]", "CPU [s]", "n", "spread [s]", "per run [s]", "wall / wall(B=1)",
                          "CPU / CPU(B=1)", "speed-up per run"],
                 rows=rows, notes=[f"The paper run ({base.run.duration:g} s, default scheme) with Γ = γ·I, γ "
                                   "log-spaced 2e3 … 2e4 over the batch (B = 1: the paper's Γ); outputs X, X̂, θ, θ̂, "
                                   "norm_err at 1 kHz, as `rollobs sweep` keeps them. The same code runs B = 1."])


# --- hooks for the recording and dashboard issues -----------------------------------------------
PLACEHOLDERS = {
    "recording": "3. Recording — not measured yet: the recording issue adds `.rrd` overhead on the paper run "
                 "and the `.rrd` size here (register a section 'recording', order 30; see this module's docstring).",
    "dashboard": "4. Dashboard — not measured yet: the dashboard issue adds the real-time factor with 1 and 3 "
                 "headless browsers (recording on) and the slider-to-plot latency here (section 'dashboard', "
                 "order 40).",
}


# --- the targets --------------------------------------------------------------------------------
def cli_run_wall(ctx: Context) -> Timing:
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "rollobs_app", "run", str(ctx.paper_scenario), "--export",
               str(Path(d) / "out.csv"), "--quiet"]
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parent.parent)
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")

        def go():
            subprocess.run(cmd, check=True, capture_output=True, env=env)

        _, tm = ctx.timed(go, label="rollobs run paper_mu_split --export out.csv", repeats=3)
    return tm


@section("targets", order=90)
def targets(ctx: Context) -> Table:
    rows = []
    acc = {t.key: t for t in ctx.results.get("accuracy", [])}
    if "accuracy_ratios" in acc:
        r = acc["accuracy_ratios"].rows[0]
        worst = min(r[c] for c in VARIABLES_COLS)
        rows.append({"figure": "default ≥ 10× more accurate than the paper's setting (max error, per variable)",
                     "target": "≥ 10", "measured": f"min over v_y, r, θ̂1, θ̂2: {worst:.3g}",
                     "met": "yes" if worst >= 10 else "NO"})
    if not ctx.quick:
        tm = cli_run_wall(ctx)
        rows.append({"figure": "`rollobs run scenarios/paper_mu_split.toml --export out.csv` wall (whole command)",
                     "target": "≤ 2.5 s", "measured": f"{tm.median:.3g} s wall (n={tm.n}, {tm.spread()} s), "
                                                      f"{tm.cpu_median:.3g} s CPU",
                     "met": "yes" if tm.median <= 2.5 else f"NO ({tm.median / 2.5:.2g}× the target)",
                     "timing": tm.to_json()})
    bt = ctx.results.get("batch", [])
    if bt:
        b = {r["B"]: r for r in bt[0].rows}
        if 64 in b:
            x, xc = b[64]["wall / wall(B=1)"], b[64]["CPU / CPU(B=1)"]
            rows.append({"figure": "batch of 64, wall over the same code at B = 1", "target": "≤ 4",
                         "measured": f"{x:.3g} (CPU: {xc:.3g})", "met": "yes" if x <= 4 else f"NO ({x / 4:.2g}× the target)"})
    return Table(key="targets", title="Targets (issue 5)", columns=["figure", "target", "measured", "met"], rows=rows,
                 notes=["--quick skips the command-line timing" if ctx.quick else
                        "The command runs in a fresh interpreter (imports, scenario, run, CSV, summary), median of 3."])


# --- running and printing -----------------------------------------------------------------------
def machine() -> dict:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    return dict(date=_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), cpu=cpu,
                cores=os.cpu_count(), python=platform.python_version(), numpy=np.__version__,
                platform=platform.platform(), loadavg_at_start=load, rollobs=__version__)


def render(tables: list[Table]) -> str:
    out = []
    for t in tables:
        out.append(f"### {t.title}\n")
        out.append("| " + " | ".join(t.columns) + " |")
        out.append("|" + "|".join("---" for _ in t.columns) + "|")
        for r in t.rows:
            out.append("| " + " | ".join(_fmt(r.get(c)) if not isinstance(r.get(c), int) or isinstance(r.get(c), bool)
                                         else str(r.get(c)) for c in t.columns) + " |")
        for n in t.notes:
            out.append(f"\n- {n}")
        out.append("")
    return "\n".join(out)


def run_bench(*, quick: bool = False, cache_dir: Path | None = None, refresh_reference: bool = False,
              only: list[str] | None = None, log: Callable[[str], None] | None = None) -> dict:
    """Run every registered section (or ``only`` those); a dict with the machine,
    the tables and the total wall time, as ``--json`` writes it."""
    from ..scenario import SCENARIO_DIR

    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    notes = load_plugins()
    ctx = Context(quick=quick, cache_dir=Path(cache_dir) if cache_dir else default_cache_dir(),
                  paper_scenario=SCENARIO_DIR / "paper_mu_split.toml", log=log, refresh_reference=refresh_reference)
    t0 = time.perf_counter()
    info = machine()
    tables: list[Table] = []
    for sec in sorted(_SECTIONS.values(), key=lambda s: s.order):
        if only and sec.name not in only:
            continue
        out = sec.func(ctx)
        out = out if isinstance(out, list) else [out]
        ctx.results[sec.name] = out
        tables += out
    for name, text in PLACEHOLDERS.items():
        if name not in _SECTIONS and (not only or name in only):
            notes.append(text)
    return dict(machine=info, quick=quick, tables=tables, notes=notes, total_wall=time.perf_counter() - t0)


def report(result: dict) -> str:
    m = result["machine"]
    head = (f"## rollobs bench — {m['date']}, {m['cpu']} ({m['cores']} cores, shared), Python {m['python']}, "
            f"NumPy {m['numpy']}, rollobs {m['rollobs']}" + (" — --quick (smoke run, not the figures)"
                                                            if result["quick"] else "") + "\n")
    body = render(result["tables"])
    tail = "".join(f"- {n}\n" for n in result["notes"])
    load = m.get("loadavg_at_start")
    return head + "\n" + body + "\n" + tail + (f"\nTotal bench wall time {result['total_wall']:.0f} s"
                                               + (f"; load average at start {load[0]:.2f}" if load else "") + ".\n")


def to_json(result: dict) -> dict:
    return dict(result, tables=[t.to_json() for t in result["tables"]])


# --- the command --------------------------------------------------------------------------------
def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(type(x).__name__)
