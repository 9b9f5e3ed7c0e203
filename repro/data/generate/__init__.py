"""`repro simulate`: record the counting dataset in simulation and write it in the real data's format; this
module is the driver (`simulate`).

The dataset replays a collection log (`repro.data.collection_log`): for `dataset=paper`, one simulated twin of
every real recording (same sample_id, count, start and end time, splits), in a lab whose light and placements
follow the clock of the real week (`repro.sim.lab`, `dataset.conditions`).

Determinism: every recording has its own seed, `[seed, date, time, microseconds]` of its sample_id, so the output
is the same byte for byte whatever the number of worker processes, in whatever order they finish, and for a
recording regenerated alone (`dataset.sample_ids=[...]`). Writes are
atomic (temporary file, then rename) and the sequence JSON is written last, so an interrupted run is
resumed by running the same command again: finished sequences are kept, the rest are recorded.

The parts, one module each: `config` (what to record, `SimulateConfig`), `plan` (one job per recording),
`write` (the real data's format), `worker` (a recording process), `manifest` (`generation.json`, `manifest.json`).
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from repro.data.format import DATA_DIR_NAME, SPLITS_DIR_NAME
from repro.data.generate.config import SimulateConfig
from repro.data.generate.manifest import MANIFEST_FILE, check_out_dir, write_manifest
from repro.data.generate.plan import collection_log, plan_jobs
from repro.data.generate.worker import close_worker, init_worker, record_job
from repro.data.generate.write import atomic_write, is_done, json_bytes, write_split_csvs
from repro.progress import progress_bar


def simulate(cfg: SimulateConfig) -> dict[str, Any]:
    """Generate (or finish generating) the dataset; return its manifest."""
    data_root = cfg.out_dir / DATA_DIR_NAME
    splits_dir = cfg.out_dir / SPLITS_DIR_NAME
    log = collection_log(cfg)
    jobs = plan_jobs(cfg, log)
    cfg.out_dir.mkdir(parents=True, exist_ok=True)
    check_out_dir(cfg)
    pending = [j for j in jobs if not is_done(j, data_root)]
    n_frames_new = sum(j.ball_count + 1 for j in pending)
    t0 = time.perf_counter()
    if pending:
        print(
            f"[simulate] {len(pending)} of {len(jobs)} sequences to record ({n_frames_new} frames, "
            f"{cfg.width}x{cfg.height}) with {cfg.workers} worker(s) into {data_root}",
            flush=True,
        )
        # Fail here, with the message, if the robot model cannot be had (a worker whose initialiser
        # fails only breaks the pool).
        from repro.sim.robot import panda_model_path

        panda_model_path()
        args = [(j, data_root, cfg.jpeg_quality) for j in pending]
        bar = progress_bar(total=len(pending), desc="simulate", unit="seq", disable=not cfg.progress)
        if cfg.workers <= 1:
            init_worker(cfg)
            try:
                for a in args:
                    record_job(a)
                    bar.update()
            finally:
                close_worker()
        else:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(
                cfg.workers,
                mp_context=ctx,
                initializer=init_worker,
                initargs=(cfg,),
            ) as pool:
                for future in as_completed([pool.submit(record_job, a) for a in args]):
                    future.result()
                    bar.update()
        bar.close()
    elapsed = time.perf_counter() - t0
    if cfg.sample_ids:
        everything = plan_jobs(dataclasses.replace(cfg, sample_ids=()), log)
        missing = sum(not is_done(j, data_root) for j in everything)
        if missing:
            print(
                f"[simulate] recorded {len(jobs)} named recording(s) in {elapsed:.1f} s; {missing} of "
                f"{len(everything)} recordings of the log are not in {data_root}, so the split CSVs and the "
                "manifest are written once they all are",
                flush=True,
            )
            return {"sample_ids": list(cfg.sample_ids), "missing": missing}
        jobs = everything
    split_counts = write_split_csvs(log, splits_dir, data_root)
    manifest = write_manifest(cfg, log, jobs, split_counts)
    dataset_hash = manifest["dataset_sha256"]
    if pending:
        timing = {
            "sequences": len(pending),
            "frames": n_frames_new,
            "wall_s": round(elapsed, 2),
            "frames_per_s": round(n_frames_new / elapsed, 2),
            "workers": cfg.workers,
            "size": f"{cfg.width}x{cfg.height}",
        }
        atomic_write(cfg.out_dir / "generation_timing.json", json_bytes(timing))
        print(
            f"[simulate] recorded {len(pending)} sequences / {n_frames_new} frames in {elapsed:.1f} s "
            f"({n_frames_new / elapsed:.1f} frames/s)",
            flush=True,
        )
    else:
        print(
            f"[simulate] {len(jobs)} sequences already present in {data_root}; nothing to record", flush=True
        )
    print(
        f"[simulate] manifest {cfg.out_dir / MANIFEST_FILE} (dataset sha256 {dataset_hash[:16]})", flush=True
    )
    return manifest
