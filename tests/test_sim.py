"""The simulated counting world (repro.sim): composition, episode contents, centring, home view, determinism."""

from __future__ import annotations

import hashlib
import itertools

import cv2
import numpy as np
import pytest

from repro.sim import D435I_COLOR, CountingRecorder, EpisodeRecord, project_points
from repro.sim.arena import WORKSPACE
from repro.sim.balls import BALL_RADIUS_M
from repro.sim.robot import ARM_JOINT_NAMES, MenagerieModelError, panda_mjcf
from repro.sim.task import (
    HOME_JOINT_JITTER_RAD,
    HOME_QPOS,
    MIN_BALL_DISTANCE_M,
    VIEW_DISTANCE_RANGE_M,
    visiting_order,
)

W, H = 160, 120


@pytest.fixture(scope="module")
def recorder():
    with CountingRecorder(width=W, height=H, max_balls=10) as rec:
        yield rec


@pytest.fixture(scope="module")
def three_balls(recorder) -> EpisodeRecord:
    return recorder.record(3, 11)


def frame_hashes(record: EpisodeRecord) -> list[str]:
    return [hashlib.sha256(f.tobytes()).hexdigest() for f in record.frames]


def chroma(rgb: np.ndarray) -> np.ndarray:
    """Colour with brightness divided out, so shading matters less than hue."""
    rgb = np.asarray(rgb, dtype=np.float64)
    return rgb / np.maximum(rgb.sum(axis=-1, keepdims=True), 1e-6)


def ball_mask(frame: np.ndarray, ball_rgb: np.ndarray) -> np.ndarray:
    """Pixels whose hue is nearer the ball's colour than the table's (the table fills most of every frame)."""
    table_rgb = np.median(frame.reshape(-1, 3), axis=0) / 255.0
    c = chroma(frame / 255.0)
    return np.linalg.norm(c - chroma(ball_rgb), axis=-1) < np.linalg.norm(c - chroma(table_rgb), axis=-1)


def test_scene_composes_with_panda_joints_and_wrist_camera(recorder):
    physics, robot = recorder.physics, recorder.task.robot
    model = physics.model
    joint_names = [model.id2name(i, "joint") for i in physics.bind(robot.joints).element_id]
    assert [n.split("/")[-1] for n in joint_names] == list(ARM_JOINT_NAMES)
    cam_id = model.name2id(robot.wrist_camera.full_identifier, "camera")
    assert model.cam_fovy[cam_id] == pytest.approx(D435I_COLOR.fovy_deg)
    assert model.nmesh > 50  # the Menagerie meshes, not a stand-in
    # The camera hangs off the hand: moving joint7 moves it.
    before = physics.data.cam_xpos[cam_id].copy()
    physics.bind(robot.joints[6]).qpos += 0.5
    physics.forward()
    moved = physics.data.cam_xpos[cam_id].copy()
    physics.bind(robot.joints[6]).qpos -= 0.5
    physics.forward()
    assert np.linalg.norm(moved - before) > 0.01


def test_d435i_intrinsics():
    assert D435I_COLOR.fy == pytest.approx(615.0)
    assert D435I_COLOR.fovy_deg == pytest.approx(42.6, abs=0.1)
    assert D435I_COLOR.fovx_deg == pytest.approx(54.9, abs=0.2)
    small = D435I_COLOR.at_size(W, H)
    assert small.fy == pytest.approx(615.0 / 4) and small.cx == pytest.approx((W - 1) / 2)


def test_three_ball_episode_frames_labels_and_joint_limits(recorder, three_balls):
    rec = three_balls
    assert rec.ball_count == 3
    assert rec.frames.shape == (4, H, W, 3) and rec.frames.dtype == np.uint8
    assert rec.labels.tolist() == [0, 1, 2, 3] and rec.labels.dtype == np.int64
    assert rec.joints.shape == (4, 7) and rec.joints.dtype == np.float64
    assert rec.ball_positions_m.shape == (3, 3) and rec.ball_rgb.shape == (3, 3)
    limits = recorder.physics.model.jnt_range[recorder.physics.bind(recorder.task.robot.joints).element_id]
    assert np.all(rec.joints >= limits[:, 0]) and np.all(rec.joints <= limits[:, 1])
    assert np.all(np.abs(rec.joints[0] - HOME_QPOS) <= HOME_JOINT_JITTER_RAD)
    assert np.isnan(rec.visited_ball_px[0]).all() and np.isfinite(rec.visited_ball_px[1:]).all()
    # Every visit is a different pose, and none is the home pose.
    assert np.min(np.abs(np.diff(rec.joints, axis=0)).max(axis=1)) > 0.05
    assert np.all((rec.ball_rgb >= 0) & (rec.ball_rgb <= 1))


@pytest.mark.parametrize("ball_count,seed", [(3, 11), (6, 5), (10, 2)])
def test_visited_ball_is_centred_in_projection_and_image(recorder, ball_count, seed):
    rec = recorder.record(ball_count, seed)
    centre = np.array([(W - 1) / 2, (H - 1) / 2])
    for k in range(1, ball_count + 1):
        recorder.set_frame_pose(k)
        _, depth = project_points(
            recorder.physics, recorder.task.robot.wrist_camera, rec.ball_positions_m[k - 1], W, H
        )
        lo, hi = VIEW_DISTANCE_RANGE_M
        assert lo - 0.01 < depth[0] < hi + 0.01  # the drawn viewing distance, give or take the centring error
        px = rec.visited_ball_px[k]
        assert np.all(np.abs(px - centre) <= 0.1 * np.array([W, H])), (k, px)
        mask = ball_mask(rec.frames[k], rec.ball_rgb[k - 1])
        u, v = np.round(px).astype(int)
        assert mask[v, u], f"frame {k}: pixel at the projected centre does not have the ball's colour"
        n, labels, _, centroids = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
        blob = labels == labels[v, u]
        # The ball's blob is centred where the projection says, and it is a whole ball of the expected size.
        assert np.linalg.norm(centroids[labels[v, u]] - px) < 1.5, (k, centroids[labels[v, u]], px)
        expected_area = np.pi * (D435I_COLOR.at_size(W, H).fy * BALL_RADIUS_M / depth[0]) ** 2
        assert 0.7 * expected_area < blob.sum() < 1.3 * expected_area, (blob.sum(), expected_area)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_home_frame_shows_every_ball(recorder, seed):
    rec = recorder.record(10, seed)
    recorder.set_frame_pose(0)
    camera = recorder.task.robot.wrist_camera
    uv, depth = project_points(recorder.physics, camera, rec.ball_positions_m, W, H)
    assert np.all(depth > 0.3)
    radius_px = D435I_COLOR.at_size(W, H).fy * BALL_RADIUS_M / depth
    assert (
        np.all(uv - radius_px[:, None] >= 0)
        and np.all(uv[:, 0] + radius_px < W)
        and np.all(uv[:, 1] + radius_px < H)
    )
    # ...and nothing (the robot) hides them: each ball's centre pixel has its colour.
    for (u, v), rgb in zip(np.round(uv).astype(int), rec.ball_rgb, strict=True):
        assert ball_mask(rec.frames[0], rgb)[v, u]


def test_same_seed_same_frames_across_history_and_recorders(recorder):
    first = recorder.record(4, 7)
    recorder.record(9, 123)
    recorder.record(2, (5, 5))
    again = recorder.record(4, 7)
    assert frame_hashes(first) == frame_hashes(again)
    np.testing.assert_array_equal(first.joints, again.joints)
    np.testing.assert_array_equal(first.ball_positions_m, again.ball_positions_m)
    with CountingRecorder(width=W, height=H, max_balls=10) as fresh:
        other = fresh.record(4, 7)
    assert frame_hashes(other) == frame_hashes(first)
    np.testing.assert_array_equal(other.joints, first.joints)
    different = recorder.record(4, 8)
    assert not set(frame_hashes(different)) & set(frame_hashes(first))
    # (SeedSequence pads entropy with zeros, so (7, 0) would equal 7.)
    assert frame_hashes(recorder.record(4, (7, 1))) != frame_hashes(first)


def test_ball_layout_inside_workspace_non_overlapping_in_azimuth_order(recorder):
    for seed in range(6):
        rec = recorder.record(10, 100 + seed)
        pos = rec.ball_positions_m
        assert WORKSPACE.contains(pos, margin_m=BALL_RADIUS_M - 1e-9).all()
        assert np.allclose(pos[:, 2], BALL_RADIUS_M)
        gaps = [np.linalg.norm(a[:2] - b[:2]) for a, b in itertools.combinations(pos, 2)]
        assert min(gaps) >= MIN_BALL_DISTANCE_M
        assert visiting_order(pos).tolist() == list(range(10))  # stored in visiting order: left to right
        assert np.all(np.diff(np.arctan2(pos[:, 1], pos[:, 0])) < 0)


def test_unused_balls_are_parked_out_of_sight(recorder, three_balls):
    recorder.record(3, 11)
    positions = recorder.physics.bind(recorder.task.balls[3].geom).xpos
    assert positions[2] < -1.0


@pytest.mark.parametrize("bad", [0, -1, 11, 2.5, True, "3"])
def test_bad_ball_count_raises(recorder, bad):
    with pytest.raises(ValueError, match="ball_count"):
        recorder.record(bad, 0)
    assert recorder.record(1, 0).frames.shape[0] == 2  # still usable


def test_counts_beyond_ten_with_larger_max_balls():
    with CountingRecorder(width=80, height=60, max_balls=20) as rec:
        out = rec.record(20, 3)
    assert out.frames.shape == (21, 60, 80, 3) and out.labels[-1] == 20
    assert np.all(np.abs(out.visited_ball_px[1:] - [39.5, 29.5]) <= [8, 6])


def test_third_person_view_renders_the_scene(recorder, three_balls):
    image = recorder.render_third_person(200, 150)
    assert image.shape == (150, 200, 3) and image.dtype == np.uint8
    assert image.std() > 20  # robot, table and floor, not a blank frame


def test_missing_menagerie_model_says_to_set_menagerie_root(monkeypatch, tmp_path):
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    with pytest.raises(MenagerieModelError, match="MENAGERIE_ROOT"):
        panda_mjcf()


def _conditions(hour: float, epoch: int = 0, **placement):
    import dataclasses
    import datetime as dt

    from repro.sim.lab import LabWeek

    t = dt.datetime(2025, 6, 21) + dt.timedelta(hours=hour)
    c = LabWeek(seed=0).conditions(t, epoch, dt.datetime(2025, 6, 21))
    if placement:
        c = dataclasses.replace(c, placement=dataclasses.replace(c.placement, **placement))
    return c


def test_the_lab_at_another_time_looks_different_and_the_same_time_looks_the_same():
    with CountingRecorder(W, H, camera_response=None) as raw:
        night = raw.record(4, 7, _conditions(2.0)).frames
        noon = raw.record(4, 7, _conditions(13.0)).frames
        again = raw.record(4, 7, _conditions(13.0)).frames
    assert np.array_equal(noon, again)
    # Without the camera's auto exposure, daylight on top of the lamps is plainly brighter.
    assert noon.mean() > night.mean() + 5


def test_a_reseated_camera_sees_the_visited_ball_off_centre():
    straight = _conditions(13.0, camera_mount_rotation_deg=(0.0, 0.0, 0.0))
    tilted = _conditions(13.0, camera_mount_rotation_deg=(1.5, 0.0, 0.0))
    with CountingRecorder(W, H) as rec:
        a = rec.record(3, 11, straight).visited_ball_px[1:]
        b = rec.record(3, 11, tilted).visited_ball_px[1:]
    shift = np.linalg.norm(b - a, axis=1)
    expected = D435I_COLOR.at_size(W, H).fy * np.tan(np.deg2rad(1.5))  # about 4 px at 160 x 120
    assert np.allclose(shift, expected, rtol=0.25)


def test_balls_come_from_the_handful_at_hand_and_the_wide_view_shows_several():
    conditions = _conditions(13.0)
    with CountingRecorder(W, H, layouts={"cluster": 1.0}) as rec:
        out = rec.record(8, 3, conditions)
    at_hand = conditions.placement.balls_at_hand_rgb
    assert all(np.isclose(at_hand, c).all(axis=1).any() for c in out.ball_rgb)
    assert out.layout == "cluster"
    assert out.visible_balls[0] == 8  # the home view shows every ball
    assert out.visible_balls[1:].max() >= 3  # a visit shows the visited ball among its neighbours
    lo, hi = VIEW_DISTANCE_RANGE_M
    f = D435I_COLOR.at_size(W, H).fy
    assert np.all(out.visited_ball_diameter_px[1:] > 0.04 * f / (hi + 0.02))
    assert np.all(out.visited_ball_diameter_px[1:] < 0.04 * f / (lo - 0.02))


def test_view_distance_and_layouts_are_checked():
    with pytest.raises(ValueError, match="view_distance_m"):
        CountingRecorder(W, H, view_distance_m=(0.8, 0.5))
    with pytest.raises(ValueError, match="layouts"):
        CountingRecorder(W, H, layouts={"spiral": 1.0})


def test_the_closeup_condition_shows_the_visited_ball_about_twice_as_wide(recorder, three_balls):
    """`dataset=closeup` (the frames' positive control): the camera at 0.25-0.35 m instead of 0.55-0.75 m."""
    from repro.config import compose

    cfg = compose("simulate", ["dataset=closeup"])
    assert cfg.dataset.name == "closeup" and list(cfg.dataset.view_distance_m) == [0.25, 0.35]
    assert cfg.dataset.out_dir != compose("simulate", []).dataset.out_dir  # beside the twin, never over it
    with CountingRecorder(W, H, view_distance_m=tuple(cfg.dataset.view_distance_m)) as near:
        close = near.record(3, 11)
    near_px, far_px = close.visited_ball_diameter_px[1:], three_balls.visited_ball_diameter_px[1:]
    assert 1.6 < np.nanmedian(near_px) / np.nanmedian(far_px) < 3.2  # depth 0.30 against 0.65 m on average
    assert close.labels.tolist() == three_balls.labels.tolist()  # the same labels: only the view moves
