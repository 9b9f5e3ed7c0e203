"""The counting task: composes table, robot and balls; owns each episode's layout, appearance and waypoints.

Paper, Supplementary Material "Data collection": balls (4 cm) lie in a 90 x 60 cm workspace; the robot visits
each ball through predefined waypoints, bringing it to the centre of the wrist camera's view. Here the waypoints
are joint configurations solved by IK when the episode is initialised, so the scripted episode only has to play
them back (see `repro.sim.episode`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from absl import logging as absl_logging
from dm_control import composer, mjcf

from repro.sim import ik
from repro.sim.arena import ROBOT_MOUNT_POS_M, TableArena
from repro.sim.balls import BALL_RADIUS_M, Ball
from repro.sim.camera import D435I_COLOR
from repro.sim.lab import LabConditions, nominal_conditions
from repro.sim.layouts import LAYOUT_FAMILIES, sample_layout
from repro.sim.robot import Panda

DEFAULT_MAX_BALLS = 10

# Home: arm upright, wrist camera 1.15 m above the table and 5 cm in front of the base, looking at (0.60, 0, 0)
# with image-up pointing away from the robot. Found by a search over camera poses (docs/simulation.md): every
# possible ball inside the view with the widest border, no part of the robot in view, reachable by the IK.
HOME_QPOS = np.array([0.0, -0.538, 0.0, -0.619, 0.0, 0.527, 0.785])
HOME_JOINT_JITTER_RAD = 0.01

MIN_BALL_GAP_M = 0.02  # free space between two balls, beyond touching
MIN_BALL_DISTANCE_M = 2 * BALL_RADIUS_M + MIN_BALL_GAP_M
PLACEMENT_TRIES = 200  # per ball, before the layout is restarted
MAX_LAYOUT_ATTEMPTS = 50

# Camera to aim point, drawn per visit (the "height jitter"). The paper's wrist views show "multi-object displays"
# for 4 and 8 balls, in which the balls "occupy minimal visual space" (Results, Grad-CAM; docs/simulation.md,
# "Views"): at 0.55-0.75 m a ball is about 38 px across at 640 x 480 and a view covers about 0.5 x 0.65 m.
VIEW_DISTANCE_RANGE_M = (0.55, 0.75)
CENTRING_ERROR_RANGE_M = (0.002, 0.010)  # aim point offset from the ball centre, horizontal
# Nominal camera tilt from straight down, by the ball's horizontal distance from the base; positive tilts put the
# camera between base and ball looking outwards (far balls), negative ones beyond the ball looking back (near).
TILT_SCHEDULE_RADIUS_M = (0.25, 0.40, 0.70, 0.97)
TILT_SCHEDULE_DEG = (-15.0, 0.0, 5.0, 30.0)
TILT_JITTER_DEG = 5.0
TILT_RETRY_OFFSETS_DEG = (0.0, 10.0, -10.0, 20.0, -20.0, 30.0, -30.0)
TILT_LIMITS_DEG = (-40.0, 45.0)
ARM_CLEARANCE_M = 0.05  # every arm link and the hand stay this high above the table top

PARKING_POSITION_M = (0.4, 0.0, -2.0)  # below the floor, out of every camera's view


@dataclasses.dataclass(frozen=True)
class Visit:
    """One waypoint: the arm configuration that brings a ball to the centre of the wrist view."""

    qpos: np.ndarray  # (7,) rad
    aim_point_m: np.ndarray  # (3,) where the optical axis meets: ball centre plus the centring error
    view_distance_m: float
    tilt_deg: float


@dataclasses.dataclass(frozen=True)
class EpisodePlan:
    home_qpos: np.ndarray  # (7,)
    ball_positions_m: np.ndarray  # (N, 3), visiting order
    ball_rgb: np.ndarray  # (N, 3), visiting order
    visits: tuple[Visit, ...]
    layout: str  # the layout family drawn for this episode


def visiting_order(positions_m: np.ndarray) -> np.ndarray:
    """Indices sorted by azimuth around the robot base, decreasing: a sweep from the robot's left to its right."""
    azimuth = np.arctan2(positions_m[:, 1] - ROBOT_MOUNT_POS_M[1], positions_m[:, 0] - ROBOT_MOUNT_POS_M[0])
    return np.argsort(-azimuth, kind="stable")


class CountingTask(composer.Task):
    """Robot on a table with up to `max_balls` balls; `ball_count` of them are laid out per episode."""

    def __init__(
        self,
        max_balls: int = DEFAULT_MAX_BALLS,
        wrist_width: int = 640,
        wrist_height: int = 480,
        view_distance_m: tuple[float, float] = VIEW_DISTANCE_RANGE_M,
        layouts: dict[str, float] | None = None,
    ) -> None:
        if max_balls < 1:
            raise ValueError(f"max_balls must be at least 1, got {max_balls}")
        lo, hi = (float(v) for v in view_distance_m)
        if not 0.1 <= lo <= hi <= 1.0:
            raise ValueError(
                f"view_distance_m must be [lo, hi] with 0.1 <= lo <= hi <= 1.0 m, got {view_distance_m}"
            )
        self._view_distance_m = (lo, hi)
        weights = dict(layouts) if layouts else dict.fromkeys(LAYOUT_FAMILIES, 1.0)
        unknown = sorted(set(weights) - set(LAYOUT_FAMILIES))
        if unknown or not weights or min(weights.values()) < 0 or sum(weights.values()) <= 0:
            raise ValueError(
                f"layouts must give non-negative weights to some of {', '.join(LAYOUT_FAMILIES)}; got {weights}"
            )
        self._layout_names = tuple(k for k in LAYOUT_FAMILIES if weights.get(k, 0) > 0)
        total = sum(weights[k] for k in self._layout_names)
        self._layout_p = np.array([weights[k] / total for k in self._layout_names])
        self.conditions: LabConditions = nominal_conditions(max_balls)
        self._arena = TableArena()
        self._robot = Panda(intrinsics=D435I_COLOR.at_size(wrist_width, wrist_height))
        self._arena.attach(self._robot).pos = ROBOT_MOUNT_POS_M
        self._balls = tuple(Ball(name=f"ball{i}") for i in range(max_balls))
        for ball in self._balls:
            self._arena.add_free_entity(ball)
        self._arena.set_offscreen_size(wrist_width, wrist_height)
        self._robot.observables.joint_positions.enabled = True
        self._robot.observables.wrist_camera.enabled = True
        self._arm_bodies = tuple(
            b for b in self._robot.mjcf_model.find_all("body") if b.name not in ("link0", "link1")
        )
        self._ball_count = 1
        self._plan: EpisodePlan | None = None

    @property
    def root_entity(self) -> TableArena:
        return self._arena

    @property
    def arena(self) -> TableArena:
        return self._arena

    @property
    def robot(self) -> Panda:
        return self._robot

    @property
    def balls(self) -> tuple[Ball, ...]:
        return self._balls

    @property
    def max_balls(self) -> int:
        return len(self._balls)

    @property
    def ball_count(self) -> int:
        return self._ball_count

    @ball_count.setter
    def ball_count(self, value: int) -> None:
        if (
            isinstance(value, bool)
            or not isinstance(value, int | np.integer)
            or not 1 <= value <= self.max_balls
        ):
            raise ValueError(
                f"ball_count must be an integer from 1 to max_balls={self.max_balls}, got {value!r}"
                " (build the recorder with a larger max_balls for bigger counts)"
            )
        self._ball_count = int(value)

    @property
    def plan(self) -> EpisodePlan:
        """The current episode's home pose, layout and waypoints (set by `initialize_episode`)."""
        if self._plan is None:
            raise RuntimeError("no episode initialised yet")
        return self._plan

    def get_reward(self, physics: mjcf.Physics) -> float:
        return 0.0  # scripted data collection, nothing to reward

    def initialize_episode(self, physics: mjcf.Physics, random_state: np.random.RandomState) -> None:
        """Draws appearance, home pose, ball layout and colours, and solves the visit waypoints.

        Every randomised quantity is drawn here from `random_state` and every one is (re)set, so an episode
        depends on its random state and `self.conditions` (the lab at its time, `repro.sim.lab`) alone, not on
        episodes before it.
        """
        conditions = self.conditions
        self._arena.apply_conditions(physics, conditions, random_state)
        self._robot.set_camera_mount_rotation(physics, conditions.placement.camera_mount_rotation_deg)
        home_qpos = HOME_QPOS + random_state.uniform(-HOME_JOINT_JITTER_RAD, HOME_JOINT_JITTER_RAD, 7)
        at_hand = conditions.placement.balls_at_hand_rgb
        if len(at_hand) < self._ball_count:
            raise ValueError(f"{len(at_hand)} balls at hand for a {self._ball_count}-ball episode")
        # Which of the balls at hand go on the table (in the order they are laid out).
        ball_rgb = at_hand[random_state.permutation(len(at_hand))[: self._ball_count]]
        layout = self._layout_names[int(random_state.choice(len(self._layout_names), p=self._layout_p))]
        workspace = self._arena.shifted_workspace(conditions.placement.workspace_offset_m)
        positions, visits, order = self._plan_layout(physics, random_state, home_qpos, layout, workspace)
        ball_rgb = ball_rgb[order]
        for i, ball in enumerate(self._balls):
            if i < self._ball_count:
                ball.set_pose(physics, position=positions[i], quaternion=np.array([1.0, 0, 0, 0]))
                ball.set_rgb(physics, ball_rgb[i])
            else:
                ball.set_pose(physics, position=PARKING_POSITION_M, quaternion=np.array([1.0, 0, 0, 0]))
                ball.set_rgb(physics, np.full(3, 0.5))
        self._robot.set_arm_qpos(physics, home_qpos)
        self._plan = EpisodePlan(home_qpos, positions, ball_rgb, visits, layout)

    # -- layout and waypoints -------------------------------------------------------------------------------

    def _plan_layout(self, physics, random_state, home_qpos, layout, workspace):
        """Non-overlapping positions of the layout family that all admit a waypoint; in visiting order, with the
        permutation applied to the drawn positions."""
        for _ in range(MAX_LAYOUT_ATTEMPTS):
            positions = sample_layout(
                layout, random_state, self._ball_count, workspace, MIN_BALL_DISTANCE_M, PLACEMENT_TRIES
            )
            if positions is None:
                continue
            order = visiting_order(positions)
            positions = positions[order]
            visits = self._solve_visits(physics, random_state, positions, home_qpos)
            if visits is not None:
                return positions, visits, order
        raise RuntimeError(
            f"no reachable {layout} layout of {self._ball_count} balls in {MAX_LAYOUT_ATTEMPTS} attempts"
        )

    def _solve_visits(self, physics, random_state, positions, home_qpos):
        """Waypoints in visiting order, each IK warm-started from the previous one (the first from home)."""
        limits = self._robot.joint_limits(physics)
        previous = home_qpos
        visits = []
        # A failed IK try is expected and retried; dm_control logs each one as a warning.
        verbosity = absl_logging.get_verbosity()
        absl_logging.set_verbosity(absl_logging.ERROR)
        try:
            for position in positions:
                visit = self._solve_visit(physics, random_state, position, previous, home_qpos, limits)
                if visit is None:
                    return None
                visits.append(visit)
                previous = visit.qpos
        finally:
            absl_logging.set_verbosity(verbosity)
        return tuple(visits)

    def _solve_visit(self, physics, random_state, ball_pos, previous_qpos, home_qpos, limits):
        view_distance = random_state.uniform(*self._view_distance_m)
        error_radius = random_state.uniform(*CENTRING_ERROR_RANGE_M)
        error_angle = random_state.uniform(0.0, 2 * np.pi)
        aim = ball_pos + error_radius * np.array([np.cos(error_angle), np.sin(error_angle), 0.0])
        radial = np.array([aim[0] - ROBOT_MOUNT_POS_M[0], aim[1] - ROBOT_MOUNT_POS_M[1], 0.0])
        radius = np.linalg.norm(radial)
        radial /= radius
        nominal_tilt = np.interp(radius, TILT_SCHEDULE_RADIUS_M, TILT_SCHEDULE_DEG) + random_state.uniform(
            -TILT_JITTER_DEG, TILT_JITTER_DEG
        )
        for offset in TILT_RETRY_OFFSETS_DEG:
            tilt = float(np.clip(nominal_tilt + offset, *TILT_LIMITS_DEG))
            t = np.deg2rad(tilt)
            forward = np.sin(t) * radial + np.array([0.0, 0.0, -np.cos(t)])
            # Image-up points away from the robot, as in the home view.
            target = (aim - view_distance * forward, ik.camera_quat(forward, radial))
            solution = ik.solve_first_feasible(
                physics,
                self._robot.wrist_camera_site,
                self._robot.joints,
                limits,
                [target],
                [previous_qpos, home_qpos],
                is_valid=self._arm_clear_of_table,
            )
            if solution is not None:
                return Visit(solution.qpos, aim, float(view_distance), tilt)
        return None

    def _arm_clear_of_table(self, physics: mjcf.Physics) -> bool:
        return bool(np.min(physics.bind(self._arm_bodies).xpos[:, 2]) > ARM_CLEARANCE_M)
