"""Ball layouts: "colored balls ... arranged in various spatial configurations" (paper, Supplementary, "Data
collection"). Each family is a way a person lays a handful of balls on a table; one is drawn per recording.

Every sampler returns (count, 3) ball centres on the table top (z = ball radius) inside the workspace, at least
`min_distance_m` apart, or None when its tries run out (the caller redraws). Each family's parameters are module
constants here and are listed in docs/simulation.md.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from repro.sim.balls import BALL_RADIUS_M

ROW_SPACING_M = (0.07, 0.11)  # centre to centre along a row
GRID_SPACING_M = (0.07, 0.10)
POSITION_JITTER_M = 0.008  # hand placement: nobody lays a perfect row
CLUSTER_SD_M = (0.05, 0.09)  # spread of a loose pile around its centre
ROW_MAX_BEND_DEG = 8.0  # a row laid by hand bends a little


def _inside(workspace, points: np.ndarray, margin_m: float = BALL_RADIUS_M) -> bool:
    return bool(np.all(workspace.contains(points, margin_m)))


def _far_enough(points: np.ndarray, min_distance_m: float) -> bool:
    d = np.linalg.norm(points[:, None, :2] - points[None, :, :2], axis=-1)
    d[np.diag_indices(len(points))] = np.inf
    return bool(d.min() >= min_distance_m) if len(points) > 1 else True


def _on_table(xy: np.ndarray) -> np.ndarray:
    return np.column_stack([xy, np.full(len(xy), BALL_RADIUS_M)])


def scattered(random_state, count, workspace, min_distance_m, tries):
    """Uniform over the workspace, one ball after another, each clear of the ones before."""
    margin = BALL_RADIUS_M
    positions = np.empty((count, 2))
    for i in range(count):
        for _ in range(tries):
            candidate = np.array(
                [
                    random_state.uniform(workspace.x_range_m[0] + margin, workspace.x_range_m[1] - margin),
                    random_state.uniform(workspace.y_range_m[0] + margin, workspace.y_range_m[1] - margin),
                ]
            )
            if i == 0 or np.min(np.linalg.norm(positions[:i] - candidate, axis=1)) >= min_distance_m:
                positions[i] = candidate
                break
        else:
            return None
    return _on_table(positions)


def _centre(random_state, workspace):
    return np.array([random_state.uniform(*workspace.x_range_m), random_state.uniform(*workspace.y_range_m)])


def _laid_by_hand(shape_xy, random_state, workspace, min_distance_m):
    """A centred arrangement put down at a random spot with a little hand jitter; None when it does not fit."""
    xy = shape_xy + _centre(random_state, workspace)
    xy += random_state.uniform(-POSITION_JITTER_M, POSITION_JITTER_M, xy.shape)
    points = _on_table(xy)
    return points if _inside(workspace, points) and _far_enough(points, min_distance_m) else None


def row(random_state, count, workspace, min_distance_m, tries):
    """A hand-laid row in any direction, slightly bent, evenly spaced."""
    for _ in range(tries):
        spacing = random_state.uniform(*ROW_SPACING_M)
        heading = random_state.uniform(0, np.pi)
        bend = np.deg2rad(random_state.uniform(-ROW_MAX_BEND_DEG, ROW_MAX_BEND_DEG))
        steps = np.arange(count) - (count - 1) / 2
        angles = heading + bend * steps / max(1, count - 1)
        xy = np.cumsum(spacing * np.column_stack([np.cos(angles), np.sin(angles)]), axis=0)
        points = _laid_by_hand(xy - xy.mean(axis=0), random_state, workspace, min_distance_m)
        if points is not None:
            return points
    return None


def grid(random_state, count, workspace, min_distance_m, tries):
    """Rows and columns (as square as the count allows), turned by any angle, the last row partly filled."""
    cols = int(np.ceil(np.sqrt(count)))
    cells = np.array([(i % cols, i // cols) for i in range(count)], dtype=np.float64)
    for _ in range(tries):
        spacing = random_state.uniform(*GRID_SPACING_M)
        theta = random_state.uniform(0, np.pi / 2)
        rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
        shape = (cells - cells.mean(axis=0)) * spacing @ rot.T
        points = _laid_by_hand(shape, random_state, workspace, min_distance_m)
        if points is not None:
            return points
    return None


def cluster(random_state, count, workspace, min_distance_m, tries):
    """A loose pile: Gaussian around a centre, each ball clear of the others."""
    for _ in range(max(1, tries // 20)):
        centre = _centre(random_state, workspace)
        sd = random_state.uniform(*CLUSTER_SD_M)
        points = np.empty((count, 2))
        for i in range(count):
            for _ in range(tries):
                candidate = centre + random_state.normal(0.0, sd, 2)
                if not _inside(workspace, _on_table(candidate[None])):
                    continue
                if i == 0 or np.min(np.linalg.norm(points[:i] - candidate, axis=1)) >= min_distance_m:
                    points[i] = candidate
                    break
            else:
                break
        else:
            return _on_table(points)
    return None


LAYOUT_FAMILIES: dict[str, Callable] = {"scattered": scattered, "row": row, "grid": grid, "cluster": cluster}


def sample_layout(family: str, random_state, count: int, workspace, min_distance_m: float, tries: int):
    try:
        sampler = LAYOUT_FAMILIES[family]
    except KeyError:
        raise ValueError(f"unknown layout family {family!r}; known: {', '.join(LAYOUT_FAMILIES)}") from None
    return sampler(random_state, count, workspace, min_distance_m, tries)
