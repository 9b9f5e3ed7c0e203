"""`make gpu-check` (repro.grid.gpu_check): without CUDA it says so and exits 2; with `--allow-cpu` it trains
E3 and V1 on tiny data and writes the table of step times, throughput, memory, precision and the grid's
estimate."""

from __future__ import annotations

import json

import pytest
import torch

from repro.grid import gpu_check
from tests.conftest import write_fake_dataset


def test_without_cuda_it_says_so_and_exits_2(monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert gpu_check.main([]) == 2
    assert gpu_check.main(["--probe"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [err[0]] * 2 and "no CUDA device" in err[0] and "--allow-cpu" in err[0]
    assert not (tmp_path / "runs").exists()  # nothing trained, nothing written


def test_a_bad_override_is_one_line_and_exit_2(monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    assert gpu_check.main(["--allow-cpu", "data.imagesize=64"]) == 2
    assert "data.imagesize" in capsys.readouterr().err


def _numbers(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


@pytest.mark.slow  # it trains (the fast tier refuses that)
def test_on_the_cpu_it_writes_the_table(monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    data = write_fake_dataset(tmp_path / "tiny", total=40)  # 10 sequences in the 10 % split
    argv = ["--allow-cpu", "--epochs", "1", "--estimate-steps", "1", f"dataset.out_dir={data}",
            "data.image_size=64", "data.batch_size=4", "data.num_workers=0", "grid.rows=[E3,V1]", "grid.seeds=[2048]",
            "tracking.system_metrics=false"]  # fmt: skip
    assert gpu_check.main(argv) == 0
    out_dir = tmp_path / "runs" / "gpu-check"
    md = (out_dir / "gpu-check.md").read_text()
    assert md in capsys.readouterr().out  # printed as written
    lines = md.splitlines()
    header = lines.index(next(line for line in lines if line.startswith("| model |")))
    assert _numbers(lines[header]) == [
        "model", "device", "precision", "epochs", "steps timed", "median step (s)", "sequences/s", "frames/s",
        "peak GPU memory (MiB)", "peak host memory (MiB)",
    ]  # fmt: skip
    rows = {r[0]: r for r in map(_numbers, lines[header + 2 : header + 4])}
    assert set(rows) == {"E3", "V1"}
    for row in rows.values():
        assert row[1] == "cpu" and row[2] == "32-true" and row[3] == "1"  # the paper profile's precision
        assert row[4] == "2"  # 3 steps of 4 sequences, the first one (warm-up) not timed
        assert all(float(v) > 0 for v in row[5:8]) and float(row[9]) > 0
        assert row[8] == "-"  # no GPU memory on the CPU
    record = json.loads((out_dir / "gpu-check.json").read_text())
    e3 = next(m for m in record["models"] if m["row"] == "E3")
    # 3.3 sequences per step on average (10 over 3 steps), each of one or more frames
    assert e3["frames_per_s"] > e3["sequences_per_s"] > 0
    grid = record["grid"]
    assert grid["runs"] == 2 * 3  # the two rows at the paper's 3 fractions, one seed
    assert grid["slowest_cell"] == "E3-100pct-s2048" and grid["total_s"] > grid["run_s"] > 0
    assert grid["slurm_timeout_min"] >= 10 and grid["slurm_mem_gb"] >= 4
    grid_header = next(line for line in lines if line.startswith("| grid |"))
    assert "| SLURM timeout_min | SLURM mem_gb |" in grid_header
    assert "[grid] estimate on this machine: E3-100pct" in md and "6 runs left" in md


@pytest.mark.parametrize("bad", [["--epochs", "0"], ["--estimate-steps", "0"]])
def test_counts_must_be_positive(bad: list[str]):
    with pytest.raises(SystemExit) as exit_:
        gpu_check.parse_args(bad)
    assert exit_.value.code == 2
