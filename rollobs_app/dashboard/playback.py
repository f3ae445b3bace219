"""Playback of a recorded run: the same ``Snapshot`` the live run publishes, cut from
a ``Trajectory`` (``recording.read``) at a playback time that advances with the wall
clock at a chosen speed. The dashboard swaps its snapshot source to this."""

from __future__ import annotations

import threading
import time

import numpy as np

from .layout import layout
from .live import MAX_WINDOW, PATH_SECONDS, SPEEDS, Convergence, Snapshot, decimation, frozen


def table_of(traj) -> np.ndarray:
    """The trajectory as rows of its model's ``Layout.columns`` (missing series are NaN;
    a missing pose is the origin)."""
    model = traj.scenario.model.model
    out = np.full((len(traj.t), len(layout(model).columns)), np.nan)
    out[:, 0] = traj.t
    data = traj.data
    for i, c in enumerate(model.columns, start=1):
        if c.key in data:
            out[:, i] = np.asarray(data[c.key]) if c.index is None else np.asarray(data[c.key])[:, c.index]
        elif c.key == "pose":
            out[:, i] = 0.0
    return out


class Playback:
    """Playback state; its methods are safe from any thread (a lock guards the few
    scalars), and ``snapshot()`` is called by the UI loop each frame."""

    def __init__(self, traj, name: str, window: float = 10.0) -> None:
        self.traj = traj
        self.name = name
        self.layout = layout(traj.scenario.model.model)
        self.table = table_of(traj)
        self.t_all = self.table[:, 0]
        self.t0, self.t1 = float(self.t_all[0]), float(self.t_all[-1])
        self.xi = np.asarray(traj.xi, float)
        self.z = np.asarray(traj.data["z"]) if "z" in traj.data else None
        self.z_hat = np.asarray(traj.data["z_hat"]) if "z_hat" in traj.data else None
        self.window_seconds = float(window)
        self._lock = threading.Lock()
        self._t = self.t0
        self._playing = True
        self._speed = 1.0
        self._wall = time.perf_counter()
        self._version = 0
        self._key: tuple | None = None  # (t, playing, speed, window) of the last snapshot
        self._snap: Snapshot | None = None
        self.truth = "theta" in traj.data  # false: a recording of a run on a measured log
        self.known = frozen(~np.isnan(self.table).all(axis=0))  # the columns it has
        self._conv = self._convergence()
        # the observer variants (their θ̂ and ‖(X̃, z̃)‖ row by row of the table)
        self.variants = tuple(traj.variants)
        self.variant_table = (
            np.column_stack([np.c_[v.theta_hat, v.norm_err] for v in traj.variants.values()]) if self.variants else None
        )

    def _convergence(self) -> list[tuple[float, float | None, float | None]]:
        """(t, t_change, t_converged) per sample, once, for the readouts."""
        c, out = Convergence(), []
        if not self.truth:  # no θ to converge to
            return [(None, None)] * len(self.t_all)
        th, thh = self.table[:, self.layout.idx("theta")], self.table[:, self.layout.idx("theta_hat")]
        for i in range(len(self.t_all)):
            c.update(self.t_all[i], th[i], thh[i])
            out.append((c.t_change, c.t_converged))
        return out

    # --- commands -------------------------------------------------------------------
    def _now(self) -> float:
        t = self._t
        if self._playing:
            t += (time.perf_counter() - self._wall) * self._speed
        return min(t, self.t1)

    def play(self) -> None:
        with self._lock:
            if self._now() >= self.t1:
                self._t = self.t0
            self._wall = time.perf_counter()
            self._playing = True

    def pause(self) -> None:
        with self._lock:
            self._t = self._now()
            self._playing = False

    def seek(self, t: float) -> None:
        with self._lock:
            self._t = float(np.clip(t, self.t0, self.t1))
            self._wall = time.perf_counter()

    def set_speed(self, speed: float) -> None:
        with self._lock:
            self._t = self._now()
            self._wall = time.perf_counter()
            self._speed = float(np.clip(speed, *SPEEDS))

    def set_window(self, seconds: float) -> None:
        with self._lock:
            self.window_seconds = float(np.clip(seconds, 1.0, MAX_WINDOW))

    def pin_rows(self, t: float):
        """``LiveRun.pin_rows`` of the recording up to ``t``."""
        k = max(int(np.searchsorted(self.t_all, t, side="right")), 1) - 1
        edits = sum(e.t <= self.t_all[k] for e in self.traj.events)
        return self.table[: k + 1][:, self.layout.pin_idx], self._conv[k][0], self.traj.scenario, edits

    @property
    def playing(self) -> bool:
        return self._playing

    # --- the frame --------------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        with self._lock:
            t = self._now()
            if t >= self.t1 and self._playing:
                self._t, self._playing = self.t1, False
            playing, speed, window = self._playing, self._speed, self.window_seconds
            key = (t, playing, speed, window)
            if key == self._key:  # paused and unchanged: the same snapshot, nothing to send
                return self._snap
        i1 = int(np.searchsorted(self.t_all, t, side="right"))
        i1 = max(i1, 1)
        i0 = int(np.searchsorted(self.t_all, t - window, side="left"))
        rows = i1 - i0
        idx = np.arange(i0, i1, decimation(rows))
        if idx[-1] != i1 - 1:
            idx = np.append(idx, i1 - 1)
        k = i1 - 1
        p0 = int(np.searchsorted(self.t_all, t - PATH_SECONDS, side="left"))
        pidx = np.unique(np.linspace(p0, k, min(400, k - p0 + 1)).astype(int))
        n_xi = len(self.xi)
        z = self.z[k] if self.z is not None else np.zeros((2, n_xi))
        z_hat = self.z_hat[k] if self.z_hat is not None else np.zeros((2, n_xi))
        t_change, t_conv = self._conv[k]
        self._version += 1
        scenario = self.traj.scenario
        try:
            scenario = self.traj.scenario_at(t) if scenario is not None else None
        except Exception:
            pass
        snap = Snapshot(
            version=self._version,
            mode="playback",
            t=float(self.t_all[k]),
            status="finished" if t >= self.t1 else "running",
            message="",
            running=playing,
            speed=speed,
            rtf=speed if playing else 0.0,
            window=frozen(self.table[idx]),
            window_seconds=window,
            xi=frozen(self.xi),
            z=frozen(np.array(z)),
            z_hat=frozen(np.array(z_hat)),
            row=frozen(self.table[k].copy()),
            path=frozen(self.table[pidx][:, self.layout.idx("pose")]),
            scenario=scenario,
            scenario_name=self.name,
            t_change=t_change,
            t_converged=t_conv,
            recording=None,
            last_recording=None,
            run_id=-1,
            truth=self.truth,
            known=self.known,
            variants=self.variants,
            variant_window=frozen(self.variant_table[idx]) if self.variants else None,
        )
        with self._lock:
            self._key, self._snap = key, snap
        return snap
