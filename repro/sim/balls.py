"""Coloured balls (paper: 4 cm diameter) and their colour palette."""

from __future__ import annotations

import numpy as np
from dm_control import composer, mjcf

BALL_RADIUS_M = 0.02

# Saturated colours like the lab's plastic balls; each ball draws one and jitters it a little.
BALL_PALETTE_RGB = np.array(
    [
        (0.85, 0.08, 0.08),  # red
        (0.10, 0.65, 0.15),  # green
        (0.10, 0.25, 0.85),  # blue
        (0.95, 0.85, 0.10),  # yellow
        (0.98, 0.50, 0.05),  # orange
        (0.55, 0.15, 0.75),  # purple
    ]
)
BALL_RGB_JITTER = 0.05


class Ball(composer.Entity):
    """One sphere with its own material, so its colour can be set per episode without recompiling."""

    def _build(self, name: str = "ball", radius_m: float = BALL_RADIUS_M) -> None:
        self._mjcf_root = mjcf.RootElement(model=name)
        self._material = self._mjcf_root.asset.add(
            "material", name="paint", rgba=(*BALL_PALETTE_RGB[0], 1.0), specular=0.35, shininess=0.5
        )
        self._geom = self._mjcf_root.worldbody.add(
            "geom", name="sphere", type="sphere", size=(radius_m,), material=self._material, mass=0.01
        )
        self._radius_m = radius_m

    @property
    def mjcf_model(self) -> mjcf.RootElement:
        return self._mjcf_root

    @property
    def geom(self) -> mjcf.Element:
        return self._geom

    @property
    def radius_m(self) -> float:
        return self._radius_m

    def set_rgb(self, physics: mjcf.Physics, rgb: np.ndarray) -> None:
        physics.bind(self._material).rgba = (*rgb, 1.0)
