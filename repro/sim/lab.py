"""The lab over the week of the real collection: light by the clock, re-placements by block, the camera's response.

The real recordings were made over a week (20-26 June 2025, Manchester), day and night, each ball count in its own
block of time (docs/official_code.md §10). Whatever changed in the lab over that week changed with
the count. This module models those changes from the things a real lab has, each documented in
docs/simulation.md ("The lab over the week"):

- daylight through a window, from the sun's elevation at the lab's latitude and the clock, and a weather draw per
  day (cloud cover) with slow changes within the day;
- ceiling lamps, switched on at dusk and left on overnight, and on during working hours;
- at the start of each placement epoch (every time the count being recorded changes): where the table top sits,
  where the balls' workspace is, how the camera sits in its mount, and which handful of balls is at hand;
- the camera's auto exposure, auto white balance and sensor noise (`CameraResponse`), applied to every frame.

Nothing here knows the ball count: a `LabConditions` is a function of a time, a placement epoch and a seed.
Everything is plain numpy; `repro.sim.arena`, `repro.sim.robot` and `repro.sim.task` apply it to the scene.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math

import numpy as np

from repro.sim.balls import BALL_PALETTE_RGB, BALL_RGB_JITTER

# --- where and when: Manchester (Kilburn building), British Summer Time ------------------------------------------
LATITUDE_DEG = 53.467
LONGITUDE_DEG = -2.234
UTC_OFFSET_H = 1.0  # BST in June

# --- daylight -----------------------------------------------------------------------------------------------------
# Direction the window light travels (world frame: x away from the robot, y to its left, z up): a window on the
# robot's left, light entering at about 35 deg below the horizontal.
WINDOW_LIGHT_DIRECTION = (0.25, -0.80, -0.55)
WINDOW_DIFFUSE_MAX = 0.95  # MuJoCo diffuse of the window light under a clear midday sky
TWILIGHT_END_DEG = -6.0  # civil twilight: no useful daylight below this solar elevation
# Cloud cover (oktas / 8) per day: Manchester late June is mostly cloudy, mean cover about 0.65 (Met Office
# climate averages: about 180 sunshine hours in June out of about 520 daylight hours).
CLOUD_BETA = (2.6, 1.4)
CLOUD_HOURLY_SD = 0.15  # within-day changes, interpolated smoothly between hourly knots
# Kasten & Czeplak (1980): global irradiance under cloud cover c is (1 - 0.75 c^3.4) of the clear-sky value.
CLOUD_KC = (0.75, 3.4)

# --- lamps ---------------------------------------------------------------------------------------------------------
LAMP_DIRECTION = (0.10, 0.15, -1.0)  # ceiling panels above the table, slightly behind-left
LAMP_DIFFUSE = 0.45
LAMP_RGB = (1.0, 0.90, 0.78)  # 4000 K LED panels
LAMP_SWITCH_DAYLIGHT = 0.30  # lamps go on when daylight falls below this (relative to clear midday)
WORKING_HOURS = (8.5, 18.0)  # lamps are also on during working hours on weekdays
AMBIENT_FLOOR = 0.06  # headlight ambient: bounce light from the room, never zero
AMBIENT_PER_LIGHT = 0.16  # ambient added per unit of direct light (walls and ceiling bounce it back)

# --- re-placements at the start of each placement epoch -----------------------------------------------------------
TABLE_SHIFT_M = 0.03  # table top moved by up to +-3 cm in x and y
TABLE_YAW_DEG = 2.0  # and turned by up to +-2 deg
WORKSPACE_SHIFT_M = 0.04  # the area the balls are laid in moved by up to +-4 cm
CAMERA_MOUNT_TILT_DEG = 1.5  # the camera re-seated in its printed mount: up to +-1.5 deg about each axis
BALL_BOX = 4  # the lab's box holds 4 balls of each palette colour; a block uses a handful from it

# --- the camera's automatic response (D435i colour stream: auto exposure and auto white balance on) ---------------
AE_TARGET = 0.42  # mean frame level the auto exposure aims at (0..1)
AE_GAIN_RANGE = (0.55, 3.2)  # exposure x gain limits: dark scenes stay darker, bright ones are pulled down
AWB_STRENGTH = 0.65  # grey-world white balance, not complete: strong casts survive in part
AWB_GAIN_RANGE = (0.7, 1.5)
NOISE_SD_BASE = 1.2  # sensor noise in 8-bit levels at unit gain, growing with the gain
NOISE_SD_PER_GAIN = 1.6


@dataclasses.dataclass(frozen=True)
class Placement:
    """What is re-set at the start of a placement epoch."""

    table_offset_m: tuple[float, float]
    table_yaw_deg: float
    workspace_offset_m: tuple[float, float]
    camera_mount_rotation_deg: tuple[float, float, float]  # rotation vector of the camera in its mount
    balls_at_hand_rgb: np.ndarray  # (n, 3) the handful of balls taken from the box


@dataclasses.dataclass(frozen=True)
class LabConditions:
    """Everything the scene needs to look like the lab at one time, in one placement epoch."""

    time: dt.datetime
    epoch: int
    daylight: float  # window light relative to a clear midday sky, 0..1
    daylight_rgb: tuple[float, float, float]
    cloud_cover: float
    solar_elevation_deg: float
    lamps_on: bool
    placement: Placement

    @property
    def window_diffuse_rgb(self) -> np.ndarray:
        return WINDOW_DIFFUSE_MAX * self.daylight * np.asarray(self.daylight_rgb)

    @property
    def lamp_diffuse_rgb(self) -> np.ndarray:
        return (LAMP_DIFFUSE if self.lamps_on else 0.0) * np.asarray(LAMP_RGB)

    @property
    def ambient(self) -> float:
        direct = WINDOW_DIFFUSE_MAX * self.daylight + (LAMP_DIFFUSE if self.lamps_on else 0.0)
        return AMBIENT_FLOOR + AMBIENT_PER_LIGHT * direct

    def summary(self) -> dict[str, object]:
        """JSON-ready description (written beside each simulated recording)."""
        p = self.placement
        return {
            "time": self.time.isoformat(),
            "epoch": self.epoch,
            "daylight": round(self.daylight, 4),
            "daylight_rgb": [round(v, 4) for v in self.daylight_rgb],
            "cloud_cover": round(self.cloud_cover, 4),
            "solar_elevation_deg": round(self.solar_elevation_deg, 3),
            "lamps_on": self.lamps_on,
            "table_offset_m": [round(v, 5) for v in p.table_offset_m],
            "table_yaw_deg": round(p.table_yaw_deg, 4),
            "workspace_offset_m": [round(v, 5) for v in p.workspace_offset_m],
            "camera_mount_rotation_deg": [round(v, 4) for v in p.camera_mount_rotation_deg],
            "balls_at_hand_rgb": np.round(p.balls_at_hand_rgb, 4).tolist(),
        }


def solar_elevation_deg(time: dt.datetime) -> float:
    """Solar elevation at the lab for a local (BST) clock time; standard declination and hour-angle formulas
    (Cooper 1969 declination, equation of time neglected: under 2 minutes in late June)."""
    doy = time.timetuple().tm_yday
    decl = math.radians(23.44) * math.sin(math.radians(360.0 / 365.0 * (284 + doy)))
    clock_h = time.hour + time.minute / 60 + time.second / 3600 + time.microsecond / 3.6e9
    solar_h = clock_h - UTC_OFFSET_H + LONGITUDE_DEG / 15.0
    hour_angle = math.radians(15.0 * (solar_h - 12.0))
    lat = math.radians(LATITUDE_DEG)
    s = math.sin(lat) * math.sin(decl) + math.cos(lat) * math.cos(decl) * math.cos(hour_angle)
    return math.degrees(math.asin(max(-1.0, min(1.0, s))))


def clear_sky_daylight(elevation_deg: float) -> float:
    """Window light under a clear sky relative to midday (elevation 60 deg), with a civil-twilight tail."""
    if elevation_deg <= TWILIGHT_END_DEG:
        return 0.0
    if elevation_deg <= 0.0:  # twilight: fades from the horizon value to nothing at -6 deg
        return 0.02 * (elevation_deg - TWILIGHT_END_DEG) / -TWILIGHT_END_DEG
    return 0.02 + 0.98 * min(
        1.0, (math.sin(math.radians(elevation_deg)) / math.sin(math.radians(60.0))) ** 1.2
    )


def daylight_rgb(elevation_deg: float, cloud_cover: float) -> tuple[float, float, float]:
    """Colour of the window light: warm near the horizon (about 2500 K), white at height, bluish when overcast
    (overcast skies are about 6500-7500 K). Normalised so the brightest channel is 1."""
    warm = np.array([1.0, 0.66, 0.40])  # ~2500 K
    white = np.array([1.0, 0.95, 0.90])  # ~5500 K direct sun + sky
    overcast = np.array([0.90, 0.95, 1.0])  # ~7000 K
    t = float(np.clip(elevation_deg / 20.0, 0.0, 1.0))
    clear = warm + (white - warm) * t
    rgb = clear + (overcast - clear) * float(np.clip(cloud_cover, 0.0, 1.0)) * (0.4 + 0.6 * t)
    return tuple(float(v) for v in rgb / rgb.max())


class LabWeek:
    """The lab's conditions as a function of time and placement epoch, deterministic from `seed`."""

    def __init__(self, seed: int = 0, max_balls: int = 10) -> None:
        self.seed = int(seed)
        self.max_balls = int(max_balls)

    def _day_rng(self, day: dt.date, salt: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, 52937, salt, day.toordinal()])

    def cloud_cover(self, time: dt.datetime) -> float:
        """Cloud cover: one Beta draw per day plus smooth hourly changes (cosine-interpolated knots)."""
        day = time.date()
        base = float(self._day_rng(day, 1).beta(*CLOUD_BETA))
        knots = self._day_rng(day, 2).normal(0.0, CLOUD_HOURLY_SD, 25)
        h = time.hour + time.minute / 60 + time.second / 3600
        i = int(h)
        w = (1 - math.cos(math.pi * (h - i))) / 2
        return float(np.clip(base + knots[i] * (1 - w) + knots[i + 1] * w, 0.0, 1.0))

    def lamps_on(self, time: dt.datetime, daylight: float) -> bool:
        h = time.hour + time.minute / 60
        working = time.weekday() < 5 and WORKING_HOURS[0] <= h < WORKING_HOURS[1]
        return bool(working or daylight < LAMP_SWITCH_DAYLIGHT)

    def placement(self, epoch: int, epoch_start: dt.datetime) -> Placement:
        """The re-placement at the start of an epoch (seeded by the epoch's start time, so the same epoch of the
        same log always gets the same placement)."""
        rng = np.random.default_rng([self.seed, 60013, int(epoch_start.timestamp() * 1e6)])
        box = np.repeat(BALL_PALETTE_RGB, BALL_BOX, axis=0)
        n = min(self.max_balls, len(box))
        picks = box[rng.choice(len(box), size=n, replace=False)]
        if self.max_balls > len(box):  # counts beyond the box: more balls of the same colours
            picks = np.concatenate([picks, box[rng.integers(len(box), size=self.max_balls - len(box))]])
        picks = np.clip(picks + rng.uniform(-BALL_RGB_JITTER, BALL_RGB_JITTER, picks.shape), 0.0, 1.0)
        return Placement(
            table_offset_m=tuple(float(v) for v in rng.uniform(-TABLE_SHIFT_M, TABLE_SHIFT_M, 2)),
            table_yaw_deg=float(rng.uniform(-TABLE_YAW_DEG, TABLE_YAW_DEG)),
            workspace_offset_m=tuple(float(v) for v in rng.uniform(-WORKSPACE_SHIFT_M, WORKSPACE_SHIFT_M, 2)),
            camera_mount_rotation_deg=tuple(
                float(v) for v in rng.uniform(-CAMERA_MOUNT_TILT_DEG, CAMERA_MOUNT_TILT_DEG, 3)
            ),
            balls_at_hand_rgb=picks,
        )

    def conditions(self, time: dt.datetime, epoch: int, epoch_start: dt.datetime) -> LabConditions:
        elevation = solar_elevation_deg(time)
        cloud = self.cloud_cover(time)
        a, b = CLOUD_KC
        daylight = clear_sky_daylight(elevation) * (1.0 - a * cloud**b)
        return LabConditions(
            time=time,
            epoch=int(epoch),
            daylight=float(daylight),
            daylight_rgb=daylight_rgb(elevation, cloud),
            cloud_cover=cloud,
            solar_elevation_deg=elevation,
            lamps_on=self.lamps_on(time, daylight),
            placement=self.placement(epoch, epoch_start),
        )


def nominal_conditions(max_balls: int = 10) -> LabConditions:
    """Lamps on, no daylight, nothing moved, one ball of each colour in turn: for callers without a log (tests,
    the benchmark, `CountingRecorder.record` without conditions)."""
    box = BALL_PALETTE_RGB[np.arange(max_balls) % len(BALL_PALETTE_RGB)]
    return LabConditions(
        time=dt.datetime(2025, 6, 23, 12, 0, 0),
        epoch=0,
        daylight=0.0,
        daylight_rgb=(1.0, 1.0, 1.0),
        cloud_cover=1.0,
        solar_elevation_deg=0.0,
        lamps_on=True,
        placement=Placement((0.0, 0.0), 0.0, (0.0, 0.0), (0.0, 0.0, 0.0), box.astype(np.float64)),
    )


@dataclasses.dataclass(frozen=True)
class CameraResponse:
    """Auto exposure, auto white balance and sensor noise of the colour stream, applied to a rendered frame.

    The auto exposure scales the frame towards a mean level `AE_TARGET` within the exposure x gain range, so a dim
    scene comes out brighter but noisier and a very dim one stays dark; the white balance pulls the channel means
    towards grey by `AWB_STRENGTH`, so a warm lamp or a blue overcast sky is corrected only in part.
    """

    ae_target: float = AE_TARGET
    ae_gain_range: tuple[float, float] = AE_GAIN_RANGE
    awb_strength: float = AWB_STRENGTH
    awb_gain_range: tuple[float, float] = AWB_GAIN_RANGE
    noise_sd_base: float = NOISE_SD_BASE
    noise_sd_per_gain: float = NOISE_SD_PER_GAIN

    def gains(self, frame: np.ndarray) -> tuple[float, np.ndarray]:
        """(exposure gain, per-channel white-balance gains) the camera would choose for this frame."""
        import cv2

        means = np.asarray(cv2.mean(frame)[:3]) / 255.0 + 1e-6
        luma = float(means @ np.array([0.299, 0.587, 0.114]))
        wb = np.clip((luma / means) ** self.awb_strength, *self.awb_gain_range)
        balanced = float((means * wb) @ np.array([0.299, 0.587, 0.114]))
        exposure = float(np.clip(self.ae_target / balanced, *self.ae_gain_range))
        return exposure, wb

    def __call__(self, frame: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The frame as the camera delivers it; the sensor noise is a window of a fixed bank of Gaussian noise,
        chosen by `rng` (drawing fresh Gaussian noise for every 640 x 480 frame costs more than rendering it)."""
        import cv2

        exposure, wb = self.gains(frame)
        scaled = cv2.transform(frame, np.diag(exposure * wb))  # per-channel gain, rounded and saturated
        sd = self.noise_sd_base + self.noise_sd_per_gain * max(0.0, exposure - 1.0)
        bank = _noise_bank(frame.shape)
        k, dy, dx = (int(v) for v in rng.integers(0, [len(bank), NOISE_BANK_MARGIN, NOISE_BANK_MARGIN]))
        h, w = frame.shape[:2]
        noise = bank[k, dy : dy + h, dx : dx + w]
        out = cv2.addWeighted(scaled, 1.0, noise, sd / NOISE_BANK_SCALE, 0.0, dtype=cv2.CV_16S)
        return np.clip(out, 0, 255).astype(np.uint8)


NOISE_BANK_FRAMES = 4
NOISE_BANK_MARGIN = 64  # windows start anywhere in a 64 x 64 square: 16384 distinct windows per bank frame
NOISE_BANK_SCALE = 16.0  # unit Gaussian noise stored as int16 in 1/16 steps
NOISE_BANK_SEED = 20250620
_NOISE_BANKS: dict[tuple[int, ...], np.ndarray] = {}


def _noise_bank(shape: tuple[int, ...]) -> np.ndarray:
    """(K, H + margin, W + margin, 3) int16 unit Gaussian noise x 16, the same on every run (fixed seed)."""
    key = tuple(shape)
    if key not in _NOISE_BANKS:
        h, w, c = shape
        rng = np.random.default_rng(NOISE_BANK_SEED)
        z = rng.standard_normal((NOISE_BANK_FRAMES, h + NOISE_BANK_MARGIN, w + NOISE_BANK_MARGIN, c))
        _NOISE_BANKS[key] = np.rint(z * NOISE_BANK_SCALE).astype(np.int16)
    return _NOISE_BANKS[key]
