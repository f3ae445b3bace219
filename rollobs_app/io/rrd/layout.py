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
                                   (ξ L_i [mm], −k_i z_i(ξ) [mm]): the contact patch
                                   at 1:1, the deflection (a few mm on a 110 mm patch)
                                   magnified k_i = the model's Patch.z_scale (the vehicle: ×2 front, ×4 rear, so
                                   that the ±y_tick ticks fill each view's height)
                                   and drawn upward (Rerun's 2D views point y down,
                                   hence the sign); the ``profiles`` property's
                                   ``z_scale`` [k_1, k_2] says the factors (a file
                                   without it was written at 1)
    events                         TextLog "key = value" at the time of each change

Observer variants (``[[observer.variant]]``, batch members 1…) add ``theta/front/<suffix>``,
``theta/rear/<suffix>`` [θ̂_i] and ``norms/<suffix>`` [‖(X̃, z̃)‖] (with its log₁₀ at
``norms_log10/<suffix>``), so the views draw them beside the main observer's.

Series names, colours, widths and strip colours are static, and so are each patch's
axes (``profiles/{front,rear}/axes``: ξ·L and deflection lines, ticks and labels in
true mm, the deflection's at ×k_i). ``norms_log10`` and ``pe/lyapunov_V_log10`` hold
log₁₀ of ``norms`` and ``pe/lyapunov_V``, which span decades: the views draw those, as
the dashboard does (Rerun 0.41's time series views have no log axis: ``ScalarAxis``
has a range and a zoom lock only, so the series is log₁₀ and the view says so).
The events' text log rounds values to 4 digits, as the controls show them, and one
line stands for the changes of a key less than ``SETTLE`` s of simulated time apart
(a slider drag); the ``events`` property keeps every change exactly. Properties (static, under
``/__properties``): ``rollobs`` (schema, package version, application, seed, dt,
steps per frame, record rate, the ξ grid), ``scenario`` (TOML text), ``events`` (JSON
list of {t, step, key, value}, re-sent at every change so a file cut short still has
them), and at ``close``: ``summary`` (JSON of ``metrics.summary``, or null) and
``end`` (JSON {status, t_end, frames}). A recording stopped early by a full disk has
no summary and ``end`` = {status: "stopped", t_end, frames, message}.

A run on a measured log (``rollobs estimate --rrd``) has no plant: its file holds
the same entities without the truth's series (``PLANT_ONLY``: θ, the states, the forces,
the norms and V that need the truth, the pose and z), and with what the observer
predicts the sensors read, ``measurements/Y1/predicted``, ``/Y2/predicted`` [Ŷ_k
front, Ŷ_k rear] (drawn with Y1, Y2);
its ``rollobs`` property says ``truth = false``.

``blueprint`` is the default Rerun layout stored in every file. Its time series views
hide Rerun's legend, which sits inside the plot over the data in whichever corner
(``PlotLegend``): each view's name says its colours instead, and hovering a line names
its series.
"""

from __future__ import annotations

from ...models.base import LOG10, LOG_ONLY, PLANT_ONLY, THICK, THIN, VARIANTS, Model, Patch
from .sdk import _rr

SCHEMA_VERSION = 1
APPLICATION_ID = "rollobs"
TIMELINE = "sim_time"

# a patch view's axes: a tick on ξ·L every AXIS_STEP mm, and on the deflection at ± Patch.y_tick mm;
# the deflection is drawn ×Patch.z_scale against the patch's 1:1 (as the dashboard magnifies
# the bristles, there ×40 in metres), per patch so that ± y_tick spans each view's height at
# the patch's width; powers of two, so the float32 strips read back to the very same z as at 1
AXIS_STEP = 25.0


def _kept(key: str, truth: bool) -> bool:
    return key not in (LOG_ONLY if truth else PLANT_ONLY)


def log10_entity(entity: str) -> str:
    """Where a recording holds log₁₀ of the series of ``entity`` (one of ``LOG10``)."""
    return f"{entity}_log10"


def scalar_entities(model: Model) -> dict[str, list[tuple[str, int | None, str]]]:
    """Entity → [(data key, column or None, series name)], in the frame's column order (all
    there are: ``scalars`` picks a run's, with a plant or on a log), from the model's columns."""
    return {entity: [(c.key, c.index, c.title) for c in cols] for entity, cols in model.entities().items()}


def profile_entities(model: Model) -> dict[str, tuple[str, int]]:
    """Profile entity → (data key, patch)."""
    return {f"profiles/{p.name}/{key}": (key, i) for i, p in enumerate(model.patches) for key in ("z", "z_hat")}


def profile_style(patch: Patch, key: str) -> tuple[str, tuple, float]:
    """A profile strip's (label, colour, radius in mm)."""
    if key == "z":
        return f"z{patch.sub} true", patch.color, 0.1 * THIN
    return f"z{patch.sub} estimate", patch.hat_color, 0.1 * THICK


def variant_entities(scenario, truth: bool = True) -> dict[str, tuple[int, str, int | None, str, tuple, bool]]:
    """Entity → (batch member, data key, column, series name, colour, log₁₀) of the
    observer variants' series: θ̂ beside each axle's θ; with a plant (``truth``) also
    ‖(X̃, z̃)‖ beside the norms, and its log₁₀ beside theirs (drawn by the views). Empty
    without variants."""
    out = {}
    patches = scenario.model.model.patches
    for m, (v, colour) in enumerate(zip(scenario.observer.variant, VARIANTS), start=1):
        for i, p in enumerate(patches):
            out[f"theta/{p.name}/{v.slug}"] = (m, "theta_hat", i, f"θ{p.sub} {v.name}", colour, False)
        if truth:
            err = f"‖(X, z)‖ of the observer error, {v.name}"
            out[f"norms/{v.slug}"] = (m, "norm_err", None, err, colour, False)
            out[f"{log10_entity('norms')}/{v.slug}"] = (m, "norm_err", None, f"log₁₀ {err}", colour, True)
    return out


def styles(model: Model, truth: bool = True) -> dict[str, dict]:
    """The static ``SeriesLines`` of every scalar entity a run records (``scalars``),
    and of the log₁₀ copies: names, colours, widths."""
    out = {}
    every = model.entities()
    for e, cols in scalars(model, truth).items():
        kept = [(c.color, c.width) for c in every[e] if _kept(c.key, truth)]
        style = dict(names=[name for _, _, name in cols], widths=[w for _, w in kept])
        if all(c is not None for c, _ in kept):
            style["colors"] = [c for c, _ in kept]
        out[e] = style
        if e in LOG10:
            out[log10_entity(e)] = dict(style, names=[f"log₁₀ {n}" for n in style["names"]])
    return out


def scalars(model: Model, truth: bool = True) -> dict[str, list[tuple[str, int | None, str]]]:
    """The scalar entities of a run with a plant (``truth``), or on a measured log."""
    out = {e: [c for c in cols if _kept(c[0], truth)] for e, cols in scalar_entities(model).items()}
    return {e: cols for e, cols in out.items() if cols}


def profiles(model: Model, truth: bool = True) -> dict[str, tuple[str, int]]:
    """The profile entities, or without z."""
    return {e: spec for e, spec in profile_entities(model).items() if _kept(spec[0], truth)}


def _key(*parts: str) -> str:
    return "; ".join(parts)


def blueprint(model: Model, lengths, truth: bool = True, variants: bool = False):
    """The default layout stored in every file, so ``rerun out.rrd`` opens readable: a
    run with a plant (``truth``) or on a measured log, with or without observer variants
    (their series in their own colours), the patches ``lengths`` [m] long. Legends hidden,
    the colours in each view's name."""
    _rr()
    import rerun.blueprint as rrb

    hidden = rrb.PlotLegend(visible=False)

    def ts(origin: str, name: str):
        return rrb.TimeSeriesView(origin=origin, name=name, plot_legend=hidden)

    patches_ = ", ".join(f"{p.name} {c}" for p, c in zip(model.patches, ("blue", "red")))
    est = "estimate thick, true thin" if truth else "estimate (no truth on a log)"
    more = ", variants in their own colours" if variants else ""
    norms = "true grey, estimate orange, error purple" if truth else "estimate orange"
    y = patches_ + ("" if truth else "; predicted orange, brown")
    patch = "z true thin, estimate thick" if truth else "ẑ estimate"
    y1 = ts("/measurements/Y1", _key("Y1 [m/s]", y))
    # V where there is a plant; on a log (no V) the measurements against their prediction
    middle = [
        ts("/" + log10_entity("pe/lyapunov_V"), "log₁₀ of Lyapunov V (Rerun has no log axis; −6 = 1e-6)")
        if truth
        else y1
    ]
    tabs = [y1] if truth else []
    tabs += [
        ts("/measurements/Y2", _key("Y2 [m/s²]", y)),
        ts("/steering", _key(model.views["inputs"], patches_)),
        ts("/forces", _key(model.views["forces"], est, patches_)),
        rrb.TextLogView(origin="/events", name="parameter changes"),
    ]

    def patch_view(p: Patch, L: float):  # L: the patch length [mm]
        y = 1.3 * p.z_scale * p.y_tick  # the ± y_tick ticks and their labels near the top and bottom
        return rrb.Spatial2DView(
            origin=f"/profiles/{p.name}",
            name=f"{p.name} patch: {patch}; deflection ×{p.z_scale:g} [mm] over ξ·L{p.sub} [mm]",
            visual_bounds=rrb.VisualBounds2D(x_range=[-5.0, L + 5.0], y_range=[-y, y]),
        )

    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                ts("/theta", _key("θ", est, patches_ + more)),
                ts("/states", _key(model.views["states"], est)),
                ts("/" + log10_entity("norms"), _key("log₁₀ norms", norms + more)),
            ),
            rrb.Horizontal(
                ts("/pe/pe_level", "PE level, green"),
                *middle,
                rrb.Tabs(*tabs),
            ),
            rrb.Horizontal(*(patch_view(p, 1000.0 * L) for p, L in zip(model.patches, lengths))),
            row_shares=[1.15, 1.2, 0.85],  # at 1600 × 1000: a label at each 0.1 of θ and each decade of V
        ),
        collapse_panels=True,
    )
