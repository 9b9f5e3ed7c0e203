"""Recording speed: `python -m repro.sim.bench [--episodes 20] [--repeats 3] [--processes 1]`.

Records episodes of mixed ball counts (1..10, cycling) in one recorder per process and prints frames/s with the
split between waypoint planning (layout sampling + IK) and rendering, per repeat and as the median.
With `--processes 2` the same load runs in two processes at once, as the dataset generator's two workers do.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing as mp
import statistics
import time

from repro.sim.episode import CountingRecorder


@dataclasses.dataclass(frozen=True)
class BenchResult:
    frames: int
    wall_s: float
    cpu_s: float  # this process's CPU time: robust to other load on the machine, unlike wall time
    plan_s: float
    render_s: float

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.wall_s


def run_once(recorder: CountingRecorder, episodes: int, seed_base: int) -> BenchResult:
    frames = 0
    plan_s = render_s = 0.0
    start, cpu_start = time.perf_counter(), time.process_time()
    for i in range(episodes):
        record = recorder.record(1 + i % 10, (seed_base, i))
        frames += len(record.frames)
        plan_s += recorder.last_timing.plan_s
        render_s += recorder.last_timing.render_s
    return BenchResult(frames, time.perf_counter() - start, time.process_time() - cpu_start, plan_s, render_s)


def _worker(args: tuple[int, int, int, int, int]) -> list[BenchResult]:
    width, height, episodes, repeats, worker = args
    with CountingRecorder(width=width, height=height) as recorder:
        recorder.record(3, (999_999, worker))  # warm-up: GL context, shader compilation
        return [run_once(recorder, episodes, 1000 * worker + r) for r in range(repeats)]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--processes", type=int, default=1)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    args = parser.parse_args(argv)

    jobs = [(args.width, args.height, args.episodes, args.repeats, w) for w in range(args.processes)]
    if args.processes == 1:
        per_worker = [_worker(jobs[0])]
    else:
        with mp.get_context("spawn").Pool(args.processes) as pool:
            per_worker = pool.map(_worker, jobs)

    print(
        f"{args.episodes} episodes (counts 1..10 cycling) at {args.width}x{args.height}, {args.processes} process(es)"
    )
    rates, cpu_per_frame = [], []
    for w, results in enumerate(per_worker):
        for r, res in enumerate(results):
            other = res.wall_s - res.plan_s - res.render_s
            print(
                f"  process {w} repeat {r}: {res.frames} frames in {res.wall_s:.2f} s = {res.frames_per_s:5.1f} frames/s"
                f"  (plan/IK {100 * res.plan_s / res.wall_s:4.1f} %, render {100 * res.render_s / res.wall_s:4.1f} %,"
                f" other {100 * other / res.wall_s:4.1f} %; {1000 * res.render_s / res.frames:.1f} ms render/frame,"
                f" {1000 * res.cpu_s / res.frames:.1f} ms CPU/frame)"
            )
            rates.append(res.frames_per_s)
            cpu_per_frame.append(res.cpu_s / res.frames)
    median = statistics.median(rates)
    print(
        f"median: {median:.1f} frames/s per process, {median * args.processes:.1f} frames/s in total;"
        f" {1000 * statistics.median(cpu_per_frame):.1f} ms CPU per frame"
    )


if __name__ == "__main__":
    main()
