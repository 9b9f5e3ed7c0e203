"""The package's layers, read from the import statements of repro/ (every `import` and `from ... import`, at
module level or inside a function): each module imports only modules of its own layer or of a lower one, and no
two modules import each other.

The layers, lowest first, follow the data flow (simulate -> dataset -> DataModule -> LightningModule -> MLflow ->
analyses -> tables and claims -> figures), but for the MLflow store: training writes through it, so it sits below
training:

1. base: `repro.config`, `repro.kinds` (the model kinds), `repro.process`, `repro.progress`, `repro.provenance`,
   `repro.readings`, `repro.stats`,
   `repro.aggregate`, `repro.experiments` (the row catalogue), `repro.reference` (the paper's numbers),
   `repro.diskfull` (a full disk in one line), `repro.menagerie` (the Panda's model file and joint limits);
2. sim: the simulator;
3. data: the dataset, its reader, cache and DataModule, the simulation driver, `repro.overrides`;
4. models: the networks;
5. tracking: the MLflow store (`repro.tracking`: the retrying client, a run's identity and key and the settings
   in effect it holds, key migration, a run's lifecycle, the one reader), which training writes through;
6. training: the LightningModule, the Trainer, the callbacks that write a run to the store;
7. runs: the grid (its cells, the sweep, the GPU check, the studies), which reads what training wrote;
8. analysis: jPCA, selectivity, geometry, a run's capture to them (`repro.analysis.captures`);
9. reporting: Table 1 (`repro.reporting.table1`), Table 2 (`repro.reporting.table2`) and the claims
   (`repro.reporting.claims`): the tables and verdicts, from the store's runs (`repro.tracking.reader`) and the
   analyses; it never imports the figure stage;
10. figures: the figure stage, which draws the figures and writes Table 2 and the claims beside them (it may
    import the reporting package, never the other way);
11. commands: `repro.cli`.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

REPRO = Path(__file__).resolve().parents[1] / "repro"

LAYERS: list[tuple[str, tuple[str, ...]]] = [
    ("base", ("repro.config", "repro.kinds", "repro.process", "repro.progress", "repro.provenance", "repro.readings",
              "repro.stats", "repro.aggregate", "repro.experiments", "repro.reference", "repro.diskfull",
              "repro.menagerie")),
    ("sim", ("repro.sim",)),
    ("data", ("repro.data", "repro.overrides")),
    ("models", ("repro.models",)),
    ("tracking", ("repro.tracking",)),
    ("training", ("repro.training",)),
    ("runs", ("repro.grid",)),
    ("analysis", ("repro.analysis",)),
    ("reporting", ("repro.reporting",)),
    ("figures", ("repro.figures",)),
    ("commands", ("repro.cli",)),
]  # fmt: skip


def _module(path: Path, root: Path = REPRO) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path, root: Path = REPRO) -> set[str]:
    """The `repro` modules one file of the package at ``root`` imports (`from repro import x` names `repro.x`
    where `x` is a module, else `repro`)."""
    module = _module(path, root)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.split(".")[0] == "repro")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join([*base, *([node.module] if node.module else [])])
            else:
                name = node.module or ""
            if name.split(".")[0] != "repro":
                continue
            # `from repro.training import convergence` imports the module repro.training.convergence
            for a in node.names:
                sub = root.parent.joinpath(*name.split("."), a.name)
                found.add(f"{name}.{a.name}" if sub.is_dir() or sub.with_suffix(".py").is_file() else name)
    return found - {module}


@functools.cache
def graph() -> dict[str, set[str]]:
    return {_module(p): imports(p) for p in sorted(REPRO.rglob("*.py"))}


def layer(module: str) -> int:
    """The index in `LAYERS` of the layer that holds ``module`` (the package `repro` itself: the base)."""
    if module == "repro":
        return 0
    for i, (_, prefixes) in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return i
    raise AssertionError(f"{module} is in no layer of tests/test_layering.py: add it to LAYERS")


def test_every_import_runs_from_a_higher_layer_to_the_same_or_a_lower_one():
    g = graph()
    assert len(g) > 80 and "repro.training.train" in g["repro.grid.job"]  # the graph is read
    upward = sorted(
        f"{m} ({LAYERS[layer(m)][0]}) imports {t} ({LAYERS[layer(t)][0]})"
        for m, targets in g.items()
        for t in targets
        if layer(t) > layer(m)
    )
    assert not upward, "\n".join(upward)


def test_no_two_modules_import_each_other():
    g = graph()
    mutual = sorted(
        f"{a} <-> {b}" for a, targets in g.items() for b in targets if a < b and a in g.get(b, ())
    )
    assert not mutual, "\n".join(mutual)


def test_an_import_against_the_layers_is_found(tmp_path):
    """The check reads what it should: a data module's function importing the grid, a relative import and
    `from repro import x` are seen, and the grid is a higher layer than the data."""
    pkg = tmp_path / "repro" / "data"
    pkg.mkdir(parents=True)
    (pkg / "bad.py").write_text(
        "from .reader import x\nfrom repro import stats\n\n\ndef f():\n    from repro.grid.cells import grid_cells\n"
    )
    (tmp_path / "repro" / "stats.py").write_text("")
    found = imports(pkg / "bad.py", tmp_path / "repro")
    assert found == {"repro.data.reader", "repro.stats", "repro.grid.cells"}
    assert layer("repro.grid.cells") > layer("repro.data.bad")


def test_the_figures_read_the_papers_table_1_as_table_1_does():
    """`repro.figures.sources.paper_table1` reads repro/reference/paper_table1.csv itself (the figure stage does
    not import Table 1's module): the same accuracy and joint MSE per row and fraction as Table 1's paper columns."""
    import numpy as np

    from repro.figures.sources import paper_table1
    from repro.reference import REFERENCE_DIR
    from repro.reporting.table1.compute import paper_table

    acc, mse = paper_table1()
    table = paper_table(REFERENCE_DIR / "paper_table1.csv")
    assert len(acc) == len(table) > 20
    # NaN (a fraction the paper has no number for) equals NaN here
    np.testing.assert_equal(acc, {(r.row, float(r.fraction)): float(r.paper_acc) for r in table.itertuples()})
    np.testing.assert_equal(mse, {(r.row, float(r.fraction)): float(r.paper_mse) for r in table.itertuples()})
