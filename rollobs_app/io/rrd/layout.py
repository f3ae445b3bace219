"""The layout of a rollobs recording (.rrd): what the writer writes and the reader reads.

Layout, recording-schema version 1 (``SCHEMA_VERSION``)
--------------------------------------------------------
Timeline ``sim_time``: a duration, the simulated time, one frame every
``RrdWriter.every`` steps (the scenario's ``run.record_rate``, 100 Hz by default).
Every entity below has one row per frame. Scalars are float64, so series read back
exactly; the profiles are float32 line strips.

    theta/front, theta/rear        [θ_i, θ̂_i]                      Scalars
    states/v_y, states/r           [v_y, v̂_y], [r, r̂]
    norms                          [‖(X,z)‖, ‖(X̂,ẑ)‖, ‖(X̃,z̃)‖]
    pe/pe_level, pe/lyapunov_V     [pe_level], [V]
    measurements/Y1, /Y2           [Y_k front, Y_k rear]
    steering                       [δ1, δ2]
    forces/front, forces/rear      [F_yi, F̂_yi]
    estimator/phi_f                [phi_f_1, phi_f_2]
    vehicle/pose                   [heading ψ, x, y]
    profiles/{front,rear}/{z,z_hat}  LineStrips2D, one strip of points
                                   (ξ L_i [mm], −z_i(ξ) [mm]): the contact patch at
                                   scale 1:1, deflection drawn upward (Rerun's 2D
                                   views point y down, hence the sign)
    events                         TextLog "key = value" at the time of each change

Series names, colours and strip colours are static. Properties (static, under
``/__properties``): ``rollobs`` (schema, package version, application, seed, dt,
steps per frame, record rate, the ξ grid), ``scenario`` (TOML text), ``events`` (JSON
list of {t, step, key, value}, re-sent at every change so a file cut short still has
them), and at ``close``: ``summary`` (JSON of ``metrics.summary``, or null) and
``end`` (JSON {status, t_end, frames}). A recording stopped early by a full disk has
no summary and ``end`` = {status: "stopped", t_end, frames, message}.

A run on a measured log (``rollobs estimate --rrd``) has no plant: its file holds
the same entities without the truth's series (``PLANT_ONLY``: θ, the states, the forces,
the norms and V that need the truth, the pose and z), and with what the observer
predicts the sensors read, ``measurements/Y1_hat``, ``/Y2_hat`` [Ŷ_k front, Ŷ_k rear];
its ``rollobs`` property says ``truth = false``.

``blueprint`` is the default Rerun layout stored in every file.
"""

from __future__ import annotations

from ...vehicle.columns import LOG_ONLY, PLANT_ONLY, entities
from .sdk import _rr

SCHEMA_VERSION = 1
APPLICATION_ID = "rollobs"
TIMELINE = "sim_time"

_TRUE = [(31, 119, 180), (44, 160, 44)]  # profiles per axle: truth
_EST = [(255, 127, 14), (214, 39, 40)]  # its estimate

# entity → [(data key, column or None, series name)], in the frame's column order (all
# there are: ``scalars`` picks a run's, with a plant or on a log),
# and the series colours: from the one column schema (``vehicle.columns``)
SCALARS: dict[str, list[tuple[str, int | None, str]]] = {
    entity: [(c.key, c.index, c.title) for c in cols] for entity, cols in entities().items()}
_COLORS = {entity: [c.color for c in cols] for entity, cols in entities().items()
           if all(c.color is not None for c in cols)}
# profile entity → (data key, axle)
PROFILES = {
    "profiles/front/z": ("z", 0), "profiles/front/z_hat": ("z_hat", 0),
    "profiles/rear/z": ("z", 1), "profiles/rear/z_hat": ("z_hat", 1),
}
_PROFILE_STYLE = {"z": ("z (true)", _TRUE[0]), "z_hat": ("ẑ (estimate)", _EST[0])}
def _kept(key: str, truth: bool) -> bool:
    return key not in (LOG_ONLY if truth else PLANT_ONLY)


def scalars(truth: bool = True) -> dict[str, list[tuple[str, int | None, str]]]:
    """The scalar entities of a run with a plant (``truth``), or on a measured log."""
    out = {e: [c for c in cols if _kept(c[0], truth)] for e, cols in SCALARS.items()}
    return {e: cols for e, cols in out.items() if cols}


def colours(truth: bool = True) -> dict[str, list]:
    """The series colours of ``scalars(truth)``."""
    return {e: [c for col, c in zip(SCALARS[e], cs) if _kept(col[0], truth)]
            for e, cs in _COLORS.items() if e in scalars(truth)}


def profiles(truth: bool = True) -> dict[str, tuple[str, int]]:
    """``PROFILES``, or without z."""
    return {e: spec for e, spec in PROFILES.items() if _kept(spec[0], truth)}


def blueprint():
    """The default layout stored in every file, so ``rerun out.rrd`` opens readable."""
    _rr()
    import rerun.blueprint as rrb

    ts = rrb.TimeSeriesView
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                ts(origin="/theta", name="θ̂ against θ (per axle)"),
                ts(origin="/states", name="states against estimates"),
                ts(origin="/norms", name="error norms"),
            ),
            rrb.Horizontal(
                rrb.Vertical(ts(origin="/pe/pe_level", name="PE level"),
                             ts(origin="/pe/lyapunov_V", name="Lyapunov V")),
                rrb.Tabs(
                    ts(origin="/measurements", name="measurements Y1, Y2"),
                    ts(origin="/steering", name="steering"),
                    ts(origin="/forces", name="tyre forces"),
                    rrb.TextLogView(origin="/events", name="parameter changes"),
                ),
            ),
            rrb.Horizontal(
                rrb.Spatial2DView(origin="/profiles/front", name="front patch: z₁, ẑ₁ [mm] over ξ·L₁ [mm]",
                                  visual_bounds=rrb.VisualBounds2D(x_range=[-5.0, 115.0], y_range=[-20.0, 20.0])),
                rrb.Spatial2DView(origin="/profiles/rear", name="rear patch: z₂, ẑ₂ [mm] over ξ·L₂ [mm]",
                                  visual_bounds=rrb.VisualBounds2D(x_range=[-5.0, 95.0], y_range=[-12.0, 12.0])),
            ),
        ),
        collapse_panels=True,
    )

