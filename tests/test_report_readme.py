"""`repro figures` rewrites each paper_figures README but keeps its hand-written run report."""

from __future__ import annotations

from pathlib import Path

from repro.figures.report import HAND_WRITTEN, hand_written

ROOT = Path(__file__).resolve().parents[1]


def test_the_part_from_the_marker_on_is_kept_and_nothing_without_it() -> None:
    text = f"# generated\n\nold table\n\n{HAND_WRITTEN}\n## How these runs were made\n\nby hand\n\n\n"
    assert hand_written(text) == f"\n{HAND_WRITTEN}\n## How these runs were made\n\nby hand\n"
    assert hand_written("# generated only\n") == ""
    regenerated = "# generated again\n" + hand_written(text)
    assert hand_written(regenerated) == hand_written(text)  # a second rewrite keeps the same report


def test_every_committed_run_report_sits_below_the_marker() -> None:
    for readme in (ROOT / "paper_figures").glob("**/README.md"):
        text = readme.read_text()
        if "## How these runs were made" in text:
            assert text.index(HAND_WRITTEN) < text.index("## How these runs were made"), readme
