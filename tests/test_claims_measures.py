"""Claims 9 (by data fraction), 10 (Grad-CAM on the visited ball) and 11 (the visual number line) on constructed
evidence, and the pure measures they read (`compute.visited_ball_share`, `compute.ball_in_square`)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from repro.analysis import visual_pca
from repro.figures import ball_attention, compute
from repro.reporting.claims import rules as R
from repro.reporting.claims.catalogue import Claim, claims
from repro.reporting.claims.evidence import Evidence
from repro.reporting.claims.report import evaluate, write_claims
from tests.test_claims import N_SEQ, PAPER, CapturedRun, capture, headline, rotation, run


def claim(number: int, variant: str = "") -> Claim:
    return next(c for c in claims(PAPER) if c.number == number and c.variant.startswith(variant))


def judge(number: int, ev: Evidence, variant: str = "", label: str | None = None) -> R.Outcome:
    c = claim(number, variant)
    return evaluate(c, ev, label if label is not None else c.labels(ev)[0])


# --- the measure of claim 10 -----------------------------------------------------------------------------
def test_visited_ball_share_on_maps_whose_answer_is_known():
    shape = (32, 32)
    mask = compute.ball_mask(shape, (10, 10), 5)
    assert mask.sum() == 21  # the pixel centres within 2.5 px of (10, 10): 1 + 4 + 4 + 4 + 8
    assert compute.visited_ball_share(mask.astype(float), (10, 10), 5) == 1.0  # every bit of mass on the ball
    assert compute.visited_ball_share(np.ones(shape), (10, 10), 5) == pytest.approx(21 / 1024)  # uniform
    half = mask.astype(float)
    half[30, 30] = 21.0  # as much mass on one far pixel as on the whole ball
    assert compute.visited_ball_share(half, (10, 10), 5) == pytest.approx(0.5)
    off = np.zeros(shape)
    off[25:, 25:] = 1.0  # everything elsewhere
    assert compute.visited_ball_share(off, (10, 10), 5) == 0.0
    # a map without mass (Grad-CAM's normalisation of a constant map) is flat: the uniform share
    assert compute.visited_ball_share(np.zeros(shape), (10, 10), 5) == pytest.approx(21 / 1024)
    # the disc is clipped by the frame: a ball centred on the corner pixel keeps its quarter
    assert compute.ball_mask(shape, (0, 0), 5).sum() == 8
    # an ellipse (across 4, down 8): two pixels to the side and four down are on it, one more is not
    ell = compute.ball_mask(shape, (16, 16), (4, 8))
    assert ell[16, 18] and not ell[16, 19] and ell[20, 16] and not ell[21, 16]
    with pytest.raises(ValueError, match="non-negative"):
        compute.visited_ball_share(-np.ones(shape), (10, 10), 5)


def test_a_recorded_ball_lands_where_the_square_resize_puts_it():
    # 640 x 480 -> 64 x 64 (aspect not kept): the image centre stays the centre, an edge stays an edge
    centre, diameter = compute.ball_in_square((319.5, 239.5), 80, (640, 480), 64)
    assert centre == pytest.approx((31.5, 31.5)) and diameter == pytest.approx((8.0, 80 * 64 / 480))
    edge, _ = compute.ball_in_square((-0.5, -0.5), 80, (640, 480), 64)
    assert edge == pytest.approx((-0.5, -0.5))


class Cache:
    """The parts of a `repro.data.cache.FrameCache` that a validation `SequenceDataset` and the sidecars need."""

    def __init__(self, root, counts, size=64):
        self.path, self.image_size = root / "cache", size
        self.ball_count = np.array(counts)
        self.sample_ids = np.array([f"id{i}" for i in range(len(counts))])
        lengths = self.ball_count + 1
        self.offsets = np.concatenate([[0], np.cumsum(lengths)])
        rng = np.random.default_rng(0)
        self.frames = rng.integers(0, 255, (int(self.offsets[-1]), size, size, 3), dtype=np.uint8)
        self.joints = rng.normal(size=(int(self.offsets[-1]), 7)).astype(np.float32)
        self.labels = np.concatenate([np.arange(n + 1) for n in counts])
        self.meta = {"data_root": str(root / "ball_data_collection")}

    def sequence_length(self, i):
        return int(self.offsets[i + 1] - self.offsets[i])


def write_recording(cache: Cache, i: int, centre=(320.0, 200.0), diameter=60.0, sidecar=True) -> None:
    import cv2

    from repro.data.format import image_relpath

    root = Path(cache.meta["data_root"])
    n, sid = int(cache.ball_count[i]), str(cache.sample_ids[i])
    image = root / str(image_relpath(n, sid, n))
    image.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(image), np.zeros((480, 640, 3), np.uint8))
    if sidecar:
        path = ball_attention._sidecar(root, n, sid)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"visited_ball_px": [None] + [list(centre)] * n,
                                    "visited_ball_diameter_px": [None] + [diameter] * n}))  # fmt: skip


def test_visited_balls_from_the_sidecars_and_the_real_data_has_none(tmp_path):
    from repro.data.datamodule import SequenceDataset

    cache = Cache(tmp_path, [2, 3])
    # the validation rows in another order than the cache's
    val = SequenceDataset(cache, np.array([1, 0]), (0, 5), 11)
    assert "ball_data_collection is not here" in ball_attention.visited_balls(
        val
    )  # a cache whose dataset moved away
    for i in (0, 1):
        write_recording(cache, i, sidecar=False)
    assert ball_attention.visited_balls(val) == ball_attention.NO_SIDECAR  # real data: not testable, says why
    write_recording(cache, 1, centre=(100.0, 50.0))
    with pytest.raises(ValueError, match="id0_sim.json: no simulation sidecar"):
        ball_attention.visited_balls(
            val
        )  # one sequence with and one without: a broken dataset, not real data
    write_recording(cache, 0)
    balls = ball_attention.visited_balls(val)
    assert balls[0] == compute.ball_in_square(
        (100.0, 50.0), 60.0, (640, 480), 64
    )  # val index 0 = cache row 1
    assert balls[1] == compute.ball_in_square((320.0, 200.0), 60.0, (640, 480), 64)
    # Grad-CAM of a network on those sequences: one share per sequence and layer, the uniform share beside it
    import torch

    from repro.models import EmbodiedCountingModel

    torch.manual_seed(0)
    shares = compute.visited_ball_shares(EmbodiedCountingModel().eval(), "embodied", val, balls)
    assert list(shares["sample_id"].unique()) == ["id1", "id0"] and len(shares) == 6
    assert shares["share"].between(0, 1).all()
    (c0, d0) = balls[0]
    assert shares["uniform"].iloc[0] == pytest.approx(compute.ball_mask((64, 64), c0, d0).mean())


# --- claim 10 ------------------------------------------------------------------------------------------------
def attention_table(
    runs, shares: dict[tuple[str, str], tuple[float, float]], uniform: float = 0.03
) -> pd.DataFrame:
    """(row, weights) -> (mean share, spread) per sequence, every layer alike."""
    rng = np.random.default_rng(1)
    lines = []
    for r in runs:
        for weights in ball_attention.WEIGHTS:
            mean, spread = shares[(r.row, weights)]
            for layer in R.ATTENTION_LAYERS:
                values = np.clip(mean + spread * rng.standard_normal(N_SEQ), 0, 1)
                lines += [{"run_id": r.run_id, "row": r.row, "seed": r.seed, "weights": weights, "sample_id": f"s{i:03d}",
                           "layer": layer, "share": v, "uniform": uniform} for i, v in enumerate(values)]  # fmt: skip
    return pd.DataFrame(lines, columns=ball_attention.COLUMNS)


ATT_RUNS = [run(r, s, 0.9 if r == "E3" else 0.5) for r in ("E3", "V1") for s in (1, 2)]
FOCUSED = {("E3", "trained"): (0.40, 0.1), ("V1", "trained"): (0.05, 0.03),
           ("E3", "untrained"): (0.03, 0.02), ("V1", "untrained"): (0.03, 0.02)}  # fmt: skip


def test_ball_attention_holds_fails_or_is_met_by_untrained_networks_too():
    out = judge(10, Evidence("c", ATT_RUNS, attention=attention_table(ATT_RUNS, FOCUSED)))
    assert out.verdict == R.REPRODUCED and out.null_verdict == R.NOT_REPRODUCED, out.reason
    assert out.reason.count("(holds)") == 6 and "E3 - V1 share at conv3" in out.reason
    assert "bootstrap" not in out.reason and "2 vs 2 seeds, 242 sequences" in out.reason
    assert "uniform 3.0 %" in out.ours and out.null.startswith("untrained networks: **not reproduced**")
    # E3 spreads its map: below the uniform share on the ball, and below V1
    diffuse = FOCUSED | {("E3", "trained"): (0.01, 0.005), ("V1", "trained"): (0.2, 0.05)}
    out = judge(10, Evidence("c", ATT_RUNS, attention=attention_table(ATT_RUNS, diffuse)))
    # not reproduced, as on untrained networks: uninformative
    assert out.verdict == R.UNINFORMATIVE and out.reason.count("(contradicted)") == 6
    # an untrained network already looks at the ball as much: the trained contrast shows nothing learned
    met = FOCUSED | {
        ("E3", "untrained"): FOCUSED[("E3", "trained")],
        ("V1", "untrained"): FOCUSED[("V1", "trained")],
    }
    out = judge(10, Evidence("c", ATT_RUNS, attention=attention_table(ATT_RUNS, met)))
    assert out.verdict == R.UNINFORMATIVE and out.null_verdict == R.REPRODUCED
    # E3 below its floor: not judged, whatever the maps show
    low = [run("E3", s, 0.6) for s in (1, 2)] + ATT_RUNS[2:]
    out = judge(10, Evidence("c", low, attention=attention_table(low, FOCUSED)))
    assert out.verdict == R.BELOW_FLOOR and "E3 10% 59.9 % vs 70.7 % (-10.7)" in out.floor


def test_ball_attention_is_not_testable_on_real_data_or_without_the_shares():
    out = judge(10, Evidence("real", ATT_RUNS, attention=ball_attention.NO_SIDECAR))
    assert out.verdict == R.NOT_TESTABLE and "the real data has none" in out.reason
    out = judge(10, Evidence("c", ATT_RUNS))
    assert out.verdict == R.NOT_TESTABLE and "make figures CONDITIONS=c" in out.reason
    table = attention_table(ATT_RUNS, FOCUSED)
    out = judge(10, Evidence("c", ATT_RUNS, attention=table[table["run_id"] != "V12"]))
    assert out.verdict == R.NOT_TESTABLE and "V1 10% s2: no trained Grad-CAM shares at conv1" in out.reason


def test_the_shares_are_kept_beside_the_claims_for_the_next_condition(tmp_path):
    table = attention_table(ATT_RUNS, FOCUSED)
    write_claims(tmp_path, {"as_recorded": ATT_RUNS}, None, "as_recorded", PAPER, table)
    assert (tmp_path / "gradcam_shares_as_recorded.csv").is_file()
    # a later figure stage of another condition reads them back, and the reason of one without shares
    paths = write_claims(tmp_path, {"shuffled": ATT_RUNS, "as_recorded": ATT_RUNS}, None, "shuffled", PAPER,
                           "Grad-CAM switched off (FigureOptions.gradcam=False)")  # fmt: skip
    lines = pd.read_csv(paths["claims.csv"]).set_index(["claim", "condition"])
    assert lines.loc[(10, "as_recorded"), "verdict"] == R.REPRODUCED
    assert lines.loc[(10, "shuffled"), "reason"] == "Grad-CAM switched off (FigureOptions.gradcam=False)"
    block = paths["claims.md"].read_text().split("## Claim 10")[1].split("## Claim 11")[0]
    assert "A measure the paper could not compute" in block and "the real data has none" in block


# --- claim 11 ------------------------------------------------------------------------------------------------
def curve(kind: str, seed: int, steps: bool = True) -> dict:
    """A capture (`test_claims.capture`, right on 90 % of the sequences) with encoder features at each
    sequence's final frame whose class means lie on a line, on a U (three quarters of a circle), or nowhere in
    particular."""
    rng = np.random.default_rng(seed)
    cap = capture(0.9, None, 0, steps=steps)
    n = cap["ball_count"].astype(float)
    if kind == "line":
        xy = np.stack([n, 0.1 * rng.standard_normal(N_SEQ)], axis=1)
    elif kind == "U":
        theta = (n - 1) / 9 * 1.5 * math.pi
        xy = 5 * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    else:
        xy = 5 * rng.standard_normal((N_SEQ, 2))
    feats = np.concatenate([xy, 0.05 * rng.standard_normal((N_SEQ, 6))], axis=1) @ rng.normal(size=(8, 16))
    cap |= {"visual_features": feats, "visual_ball_count": cap["ball_count"], "visual_sequence": np.arange(N_SEQ),
            "visual_step": cap["ball_count"]}  # fmt: skip
    return cap


def curve_run(row: str, seed: int, best: str, first: str) -> CapturedRun:
    r = run(row, seed, 0.9)
    steps = r.model_kind == "embodied"
    return dataclasses.replace(
        r, captures={"best": curve(best, seed, steps), "epoch_001": curve(first, seed + 10, steps)}
    )


def test_number_line_for_e3_and_a_u_for_v1_against_the_earliest_capture():
    ok = [curve_run("E3", s, "line", "noise") for s in (1, 2)] + [
        curve_run("V1", s, "U", "noise") for s in (1, 2)
    ]
    out = judge(11, Evidence("c", ok), "E3, V1")
    assert out.verdict == R.REPRODUCED and out.null_verdict != R.REPRODUCED, out.reason
    assert "E3 ordinality ρ 1.00" in out.reason and "E3 - V1 linearity index" in out.reason
    # the statistic is the one Fig. 2d prints (repro.analysis.visual_pca, one place)
    lin = [visual_pca(r.captures["best"], "final")[0].linearity_index_ for r in ok[2:]]
    assert f"V1 linearity index {np.mean(lin):.2f}" in out.reason and max(lin) < R.U_INDEX
    # V1 on a line too: no U, no difference in linearity (its earliest captures on a line as well, so that the
    # null fails every part: not the verdict of the trained runs)
    flat = ok[:2] + [curve_run("V1", s, "line", "line") for s in (1, 2)]
    out = judge(11, Evidence("c", flat), "E3, V1")
    assert out.verdict == R.MIXED and "U-shaped) (contradicted)" in out.reason
    assert "(holds)" in out.reason.split(";")[0]  # E3's ordinality still holds
    # the earliest captures already have the shapes: nothing learned
    early = [curve_run("E3", s, "line", "line") for s in (1, 2)] + [
        curve_run("V1", s, "U", "U") for s in (1, 2)
    ]
    out = judge(11, Evidence("c", early), "E3, V1")
    assert out.verdict == R.UNINFORMATIVE and out.null_verdict == R.REPRODUCED


def test_the_pretrained_number_line_needs_the_weights_and_is_judged_once_they_are_there():
    e3v1 = [curve_run("E3", s, "line", "noise") for s in (1, 2)] + [
        curve_run("V1", s, "U", "noise") for s in (1, 2)
    ]
    out = judge(11, Evidence("c", e3v1), "E9, V3")
    assert out.verdict == R.NOT_TESTABLE and "ImageNet AlexNet weights" in out.reason
    assert "model.weights_path=<file>" in out.reason and "alexnet-owt" in out.reason
    pre = [curve_run("E9", s, "line", "noise") for s in (1, 2)] + [
        curve_run("V3", s, "U", "noise") for s in (1, 2)
    ]
    out = judge(11, Evidence("c", pre), "E9, V3")
    assert out.verdict == R.REPRODUCED and "E9 linearity index 1.00 (≥ 0.9 needed)" in out.reason
    # a U is not "a clear linear trajectory" (the earliest captures fail every part: not the trained verdict)
    bent = [curve_run("E9", s, "U", "U") for s in (1, 2)] + [curve_run("V3", s, "U", "line") for s in (1, 2)]
    assert judge(11, Evidence("c", bent), "E9, V3").verdict == R.MIXED


# --- claim 9 per data fraction -------------------------------------------------------------------------------
def at(fraction: float, runs):
    return [dataclasses.replace(r, fraction=fraction, run_id=f"{r.run_id}@{fraction}") for r in runs]


def test_rotation_has_one_verdict_per_fraction_run_and_says_which_were_not():
    e3 = [run("E3", s, 0.9) for s in (1, 2)]
    head = rotation("official", 0.85, 22.0, 0.7) | {"phase vs count r (50%, official)": (0.85, 0.1),
                                                    "phase slope deg/count (50%, official)": (30.0, 1.0)}  # fmt: skip
    ev = Evidence("c", e3 + at(0.5, e3), headline(head))
    assert judge(9, ev, "10 %").verdict == R.REPRODUCED
    out = judge(9, ev, "50 %")  # r 0.85 is below 0.975 - 0.075 = 0.90: the 10 % value is not the 50 % claim
    assert (
        out.verdict == R.MIXED
        and "phase vs count r (50%, official) ≥ 0.90" in out.reason.split("(contradicted)")[0]
    )
    out = judge(9, ev, "100 %")
    assert out.verdict == R.NOT_TESTABLE and out.reason == "E3 at 100 % data was not run"
    # a fraction run but not learned is below its floor at that fraction only; still learning: provisional there
    unlearned = [dataclasses.replace(r, tags=r.tags | {"convergence": "not learned"}) for r in at(0.5, e3)]
    ev = Evidence("c", e3 + unlearned, headline(head))
    assert judge(9, ev, "50 %").verdict == R.BELOW_FLOOR and judge(9, ev, "10 %").verdict == R.REPRODUCED
    learning = [dataclasses.replace(r, tags=r.tags | {"convergence": "still learning"}) for r in at(0.5, e3)]
    ev = Evidence("c", e3 + learning, headline(head))
    assert judge(9, ev, "50 %").provisional and not judge(9, ev, "10 %").provisional


def test_claims_md_has_one_line_per_fraction_for_claim_9(tmp_path):
    head = pd.DataFrame([{"quantity": q, "ours": t, "baseline": b, "step_matched": t}
                         for q, (t, b) in rotation("official", 0.85, 22.0, 0.7).items()])  # fmt: skip
    md = write_claims(tmp_path, {"c": [run("E3", s, 0.9) for s in (1, 2)]}, head, "c", PAPER)["claims.md"]
    summary = md.read_text().split("\n## ")[0]
    for f, verdict in (("100 %", R.NOT_TESTABLE), ("50 %", R.NOT_TESTABLE), ("10 %", R.REPRODUCED)):
        assert f"terminal phase vs count [{f} data] | **{verdict}** |" in summary
    assert "E3 at 50 % data was not run" in md.read_text()


@dataclasses.dataclass
class ExportedRun(CapturedRun):
    """A run whose exported weights file is on disk (a store would download it)."""

    weights: Path | None = None

    def artifact_file(self, path: str) -> Path:
        assert path == "checkpoints/best.pt" and self.weights is not None
        return self.weights


def test_attention_table_scores_every_sequence_with_the_trained_and_a_seeded_untrained_network(tmp_path):
    import torch
    from omegaconf import OmegaConf

    from repro.config import compose
    from repro.data.datamodule import SequenceDataset
    from repro.training.modules import build_network

    model = OmegaConf.to_container(compose("train", ["profile=smoke", "experiment=V1"]).model, resolve=True)
    torch.manual_seed(123)  # the "trained" weights: another initialisation than the run's seed gives
    net = build_network(model, 11, 2)
    weights = tmp_path / "best.pt"
    torch.save({"kind": model["kind"], "model": model, "max_count": 10, "joint_dim": 2, "epoch": 1,
                "state_dict": net.state_dict()}, weights)  # fmt: skip
    cache = Cache(tmp_path, [1, 2, 3])
    val = SequenceDataset(cache, np.arange(3), (0, 5), 11)
    for i in range(3):
        write_recording(cache, i)
    base = run("V1", 7, 0.5)
    runs = [
        ExportedRun(**{f.name: getattr(base, f.name) for f in dataclasses.fields(base)}, weights=weights),
        run("E3", 1, 0.9),  # no best.pt artifact: left out
    ]
    runs[0] = dataclasses.replace(
        runs[0], params={"data.image_size": "64"}, artifacts=["checkpoints/best.pt"]
    )
    table = ball_attention.attention_table(runs, lambda size: val)
    assert set(table["run_id"]) == {"V17"} and len(table) == 3 * 2 * len(R.ATTENTION_LAYERS)
    assert set(table["weights"]) == set(ball_attention.WEIGHTS)
    again = ball_attention.attention_table(runs, lambda size: val)
    untrained = table[table["weights"] == "untrained"]["share"].to_numpy()
    assert np.array_equal(untrained, again[again["weights"] == "untrained"]["share"].to_numpy())  # seeded
    torch.manual_seed(7)
    seeded = build_network(model, 11, 2).state_dict()
    first = ball_attention._untrained(runs[0]).state_dict()
    assert all(torch.equal(seeded[k], first[k]) for k in seeded)  # the run's seed, no weights loaded
    assert not torch.equal(first[next(iter(first))], net.state_dict()[next(iter(first))])
    assert ball_attention.attention_table(runs, None).startswith("no validation frames")
