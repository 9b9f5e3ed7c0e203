"""Read a dataset in the real data's format (simulated, or the OSF recordings with the official CSVs).

Paths are built as `data_root / relative_path` (the official loaders open the CSV's cluster-relative
`json_path` verbatim and silently return zeros when that fails, docs/official_code.md §1.3). Anything
inconsistent raises a `DatasetError` that names the file.

Given the dataset's `max_count` and the arm's joint limits (`repro check-data`, the training DataModule), values
out of range are refused too, each naming the file and the value (`Ranges`): a ball count outside
1..max_count, a recording longer than the format's `max_count + 1` frames (`repro.data.format.max_sequence_length`),
a joint angle outside the Panda's limits (`repro.menagerie.panda_joint_limits`; e.g. angles in degrees).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from collections.abc import Iterable
from pathlib import Path, PurePosixPath

import numpy as np
import pandas as pd

from repro.data.errors import DatasetError
from repro.data.format import (
    DATA_DIR_NAME,
    FRAME_KEYS,
    JSON_KEYS,
    N_JOINTS,
    SPLITS_DIR_NAME,
    max_sequence_length,
    parse_collection_time,
    resolve_image_path,
)
from repro.data.splits import SPLITS, VAL, check_split, split_csv_name

REQUIRED_CSV_COLUMNS = ("sample_id", "ball_count")
# Slack on the joint limits for a recorded angle (encoder readings at a limit): 0.01 rad = 0.57 degrees
JOINT_LIMIT_SLACK_RAD = 0.01


@dataclasses.dataclass(frozen=True)
class Ranges:
    """The values a recording may hold: ball counts 1..`max_count` (so at most `max_count + 1` frames) and
    joint angles within `joint_limits` ((7, 2) radians, lower and upper; None: not checked) give or take
    `JOINT_LIMIT_SLACK_RAD`."""

    max_count: int
    joint_limits: np.ndarray | None = None

    @classmethod
    def panda(cls, max_count: int) -> Ranges:
        """Counts up to ``max_count`` and the Menagerie Panda's joint limits (the model the simulator uses)."""
        from repro.menagerie import panda_joint_limits

        return cls(int(max_count), panda_joint_limits())

    def check(self, json_path: Path, ball_count: int, n_frames: int, joints: np.ndarray) -> None:
        """Raise a `DatasetError` naming ``json_path`` and the value for the first value out of range."""
        if not 1 <= ball_count <= self.max_count:
            raise _fail(
                json_path,
                f"ball_count {ball_count} is outside 1..{self.max_count} (dataset.max_count={self.max_count})",
            )
        longest = max_sequence_length(self.max_count)
        if n_frames > longest:
            raise _fail(
                json_path,
                f"{n_frames} frames: longer than the format allows ({longest} frames, ball_count + 1 with "
                f"dataset.max_count={self.max_count})",
            )
        if self.joint_limits is None:
            return
        lo, hi = self.joint_limits[:, 0], self.joint_limits[:, 1]
        outside = (joints < lo - JOINT_LIMIT_SLACK_RAD) | (joints > hi + JOINT_LIMIT_SLACK_RAD)
        if outside.any():
            k, j = (int(i) for i in np.argwhere(outside)[0])
            hint = (
                "; the angles look like degrees, the format's are radians"
                if np.abs(joints).max() > 2 * math.pi
                else ""
            )
            raise _fail(
                json_path,
                f"frame {k} joint{j + 1} = {joints[k, j]:.6g} rad is outside the Panda's limits "
                f"[{lo[j]:.4f}, {hi[j]:.4f}] rad ({int(outside.sum())} value(s) out of range){hint}",
            )


@dataclasses.dataclass(frozen=True)
class Sequence:
    """One counting sequence: N balls, N+1 frames labelled 0..N."""

    sample_id: str
    ball_count: int
    json_path: Path
    image_paths: tuple[Path, ...]
    joints: np.ndarray  # (N+1, 7) float64, rad
    labels: np.ndarray  # (N+1,) int64
    collection_time: str

    @property
    def sequence_length(self) -> int:
        return len(self.image_paths)


@dataclasses.dataclass(frozen=True)
class BallCountingDataset:
    data_root: Path
    splits_dir: Path
    sequences: dict[str, Sequence]  # by sample_id
    splits: dict[str, tuple[str, ...]]  # split -> sample ids, in CSV order

    def split(self, name: str) -> list[Sequence]:
        check_split(name)
        if name not in self.splits:
            raise ValueError(f"split {name!r} was not read; read splits: {', '.join(self.splits)}")
        return [self.sequences[s] for s in self.splits[name]]

    def counts(self, name: str) -> dict[int, int]:
        out: dict[int, int] = {}
        for seq in self.split(name):
            out[seq.ball_count] = out.get(seq.ball_count, 0) + 1
        return dict(sorted(out.items()))

    @property
    def n_frames(self) -> int:
        return sum(s.sequence_length for s in self.sequences.values())

    def fingerprint(self) -> str:
        """Content hash of the split CSVs, the sequence JSONs and every image's bytes.

        Keys the training cache and enters the run key. A simulated dataset's manifest hash covers the image
        bytes too (`repro.data.generate.manifest`) and is used when present; other datasets (the real recordings) are
        hashed here, so an image edited in place, even without a change of size, changes the fingerprint
        (0.9 s for 5235 JPEGs at 640x480 in the page cache, 4.2 s from disk). Memoised per process on the
        files' sizes and modification times.
        """
        manifest = self.data_root.parent / "manifest.json"
        if manifest.is_file():
            try:
                return "manifest:" + json.loads(manifest.read_text())["dataset_sha256"]
            except (KeyError, ValueError):
                pass
        signature = self.stat_signature()
        if signature not in _FINGERPRINTS:
            h = hashlib.sha256()
            for split in sorted(self.splits):
                h.update((self.splits_dir / split_csv_name(split)).read_bytes())
            for sid in sorted(self.sequences):
                seq = self.sequences[sid]
                h.update(seq.json_path.read_bytes())
                for p in seq.image_paths:
                    h.update(f"{p.name}:".encode())
                    h.update(hashlib.sha256(p.read_bytes()).digest())
            _FINGERPRINTS[signature] = "content:" + h.hexdigest()
        return _FINGERPRINTS[signature]

    def stat_signature(self) -> str:
        """Hash of every file's size and modification time (ns): cheap, and changes when any file is
        rewritten, even with the same size (the training cache's key includes it)."""
        h = hashlib.sha256(str(self.data_root).encode())
        paths = [self.splits_dir / split_csv_name(split) for split in sorted(self.splits)]
        for sid in sorted(self.sequences):
            paths += [self.sequences[sid].json_path, *self.sequences[sid].image_paths]
        for p in paths:
            st = p.stat()
            h.update(f"{p}:{st.st_size}:{st.st_mtime_ns};".encode())
        return h.hexdigest()

    def image_paths(self) -> list[Path]:
        return [p for sid in sorted(self.sequences) for p in self.sequences[sid].image_paths]


_FINGERPRINTS: dict[str, str] = {}  # stat signature -> content fingerprint (this process)


# PIL's image modes, in words (a mode not listed is shown as PIL names it).
_MODE_WORDS = {"RGB": "colour", "L": "grayscale", "RGBA": "colour with alpha", "CMYK": "CMYK colour",
               "P": "palette colour", "LA": "grayscale with alpha", "1": "black and white",
               "I;16": "16-bit grayscale"}  # fmt: skip


@dataclasses.dataclass(frozen=True)
class FrameFormat:
    """A frame's size and colour format as its file stores them (the header, not the decoded pixels: OpenCV
    decodes a grayscale JPEG to three equal channels, so the pixels alone do not tell)."""

    width_px: int
    height_px: int
    mode: str  # PIL's mode: RGB, L, ...

    def __str__(self) -> str:
        return f"{self.width_px}x{self.height_px} {_MODE_WORDS.get(self.mode, self.mode)}"


def frame_format(path: Path) -> FrameFormat:
    """The size and colour format of the image at `path`, from its header; a `DatasetError` when there is none."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as image:
            return FrameFormat(int(image.width), int(image.height), str(image.mode))
    except (OSError, UnidentifiedImageError) as err:
        raise DatasetError(path, f"image header cannot be read ({err})") from err


def check_recording_formats(sequence: Sequence, formats: list[FrameFormat]) -> None:
    """Every frame of a recording has the recording's size and colour format: that of most of its frames (the
    first frame's on a tie). A frame of another one would be resized and cached without a word (a 320x240
    grayscale frame in a 640x480 colour recording becomes a grey frame), so it is a `DatasetError` naming it."""
    if len(formats) != sequence.sequence_length:
        raise ValueError(
            f"{len(formats)} formats for the {sequence.sequence_length} frames of {sequence.json_path}"
        )
    recording = max(formats, key=formats.count)  # max keeps the first of equals
    for k, (path, fmt) in enumerate(zip(sequence.image_paths, formats, strict=True)):
        if fmt != recording:
            raise DatasetError(
                path,
                f"frame {k} of {sequence.json_path.name} is {fmt}; the recording's frames are {recording}",
            )


def decode_images(dataset: BallCountingDataset, workers: int | None = None, progress: bool = True) -> int:
    """Decode every image of `dataset` as the training cache does (OpenCV), in parallel threads, with a
    progress bar, and check that each recording's frames share its size and colour format; raise a
    `DatasetError` naming the first image that is empty, cannot be decoded or is of another format."""
    from concurrent.futures import ThreadPoolExecutor

    import cv2

    from repro.progress import progress_bar

    def check(path: Path) -> FrameFormat:
        if path.stat().st_size == 0:
            raise DatasetError(path, "image empty file")
        if cv2.imread(str(path), cv2.IMREAD_COLOR) is None:
            raise DatasetError(path, "image cannot be read or decoded")
        return frame_format(path)

    paths = dataset.image_paths()
    workers = workers or min(4, os.cpu_count() or 1)
    with ThreadPoolExecutor(workers) as pool:
        formats = iter(
            progress_bar(
                pool.map(check, paths), total=len(paths), desc="decode", unit="image", disable=not progress
            )
        )
        for sid in sorted(dataset.sequences):  # the order of `image_paths()`
            sequence = dataset.sequences[sid]
            check_recording_formats(sequence, [next(formats) for _ in sequence.image_paths])
    return len(paths)


def dataset_label(data_root: str | Path, configured_name: str, configured_root: str | Path) -> str:
    """What the `dataset` tag of a run says: the configured dataset's name when its data root is the one read;
    otherwise (`data.root=...` pointing elsewhere) `simulated` for a folder written by `repro simulate` (it has a
    manifest) or `custom`, so that a run is never tagged with a dataset it did not read."""
    root = Path(data_root).resolve()
    if root == Path(configured_root).resolve():
        return str(configured_name)
    manifest = root.parent / "manifest.json"
    if manifest.is_file():
        try:
            if json.loads(manifest.read_text()).get("generator") == "repro simulate":
                return "simulated"
        except ValueError:
            pass
    return "custom"


def default_splits_dir(data_root: Path) -> Path:
    return Path(data_root).parent / SPLITS_DIR_NAME


def read_split_csv(path: Path) -> pd.DataFrame:
    if not path.is_file():
        raise DatasetError(path, "split CSV not found")
    try:
        frame = pd.read_csv(path, dtype={"sample_id": str})
    except (pd.errors.ParserError, UnicodeDecodeError, pd.errors.EmptyDataError) as err:
        raise DatasetError(path, f"cannot be read as CSV ({err})") from err
    missing = [c for c in REQUIRED_CSV_COLUMNS if c not in frame.columns]
    if "relative_path" not in frame.columns and "json_path" not in frame.columns:
        missing.append("relative_path (or json_path)")
    if missing:
        raise DatasetError(path, f"missing column(s) {', '.join(missing)}; has {', '.join(frame.columns)}")
    dupes = frame["sample_id"][frame["sample_id"].duplicated()].tolist()
    if dupes:
        raise DatasetError(path, f"sample_id listed more than once: {', '.join(dupes[:5])}")
    return frame


def _relative_json_path(row: pd.Series, csv_path: Path) -> PurePosixPath:
    rel = row.get("relative_path")
    if isinstance(rel, str) and rel:
        return PurePosixPath(rel.replace("\\", "/"))
    parts = PurePosixPath(str(row["json_path"]).replace("\\", "/")).parts
    if DATA_DIR_NAME not in parts:
        raise DatasetError(
            csv_path, f"sample {row['sample_id']}: json_path {row['json_path']!r} has no relative_path"
        )
    return PurePosixPath(*parts[parts.index(DATA_DIR_NAME) + 1 :])


def _fail(path: Path, problem: str) -> DatasetError:
    return DatasetError(path, problem)


def read_sequence(
    data_root: Path,
    json_path: Path,
    sample_id: str,
    ball_count: int,
    check_images: bool = True,
    csv_path: Path | None = None,
    ranges: Ranges | None = None,
) -> Sequence:
    """Parse and check one sequence JSON against what its CSV row says (the row of `csv_path`, named in the
    message where the two disagree) and, given ``ranges``, its values against them."""
    row = f"the row in {csv_path}" if csv_path else "the CSV row"
    if not json_path.is_file():
        raise _fail(json_path, f"sequence JSON of sample {sample_id} not found")
    try:
        doc = json.loads(json_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise _fail(json_path, f"unreadable JSON ({err})") from err
    if not isinstance(doc, dict):
        raise _fail(json_path, "top level is not a JSON object")
    missing = [k for k in JSON_KEYS if k not in doc]
    if missing:
        raise _fail(json_path, f"missing key(s) {', '.join(missing)}")
    if str(doc["sample_id"]) != sample_id:
        raise _fail(json_path, f"sample_id {doc['sample_id']!r} disagrees with {row}: {sample_id!r}")
    if doc["ball_count"] != ball_count:
        raise _fail(json_path, f"ball_count {doc['ball_count']!r} disagrees with {row}: {ball_count}")
    try:
        parse_collection_time(doc["collection_time"])  # the audit's durations are read from it
    except ValueError as err:
        raise _fail(json_path, str(err)) from err
    frames = doc["frames"]
    if not isinstance(frames, list) or not frames:
        raise _fail(json_path, "frames is not a non-empty list")
    if doc["sequence_length"] != len(frames):
        raise _fail(
            json_path, f"sequence_length {doc['sequence_length']!r} disagrees with the {len(frames)} frames"
        )
    joints = np.empty((len(frames), N_JOINTS), dtype=np.float64)
    labels = np.empty(len(frames), dtype=np.int64)
    images: list[Path] = []
    for k, frame in enumerate(frames):
        if not isinstance(frame, dict) or any(key not in frame for key in FRAME_KEYS[:3]):
            raise _fail(json_path, f"frame {k} lacks one of {', '.join(FRAME_KEYS[:3])}")
        q = frame["joints"]
        if not isinstance(q, list) or len(q) != N_JOINTS:
            n = len(q) if isinstance(q, list) else type(q).__name__
            raise _fail(json_path, f"frame {k} has {n} joint values, expected {N_JOINTS}")
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in q):
            raise _fail(json_path, f"frame {k} has non-numeric or non-finite joints {q}")
        joints[k] = q
        if not isinstance(frame["label"], int) or isinstance(frame["label"], bool):
            raise _fail(json_path, f"frame {k} label {frame['label']!r} is not an integer")
        labels[k] = frame["label"]
        image = resolve_image_path(data_root, str(frame["image_path"]))
        if check_images and not image.is_file():
            raise _fail(image, f"image of frame {k} of {json_path.name} not found")
        images.append(image)
    if ranges is not None:  # before the labels: a recording too long is named as such
        ranges.check(json_path, ball_count, len(frames), joints)
    expected = np.arange(ball_count + 1)
    if labels.shape != expected.shape or not np.array_equal(labels, expected):
        raise _fail(json_path, f"frame labels {labels.tolist()} are not 0..{ball_count}")
    return Sequence(
        sample_id=sample_id,
        ball_count=int(ball_count),
        json_path=json_path,
        image_paths=tuple(images),
        joints=joints,
        labels=labels,
        collection_time=str(doc["collection_time"]),
    )


def read_dataset(
    data_root: str | Path,
    splits_dir: str | Path | None = None,
    splits: Iterable[str] = SPLITS,
    check_images: bool = True,
    ranges: Ranges | None = None,
) -> BallCountingDataset:
    """Read and check the split CSVs and every sequence they list (and, given ``ranges``, its values)."""
    data_root = Path(data_root).resolve()
    if not data_root.is_dir():
        raise DatasetError(
            data_root,
            "data root folder not found. It is <dataset.out_dir>/ball_data_collection: for the real recordings "
            "set REPRO_REAL_DATA (or dataset.out_dir=...) to the folder holding ball_data_collection/ and "
            "Tools_script/ (docs/dataset.md); a simulated dataset is written there by `repro simulate`",
        )
    splits_dir = Path(splits_dir).resolve() if splits_dir else default_splits_dir(data_root)
    sequences: dict[str, Sequence] = {}
    membership: dict[str, tuple[str, ...]] = {}
    listed_in: dict[str, Path] = {}  # sample_id -> the CSV whose row was checked against its JSON
    for split in splits:
        check_split(split)
        csv_path = splits_dir / split_csv_name(split)
        frame = read_split_csv(csv_path)
        ids: list[str] = []
        for _, row in frame.iterrows():
            sid = str(row["sample_id"])
            try:
                count = int(row["ball_count"])
            except (TypeError, ValueError) as err:
                raise DatasetError(
                    csv_path, f"sample {sid}: ball_count {row['ball_count']!r} is not an integer"
                ) from err
            if (
                "sequence_length" in row
                and not pd.isna(row["sequence_length"])
                and int(row["sequence_length"]) != count + 1
            ):
                raise DatasetError(
                    csv_path, f"sample {sid}: sequence_length {row['sequence_length']} is not ball_count + 1"
                )
            if sid in sequences:
                if sequences[sid].ball_count != count:
                    raise DatasetError(
                        csv_path,
                        f"sample {sid}: ball_count {count} disagrees with {sequences[sid].ball_count} in "
                        f"{listed_in[sid]}",
                    )
            else:
                json_path = data_root.joinpath(*_relative_json_path(row, csv_path).parts)
                sequences[sid] = read_sequence(
                    data_root, json_path, sid, count, check_images, csv_path, ranges
                )
                listed_in[sid] = csv_path
            ids.append(sid)
        membership[split] = tuple(ids)
    if VAL in membership:
        val_ids = set(membership[VAL])
        leaked: dict[str, list[str]] = {}  # sample_id -> the training CSVs that list it
        for split, ids in membership.items():
            if split != VAL:
                for sid in val_ids.intersection(ids):
                    leaked.setdefault(sid, []).append(split_csv_name(split))
        if leaked:
            listed = "; ".join(
                f"{sid} in {split_csv_name(VAL)} and {', '.join(leaked[sid])}" for sid in sorted(leaked)[:5]
            )
            raise DatasetError(
                splits_dir,
                f"sample(s) in both validation and training: {listed}"
                + (f" (and {len(leaked) - 5} more)" if len(leaked) > 5 else ""),
            )
    return BallCountingDataset(
        data_root=data_root, splits_dir=splits_dir, sequences=sequences, splits=membership
    )
