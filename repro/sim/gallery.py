"""Image gallery of the simulated set-up, for docs/gallery/ (`python -m repro.sim.gallery [out_dir] [seed]`)."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from repro.sim.camera import project_points
from repro.sim.episode import CountingRecorder

GALLERY_BALL_COUNT = 5
VISIT_FRAMES = (1, 3, 5)
SHEET_TILE = (320, 240)


def _write_png(path: Path, rgb: np.ndarray) -> None:
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise OSError(f"could not write {path}")


def contact_sheet(frames: np.ndarray, labels: np.ndarray, columns: int = 3) -> np.ndarray:
    """Frames tiled row by row at `SHEET_TILE`, each captioned with its label (count so far)."""
    tiles = []
    for frame, label in zip(frames, labels, strict=True):
        tile = cv2.resize(frame, SHEET_TILE, interpolation=cv2.INTER_AREA)
        caption = "home, label 0" if label == 0 else f"visit {label}, label {label}"
        cv2.putText(tile, caption, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(tile, caption, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
    blank = np.full_like(tiles[0], 255)
    tiles += [blank] * (-len(tiles) % columns)
    rows = [np.hstack(tiles[i : i + columns]) for i in range(0, len(tiles), columns)]
    return np.vstack(rows)


def outline_workspace(recorder: CountingRecorder, rgb: np.ndarray) -> np.ndarray:
    """Draws the workspace rectangle into a third-person render (figure annotation, not simulated)."""
    arena = recorder.task.arena
    height, width = rgb.shape[:2]
    corners = arena.workspace.corners_m[[0, 1, 3, 2]]
    uv, _ = project_points(recorder.physics, arena.third_person_camera, corners, width, height)
    out = rgb.copy()
    cv2.polylines(out, [np.round(uv).astype(np.int32)], True, (40, 90, 200), 2, cv2.LINE_AA)
    return out


def write_gallery(out_dir: Path, seed: int = 0) -> list[Path]:
    """Writes the set-up (third person, at home and during a visit), the home frame, visit frames and a contact
    sheet of one `GALLERY_BALL_COUNT`-ball episode; returns the files written."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []

    def write(name: str, rgb: np.ndarray) -> None:
        path = out_dir / name
        _write_png(path, rgb)
        written.append(path)

    with CountingRecorder() as recorder:
        record = recorder.record(GALLERY_BALL_COUNT, seed)
        write("setup_home.png", outline_workspace(recorder, recorder.render_third_person(800, 600)))
        recorder.set_frame_pose(VISIT_FRAMES[1])
        write(
            f"setup_visit{VISIT_FRAMES[1]}.png",
            outline_workspace(recorder, recorder.render_third_person(800, 600)),
        )
        write("wrist_home.png", record.frames[0])
        for k in VISIT_FRAMES:
            write(f"wrist_visit{k}.png", record.frames[k])
        write("episode_contact_sheet.png", contact_sheet(record.frames, record.labels))
    return written


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("docs/gallery")
    for path in write_gallery(target, seed=int(sys.argv[2]) if len(sys.argv) > 2 else 0):
        print(f"{path}  {path.stat().st_size / 1024:.0f} kB")
