"""The catalogue of experiments: every row, of the paper's Table 1 or not, declared once in `ROWS`.

A row's declaration is all there is to it. From it derive:

- its experiment config: `experiment=<row>` is registered in Hydra's ConfigStore (`register_configs`, called by
  `repro.config` at import), as a `# @package _global_` node that selects the row's model kind
  (`override /model: <kind>`) and sets `row`, `model.pretrained`, `data.curriculum`, `data.joint_shuffle` and
  the row's own `overrides`; a file `conf/experiment/<name>.yaml` of a user's comes first in Hydra's search path;
- the configs' default row list (`grid.rows: ${experiment_rows:}`: the paper's rows, `PAPER_ROWS`);
- its label (`Row.label`), its colour (`Row.colour`), its model kind, its place in every table and figure
  (`ROW_ORDER`, `rows_in(view)`), the tables' design columns;
- its paper value: `repro/reference/paper_table1.csv` lists exactly the paper's rows (`in_paper=True`);
  a variant or a row beyond the paper has none, and the tables print "-".

Adding a row is adding one `Row(...)` to `ROWS` (tests/test_experiments.py shows it in a test).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any

from repro import readings as _readings
from repro.kinds import KINDS

KIND_LABELS = {name: k.label for name, k in KINDS.items()}  # repro/kinds.py
CURRICULUM_LABELS = {"easy_to_hard": "easy→hard", "hard_to_easy": "hard→easy", "random": "random"}
# How Table 1 spells the curricula (plain ASCII arrows, as in the paper's table).
CURRICULUM_TABLE_NAMES = {"easy_to_hard": "Easy->Hard", "hard_to_easy": "Hard->Easy", "random": "Random"}

# The metrics Table 1 reports, as logged at the best checkpoint (lowest validation loss).
ACC = "best/val/final_accuracy"  # accuracy of the final padded step (fraction; the tables print %)
# The figures' accuracy: Table 1's default reading (repro.readings, the last real frame), as every model logs it
# per epoch (CURVE) and at its best checkpoint (READ_ACC); a model with one prediction per sequence logs the same
# number under it as under `val/final_accuracy`.
CURVE = _readings.READINGS[_readings.DEFAULT_READING].history_keys[0]
READ_ACC = f"best/{CURVE}"
MSE = "best/val/joint_mse_x100"  # joint-prediction MSE x10^2 (embodied rows only)

# The tables and figures a row can appear in (`Row.views`, `rows_in`). Every row is in "table1".
VIEWS = (
    "table1",  # Table 1 (repro.reporting.table1): the paper's rows always, other rows once they have runs
    "fig2",  # Fig. 2: embodied vs single image, with and without pretraining (bars, curves, PCA, Grad-CAM)
    "fig3",  # Fig. 3: intact vs shuffled joints
    "fig4",  # Fig. 4: the curricula
    "fig5",  # Fig. 5 a-c, h-k: the unit analyses and dynamics of one model
    "table2",  # Table 2 and Fig. 5 d-g: representational geometry across conditions
)
OTHER_COLOUR = "#777777"  # a row declared without a colour, and names outside the catalogue


@dataclasses.dataclass(frozen=True)
class Row:
    """One row: a model kind, the three factors the paper varies, and where it is shown.

    ``variant_of`` names the paper row it changes (then ``overrides`` holds the config keys that differ from
    it, dotted, e.g. ``{"model.frames_mode": "all_padded"}``); ``in_paper`` marks the paper's own rows."""

    name: str
    model_kind: str  # embodied | single_image | sequence_pooling (conf/model/<kind>.yaml)
    pretrained: bool  # ImageNet AlexNet encoder (Table 1 "Pretrain")
    joint_shuffle: bool = False  # Table 1 "Joint Shuffle" (embodied rows only)
    curriculum: str = "random"  # random | easy_to_hard | hard_to_easy
    colour: str = OTHER_COLOUR  # figures: embodied in blues, vision-only in reds, pretrained darker
    in_paper: bool = False  # a row of the paper's Table 1 (repro/reference/paper_table1.csv lists it)
    variant_of: str | None = None
    overrides: Mapping[str, Any] = dataclasses.field(default_factory=dict, hash=False)
    views: tuple[str, ...] = ("table1",)
    note: str = ""  # what a variant or a row beyond the paper changes, for its label

    def __post_init__(self) -> None:
        if self.model_kind not in KIND_LABELS:
            raise ValueError(
                f"row {self.name}: unknown model kind {self.model_kind!r}; one of {list(KIND_LABELS)}"
            )
        if self.curriculum not in CURRICULUM_LABELS:
            raise ValueError(f"row {self.name}: unknown curriculum {self.curriculum!r}")
        if unknown := set(self.views) - set(VIEWS):
            raise ValueError(f"row {self.name}: unknown views {sorted(unknown)}; the views are {VIEWS}")

    @property
    def embodied(self) -> bool:
        return self.model_kind == "embodied"

    @property
    def predicts_joints(self) -> bool:
        """Does the row's next-step joint MSE mean anything? Not for a vision-only row, not for a row given
        zeros for its joints (E3-frames, E3-clock: `model.zero_inputs`), whose target is zero too, and not for a
        row whose lambda is 0 (E0-count, E0-frames: no joint head, `model.joint_loss_weight: 0`)."""
        return (
            self.embodied
            and str(self.overrides.get("model.zero_inputs", "none")) == "none"
            and float(self.overrides.get("model.joint_loss_weight", 1.0)) != 0
        )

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
        if self.note:
            bits.append(self.note)
        return f"{self.name} ({', '.join(bits)})"

    def config(self) -> dict[str, Any]:
        """The experiment config node (package `_global_`): the model kind, the factors, the overrides."""
        node: dict[str, Any] = {
            "defaults": [{"override /model": self.model_kind}],
            "row": self.name,
            "model": {"pretrained": self.pretrained},
            "data": {"curriculum": self.curriculum, "joint_shuffle": self.joint_shuffle},
        }
        for dotted, value in self.overrides.items():
            *parents, leaf = dotted.split(".")
            at = node
            for key in parents:
                at = at.setdefault(key, {})
            at[leaf] = value
        return node


_EMB, _IMG, _POOL = "embodied", "single_image", "sequence_pooling"
_E2H, _H2E, _RND = "easy_to_hard", "hard_to_easy", "random"
# The declarations, in the tables' order: Table 1's rows as the paper orders them (E1-E6, V1, V2 random init;
# E7-E12, V3, V4 pretrained), then the rows the paper does not have.
ROWS: tuple[Row, ...] = (
    Row("E1", _EMB, False, False, _E2H, "#7fb9da", True, views=("table1", "fig4")),
    Row("E2", _EMB, False, False, _H2E, "#b7d4ea", True, views=("table1", "fig4")),
    Row("E3", _EMB, False, False, _RND, "#3a78c2", True, views=("table1", "fig2", "fig3", "fig4", "fig5", "table2")),
    Row("E4", _EMB, False, True, _E2H, "#7fb9da", True),
    Row("E5", _EMB, False, True, _H2E, "#b7d4ea", True),
    Row("E6", _EMB, False, True, _RND, "#7fb0e0", True, views=("table1", "fig3", "table2")),
    Row("V1", _IMG, False, colour="#d6453d", in_paper=True, views=("table1", "fig2")),
    Row("V2", _POOL, False, colour="#f08a7e", in_paper=True),
    Row("E7", _EMB, True, False, _E2H, "#2e7ebc", True, views=("table1", "fig4")),
    Row("E8", _EMB, True, False, _H2E, "#5ba3d0", True, views=("table1", "fig4")),
    Row("E9", _EMB, True, False, _RND, "#0b2f6b", True, views=("table1", "fig2", "fig3", "fig4", "table2")),
    Row("E10", _EMB, True, True, _E2H, "#2e7ebc", True),
    Row("E11", _EMB, True, True, _H2E, "#5ba3d0", True),
    Row("E12", _EMB, True, True, _RND, "#3c5a8a", True, views=("table1", "fig3", "table2")),
    Row("V3", _IMG, True, colour="#7a0c0c", in_paper=True, views=("table1", "fig2")),
    Row("V4", _POOL, True, colour="#b8524a", in_paper=True),
    # Variants of paper rows (the like-with-like comparisons; no paper value).
    Row("V1-allframes", _IMG, False, colour="#e8736b", variant_of="V1", note="loss on every padded frame",
        overrides={"model.frames_mode": "all_padded"}),
    Row("E6-within", _EMB, False, True, _RND, "#a9c9ea", variant_of="E6", note="joints shuffled within the sequence",
        overrides={"data.joint_shuffle_mode": "within_sequence"}),
    # Beyond the paper: how much of the embodied model's counting its joints carry alone (docs/models.md).
    Row("E3-joints", _EMB, False, False, _RND, "#1f3f66", variant_of="E3", note="joints only, no visual stream",
        overrides={"model.visual_stream": False}),
    # The nulls of the claims: E3 with zeros for its joints (frames only), and for its joints and frames (a clock:
    # it can learn only the step number and the training prior).
    Row("E3-frames", _EMB, False, False, _RND, "#5e88b8", variant_of="E3", note="frames only, joints zeroed",
        overrides={"model.zero_inputs": "joints"}),
    Row("E3-clock", _EMB, False, False, _RND, "#999999", variant_of="E3", note="clock only: constant inputs",
        overrides={"model.zero_inputs": "all"}),
    # The authors' earlier pipeline, whose real-data training logs are the package's anchor (docs/anchor.md):
    # its models (repro/models/earlier.py), its 7 z-scored joints and its batches; profile `earlier` is its recipe.
    Row("E0", _EMB, False, False, _RND, "#6a51a3", note="the authors' earlier model",
        overrides={"model._target_": "repro.models.EarlierEmbodiedModel", "model.num_layers": 1,
                   "model.motor_input": "zscore", "data.joint_indices": list(range(7)), "data.batch_size": 16}),
    Row("V0", _IMG, False, colour="#a6611a", note="the authors' earlier single-image CNN, every real frame",
        overrides={"model._target_": "repro.models.EarlierSingleImageClassifier", "model.frames_mode": "all_real",
                   "data.batch_size": 4}),
    # The earlier pipeline's two ablations (`Model_embodiment_ablation.py`): E0 without its joint head (lambda 0,
    # the recorded joints read at every step) and its frames-only model (no joints read at any step, nothing fed
    # back). The same data as E0 (7 joints, batch 16); neither has a joint MSE (`Row.predicts_joints`).
    Row("E0-count", _EMB, False, False, _RND, "#9e9ac8", variant_of="E0",
        note="the earlier ablation: frames and joints, no joint head",
        overrides={"model._target_": "repro.models.EarlierCountingOnlyModel", "model.num_layers": 1,
                   "model.attention_heads": 2, "model.motor_input": "zscore", "model.joint_loss_weight": 0.0,
                   "data.joint_indices": list(range(7)), "data.batch_size": 16}),
    Row("E0-frames", _EMB, False, False, _RND, "#cbc9e2", variant_of="E0",
        note="the earlier ablation: frames only, no joints",
        overrides={"model._target_": "repro.models.EarlierVisualOnlyModel", "model.num_layers": 1,
                   "model.joint_loss_weight": 0.0, "data.joint_indices": list(range(7)), "data.batch_size": 16}),
)  # fmt: skip


def _index(rows: tuple[Row, ...]) -> dict[str, Row]:
    by_name: dict[str, Row] = {}
    for r in rows:
        if r.name in by_name:
            raise ValueError(f"row {r.name} is declared twice in repro.experiments.ROWS")
        if r.variant_of is not None and r.variant_of not in by_name:
            raise ValueError(
                f"row {r.name} is a variant of {r.variant_of!r}, which is not declared before it"
            )
        by_name[r.name] = r
    return by_name


_INDEXED: tuple[tuple[Row, ...], dict[str, Row]] = (ROWS, _index(ROWS))


def _by_name() -> dict[str, Row]:
    """`ROWS` by name; re-read when `ROWS` was extended (a test declaring a row replaces the tuple)."""
    global _INDEXED
    if _INDEXED[0] is not ROWS:
        _INDEXED = (ROWS, _index(ROWS))
    return _INDEXED[1]


def row_order() -> tuple[str, ...]:
    """Every row's name, in the tables' order."""
    return tuple(_by_name())


def paper_rows() -> tuple[str, ...]:
    """The paper's Table 1 rows, in its order (the default `grid.rows`)."""
    return tuple(r.name for r in _by_name().values() if r.in_paper)


def rows_in(view: str) -> tuple[str, ...]:
    """The rows shown in ``view`` (one of `VIEWS`), in the tables' order."""
    if view not in VIEWS:
        raise KeyError(f"{view!r} is not a view; the views are {', '.join(VIEWS)}")
    return tuple(r.name for r in _by_name().values() if view in r.views)


ROW_ORDER: tuple[str, ...] = row_order()  # as declared at import; `row_order()` also sees rows added later
PAPER_ROWS: tuple[str, ...] = paper_rows()


def register_configs(files: Iterable[str] = ()) -> None:
    """Every row as the Hydra config `experiment/<name>` (ConfigStore), so that `experiment=E9` composes the
    row's declaration. ``files``: the names that `conf/experiment/<name>.yaml` files hold; such a file is used
    instead of the declaration (Hydra refuses a file and a stored node of the same name)."""
    from hydra.core.config_store import ConfigStore

    store = ConfigStore.instance()
    skip = set(files)
    stored = store.repo.setdefault("experiment", {})
    declared = _by_name()
    # a row this function stored earlier and that is no longer declared (a catalogue changed at run time, e.g.
    # by a test) leaves the store too, so the options Hydra lists are the catalogue's
    for name in _REGISTERED - set(declared):
        stored.pop(f"{name}.yaml", None)
        _REGISTERED.discard(name)
    for r in declared.values():
        if r.name in skip:
            stored.pop(f"{r.name}.yaml", None)  # registered by an earlier call, before the file existed
            _REGISTERED.discard(r.name)
        else:
            store.store(group="experiment", name=r.name, node=r.config(), package="_global_")
            _REGISTERED.add(r.name)


_REGISTERED: set[str] = set()  # the experiment nodes `register_configs` stored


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
    """The catalogue's row ``name``; a clear error for a name that is not declared."""
    try:
        return _by_name()[name]
    except KeyError:
        raise KeyError(
            f"{name!r} is not a row of the catalogue; the rows are {', '.join(row_order())}"
        ) from None


def row_index(name: str) -> int:
    """Position in the tables' order (rows outside the catalogue, e.g. "custom", sort last)."""
    order = row_order()
    return order.index(name) if name in order else len(order)


def row_label(name: str) -> str:
    found = _by_name().get(name)
    return found.label if found else name


def row_colour(name: str) -> str:
    found = _by_name().get(name)
    return found.colour if found else OTHER_COLOUR


def is_embodied(name: str) -> bool:
    """Whether ``name`` is a row of an embodied model (False for names outside the catalogue)."""
    found = _by_name().get(name)
    return found is not None and found.embodied
