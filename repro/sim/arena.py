"""The table the robot stands on: workspace rectangle, lights, a third-person camera.

World frame: origin on the table top directly below the robot base, x forward (away from the robot), y to the
robot's left, z up; the table top is the plane z = 0. The robot stands on a 20 cm riser so that its wrist camera can
rise high enough to see the whole workspace from the home pose.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from dm_control import composer, mjcf
from dm_control.manipulation.shared import workspaces

from repro.sim.camera import look_at_xyaxes
from repro.sim.lab import (
    AMBIENT_FLOOR,
    AMBIENT_PER_LIGHT,
    LAMP_DIFFUSE,
    LAMP_DIRECTION,
    WINDOW_LIGHT_DIRECTION,
    LabConditions,
)

TABLE_RGB = (0.72, 0.66, 0.56)  # light beech
TABLE_RGB_JITTER = 0.03
TABLE_TEXTURE_PX = 1024  # over the whole 2 x 2 m top: about 2 mm per texel
TABLE_TEXTURE_SEED = 20250620
TABLE_TOP_THICKNESS_M = 0.04
TABLE_HEIGHT_M = 0.75
TABLE_X_RANGE_M = (-0.35, 1.65)
TABLE_Y_RANGE_M = (-1.0, 1.0)
PEDESTAL_HEIGHT_M = 0.20
PEDESTAL_HALF_SIZE_M = (0.15, 0.13, PEDESTAL_HEIGHT_M / 2)
PEDESTAL_CENTRE_XY_M = (-0.03, 0.0)  # under the Panda's base plate, which reaches further back than forward
ROBOT_MOUNT_POS_M = (0.0, 0.0, PEDESTAL_HEIGHT_M)

LIGHT_DIRECTION_JITTER_RAD = np.deg2rad(
    5.0
)  # per episode: people, blinds and doors change the light a little
LIGHT_INTENSITY_JITTER = 0.08  # relative


@dataclasses.dataclass(frozen=True)
class Workspace:
    """Axis-aligned rectangle on the table top where balls may lie (paper: 90 x 60 cm)."""

    x_range_m: tuple[float, float]
    y_range_m: tuple[float, float]

    @property
    def corners_m(self) -> np.ndarray:
        """(4, 3) corners on the table top."""
        return np.array([[x, y, 0.0] for x in self.x_range_m for y in self.y_range_m])

    def contains(self, points_m: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        p = np.atleast_2d(points_m)
        return (
            (p[:, 0] >= self.x_range_m[0] + margin_m)
            & (p[:, 0] <= self.x_range_m[1] - margin_m)
            & (p[:, 1] >= self.y_range_m[0] + margin_m)
            & (p[:, 1] <= self.y_range_m[1] - margin_m)
        )


# 60 cm deep (x) by 90 cm wide (y), centred on the robot's forward axis.
WORKSPACE = Workspace(x_range_m=(0.25, 0.85), y_range_m=(-0.45, 0.45))


@dataclasses.dataclass(frozen=True)
class LightSpec:
    name: str
    direction: tuple[float, float, float]
    diffuse: float
    specular: float


# Daylight through a window on the robot's left and the ceiling lamps (repro.sim.lab sets their colour and
# strength from the clock); the values here are the nominal scene (lamps on, no daylight). No shadows (they cost
# ~10x on the CPU renderer).
LIGHTS = (
    LightSpec("window", WINDOW_LIGHT_DIRECTION, 0.0, 0.15),
    LightSpec("lamp", LAMP_DIRECTION, LAMP_DIFFUSE, 0.15),
)
HEADLIGHT_AMBIENT = AMBIENT_FLOOR + AMBIENT_PER_LIGHT * LAMP_DIFFUSE
HEADLIGHT_DIFFUSE = 0.05

THIRD_PERSON_EYE_M = (2.2, -1.75, 1.7)
THIRD_PERSON_TARGET_M = (0.4, 0.0, 0.42)
THIRD_PERSON_FOVY_DEG = 40.0


class TableArena(composer.Arena):
    """Floor, table with the robot's riser, workspace marker (invisible site), two lights, a third-person camera."""

    def _build(self, name: str = "counting_table", workspace: Workspace = WORKSPACE) -> None:
        super()._build(name=name)
        self._workspace = workspace
        root = self._mjcf_root
        # No shadows and no multisampling: each would multiply the CPU (llvmpipe) render time; the wrist camera
        # blurs like a lens instead (repro.sim.camera.lens_blur), third-person figures are supersampled.
        root.visual.quality.shadowsize = 0
        root.visual.quality.offsamples = 0
        getattr(root.visual, "global").fovy = THIRD_PERSON_FOVY_DEG
        root.visual.headlight.ambient = (HEADLIGHT_AMBIENT,) * 3
        root.visual.headlight.diffuse = (HEADLIGHT_DIFFUSE,) * 3
        root.visual.headlight.specular = (0.0, 0.0, 0.0)
        # Recorded poses are set kinematically; contacts are never needed and only slow `forward`.
        root.option.flag.contact = "disable"
        root.statistic.extent = 2.0  # fixes znear/zfar (scaled by extent) independently of parked bodies
        root.statistic.center = (0.4, 0.0, 0.0)

        root.asset.add("texture", type="skybox", builtin="flat", rgb1=(0.85, 0.86, 0.88), width=8, height=8)
        floor_z = -TABLE_HEIGHT_M
        root.worldbody.add(
            "geom",
            name="floor",
            type="plane",
            pos=(0.4, 0.0, floor_z),
            size=(3.0, 3.0, 0.1),
            rgba=(0.45, 0.45, 0.47, 1),
        )
        x0, x1 = TABLE_X_RANGE_M
        y0, y1 = TABLE_Y_RANGE_M
        # A mottled laminate rather than a flat colour: like a real table top, it gives every wrist view its own
        # background, so that two visits look different even when their balls have the same colour.
        table_texture = root.asset.add(
            "texture", name="table_laminate", type="2d", file=mjcf.Asset(table_texture_png(), ".png")
        )
        self._table_material = root.asset.add(
            "material",
            name="table",
            rgba=(*TABLE_RGB, 1.0),
            specular=0.1,
            shininess=0.1,
            texture=table_texture,
            texrepeat=(1, 1),
            texuniform=False,
        )
        self._table_top = root.worldbody.add(
            "geom",
            name="table_top",
            type="box",
            pos=((x0 + x1) / 2, (y0 + y1) / 2, -TABLE_TOP_THICKNESS_M / 2),
            size=((x1 - x0) / 2, (y1 - y0) / 2, TABLE_TOP_THICKNESS_M / 2),
            material=self._table_material,
        )
        leg_half_height = (TABLE_HEIGHT_M - TABLE_TOP_THICKNESS_M) / 2
        for i, (lx, ly) in enumerate([(x0, y0), (x0, y1), (x1, y0), (x1, y1)]):
            root.worldbody.add(
                "geom",
                name=f"table_leg{i}",
                type="box",
                pos=(lx + np.sign(0.4 - lx) * 0.05, ly - np.sign(ly) * 0.05, floor_z + leg_half_height),
                size=(0.03, 0.03, leg_half_height),
                rgba=(0.3, 0.3, 0.32, 1),
            )
        root.worldbody.add(
            "geom",
            name="pedestal",
            type="box",
            pos=(*PEDESTAL_CENTRE_XY_M, PEDESTAL_HEIGHT_M / 2),
            size=PEDESTAL_HALF_SIZE_M,
            rgba=(0.35, 0.36, 0.38, 1),
        )
        workspaces.add_bbox_site(
            body=root.worldbody,
            lower=(workspace.x_range_m[0], workspace.y_range_m[0], 0.0),
            upper=(workspace.x_range_m[1], workspace.y_range_m[1], 0.001),
            visible=False,
            name="workspace",
        )
        self._lights = tuple(
            root.worldbody.add(
                "light",
                name=spec.name,
                directional=True,
                castshadow=False,
                pos=(0.4, 0.0, 2.0),
                dir=spec.direction,
                diffuse=(spec.diffuse,) * 3,
                specular=(spec.specular,) * 3,
            )
            for spec in LIGHTS
        )
        self._third_person_camera = root.worldbody.add(
            "camera",
            name="third_person",
            pos=THIRD_PERSON_EYE_M,
            xyaxes=look_at_xyaxes(np.array(THIRD_PERSON_EYE_M), np.array(THIRD_PERSON_TARGET_M)),
            fovy=THIRD_PERSON_FOVY_DEG,
        )

    @property
    def workspace(self) -> Workspace:
        """The nominal workspace (the episode's own, shifted by its placement, is `shifted_workspace`)."""
        return self._workspace

    def shifted_workspace(self, offset_m: tuple[float, float]) -> Workspace:
        ws = self._workspace
        return Workspace(
            x_range_m=(ws.x_range_m[0] + offset_m[0], ws.x_range_m[1] + offset_m[0]),
            y_range_m=(ws.y_range_m[0] + offset_m[1], ws.y_range_m[1] + offset_m[1]),
        )

    @property
    def third_person_camera(self) -> mjcf.Element:
        return self._third_person_camera

    def set_offscreen_size(self, width: int, height: int) -> None:
        """Grows the offscreen framebuffer to fit renders of `width` x `height` (before compiling)."""
        g = getattr(self._mjcf_root.visual, "global")
        g.offwidth = max(width, g.offwidth or 0)
        g.offheight = max(height, g.offheight or 0)

    def apply_conditions(
        self, physics: mjcf.Physics, conditions: LabConditions, random_state: np.random.RandomState
    ) -> None:
        """The lab at the episode's time: window and lamp light, room ambient, where the table top sits; plus a
        small per-episode jitter of tint and light. Every value is set, none is carried over."""
        rgb = np.clip(
            np.array(TABLE_RGB) + random_state.uniform(-TABLE_RGB_JITTER, TABLE_RGB_JITTER, 3), 0, 1
        )
        physics.bind(self._table_material).rgba = (*rgb, 1.0)
        diffuse = {"window": conditions.window_diffuse_rgb, "lamp": conditions.lamp_diffuse_rgb}
        for light, spec in zip(self._lights, LIGHTS, strict=True):
            direction = _rotate_small(
                np.array(spec.direction), random_state.uniform(-1, 1, 3) * LIGHT_DIRECTION_JITTER_RAD
            )
            scale = 1.0 + random_state.uniform(-LIGHT_INTENSITY_JITTER, LIGHT_INTENSITY_JITTER)
            bound = physics.bind(light)
            bound.dir = direction / np.linalg.norm(direction)
            bound.diffuse = diffuse[spec.name] * scale
            bound.specular = (spec.specular * float(diffuse[spec.name].max() > 0),) * 3
        physics.model.vis.headlight.ambient[:] = conditions.ambient
        placement = conditions.placement
        x0, x1 = TABLE_X_RANGE_M
        y0, y1 = TABLE_Y_RANGE_M
        top = physics.bind(self._table_top)
        top.pos = (
            (x0 + x1) / 2 + placement.table_offset_m[0],
            (y0 + y1) / 2 + placement.table_offset_m[1],
            -TABLE_TOP_THICKNESS_M / 2,
        )
        half_yaw = np.deg2rad(placement.table_yaw_deg) / 2
        top.quat = (np.cos(half_yaw), 0.0, 0.0, np.sin(half_yaw))


def table_texture_png(size: int = TABLE_TEXTURE_PX, seed: int = TABLE_TEXTURE_SEED) -> bytes:
    """A deterministic mottled grey-scale laminate (multiplied by the table tint): smooth blobs of a few
    centimetres over a faint grain, +-15 % brightness. The same bytes on every run (fixed seed)."""
    import cv2

    rng = np.random.default_rng(seed)
    field = np.zeros((size, size), np.float32)
    for sigma_px, weight in ((6.0, 0.25), (18.0, 0.45), (48.0, 0.30)):  # about 1, 4 and 10 cm blobs
        noise = rng.standard_normal((size, size)).astype(np.float32)
        blob = cv2.GaussianBlur(noise, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT)
        field += weight * blob / (blob.std() + 1e-8)
    field /= field.std() + 1e-8
    grain = rng.standard_normal((size, size)).astype(np.float32)
    shade = 0.85 + 0.07 * np.tanh(field) + 0.015 * grain
    gray = np.clip(shade * 255.0, 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR))
    if not ok:
        raise RuntimeError("could not encode the table texture")
    return buf.tobytes()


def _rotate_small(vector: np.ndarray, rotation_vector: np.ndarray) -> np.ndarray:
    """Rotates `vector` by the axis-angle `rotation_vector` (Rodrigues)."""
    angle = np.linalg.norm(rotation_vector)
    if angle == 0.0:
        return vector
    k = rotation_vector / angle
    return (
        vector * np.cos(angle)
        + np.cross(k, vector) * np.sin(angle)
        + k * np.dot(k, vector) * (1 - np.cos(angle))
    )
