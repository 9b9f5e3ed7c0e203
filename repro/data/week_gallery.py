"""The week at a glance, for docs/gallery/ (`python -m repro.data.week_gallery [out_dir]`).

- `week_as_recorded_vs_shuffled.png`: one recording from each count block (the middle recording in time of the
  block's main placement epoch), its home frame and its final frame, as recorded and with shuffled conditions.
  The same recordings, seeds and layouts in both halves: only the lab's conditions differ.
- `week_conditions.png`: the lab over the week of the real log: daylight, lamps, cloud cover, the exposure gain
  the camera would need, and the count blocks.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from repro.data.generate.config import SimulateConfig
from repro.data.generate.plan import lab_conditions, plan_jobs

TILE = (256, 192)


def block_examples(jobs) -> list:
    """Per count, the middle recording (in time) of its largest placement epoch."""
    out = []
    for n in sorted({j.ball_count for j in jobs}):
        mine = [j for j in jobs if j.ball_count == n]
        epochs = [j.epoch for j in mine]
        main = max(set(epochs), key=epochs.count)
        block = [j for j in mine if j.epoch == main]
        out.append(block[len(block) // 2])
    return out


def _caption(tile: np.ndarray, text: str) -> np.ndarray:
    tile = tile.copy()
    (w, h), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
    cv2.rectangle(tile, (0, 0), (w + 10, h + 10), (0, 0, 0), -1)
    cv2.putText(tile, text, (5, h + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return tile


def _label_column(text: str, height: int) -> np.ndarray:
    col = np.full((height, 150, 3), 255, np.uint8)
    for i, line in enumerate(text.split("\n")):
        cv2.putText(
            col,
            line,
            (6, height // 2 - 10 + 20 * i),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5,
            (0, 0, 0),
            1,
            cv2.LINE_AA,
        )
    return col


def write_week_gallery(out_dir: Path, seed: int = 0) -> list[Path]:
    from repro.sim import CountingRecorder
    from repro.sim.lab import LabWeek

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    plans = {
        c: {j.sample_id: j for j in plan_jobs(SimulateConfig(out_dir=out_dir, seed=seed, conditions=c))}
        for c in ("as_recorded", "shuffled")
    }
    examples = block_examples(list(plans["as_recorded"].values()))
    lab = LabWeek(seed=seed)
    rows = []
    with CountingRecorder(640, 480) as recorder:
        for condition in ("as_recorded", "shuffled"):
            homes, finals = [], []
            for example in examples:
                job = plans[condition][example.sample_id]
                conditions = lab_conditions(job, lab)
                rec = recorder.record(job.ball_count, list(job.seed), conditions)
                when = job.conditions_time.strftime("%a %H:%M")
                homes.append(
                    _caption(
                        cv2.resize(rec.frames[0], TILE, interpolation=cv2.INTER_AREA),
                        f"{job.ball_count} balls, lab of {when}",
                    )
                )
                finals.append(
                    _caption(
                        cv2.resize(rec.frames[-1], TILE, interpolation=cv2.INTER_AREA),
                        f"final frame, label {job.ball_count}",
                    )
                )
            rows.append(np.hstack([_label_column(f"{condition}\nhome frame", TILE[1]), *homes]))
            rows.append(np.hstack([_label_column(f"{condition}\nfinal frame", TILE[1]), *finals]))
    sheet = np.vstack(rows)
    path = out_dir / "week_as_recorded_vs_shuffled.png"
    cv2.imwrite(str(path), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return [path, write_week_conditions(out_dir, seed)]


def write_week_conditions(out_dir: Path, seed: int = 0) -> Path:
    import datetime as dt

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from repro.data.collection_log import official_log
    from repro.sim.lab import LabWeek

    log = official_log()
    lab = LabWeek(seed=seed)
    t0 = dt.datetime(2025, 6, 20, 12)
    times = [t0 + dt.timedelta(minutes=15 * k) for k in range(int(7 * 24 * 4))]
    conds = [lab.conditions(t, 0, t0) for t in times]
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(11, 4.6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    ax.plot(
        times, [c.daylight for c in conds], color="#e6a100", label="daylight (relative to a clear midday)"
    )
    ax.plot(times, [c.cloud_cover for c in conds], color="#7f8c99", lw=0.8, label="cloud cover")
    ax.fill_between(
        times,
        0,
        [1.0 if c.lamps_on else 0.0 for c in conds],
        color="#3b6fb6",
        alpha=0.12,
        step="post",
        label="lamps on",
    )
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("level")
    ax.legend(loc="upper right", fontsize=8, ncol=3, frameon=False)
    ax.set_title(
        "The lab over the week of the real log (Manchester, 20-26 June 2025), as simulated", fontsize=10
    )
    cmap = plt.get_cmap("tab10")
    bx.scatter(
        [e.start for e in log.entries],
        [e.ball_count for e in log.entries],
        c=[cmap((e.ball_count - 1) % 10) for e in log.entries],
        s=5,
        marker="|",
    )
    bx.set_ylabel("count")
    bx.set_yticks(range(1, 11))
    bx.tick_params(axis="y", labelsize=7)
    bx.set_xlim(times[0], times[-1])
    fig.autofmt_xdate()
    fig.tight_layout()
    path = Path(out_dir) / "week_conditions.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("docs/gallery")
    for p in write_week_gallery(target):
        print(f"{p}  {p.stat().st_size / 1024:.0f} kB")
