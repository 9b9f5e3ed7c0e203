"""The lab over the week: light by the clock, re-placements per epoch, the camera's response, layout families."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest

from repro.sim.arena import WORKSPACE
from repro.sim.lab import (
    AE_GAIN_RANGE,
    CameraResponse,
    LabWeek,
    clear_sky_daylight,
    solar_elevation_deg,
)
from repro.sim.layouts import LAYOUT_FAMILIES, sample_layout

JUNE_21 = dt.date(2025, 6, 21)


def at(hour: float, day: dt.date = JUNE_21) -> dt.datetime:
    return dt.datetime.combine(day, dt.time()) + dt.timedelta(hours=hour)


def test_sun_over_manchester_in_late_june():
    # Solar noon is about 13:09 BST; the sun is then 60 deg high (90 - 53.5 + 23.4), and it sets after 21:30.
    noon = max((solar_elevation_deg(at(h / 60)), h / 60) for h in range(10 * 60, 16 * 60))
    assert noon[0] == pytest.approx(59.9, abs=0.3)
    assert 13.0 < noon[1] < 13.3
    assert solar_elevation_deg(at(4.5)) < 0 < solar_elevation_deg(at(5.0))
    assert solar_elevation_deg(at(21.4)) > 0 > solar_elevation_deg(at(21.7))
    assert solar_elevation_deg(at(1.0)) < -6
    assert clear_sky_daylight(solar_elevation_deg(at(1.0))) == 0.0


def test_daylight_lamps_and_weather_follow_the_clock():
    week = LabWeek(seed=0)
    night = week.conditions(at(2.0), 0, at(0.0))
    midday = week.conditions(at(13.0), 0, at(0.0))
    assert night.daylight == 0.0 and night.lamps_on
    assert midday.daylight > 0.05
    assert midday.ambient > night.ambient or not midday.lamps_on
    # Weather: one draw per day, so two days differ and a day is the same whenever asked.
    clouds = [week.cloud_cover(at(12.0, JUNE_21 + dt.timedelta(days=d))) for d in range(7)]
    assert len(set(np.round(clouds, 6))) == 7
    assert week.cloud_cover(at(12.0)) == LabWeek(seed=0).cloud_cover(at(12.0))
    assert week.cloud_cover(at(12.0)) != LabWeek(seed=1).cloud_cover(at(12.0))
    # Saturday: lamps only when it is dark; Monday 10:00: on for the working day.
    assert not week.lamps_on(at(13.0), 0.8)
    assert week.lamps_on(at(10.0, dt.date(2025, 6, 23)), 0.8)


def test_placements_change_between_epochs_and_hold_within_one():
    week = LabWeek(seed=0)
    a1 = week.conditions(at(9.0), 3, at(8.0)).placement
    a2 = week.conditions(at(17.0), 3, at(8.0)).placement
    b = week.conditions(at(9.0), 4, at(8.5)).placement
    assert a1.table_offset_m == a2.table_offset_m and np.array_equal(
        a1.balls_at_hand_rgb, a2.balls_at_hand_rgb
    )
    assert a1.table_offset_m != b.table_offset_m
    assert a1.camera_mount_rotation_deg != b.camera_mount_rotation_deg
    assert a1.balls_at_hand_rgb.shape == (10, 3)
    assert not np.array_equal(a1.balls_at_hand_rgb, b.balls_at_hand_rgb)


def test_lab_conditions_never_see_the_count():
    import inspect

    for fn in (LabWeek.conditions, LabWeek.placement, LabWeek.cloud_cover, LabWeek.lamps_on):
        assert "count" not in " ".join(inspect.signature(fn).parameters)


def test_auto_exposure_brightens_a_dim_frame_within_its_range_and_white_balance_corrects_in_part():
    response = CameraResponse()
    rng = np.random.default_rng(0)
    dim = np.full((48, 64, 3), 40, np.uint8)
    very_dim = np.full((48, 64, 3), 8, np.uint8)
    out = response(dim, rng)
    assert 95 < out.mean() < 120  # pulled towards the 0.42 target (107)
    assert response(very_dim, rng).mean() < 8 * AE_GAIN_RANGE[1] + 2  # the gain runs out: stays dark
    warm = np.zeros((48, 64, 3), np.uint8)
    warm[...] = (150, 100, 60)
    balanced = response(warm, np.random.default_rng(0)).reshape(-1, 3).mean(axis=0)
    assert balanced[0] / balanced[2] < 150 / 60  # the cast is reduced
    assert balanced[0] / balanced[2] > 1.05  # but not removed
    # Noise: the same draw gives the same frame; another draw another one.
    assert np.array_equal(response(dim, np.random.default_rng(3)), response(dim, np.random.default_rng(3)))
    assert not np.array_equal(
        response(dim, np.random.default_rng(3)), response(dim, np.random.default_rng(4))
    )


@pytest.mark.parametrize("family", list(LAYOUT_FAMILIES))
@pytest.mark.parametrize("count", [1, 4, 10])
def test_layout_families_give_valid_layouts(family, count):
    ws = WORKSPACE
    rs = np.random.RandomState(count)
    spreads = []
    for _ in range(10):
        p = sample_layout(family, rs, count, ws, 0.06, 200)
        assert p is not None and p.shape == (count, 3)
        assert ws.contains(p, 0.02).all()
        if count > 1:
            d = np.linalg.norm(p[:, None, :2] - p[None, :, :2], axis=-1)
            assert d[~np.eye(count, dtype=bool)].min() >= 0.06
            spreads.append(np.ptp(p[:, :2], axis=0).max())
    if count == 10 and family == "cluster":
        assert np.median(spreads) < 0.45  # a pile, not a scatter over the 0.9 m workspace
    if count == 10 and family == "row":
        # Collinear: the second principal axis is small.
        centred = p[:, :2] - p[:, :2].mean(axis=0)
        s = np.linalg.svd(centred, compute_uv=False)
        assert s[1] / s[0] < 0.25


def test_unknown_layout_family_is_named():
    with pytest.raises(ValueError, match="unknown layout family 'spiral'"):
        sample_layout("spiral", np.random.RandomState(0), 3, WORKSPACE, 0.06, 10)
