"""The repository's documentation is self-contained: what the docs and the code cite from the official research code
lives in docs/official_code.md, and every citation of it names a section that exists there."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OFFICIAL = ROOT / "docs" / "official_code.md"

# Written in pieces so that this file does not match itself.
FORBIDDEN = (
    "notes" + " §",  # the notes on the official code, a file outside the repository
    "shared/" + "reference",  # the folder beside the clone that holds them
    "reference_code_notes" + ".md",
    "collection_log" + ".md",
)

HEADING = re.compile(r"^#{2,6} (§(\d+(?:\.\d+)*) .+)$")
SECTION_REF = re.compile(r"§(\d+(?:\.\d+)*)(?:\s*[-–]\s*§?(\d+(?:\.\d+)*))?")
# `docs/official_code.md §5`, `official_code.md §2-§5`, `official_code.md §6, §7.13` (code comments).
PLAIN_CITATION = re.compile(
    r"official_code\.md\s+(§\d+(?:\.\d+)*(?:\s*,\s*§\d+(?:\.\d+)*|\s*[-–]\s*§?\d+(?:\.\d+)*)*)"
)
# `[official code §1.6](official_code.md#16-split-sizes-per-count)` (docs).
LINK_CITATION = re.compile(r"\[([^\]]*)\]\([^)\s]*official_code\.md(?:#([^)\s]*))?\)")


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation (including §) dropped, spaces -> hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def sections(text: str) -> dict[str, str]:
    """Section number -> anchor of each numbered heading (`## §1.6 Split sizes per count`)."""
    found: dict[str, str] = {}
    for line in text.splitlines():
        m = HEADING.match(line)
        if m:
            if m.group(2) in found:
                raise AssertionError(f"docs/official_code.md: section §{m.group(2)} appears twice")
            found[m.group(2)] = slug(m.group(1))
    return found


def referenced(text: str) -> list[str]:
    """Every section number in a run of references such as `§1.2-§1.4, §7.18` (both ends of a range)."""
    out: list[str] = []
    for m in SECTION_REF.finditer(text):
        out.extend(g for g in m.groups() if g)
    return out


def citation_problems(text: str, known: dict[str, str]) -> list[str]:
    """What is wrong with the citations of docs/official_code.md in `text`, one line each."""
    problems: list[str] = []
    for m in PLAIN_CITATION.finditer(text):
        problems += [f"{m.group(0)!r}: no section §{n}" for n in referenced(m.group(1)) if n not in known]
    for m in LINK_CITATION.finditer(text):
        label, anchor = m.group(1), m.group(2)
        numbers = referenced(label)
        problems += [f"{m.group(0)!r}: no section §{n}" for n in numbers if n not in known]
        if anchor is not None:
            if numbers and numbers[0] in known and anchor != known[numbers[0]]:
                problems.append(f"{m.group(0)!r}: the anchor of §{numbers[0]} is #{known[numbers[0]]}")
            elif not numbers and anchor not in known.values():
                problems.append(f"{m.group(0)!r}: no heading with anchor #{anchor}")
    return problems


def tracked_files() -> list[Path]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: the tracked files are unknown")
    return [ROOT / name for name in out.split("\0") if name and (ROOT / name).is_file()]


def read_text(path: Path) -> str:
    return path.read_bytes().decode("utf-8", errors="replace")


def test_the_checker_finds_what_it_should() -> None:
    known = sections("## §1 Data\n### §1.6 Split sizes per count\n### §7.18 The `1_ball` path fix\n")
    assert known == {"1": "1-data", "1.6": "16-split-sizes-per-count", "7.18": "718-the-1_ball-path-fix"}
    assert referenced("§1.2-§1.4, §7.18") == ["1.2", "1.4", "7.18"]
    assert referenced("§2-5") == ["2", "5"]
    good = (
        "x (docs/official_code.md §1.6, §7.18): y; [official code §1.6](official_code.md#16-split-sizes-per-count),"
        " [§7.18](official_code.md#718-the-1_ball-path-fix), [the page](official_code.md)"
    )
    assert citation_problems(good, known) == []
    assert len(citation_problems("(docs/official_code.md §1.6, §7.9)", known)) == 1  # §7.9 missing
    assert len(citation_problems("docs/official_code.md §1-§2", known)) == 1  # the range's end is missing
    assert len(citation_problems("[official code §1.6](official_code.md#1-data)", known)) == 1  # wrong anchor
    assert len(citation_problems("[official code §8](official_code.md#8-x)", known)) == 1
    assert len(citation_problems("[here](docs/official_code.md#no-such)", known)) == 1
    # A citation of the page at "§N" with a number after it, not the words that follow a comma.
    assert citation_problems("docs/official_code.md §1.6, 11 classes", known) == []


def test_no_tracked_file_cites_material_outside_the_repository() -> None:
    offenders = []
    for path in tracked_files():
        for number, line in enumerate(read_text(path).splitlines(), 1):
            offenders += [f"{path.relative_to(ROOT)}:{number}: {s!r}" for s in FORBIDDEN if s in line]
    assert not offenders, "cite docs/official_code.md instead:\n" + "\n".join(offenders)


def test_every_citation_of_official_code_names_a_section_that_exists() -> None:
    text = OFFICIAL.read_text(encoding="utf-8")
    known = sections(text)
    assert {"1.3", "1.6", "2", "3", "5", "6", "7.1", "7.18", "10"} <= set(known)
    problems = [
        f"docs/official_code.md (a cross-reference): §{n}" for n in referenced(text) if n not in known
    ]
    cited = 0
    for path in tracked_files():
        if path.resolve() == Path(__file__).resolve():
            continue  # its own examples of wrong citations
        content = read_text(path)
        found = citation_problems(content, known)
        problems += [f"{path.relative_to(ROOT)}: {p}" for p in found]
        cited += len(PLAIN_CITATION.findall(content)) + len(LINK_CITATION.findall(content))
    assert not problems, "\n".join(problems)
    assert cited > 50  # the package's docs and comments do cite it (the scan is not reading nothing)


README = ROOT / "README.md"
# Tracked at the top level but not worth a line of the README's tree.
UNLISTED_TOP_LEVEL = {".gitignore", ".gitattributes"}


def what_is_where(text: str) -> dict[str, str]:
    """The README's "What is where" block: path -> what it says about it. The block is the first fenced block after
    the heading; each entry starts at the line's first column with a path, a line that starts with a space goes on
    the entry above it."""
    at = text.index("## What is where")
    start = text.index("```", at)
    body = text[text.index("\n", start) + 1 : text.index("```", start + 3)]
    entries: dict[str, str] = {}
    last = None
    for line in body.splitlines():
        if not line.strip():
            continue
        if line[0].isspace():
            if last is None:
                raise AssertionError(f"README 'What is where': a continuation line opens the block: {line!r}")
            entries[last] += " " + line.strip()
            continue
        path, _, what = line.partition(" ")
        if path in entries:
            raise AssertionError(f"README 'What is where': {path} is named twice")
        entries[path] = what.strip()
        last = path
    return entries


def named_tree() -> set[str]:
    """What the README's tree must name: every tracked top-level file and folder, every config group of conf/
    (a folder), every module and package directly in repro/ (new files inside a package need no line)."""
    top = {p.relative_to(ROOT).parts[0] for p in tracked_files()}
    names = {t + "/" if (ROOT / t).is_dir() else t for t in top - UNLISTED_TOP_LEVEL}
    names |= {f"conf/{p.name}/" for p in (ROOT / "conf").iterdir() if p.is_dir()}
    repro = ROOT / "repro"
    names |= {f"repro/{p.name}" for p in repro.glob("*.py")}
    names |= {f"repro/{p.name}/" for p in repro.iterdir() if (p / "__init__.py").is_file()}
    return names


def test_what_is_where_reads_the_block() -> None:
    text = "# x\n\n## What is where\n\nintro\n\n```\na/     one\n  more of it\nb.py   two\n\n```\n\n```\nc/ no\n```\n"
    assert what_is_where(text) == {"a/": "one more of it", "b.py": "two"}
    with pytest.raises(AssertionError, match="named twice"):
        what_is_where("## What is where\n```\na/ one\na/ two\n```\n")


def test_the_readme_tree_matches_the_repository() -> None:
    entries = what_is_where(README.read_text(encoding="utf-8"))
    missing = sorted(named_tree() - set(entries))
    assert not missing, "README 'What is where' does not name: " + ", ".join(missing)
    absent = sorted(p for p in entries if not (ROOT / p).exists() or p.endswith("/") != (ROOT / p).is_dir())
    assert not absent, (
        "README 'What is where' names what is not in the tree (or a folder without its /): "
        + (", ".join(absent))
    )
    assert all(entries.values()), "every line of README 'What is where' says what its path holds"


MARKDOWN_LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def anchors(text: str) -> set[str]:
    """GitHub's anchor of every heading of a markdown text, fenced blocks left out."""
    found, fenced = set(), False
    for line in text.splitlines():
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and (m := re.match(r"^#{1,6} (.+)$", line)):
            found.add(slug(m.group(1)))
    return found


def test_every_relative_link_of_the_docs_reaches_a_file_and_heading_that_exist() -> None:
    problems, checked = [], 0
    for path in tracked_files():
        if path.suffix != ".md":
            continue
        for m in MARKDOWN_LINK.finditer(read_text(path)):
            target = m.group(1)
            if re.match(r"^[a-z]+:", target):
                continue  # https:, mailto:
            name, _, anchor = target.partition("#")
            dest = (path.parent / name).resolve() if name else path
            checked += 1
            where = f"{path.relative_to(ROOT)}: ({target})"
            if not dest.exists():
                problems.append(f"{where}: no such file")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(read_text(dest)):
                problems.append(f"{where}: no heading with that anchor")
    assert not problems, "\n".join(problems)
    assert checked > 100  # the docs do link (the scan is not reading nothing)
