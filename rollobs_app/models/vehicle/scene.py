"""The vehicle's 3D view in the dashboard, seen from above: the single-track vehicle in its own frame (heading
up the screen), its steering angle, both contact patches with their bristles, the
truth z(ξ) and the estimate ẑ(ξ) in two colours, and the recent path.

The dashboard gives it viser's scene and a snapshot of the run (``update``: the
newest row's ``value(name)``, the profiles ``z``, ``z_hat`` on ``xi``, ``truth``, the
recent ``path``). Every scene node is made once in ``VehicleScene.__init__``;
``update`` only moves points (viser ``docs/performance_tips.rst``). The patches are drawn magnified: the
0.1 m patch spans the drawn tyre (``PATCH_DRAWN`` m) and a deflection z is drawn as
``DEFLECTION_SCALE`` · z, clipped at ``DEFLECTION_CLIP`` (the paper's initial
z = 0.3 m would otherwise leave the screen).
"""

from __future__ import annotations

import numpy as np

from ..base import FRONT, HAT, Scene

TRUE_RGB = FRONT  # truth z: blue
HAT_RGB = HAT  # estimate ẑ: orange
BODY_RGB = (70, 70, 80)
PATH_RGB = (120, 160, 120)
PATCH_DRAWN = 0.9  # [m] drawn length of a contact patch
DEFLECTION_SCALE = 40.0  # drawn [m] per [m] of bristle deflection
DEFLECTION_CLIP = 1.2  # [m] drawn
BRISTLES = 26  # per patch
PATH_POINTS = 401
Z = 0.02  # draw slightly above the ground grid


def _rot(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def _rect(cx: float, length: float, width: float, angle: float) -> np.ndarray:
    """Outline segments (4, 2, 2) of a rectangle centred at (cx, 0), rotated by angle."""
    hl, hw = length / 2, width / 2
    c = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]]) @ _rot(angle).T + [cx, 0.0]
    return np.stack([c, np.roll(c, -1, axis=0)], axis=1)


def _lift(seg2: np.ndarray, z: float = Z) -> np.ndarray:
    out = np.zeros(seg2.shape[:-1] + (3,))
    out[..., :2] = seg2
    out[..., 2] = z
    return out


class VehicleScene:
    def __init__(self, scene, l1: float = 1.0, l2: float = 1.6) -> None:
        self.l1, self.l2 = l1, l2
        self.scene = scene
        scene.set_up_direction("+z")
        # a flat top view needs neither image-based lighting nor shadows; with software
        # WebGL, building viser's default environment map blocks a new page for 15–20 s
        scene.configure_environment_map(hdri=None)
        scene.configure_default_lights(cast_shadow=False)
        self.grid = scene.add_grid(
            "/ground",
            width=200.0,
            height=200.0,
            cell_size=1.0,
            section_size=5.0,
            cell_color=(225, 225, 225),
            section_color=(190, 190, 190),
            plane_color=(250, 250, 248),
            plane_opacity=1.0,
            position=(0.0, 0.0, -0.01),
            fade_distance=60.0,
            shadow_opacity=0.0,
        )
        body = np.concatenate(
            [
                _rect(-0.3, 4.2, 1.7, 0.0),
                np.array([[[-l2, 0.0], [l1, 0.0]]]),  # the single track
                np.array([[[1.8, 0.0], [1.4, 0.25]], [[1.8, 0.0], [1.4, -0.25]]]),
            ]
        )  # heading mark
        scene.add_box(
            "/vehicle/body_fill", color=(240, 244, 252), dimensions=(4.2, 1.7, 0.01), position=(-0.3, 0.0, 0.0)
        )
        scene.add_line_segments("/vehicle/body", _lift(body), BODY_RGB, thickness=0.04)
        self.wheels = scene.add_line_segments(
            "/vehicle/wheels", _lift(self._wheels(0.0, 0.0)), (20, 20, 20), thickness=0.05
        )
        self.steer = scene.add_line_segments("/vehicle/steer", _lift(self._steer(0.0)), (200, 40, 40), thickness=0.03)
        xi = np.linspace(0.0, 1.0, BRISTLES)
        self._xi = xi
        empty = np.zeros((2 * (2 * BRISTLES - 1), 2, 3))
        # the truth drawn wide underneath, the estimate narrow on top: both stay visible
        self.true = scene.add_line_segments("/vehicle/bristles_true", empty, TRUE_RGB, thickness=0.055)
        self.hat = scene.add_line_segments("/vehicle/bristles_hat", empty, HAT_RGB, thickness=0.022)
        self.path = scene.add_line_segments("/path", np.zeros((PATH_POINTS - 1, 2, 3)), PATH_RGB, thickness=0.08)
        scene.add_label("/vehicle/front_label", "front patch", position=(l1 + 0.6, 1.3, 0.05))
        scene.add_label("/vehicle/rear_label", "rear patch", position=(-l2 - 0.6, 1.3, 0.05))

    def _wheels(self, d1: float, d2: float) -> np.ndarray:
        return np.concatenate([_rect(self.l1, PATCH_DRAWN, 0.3, d1), _rect(-self.l2, PATCH_DRAWN, 0.3, d2)])

    def _steer(self, d1: float) -> np.ndarray:
        tip = np.array([self.l1, 0.0]) + 3.0 * np.array([np.cos(d1), np.sin(d1)])
        return np.array([[[self.l1, 0.0], tip]])

    def _bristles(self, z: np.ndarray, xi_src: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Segments of both patches: a bristle per ξ sample, base on the tyre's centre
        line, tip deflected sideways, plus the profile line through the tips."""
        out = []
        for i, (cx, delta) in enumerate(((self.l1, U[0]), (-self.l2, U[1]))):
            d = np.clip(DEFLECTION_SCALE * np.interp(self._xi, xi_src, z[i]), -DEFLECTION_CLIP, DEFLECTION_CLIP)
            # ξ = 0 is the leading edge (the front of the patch), ξ = 1 the trailing edge
            x = PATCH_DRAWN / 2 - self._xi * PATCH_DRAWN
            base = np.stack([x, np.zeros_like(x)], axis=-1)
            tip = np.stack([x, d], axis=-1)
            R = _rot(delta).T
            base, tip = base @ R + [cx, 0.0], tip @ R + [cx, 0.0]
            out.append(np.stack([base, tip], axis=1))
            out.append(np.stack([tip[:-1], tip[1:]], axis=1))
        return np.concatenate(out)

    def update(self, snap) -> None:
        U = (snap.value("delta_1"), snap.value("delta_2"))
        self.wheels.points = _lift(self._wheels(*U))
        self.steer.points = _lift(self._steer(U[0]))
        self.true.visible = snap.truth  # a log has no true profile
        if snap.truth:
            self.true.points = _lift(self._bristles(snap.z, snap.xi, U), Z + 0.01)
        self.hat.points = _lift(self._bristles(snap.z_hat, snap.xi, U), Z + 0.02)
        psi, x, y = (snap.value(n) for n in ("heading", "x", "y"))
        to_car = _rot(-psi)
        # the ground moves under the car: a world-fixed grid, shifted modulo its period
        off = -(np.array([x, y]) % 5.0) @ to_car.T
        self.grid.position = (off[0], off[1], -0.01)
        self.grid.wxyz = (np.cos(-psi / 2), 0.0, 0.0, np.sin(-psi / 2))
        p = snap.path
        pts = np.zeros((PATH_POINTS, 2))
        if len(p):
            rel = (p[-PATH_POINTS:, 1:] - [x, y]) @ to_car.T
            pts[-len(rel) :] = rel
            pts[: PATH_POINTS - len(rel)] = rel[0]
        self.path.points = _lift(np.stack([pts[:-1], pts[1:]], axis=1), 0.0)


def key(value) -> str:
    """The 3D view's key, from the newest row's ``value(name)``."""
    return f"3D view, from above: steering δ1 = {value('delta_1'):+.3f} rad (red)"


SCENE = Scene(
    make=lambda scene, vehicle: VehicleScene(scene, *vehicle.l),
    camera=((-0.3, 0.0, 6.0), (-0.3, 0.0, 0.0), (1.0, 0.0, 0.0)),  # position, look at, up: the car from above
    deflection_scale=DEFLECTION_SCALE,
    key=key,
    hint="The car from above, as at the start (for this page)",
)
