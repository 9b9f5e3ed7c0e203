"""The catalogue of the paper's experiments: Table 1's rows, their factors and their labels, in one place.

Everything that lists or describes the rows derives from here: the configs' default row list
(`grid.rows: ${experiment_rows:}`), the tables' order and labels (`repro.grid.table`), the figures' row order,
legends and the "pretrained rows" of their captions (`repro.figures.style`), the paper's comparisons, and the
metric keys the tables and figures read. The experiment files `conf/experiment/<row>.yaml` and the design
columns of `repro/reference/paper_table1.csv` are checked against it (`tests/test_experiments.py`).
"""

from __future__ import annotations

import dataclasses

MODEL_KINDS = ("embodied", "single_image", "sequence_pooling")
CURRICULA = ("random", "easy_to_hard", "hard_to_easy")
KIND_LABELS = {"embodied": "embodied", "single_image": "single image", "sequence_pooling": "sequence pooling"}
CURRICULUM_LABELS = {"easy_to_hard": "easy→hard", "hard_to_easy": "hard→easy", "random": "random"}
# How Table 1 spells the curricula (plain ASCII arrows, as in the paper's table).
CURRICULUM_TABLE_NAMES = {"easy_to_hard": "Easy->Hard", "hard_to_easy": "Hard->Easy", "random": "Random"}

# The metrics Table 1 reports, as logged at the best checkpoint (lowest validation loss).
ACC = "best/val/final_accuracy"  # accuracy of the final padded step (fraction; the tables print %)
MSE = "best/val/joint_mse_x100"  # joint-prediction MSE x10^2 (embodied rows only)


@dataclasses.dataclass(frozen=True)
class Row:
    """One Table 1 row: a model kind and the three factors the paper varies."""

    name: str
    model_kind: str  # embodied | single_image | sequence_pooling
    pretrained: bool  # ImageNet AlexNet encoder (Table 1 "Pretrain")
    joint_shuffle: bool  # Table 1 "Joint Shuffle" (embodied rows only)
    curriculum: str  # random | easy_to_hard | hard_to_easy

    @property
    def embodied(self) -> bool:
        return self.model_kind == "embodied"

    @property
    def baseline(self) -> str:
        """The vision-only baseline's kind ("" for an embodied row), as Table 1's "baseline" column."""
        return "" if self.embodied else self.model_kind

    @property
    def label(self) -> str:
        """ "E9 (embodied, pretrained)" and the like, for legends."""
        bits = [KIND_LABELS[self.model_kind], "pretrained" if self.pretrained else "random init"]
        if self.joint_shuffle:
            bits.append("shuffled joints")
        if self.curriculum != "random":
            bits.append(CURRICULUM_LABELS[self.curriculum])
        return f"{self.name} ({', '.join(bits)})"


def _rows() -> tuple[Row, ...]:
    out = []
    for pretrained, numbers, baselines in (
        (False, range(1, 7), ("V1", "V2")),
        (True, range(7, 13), ("V3", "V4")),
    ):
        for number, (shuffle, curriculum) in zip(
            numbers,
            [(s, c) for s in (False, True) for c in ("easy_to_hard", "hard_to_easy", "random")],
            strict=True,
        ):
            out.append(Row(f"E{number}", "embodied", pretrained, shuffle, curriculum))
        for name, kind in zip(baselines, ("single_image", "sequence_pooling"), strict=True):
            out.append(Row(name, kind, pretrained, False, "random"))
    return tuple(out)


ROWS: tuple[Row, ...] = _rows()  # Table 1's order: E1-E6, V1, V2 (random init), E7-E12, V3, V4 (pretrained)
ROW_ORDER: tuple[str, ...] = tuple(r.name for r in ROWS)
_BY_NAME = {r.name: r for r in ROWS}

# (label, a, b): the paper's comparisons (Results sections A-C); differences are a - b.
COMPARISONS: tuple[tuple[str, str, str], ...] = (
    ("embodied vs single-image, no pretraining", "E3", "V1"),
    ("embodied vs sequence pooling, no pretraining", "E3", "V2"),
    ("embodied vs single-image, pretrained", "E9", "V3"),
    ("embodied vs sequence pooling, pretrained", "E9", "V4"),
    ("intact vs shuffled joints, no pretraining", "E3", "E6"),
    ("intact vs shuffled joints, pretrained", "E9", "E12"),
    ("random vs easy-to-hard, no pretraining", "E3", "E1"),
    ("random vs hard-to-easy, no pretraining", "E3", "E2"),
    ("easy-to-hard vs hard-to-easy, no pretraining", "E1", "E2"),
    ("random vs easy-to-hard, pretrained", "E9", "E7"),
    ("random vs hard-to-easy, pretrained", "E9", "E8"),
    ("pretrained vs not, embodied", "E9", "E3"),
    ("pretrained vs not, single-image", "V3", "V1"),
)


def row(name: str) -> Row:
    """The catalogue's row ``name``; a clear error for a name that is not a Table 1 row."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"{name!r} is not a Table 1 row; the rows are {', '.join(ROW_ORDER)}") from None


def row_index(name: str) -> int:
    """Position in Table 1's order (rows outside the catalogue, e.g. "custom", sort last)."""
    return ROW_ORDER.index(name) if name in _BY_NAME else len(ROW_ORDER)


def row_label(name: str) -> str:
    return _BY_NAME[name].label if name in _BY_NAME else name
