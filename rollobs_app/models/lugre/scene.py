"""The LuGre quarter car's 3D view in the dashboard, seen from the side: the wheel on
the road, its contact patch under it with the bristles leaning by their longitudinal
deflection, the truth z(ξ) and the estimate ẑ(ξ) in two colours (docs/dashboard.md).

The dashboard gives it viser's scene and a snapshot of the run (``update``: the newest
row's ``value(name)``, the profiles ``z`` and ``z_hat`` on ``xi``, ``truth``). Every node
is made once; ``update`` only moves points. The patch is drawn magnified: it spans
``PATCH_DRAWN`` m under a wheel of radius ``RADIUS`` m, and a deflection z is drawn as
``DEFLECTION_SCALE`` · z, clipped at ``DEFLECTION_CLIP``."""

from __future__ import annotations

import numpy as np

from ..base import FRONT, HAT, Scene

RADIUS = 1.0  # [m] drawn
PATCH_DRAWN = 1.2  # [m] drawn length of the contact patch
DEFLECTION_SCALE = 50.0  # drawn [m] per [m] of bristle deflection (the saturated z is about 1 cm)
DEFLECTION_CLIP = 0.8  # [m] drawn
BRISTLE = 0.3  # [m] drawn bristle height, from the tyre's tread down to the road
BRISTLES = 21
SPOKES = 8


def _segments(points: np.ndarray) -> np.ndarray:
    """(n, 3) points → the (n − 1, 2, 3) segments of the line through them."""
    return np.stack([points[:-1], points[1:]], axis=1)


def _xz(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Points in the view's plane (y = 0), slightly in front of the wheel."""
    return np.stack([x, np.full_like(x, -0.02), z], axis=-1)


class WheelScene:
    def __init__(self, scene) -> None:
        scene.set_up_direction("+z")
        scene.configure_environment_map(hdri=None)  # a flat view: no image-based lighting (software WebGL)
        scene.configure_default_lights(cast_shadow=False)
        a = np.linspace(0.0, 2 * np.pi, 73)
        centre = RADIUS + BRISTLE
        rim = _xz(RADIUS * np.cos(a), centre + RADIUS * np.sin(a))
        s = np.linspace(0.0, np.pi, SPOKES, endpoint=False)
        c, n = RADIUS * np.cos(s), RADIUS * np.sin(s)
        spokes = np.stack([_xz(c, centre + n), _xz(-c, centre - n)], axis=1)
        scene.add_line_segments("/wheel/rim", _segments(rim), (20, 20, 20), thickness=0.06)
        scene.add_line_segments("/wheel/spokes", spokes, (150, 150, 150), thickness=0.02)
        road = _xz(np.array([-4.0, 4.0]), np.zeros(2))
        scene.add_line_segments("/road", _segments(road), (90, 90, 90), thickness=0.05)
        self._xi = np.linspace(0.0, 1.0, BRISTLES)
        # ξ = 0 is the leading edge, in the direction of travel (+x), ξ = 1 the trailing edge
        self._x = PATCH_DRAWN / 2 - self._xi * PATCH_DRAWN
        empty = np.zeros((2 * BRISTLES - 1, 2, 3))
        self.true = scene.add_line_segments("/wheel/bristles_true", empty, FRONT, thickness=0.055)
        self.hat = scene.add_line_segments("/wheel/bristles_hat", empty, HAT, thickness=0.022)
        scene.add_label("/wheel/patch_label", "contact patch (leading edge right)", position=(0.0, -0.05, -0.35))
        scene.add_label("/wheel/travel", "travel →", position=(2.6, -0.05, 0.25))

    def _bristles(self, z: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """A bristle per ξ sample, from the tread down to its tip on the road, leaning by
        its deflection; and the profile line through the tips."""
        d = np.clip(DEFLECTION_SCALE * np.interp(self._xi, xi, z), -DEFLECTION_CLIP, DEFLECTION_CLIP)
        top = _xz(self._x, np.full_like(self._x, BRISTLE))
        tip = _xz(self._x - d, np.zeros_like(self._x))  # the road holds the tip back
        return np.concatenate([np.stack([top, tip], axis=1), _segments(tip)])

    def update(self, snap) -> None:
        self.true.visible = snap.truth  # a log has no true profile
        if snap.truth:
            self.true.points = self._bristles(snap.z[0], snap.xi)
        self.hat.points = self._bristles(snap.z_hat[0], snap.xi)


def key(value) -> str:
    """The 3D view's key, from the newest row's ``value(name)``."""
    return f"3D view, from the side: slip v = U − V = {value('Y1'):+.3f} m/s at U = ωR = {value('U'):.2f} m/s"


SCENE = Scene(
    make=lambda scene, wheel: WheelScene(scene),
    camera=((0.0, -7.0, 1.0), (0.0, 0.0, 0.9), (0.0, 0.0, 1.0)),  # position, look at, up: from the side
    deflection_scale=DEFLECTION_SCALE,
    key=key,
    hint="The wheel from the side, as at the start (for this page)",
)
