"""Lecture mode (``rollobs serve --lecture``): the Help's "Try this" experiments as
one-click steps, and the page's CSS for a projector.

Each step is a script: a bundled scenario with its changes from t = 0 (``Step.setup``),
timed edits (``Step.events``) and the time its run stops (``Step.until``). Taking a
step starts that run afresh (``LiveRun.play``), whatever ran before, so the steps
may be taken in any order, or again, with the same result; "Γ ×10" is ten times the
scenario's Γ. The step's two sentences say what the run shows, in words; its figures
come from the run itself (``Step.figures``, through ``core.metrics`` as ``rollobs
run`` counts them) and show under the sentences once the run stops or is paused
(``Step.showed``). ``tests/test_lecture.py`` runs every step and checks each claim
against those figures and against ``rollobs run``'s own run of the same script.

The steps act on the dashboard only through its public commands (``Lecture(gui,
dash)``: ``dash.live``, ``dash.jump_now``, ``dash.unpin``, ``dash.set_window``,
``dash.plots.show_only``)."""

from __future__ import annotations

import dataclasses
import html
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

import numpy as np

from ..core.metrics import CONVERGENCE_TOL, convergence_times
from ..core.problem import Event
from ..errors import ScenarioError
from ..scenario import Scenario, load, resolve
from .guard import uuid_of
from .layout import layout
from .readouts import fmt


def lecture_model(model) -> None:
    """A ``ScenarioError`` line unless the lecture has steps for ``model`` (``LECTURES``)."""
    if model.name not in LECTURES:
        raise ScenarioError(
            f"model.name: the lecture's steps are the paper's experiments on the {' and '.join(LECTURES)} "
            f"models, not {model.name!r}; serve it without --lecture"
        )


TOL = f"{100 * CONVERGENCE_TOL:g} %"
KILL_AT = 3.0  # [s] step 3: the steering goes straight here, θ̂ having converged
WAIT_AT = 3.0  # [s] step 2: the run waits here for "Friction jump now"
AFTER_JUMP = 5.0  # [s] step 2: the run stops this long after the jump
STRAIGHT = {"kind": "sines", "amplitude": [], "omega": [], "phase": [], "offset": 0.0}


@dataclasses.dataclass(frozen=True)
class Run:
    """What a step's figures are computed from: its run since t = 0, sample by sample
    (the live ring's rows, or a ``Trajectory``), with its observer variants."""

    t: np.ndarray  # (m,)
    theta: np.ndarray  # (m, 2)
    theta_hat: np.ndarray  # (m, 2)
    norm_err: np.ndarray  # (m,)
    pe: np.ndarray  # (m,)
    variants: dict[str, tuple[np.ndarray, np.ndarray]]  # name → θ̂ (m, 2), ‖(X̃, z̃)‖ (m,)
    scenario: Scenario  # its t = 0 scenario

    @classmethod
    def of_rows(cls, rows: np.ndarray, variant_rows: np.ndarray, scenario: Scenario) -> Run:
        """From the live run's ring (``LiveRun.ring_rows``: its ``Layout.columns``, and
        each variant's θ̂ and ‖(X̃, z̃)‖)."""
        lay = layout(scenario.model.model)
        names, k = [v.name for v in scenario.observer.variant], lay.nz + 1
        variants = {
            n: (variant_rows[:, k * i : k * i + k - 1], variant_rows[:, k * i + k - 1]) for i, n in enumerate(names)
        }
        return cls(
            rows[:, 0],
            rows[:, lay.idx("theta")],
            rows[:, lay.idx("theta_hat")],
            rows[:, lay.col["norm_err"]],
            rows[:, lay.col["pe_level"]],
            variants,
            scenario,
        )

    @classmethod
    def of_trajectory(cls, traj) -> Run:
        """From a ``Trajectory`` of ``simulate_scenario`` (``rollobs run``'s)."""
        return cls(
            traj.t,
            traj.theta,
            traj.theta_hat,
            traj.norm_err,
            traj.pe_level,
            {n: (tr.theta_hat, tr.norm_err) for n, tr in traj.variants.items()},
            traj.scenario,
        )

    def phases(self, theta_hat: np.ndarray | None = None) -> list[dict]:
        """``core.metrics.convergence_times`` of θ̂ (the main observer's, or ``theta_hat``)."""
        th = self.theta_hat if theta_hat is None else theta_hat
        return convergence_times(SimpleNamespace(t=self.t, theta=self.theta, theta_hat=th))


def _after(phase: dict) -> float | None:
    """How long after its start (the change of θ) a phase's θ̂ converged, as every
    readout counts it (None: not by the run's end)."""
    return phase["after"]


def _from(t: float | None) -> str:
    """ "from t = 1.84 s on", or "not yet" (not converged by the run's end)."""
    return "not yet" if t is None else f"from t = {t:.2f} s on"


def _within(t: float | None) -> str:
    """ "θ̂ is within 2 % of θ from t = 1.84 s on", or that it is not by the run's end."""
    return f"θ̂ is within {TOL} of θ {_from(t)}" if t is not None else f"θ̂ is not within {TOL} of θ by the run's end"


def _later(v: float | None) -> str:
    """ "1.48 s later", or "not yet"."""
    return "not yet" if v is None else f"{v:.2f} s later"


def _vec(v) -> str:
    return "[" + ", ".join(f"{x:.2f}" for x in v) + "]"


# --- the figures of each step, from its run, and the line that states them ---------------
def _jump_figures(run: Run) -> dict:
    ph = run.phases()
    return {
        "settled": ph[0]["t_converged"],
        "t_jump": ph[1]["t_start"] if len(ph) > 1 else None,
        "after_jump": _after(ph[1]) if len(ph) > 1 else None,
    }


def _jump_showed(f: dict) -> str:
    first = _within(f["settled"])
    if f["t_jump"] is None:
        return first + "; no jump yet."
    return f"{first}; after the jump at t = {f['t_jump']:.2f} s, within {TOL} again: {_later(f['after_jump'])}."


def _kill_figures(run: Run) -> dict:
    ph = run.phases()
    th, thh = run.theta[-1], run.theta_hat[-1]
    high = run.pe >= run.scenario.run.pe_threshold
    since = None if high[-1] else float(run.t[np.flatnonzero(high)[-1] + 1]) if high.any() else float(run.t[0])
    return {
        "settled": ph[0]["t_converged"],
        "t_jump": ph[1]["t_start"] if len(ph) > 1 else None,
        "after_jump": _after(ph[1]) if len(ph) > 1 else None,
        "theta": th.tolist(),
        "theta_hat": thh.tolist(),
        "error": (100 * (thh - th) / th).tolist(),  # [%] per axle, at the run's end
        "pe_low_since": since,  # PE level below the threshold from this time on
        "t": float(run.t[-1]),
    }


def _kill_showed(f: dict) -> str:
    text = f"{_within(f['settled'])}."
    if f["pe_low_since"] is not None:
        text += f" The PE level is below its threshold from t = {f['pe_low_since']:.2f} s on."
    if f["t_jump"] is not None:
        off = ", ".join(f"{e:+.0f} %" for e in f["error"])
        text += (
            f" After the jump at t = {f['t_jump']:.2f} s, θ = {_vec(f['theta'])} and θ̂ = "
            f"{_vec(f['theta_hat'])} at t = {f['t']:.2f} s: off by {off}"
            + (
                f", not back within {TOL}."
                if f["after_jump"] is None
                else f"; back within {TOL} {_later(f['after_jump'])}."
            )
        )
    return text


def _gamma_figures(run: Run) -> dict:
    (name, (thv, _)), *_ = run.variants.items()
    main, variant = run.phases(), run.phases(thv)
    return {
        "variant": name,
        "gamma": run.scenario.observer.Gamma[0],
        "gamma_variant": run.scenario.observer.of(run.scenario.observer.variant[0]).Gamma[0],
        "settled": (main[0]["t_converged"], variant[0]["t_converged"]),
        "t_jump": main[1]["t_start"] if len(main) > 1 else None,
        "after_jump": (_after(main[1]), _after(variant[1])) if len(main) > 1 else (None, None),
    }


def _gamma_showed(f: dict) -> str:
    (a0, b0), (a1, b1) = f["settled"], f["after_jump"]
    g, gv = fmt(f["gamma"]), fmt(f["gamma_variant"])
    text = f"θ̂ within {TOL} of θ: {_from(a0)} with Γ = {g}, {_from(b0)} with Γ = {gv}."
    if f["t_jump"] is not None:
        text += f" After the jump at t = {f['t_jump']:.2f} s: {_later(a1)} with Γ = {g}, {_later(b1)} with Γ = {gv}."
    return text


def _mismatch_figures(run: Run) -> dict:
    (name, (thv, nev)), *_ = run.variants.items()
    return {
        "variant": name,
        "theta_gap": float(np.max(np.abs(run.theta_hat - thv))),  # the most the two θ̂ differ
        "norm_err": (float(run.norm_err[-1]), float(nev[-1])),  # at the run's end: main, variant
        "ratio": run.scenario.observer.vx_hat_ratio,
        "t": float(run.t[-1]),
    }


def _mismatch_showed(f: dict) -> str:
    a, b = f["norm_err"]
    gap = "not at all" if f["theta_gap"] == 0 else f"by at most {f['theta_gap']:.1e}"
    return (
        f"The two θ̂ differ {gap}. At t = {f['t']:.2f} s, ‖(X̃, z̃)‖ = {a:.1e} with "
        f"v̂x = {f['ratio']:g} vx, {b:.1e} with the true speed."
    )


def _noise_figures(run: Run) -> dict:
    last = run.t >= run.t[-1] - 1.0  # the run's last second
    th, thh = run.theta[last], run.theta_hat[last]
    return {
        "bias": (100 * (thh - th).mean(0) / th.mean(0)).tolist(),  # [%] mean over the last second
        "spread": (100 * (thh - th).std(0) / th.mean(0)).tolist(),  # [%] its standard deviation
        "norm_err": float(100 * run.norm_err[-1] / run.norm_err[0]),  # [%] of its initial value
        "t": float(run.t[-1]),
    }


def _noise_showed(f: dict) -> str:
    (b1, b2), (s1, s2) = f["bias"], f["spread"]
    return (
        f"Over its last second θ̂ is off by {b1:+.0f} % (front) and {b2:+.0f} % (rear) on "
        f"average, ± {s1:.0f} %, {s2:.0f} %; ‖(X̃, z̃)‖ at t = {f['t']:.2f} s is "
        f"{f['norm_err']:.1f} % of its initial value."
    )


def _model_figures(run: Run) -> dict:
    last = run.t >= run.t[-1] - 1.0  # the run's last second
    th = run.theta[last].mean(0)

    def bias(theta_hat: np.ndarray) -> list[float]:  # [%] off θ, mean over the last second
        return (100 * (theta_hat[last].mean(0) - th) / th).tolist()

    return {
        "exact": bias(run.theta_hat),
        **{name: bias(thv) for name, (thv, _) in run.variants.items()},
        "t": float(run.t[-1]),
    }


def _model_showed(f: dict) -> str:
    biases = {name: v for name, v in f.items() if name != "t"}  # the exact model first, then each variant
    parts = [f"{name} {a:+.1f} %, {b:+.1f} %" for name, (a, b) in biases.items()]
    return f"θ̂ off θ over the last second (front, rear): {'; '.join(parts)}."


# --- the steps -------------------------------------------------------------------------
def _held(sc: Scenario) -> dict:
    """θ held at its first level (no scheduled jump)."""
    return {f"friction.theta_{i}": [[0.0, s[0][1]]] for i, s in enumerate(sc.friction.schedules, start=1)}


def _gamma_x10(sc: Scenario) -> dict:
    g = sc.observer.Gamma
    return {"observer.variant": [{"name": "Γ ×10", "Gamma": [10 * g[0], 10 * g[1]]}]}


def _facts(sc: Scenario) -> dict:
    """The scenario's own values that a step's sentences name."""
    steps, ob = sc.friction.schedules, sc.observer
    return {
        "theta_a": _vec([s[0][1] for s in steps]),
        "theta_b": _vec([s[-1][1] for s in steps]),
        "t_jump": f"{steps[0][-1][0]:g}",
        "gamma": fmt(ob.Gamma[0]),
        "gamma10": fmt(10 * ob.Gamma[0]),
        "ratio": f"{ob.vx_hat_ratio:g}",
        "slower": f"{100 * (1 - ob.vx_hat_ratio):.0f}",
        "rate": f"{sc.sensors.sample_rate:g}",
        "pe": f"{sc.run.pe_threshold:g}",
        "kill": f"{KILL_AT:g}",
        "wait": f"{WAIT_AT:g}",
        "after": f"{AFTER_JUMP:g}",
    }


@dataclasses.dataclass(frozen=True)
class Step:
    title: str
    says: str  # two sentences; {names} are the scenario's values (``_facts``)
    file: str  # the bundled scenario it starts from
    figures: Callable[[Run], dict]  # its figures, from its run
    showed: Callable[[dict], str]  # the line that states them
    setup: Callable[[Scenario], dict] = lambda sc: {}  # changes from t = 0
    events: tuple[tuple[float, str, Any], ...] = ()  # timed edits (t, key, value)
    until: float | None = None  # the run stops here (None: the scenario's duration)
    plots: tuple[str, ...] = ("theta", "err", "pe")  # the charts it shows (``Plots.NAMES``)
    waits: bool = False  # it waits for "Friction jump now" at ``until``

    def scenario(self) -> Scenario:
        """Its t = 0 scenario: the bundled file with the step's changes."""
        sc = load(resolve(self.file))
        changes = self.setup(sc)
        return sc.edits(changes) if changes else sc

    def script(self) -> tuple[Scenario, list[Event], float]:
        """Its scenario, its timed edits and where its run stops."""
        sc = self.scenario()
        events = [Event(t, round(t / sc.numerics.dt), key, value) for t, key, value in self.events]
        return sc, events, sc.run.duration if self.until is None else self.until

    def text(self) -> str:
        return self.says.format(**_facts(self.scenario()))


STEPS = (
    Step(
        "1. The paper's jump",
        "The road's θ falls from {theta_a} to {theta_b} at t = {t_jump} s: the tyres grip better. "
        "From two sensors per axle, θ̂ finds the first values and then the new ones.",
        "paper_mu_split",
        _jump_figures,
        _jump_showed,
    ),
    Step(
        "2. Friction jump now",
        "The road keeps θ = {theta_a}; the run waits at t = {wait} s with θ̂ on it. Press "
        "*Friction jump now*: θ changes at that instant, θ̂ leaves the old values and settles on "
        "the new ones, and the run stops {after} s later.",
        "paper_mu_split",
        _jump_figures,
        _jump_showed,
        setup=_held,
        until=WAIT_AT,
        waits=True,
    ),
    Step(
        "3. Kill the excitation",
        "θ̂ finds θ under the paper's steering; at t = {kill} s the steering goes straight and the "
        "tyres stop working. At t = {t_jump} s the road changes, and θ̂ does not follow: the readout "
        "says it is frozen.",
        "paper_mu_split",
        _kill_figures,
        _kill_showed,
        events=((KILL_AT, "steering.front", STRAIGHT),),
        plots=("theta", "pe", "y"),
    ),
    Step(
        "4. Γ ×10 side by side",
        "Two observers on the same car and sensors: the scenario's Γ = {gamma}, and a variant with "
        "ten times it, Γ = {gamma10}, in its own colour. With Γ ×10, θ̂ converges sooner, after "
        "the start and after the jump at t = {t_jump} s.",
        "paper_mu_split",
        _gamma_figures,
        _gamma_showed,
        setup=_gamma_x10,
        plots=("theta", "err", "pe"),
    ),
    Step(
        "5. Speed mismatch",
        "The main observer believes the car is {slower} % slower than it is (v̂x = {ratio} vx); a "
        "variant has the true speed. Its state and bristle profiles are off, yet θ̂ is the same "
        "for both: the estimator uses the boundary values only.",
        "speed_mismatch",
        _mismatch_figures,
        _mismatch_showed,
        setup=lambda sc: {"observer.variant": [{"name": "true speed", "vx_hat_ratio": 1.0}]},
        plots=("theta", "err", "prof"),
    ),
    Step(
        "6. Noisy sensors",
        "A smart tyre measures once per revolution ({rate} Hz), with noise. The vehicle states "
        "stay accurate, while θ̂ comes out biased.",
        "noisy_sensors",
        _noise_figures,
        _noise_showed,
        plots=("theta", "state", "y"),
    ),
    Step(
        "7. A wrong model",
        "Three observers on one car: the exact model, one with the tyres' σ 20 % high, one with "
        "the mass 20 % high. σ enters Σ: that θ̂ comes out 1/1.2 of θ, 17 % low. The mass does "
        "not: that θ̂ is right, while its states are off.",
        "model_error_stiffness",
        _model_figures,
        _model_showed,
        setup=_held,
        plots=("theta", "err"),  # two: with the 3D view on, their legends of three observers take two lines
    ),
)

# the LuGre quarter car's (docs/model.md §5c): the same observer on a second system of the class
WHEEL_STEPS = (
    Step(
        "1. Dry road, then wet",
        "The wheel pulls the car away on a dry road, θ = {theta_a}; at t = {t_jump} s the road "
        "turns wet, θ = {theta_b}: less grip. From the patch's two boundary measurements, θ̂ finds "
        "the dry road, then the wet one.",
        "lugre_traction",
        _jump_figures,
        _jump_showed,
    ),
    Step(
        "2. Gentle braking",
        "The car coasts down, the wheel turning almost as fast as it rolls: the slip stays at a "
        "few cm/s, the PE level far below {pe}. θ is then not identifiable, and θ̂ stays far "
        "from θ = {theta_a}: the readout says it is frozen.",
        "lugre_gentle_braking",
        _kill_figures,
        _kill_showed,
        plots=("theta", "pe", "state"),
    ),
)
LECTURES = {"single_track": STEPS, "lugre": WHEEL_STEPS}  # a model's steps, by its name

# the page for a projector: larger text (Mantine sizes in rem), the control panel a
# little wider; the plots in one panel, the three a step shows one above the other
# (PLOT_HEIGHT px each fit a 1000 px tall screen). The panel is PLOT_WIDTH px wide on a
# 1600 px screen, or PLOT_WIDTH_3D beside the 3D view (``show_3d``). viser 1.1.1 keeps
# MIN_CANVAS px of the 3D canvas between docked panels whatever their widths (its
# client's MIN_CANVAS_PX; wider panels are scaled down to leave it): with the 3D view
# off, that strip shows the car from above
CSS = (
    "<style>html { font-size: 17px; } .mantine-Text-root, .mantine-InputWrapper-label { font-size: 1rem; } "
    # viser pulls a chart's legend 1em up over its canvas, onto the x axis label: not here
    ".uplot .u-legend { font-size: 15px !important; margin-top: 0 !important; } "
    ".u-title { font-size: 17px !important; }</style>"
)
SIDEBAR = 440  # [px] the control panel's width in lecture mode
MIN_CANVAS = 120  # [px]
PLOT_HEIGHT = 215
PLOT_WIDTH, PLOT_WIDTH_3D = 1600 - SIDEBAR - MIN_CANVAS, 640


@dataclasses.dataclass
class LectureState:
    """The step taken and its run's figures: one per lecture, which every page of it
    shows (a classroom's presenter and viewers alike)."""

    step: Step | None = None
    run_id: int | None = None  # the run of the step taken
    figures_of: tuple | None = None  # (run id, version) the figures are of
    figures: dict | None = None


START = "Each step sets a run up from t = 0 and runs it."


class Lecture:
    """The Lecture tab's content, built where the gui is placing elements: the steps and
    the run's buttons (``controls``: a presenter's), the step's sentences, its figures
    and the readouts (everyone's)."""

    def __init__(self, gui, dash, state: LectureState, controls: bool = True) -> None:
        self.dash, self.state = dash, state
        self._laid_out: Step | None = None  # the step whose charts the page shows
        self.buttons = []
        self.steps = LECTURES[dash.model.name]
        if controls:
            with gui.add_folder("Steps"):  # two columns of them (``css``)
                for step in self.steps:
                    b = gui.add_button(step.title)
                    b.on_click(lambda e, step=step: self.take(step))
                    self.buttons.append(b)
        self.says_md = gui.add_markdown(START)
        self.jump_btn = gui.add_button("Friction jump now", color="orange", visible=False) if controls else None
        if self.jump_btn is not None:
            self.jump_btn.on_click(lambda e: self.jump())
        self.showed_md = gui.add_markdown("")
        if controls:
            self.controls = gui.add_button_group("Lecture run", ("Run", "Pause", "Step", "Restart"))
            self.controls.on_click(lambda e: self.control(e.target.value))
        self.readout_md = gui.add_markdown("")  # the Run tab's readouts, here too
        self.show_3d = gui.add_checkbox(
            "Show the 3D view",
            False,
            hint="The car from above, bristles ×40: blue = z (truth), orange = ẑ (observer). "
            "Off: the plots take the width of the screen",
        )
        self.show_3d.on_update(lambda e: self.layout())

    @property
    def css(self) -> str:
        """The page's CSS for the tab: compact step buttons in two columns, so that a
        step's sentences and readouts fit beside them."""
        if not self.buttons:
            return ""
        ids = [f'[id="{uuid_of(b)}"]' for b in self.buttons]
        boxes = ", ".join(f"div:has(> {i})" for i in ids)  # viser's box around a button: 0.5em below
        grid = f"div:has(> div > {ids[0]})"  # the Steps folder's column of boxes: two columns
        return (
            f"<style>{', '.join(ids)} {{ height: 1.6rem; }} {boxes} {{ padding-bottom: 0.25em !important; }} "
            f"{grid} {{ display: grid !important; grid-template-columns: 1fr 1fr; column-gap: 0.4em; }}</style>"
        )

    def take(self, step: Step) -> None:
        """Start ``step``'s run afresh: its scenario from t = 0, its timed edits, its end;
        no pin, the plot window its whole run, its charts; the simulated plant (a
        recording played back or a measurement log open before is left)."""
        sc, events, until = step.script()
        self.dash.playback = None
        if self.dash.live.log is not None:
            self.dash.live.open_log(None)
        state = self.state  # until its run is on: no figures of another run under its sentences
        state.run_id, state.step, state.figures, state.figures_of = None, step, None, None
        self.dash.unpin()
        self.dash.set_window(until + (AFTER_JUMP if step.waits else 0.0))  # the whole run on the plot
        self.said(step)
        self.dash.live.play(sc, step.file, events, until)
        self.dash.live.run()
        state.run_id = self.dash.live.snapshot().run_id

    def said(self, step: Step | None) -> None:
        """This page shows ``step``: its charts, its sentences, its button standing out."""
        self._laid_out = step
        self.layout()
        if self.jump_btn is not None:
            self.jump_btn.visible = step is not None and step.waits
        for b, other in zip(self.buttons, self.steps):  # the step taken stands out
            b.color = "teal" if other is step else None
        self.says_md.content = START if step is None else f"**{html.escape(step.title)}**\n\n{step.text()}"
        self.showed_md.content = ""

    def jump(self) -> None:
        """Step 2: θ to its other level now; the run goes on for ``AFTER_JUMP`` s."""
        t = self.dash.live.snapshot().t
        self.dash.jump_now()
        self.dash.set_window(max(self.dash.live.latest.window_seconds, t + AFTER_JUMP))
        self.dash.live.until(t + AFTER_JUMP)
        self.dash.live.run()

    def control(self, what: str) -> None:
        live = self.dash.live
        if what == "Restart":
            if self.state.step is not None:
                self.take(self.state.step)
            else:
                live.reset()
        else:
            {"Run": live.run, "Pause": live.pause, "Step": live.step_once}[what]()

    def run_now(self) -> Run:
        """The step's run so far (the live run's, at full rate)."""
        rows, variant_rows, sc = self.dash.live.request(lambda r: (*r.ring_rows(), r.start_scenario))
        return Run.of_rows(rows, variant_rows, sc)

    def show(self, snap) -> None:
        """The step taken (on any page of the lecture), and the line of its figures once
        its run stops or pauses (UI thread)."""
        state = self.state
        step = state.step
        if step is not self._laid_out:
            self.said(step)
        if step is None or snap.run_id != state.run_id:
            text = ""
        elif snap.running:
            text = f"<small>This run's figures show here when it stops (t = {snap.t_end or 0:.2f} s) or pauses.</small>"
        else:
            if state.figures_of != (snap.run_id, snap.version):  # (once a lecture: every page shows them)
                state.figures = step.figures(self.run_now())
                state.figures_of = (snap.run_id, snap.version)
            text = f"**This run:** {step.showed(state.figures)}"
        if self.showed_md.content != text:
            self.showed_md.content = text

    def layout(self) -> None:
        """The plots' width (the whole screen, or room for the 3D view) and the charts of
        the step taken (before any: the first step's)."""
        self.dash.plot_panels[0].set_width(PLOT_WIDTH_3D if self.show_3d.value else PLOT_WIDTH)
        self.dash.plots.show_only((self.state.step or self.steps[0]).plots)
