"""The scripted counting episode: home frame, then one frame per visited ball (paper, "Data collection").

A frame's label is the number of balls counted so far, so N balls give N + 1 frames labelled 0..N.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence

import cv2
import numpy as np
from dm_control import mjcf

from repro.sim.camera import PersistentMJCFCamera, project_points
from repro.sim.lab import CameraResponse, LabConditions, nominal_conditions
from repro.sim.task import DEFAULT_MAX_BALLS, VIEW_DISTANCE_RANGE_M, CountingTask

DEFAULT_CAMERA_RESPONSE = CameraResponse()  # auto exposure, white balance, noise; None records raw renders
THIRD_PERSON_MAX_SIZE = (1024, 768)  # largest `render_third_person` image
THIRD_PERSON_SUPERSAMPLING = 2  # figures are rendered at 2x and downsampled (the scene has no multisampling)


@dataclasses.dataclass(frozen=True)
class EpisodeRecord:
    ball_count: int
    frames: np.ndarray  # (N+1, H, W, 3) uint8 RGB, frame 0 = home
    joints: np.ndarray  # (N+1, 7) float64, Franka joint1..joint7, rad
    labels: np.ndarray  # (N+1,) int64, 0..N
    ball_positions_m: np.ndarray  # (N, 3) float64 world positions, in visiting order
    ball_rgb: np.ndarray  # (N, 3) float64 colours in [0, 1], visiting order
    visited_ball_px: (
        np.ndarray
    )  # (N+1, 2) float64 projected (u, v) of the ball visited at that frame; NaN row 0
    visible_balls: np.ndarray  # (N+1,) int64 balls whose centre projects inside the frame
    visited_ball_diameter_px: (
        np.ndarray
    )  # (N+1,) float64 apparent diameter of the visited ball; NaN at frame 0
    layout: str = "scattered"  # the layout family of the episode
    exposure_gain: np.ndarray | None = None  # (N+1,) the auto exposure's gain per frame


@dataclasses.dataclass(frozen=True)
class EpisodeTiming:
    """Wall-clock split of the last `record` call, for the benchmark."""

    plan_s: float  # layout sampling and waypoint IK (inside `CountingTask.initialize_episode`)
    render_s: float  # wrist-camera frames
    total_s: float


def random_state_from_seed(seed: int | Sequence[int]) -> np.random.RandomState:
    """Composer tasks draw from a `RandomState`; feed it from `SeedSequence(seed)` so seeds may be tuples."""
    return np.random.RandomState(np.random.MT19937(np.random.SeedSequence(seed)))


class CountingRecorder:
    """One composed scene and one renderer per process; records many episodes."""

    def __init__(
        self,
        width: int = 640,
        height: int = 480,
        max_balls: int = DEFAULT_MAX_BALLS,
        view_distance_m: tuple[float, float] = VIEW_DISTANCE_RANGE_M,
        layouts: dict[str, float] | None = None,
        camera_response: CameraResponse | None = DEFAULT_CAMERA_RESPONSE,
    ) -> None:
        self._width, self._height = width, height
        self._task = CountingTask(
            max_balls=max_balls,
            wrist_width=width,
            wrist_height=height,
            view_distance_m=view_distance_m,
            layouts=layouts,
        )
        self._camera_response = camera_response
        self._task.arena.set_offscreen_size(*(THIRD_PERSON_SUPERSAMPLING * n for n in THIRD_PERSON_MAX_SIZE))
        self._physics = mjcf.Physics.from_mjcf_model(self._task.root_entity.mjcf_model)
        robot = self._task.robot
        self._wrist_frame = robot.observables.wrist_camera.observation_callable(self._physics)
        self._arm_joints = robot.observables.joint_positions.observation_callable(self._physics)
        self._third_person: dict[tuple[int, int], Callable[[], np.ndarray]] = {}
        self.last_timing: EpisodeTiming | None = None

    @property
    def task(self) -> CountingTask:
        return self._task

    @property
    def physics(self) -> mjcf.Physics:
        return self._physics

    @property
    def max_balls(self) -> int:
        return self._task.max_balls

    def record(
        self, ball_count: int, seed: int | Sequence[int], conditions: LabConditions | None = None
    ) -> EpisodeRecord:
        """Lays out `ball_count` balls from `seed` in the lab as it was under `conditions` (light, placements,
        balls at hand; `repro.sim.lab`; None: the nominal lab) and records the home frame and one frame per visit.

        `seed` (non-negative int or sequence of them) feeds `np.random.SeedSequence`; note that SeedSequence pads
        with zeros, so `(s, 0)` and `s` give the same episode.
        """
        if self._physics is None:
            raise RuntimeError("the recorder is closed")
        start = time.perf_counter()
        self._task.ball_count = ball_count  # validates
        self._task.conditions = conditions or nominal_conditions(self._task.max_balls)
        physics, robot = self._physics, self._task.robot
        # Sensor noise of this episode: its own stream, after everything the task draws.
        seed_words = [int(seed)] if np.isscalar(seed) else [int(v) for v in seed]
        noise_rng = np.random.default_rng([*seed_words, 7368787])
        with physics.reset_context():
            self._task.initialize_episode(physics, random_state_from_seed(seed))
        plan = self._task.plan
        planned = time.perf_counter()

        frames = np.empty((ball_count + 1, self._height, self._width, 3), dtype=np.uint8)
        joints = np.empty((ball_count + 1, 7))
        visited_px = np.full((ball_count + 1, 2), np.nan)
        diameter_px = np.full(ball_count + 1, np.nan)
        visible = np.zeros(ball_count + 1, dtype=np.int64)
        gains = np.ones(ball_count + 1)
        focal = self._task.robot.intrinsics.at_size(self._width, self._height).fy
        render_s = 0.0
        for k in range(ball_count + 1):
            if k > 0:
                robot.set_arm_qpos(physics, plan.visits[k - 1].qpos)
                physics.forward()
            uv, depth = self.project_to_wrist_image(plan.ball_positions_m)
            inside = (depth > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] <= self._width - 0.5)
            inside &= (uv[:, 1] >= -0.5) & (uv[:, 1] <= self._height - 0.5)
            visible[k] = int(inside.sum())
            if k > 0:
                visited_px[k] = uv[k - 1]
                diameter_px[k] = 2 * self._task.balls[0].radius_m * focal / depth[k - 1]
            t0 = time.perf_counter()
            frame = self._wrist_frame()
            if self._camera_response is not None:
                gains[k] = self._camera_response.gains(frame)[0]
                frame = self._camera_response(frame, noise_rng)
            frames[k] = frame
            render_s += time.perf_counter() - t0
            joints[k] = self._arm_joints()
        # Leave the scene at home, as the episode began, for third-person views of the layout.
        robot.set_arm_qpos(physics, plan.home_qpos)
        physics.forward()
        self.last_timing = EpisodeTiming(planned - start, render_s, time.perf_counter() - start)
        return EpisodeRecord(
            ball_count=ball_count,
            frames=frames,
            joints=joints,
            labels=np.arange(ball_count + 1, dtype=np.int64),
            ball_positions_m=plan.ball_positions_m.copy(),
            ball_rgb=plan.ball_rgb.copy(),
            visited_ball_px=visited_px,
            visible_balls=visible,
            visited_ball_diameter_px=diameter_px,
            layout=plan.layout,
            exposure_gain=gains,
        )

    def project_to_wrist_image(self, points_world_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(uv_px, depth_m) of world points in the wrist image (this recorder's size) at the current state."""
        return project_points(
            self._physics, self._task.robot.wrist_camera, points_world_m, self._width, self._height
        )

    def set_frame_pose(self, k: int) -> None:
        """Puts the arm where it was for frame `k` of the last episode (0 = home), e.g. for a third-person view."""
        plan = self._task.plan
        qpos = plan.home_qpos if k == 0 else plan.visits[k - 1].qpos
        self._task.robot.set_arm_qpos(self._physics, qpos)
        self._physics.forward()

    def render_third_person(self, width: int = 640, height: int = 480) -> np.ndarray:
        """RGB view of the current state from the fixed third-person camera (at most 1024 x 768)."""
        if width > THIRD_PERSON_MAX_SIZE[0] or height > THIRD_PERSON_MAX_SIZE[1]:
            raise ValueError(
                f"third-person renders are limited to {THIRD_PERSON_MAX_SIZE}, got {(width, height)}"
            )
        render = self._third_person.get((width, height))
        if render is None:
            s = THIRD_PERSON_SUPERSAMPLING
            camera = PersistentMJCFCamera(
                self._task.arena.third_person_camera, height=s * height, width=s * width
            )
            render = self._third_person[(width, height)] = camera.observation_callable(self._physics)
        return cv2.resize(render(), (width, height), interpolation=cv2.INTER_AREA)

    def close(self) -> None:
        """Frees the physics and its GL context; the recorder is unusable afterwards."""
        if self._physics is not None:
            self._third_person.clear()
            self._wrist_frame = self._arm_joints = None
            self._physics.free()
            self._physics = None

    def __enter__(self) -> CountingRecorder:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
