"""Lecture mode (``rollobs serve --lecture``): the Help's "Try this" experiments as
one-click steps, each with two sentences for the audience, and the page's CSS for a
projector (larger text, shorter plots, so that every plot fits on a 1600 × 1000
screen beside the controls). The steps act on the dashboard only through its public
commands (``Lecture(gui, dash)``: ``dash.live``, ``dash.jump_now``, ``dash.pin_now``)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from ..scenario import load, resolve


@dataclasses.dataclass(frozen=True, slots=True)
class Step:
    title: str
    says: str  # two sentences
    act: Callable[[Any], None]  # act(dashboard): sets the run up; the Lecture tab then runs it


def _scenario(name: str) -> Callable[[Any], None]:
    def act(dash) -> None:
        dash.live.load(load(resolve(name)), name)

    return act


def _no_steering(dash) -> None:
    st = dash.live.latest.scenario.steering.front
    dash.live.edit("steering.front", {"kind": "sines", "amplitude": [], "omega": [], "offset": st.offset}, follow=True)


def _gamma_x10(dash) -> None:
    g = dash.live.latest.scenario.observer.Gamma
    dash.pin_now()
    dash.live.edit("observer.Gamma", [10 * g[0], 10 * g[1]], follow=True)
    dash.live.restart()


def _mismatch(dash) -> None:
    dash.live.edit("observer.vx_hat_ratio", 0.8, follow=True)


STEPS = (
    Step(
        "1. The paper's jump",
        "The road's θ falls from [1.2, 0.8] to [0.6, 0.4] at t = 5 s: the tyres grip "
        "better. From two sensors per axle, θ̂ finds the new values within about a second.",
        _scenario("paper_mu_split"),
    ),
    Step(
        "2. Friction jump now",
        "The road changes under the car at this instant. Watch θ̂ leave the old values "
        "and settle on the new ones; the readout gives the time it took.",
        lambda dash: dash.jump_now(),
    ),
    Step(
        "3. Kill the excitation",
        "The steering goes straight: the tyres no longer work, so the measurements say "
        "nothing new about θ. The PE level falls to zero and θ̂ freezes where it is.",
        _no_steering,
    ),
    Step(
        "4. Γ ×10 side by side",
        "The run so far stays as faint traces, and a new run starts from t = 0 with ten "
        "times the adaptation gain Γ. θ̂ converges faster, at the price of larger swings.",
        _gamma_x10,
    ),
    Step(
        "5. Speed mismatch",
        "The observer now believes the car is 20 % slower than it is (v̂x = 0.8 vx). Its "
        "bristle profiles are wrong, yet θ̂ is not affected: the estimator uses the boundary values only.",
        _mismatch,
    ),
    Step(
        "6. Noisy sensors",
        "A smart tyre measures once per revolution, with noise. The vehicle states stay "
        "accurate, while θ̂ comes out biased: noise and sampling cost the estimate most.",
        _scenario("noisy_sensors"),
    ),
)

# the page for a projector: larger text (Mantine sizes in rem); the plots in two
# columns of three, PLOT_HEIGHT px each, fit a 1000 px tall screen. The first column
# is PLOT_WIDTH px wide on a 1600 px screen, or PLOT_WIDTH_3D beside the 3D view
# (``show_3d``); viser 1.1 keeps a second panel docked on the right at its own width
# (about 300 px: set_width has no effect on it)
CSS = "<style>html { font-size: 19px; } .mantine-Text-root, .mantine-InputWrapper-label { font-size: 1rem; }</style>"
PLOT_HEIGHT = 200
PLOT_WIDTH, PLOT_WIDTH_3D = 860, 480


class Lecture:
    """The Lecture tab's content, built where the gui is placing elements."""

    def __init__(self, gui, dash) -> None:
        self.dash = dash
        gui.add_markdown("Each step sets the run up and runs it; the two sentences are what it shows.")
        self.readout_md = gui.add_markdown("")  # the Run tab's readouts, here too
        self.buttons = []
        for step in STEPS:
            b = gui.add_button(step.title)
            b.on_click(lambda e, step=step: self.take(step))
            gui.add_markdown(f"<small>{step.says}</small>")
            self.buttons.append(b)
        self.show_3d = gui.add_checkbox(
            "Show the 3D view", False, hint="Off: the plots take the width of the screen, in two columns"
        )
        self.show_3d.on_update(lambda e: self.layout())

    def take(self, step: Step) -> None:
        step.act(self.dash)
        self.dash.live.run()

    def layout(self) -> None:
        """The plot columns' width: the whole screen, or room for the 3D view."""
        self.dash.plot_panels[0].set_width(PLOT_WIDTH_3D if self.show_3d.value else PLOT_WIDTH)
