"""A compact training cache: every frame decoded once, resized to a square, stored as uint8.

Training reads the cache, never the JPEGs. One cache per (dataset content, image size) lives in
`runs/cache/<key>_<S>px/` and is reused by every run. It is built in a temporary folder and moved into
place in one rename, so an interrupted build leaves nothing half-written. The frames file's space is reserved
before it is memory-mapped (`reserve`): a full disk is an error naming the file (`repro.diskfull.DiskFull`), not a
SIGBUS on the first write past the end of the space, and the temporary folder is removed. A build's temporary
folder is held by a lock; the next build removes every `.tmp-*` folder whose build is gone (`remove_stale_builds`).

Resizing: the official loaders use PIL `Resize((224, 224))` on 640x480 frames (aspect not kept, no crop,
docs/official_code.md §2). Here OpenCV's area interpolation does the same square resize (an antialiased downscale);
pixel values differ slightly from PIL's bilinear filter.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import fcntl
import hashlib
import json
import os
import shutil
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from repro.data.errors import DatasetError
from repro.data.reader import BallCountingDataset, FrameFormat, check_recording_formats, frame_format
from repro.diskfull import DiskFull, writing
from repro.progress import progress_bar

CACHE_VERSION = 1
RESIZE = "cv2.INTER_AREA"


@dataclasses.dataclass(frozen=True)
class FrameCache:
    """Frames, joints and labels of every sequence of a dataset, with split membership."""

    path: Path
    image_size: int
    frames: np.ndarray  # (n_frames, S, S, 3) uint8 RGB, memory-mapped
    offsets: np.ndarray  # (n_sequences + 1,) int64: frames of sequence i are offsets[i]:offsets[i+1]
    joints: np.ndarray  # (n_frames, 7) float32, rad
    labels: np.ndarray  # (n_frames,) int64
    ball_count: np.ndarray  # (n_sequences,) int64
    sample_ids: np.ndarray  # (n_sequences,) str
    splits: dict[str, np.ndarray]  # split -> sequence indices (CSV order)
    meta: dict

    @property
    def n_sequences(self) -> int:
        return int(self.ball_count.size)

    def sequence_length(self, i: int) -> int:
        return int(self.offsets[i + 1] - self.offsets[i])

    @classmethod
    def load(cls, path: str | Path) -> FrameCache:
        path = Path(path)
        meta_path = path / "meta.json"
        if not meta_path.is_file():
            raise DatasetError(path, "not a frame cache (meta.json missing)")
        meta = json.loads(meta_path.read_text())
        if meta.get("version") != CACHE_VERSION:
            raise DatasetError(
                path, f"cache version {meta.get('version')} != {CACHE_VERSION}; delete it to rebuild"
            )
        index = np.load(path / "index.npz", allow_pickle=False)
        splits = {k.removeprefix("split_"): index[k] for k in index.files if k.startswith("split_")}
        return cls(
            path=path,
            image_size=int(meta["image_size"]),
            frames=np.load(path / "frames.npy", mmap_mode="r"),
            offsets=index["offsets"],
            joints=index["joints"],
            labels=index["labels"],
            ball_count=index["ball_count"],
            sample_ids=index["sample_ids"],
            splits=splits,
            meta=meta,
        )


def cache_key(dataset: BallCountingDataset, image_size: int) -> str:
    """The dataset's content fingerprint, its files' sizes and modification times (so a file rewritten in place
    gets a new cache even where the fingerprint is the simulated dataset's manifest hash), the size and resize."""
    h = hashlib.sha256(
        f"v{CACHE_VERSION};{RESIZE};{image_size};{dataset.fingerprint()};{dataset.stat_signature()}".encode()
    )
    for split in sorted(dataset.splits):
        h.update(f"{split}:{','.join(dataset.splits[split])};".encode())
    return h.hexdigest()[:16]


def cache_path(dataset: BallCountingDataset, image_size: int, cache_root: str | Path) -> Path:
    return Path(cache_root) / f"{cache_key(dataset, image_size)}_{image_size}px"


def _decode(path: Path, image_size: int) -> tuple[np.ndarray, FrameFormat]:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise DatasetError(path, "image cannot be read or decoded")
    image = cv2.resize(image, (image_size, image_size), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB), frame_format(path)


def build_cache(
    dataset: BallCountingDataset,
    image_size: int,
    cache_root: str | Path,
    workers: int | None = None,
    progress: bool = True,
) -> FrameCache:
    """Return the cache of `dataset` at `image_size`, building it first if it does not exist. A frame that
    cannot be decoded, or whose size or colour format is not its recording's, stops the build with a
    `DatasetError` naming the file, a full disk with a `DiskFull` naming the file being written, and nothing is
    left behind; the build folders of earlier builds that are gone are removed first."""
    if image_size < 63:
        raise ValueError(f"image_size={image_size}: AlexNet's features need at least 63 px")
    remove_stale_builds(cache_root)
    target = cache_path(dataset, image_size, cache_root)
    if (target / "meta.json").is_file():
        return FrameCache.load(target)
    sample_ids = sorted(dataset.sequences, key=lambda s: (dataset.sequences[s].ball_count, s))
    sequences = [dataset.sequences[s] for s in sample_ids]
    lengths = np.array([s.sequence_length for s in sequences], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    n_frames = int(offsets[-1])
    tmp = Path(cache_root) / f"{TMP_PREFIX}{target.name}-{os.getpid()}"
    shape = (n_frames, image_size, image_size, 3)
    with _build_lock(tmp):
        shutil.rmtree(tmp, ignore_errors=True)
        try:
            with writing(tmp):
                tmp.mkdir(parents=True)
            _write_cache(dataset, tmp, target, shape, sequences, sample_ids, offsets, workers, progress)
        except DiskFull as err:
            size = f"{np.prod(shape) / 1e6:.1f} MB of frames"
            err.after = f"the cache needs {size} at {image_size}px; its partial folder {tmp.name} is removed"
            raise
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return FrameCache.load(target)


def _write_cache(
    dataset: BallCountingDataset,
    tmp: Path,
    target: Path,
    shape: tuple[int, int, int, int],
    sequences: list,
    sample_ids: list[str],
    offsets: np.ndarray,
    workers: int | None,
    progress: bool,
) -> None:
    """Write the cache into the folder ``tmp`` and move it to ``target``; a full disk is a `DiskFull`."""
    n_frames, image_size = shape[0], shape[1]
    with writing(tmp / "frames.npy"):
        frames = np.lib.format.open_memmap(tmp / "frames.npy", mode="w+", dtype=np.uint8, shape=shape)
        reserve(tmp / "frames.npy", frames.offset, frames.offset + frames.nbytes)
    paths = [p for s in sequences for p in s.image_paths]
    workers = workers or min(4, os.cpu_count() or 1)
    with ThreadPoolExecutor(workers) as pool:
        decoded = pool.map(lambda p: _decode(p, image_size), paths)
        formats: list[FrameFormat] = []
        k = 0  # the sequence being read
        for i, (image, fmt) in enumerate(
            progress_bar(
                decoded, total=n_frames, desc=f"cache {image_size}px", unit="frame", disable=not progress
            )
        ):
            frames[i] = image
            formats.append(fmt)
            if i + 1 == offsets[k + 1]:  # its last frame: the recording is checked before the next one
                check_recording_formats(sequences[k], formats)
                formats, k = [], k + 1
    with writing(tmp / "frames.npy"):
        frames.flush()
    del frames
    row = {sid: i for i, sid in enumerate(sample_ids)}
    with writing(tmp / "index.npz"):
        np.savez(
            tmp / "index.npz",
            offsets=offsets,
            joints=np.concatenate([s.joints for s in sequences]).astype(np.float32),
            labels=np.concatenate([s.labels for s in sequences]).astype(np.int64),
            ball_count=np.array([s.ball_count for s in sequences], dtype=np.int64),
            sample_ids=np.array(sample_ids),
            **{
                f"split_{k}": np.array([row[s] for s in v], dtype=np.int64) for k, v in dataset.splits.items()
            },
        )
    meta = {
        "version": CACHE_VERSION,
        "image_size": image_size,
        "resize": RESIZE,
        "data_root": str(dataset.data_root),
        "fingerprint": dataset.fingerprint(),
        "n_sequences": len(sequences),
        "n_frames": n_frames,
        "splits": {k: len(v) for k, v in dataset.splits.items()},
    }
    with writing(tmp / "meta.json"):
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2, sort_keys=True))
    try:
        os.replace(tmp, target)
    except OSError:
        if not (target / "meta.json").is_file():  # not a concurrent build that won the race
            raise


def reserve(path: Path, start: int, end: int) -> None:
    """Allocate the bytes ``start``..``end`` of the file ``path`` on its disk, so that writing them through a
    memory map cannot fail (a write into a sparse file's hole on a full disk is a SIGBUS, with no message): a
    full disk is an ``OSError`` ENOSPC here. `os.posix_fallocate` where the system has it, else zeros written."""
    with open(path, "r+b") as f:
        if hasattr(os, "posix_fallocate"):
            try:
                os.posix_fallocate(f.fileno(), start, end - start)
                return
            except OSError as err:
                if err.errno not in (errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                    raise
        f.seek(start)
        chunk = bytes(1 << 24)
        for at in range(start, end, len(chunk)):
            f.write(chunk[: min(len(chunk), end - at)])
        f.flush()
        os.fsync(f.fileno())


TMP_PREFIX = (
    ".tmp-"  # a build's folder, `<cache root>/.tmp-<cache name>-<pid>`, beside its lock file `<folder>.lock`
)


@contextlib.contextmanager
def _build_lock(tmp: Path) -> Iterator[None]:
    """Hold the lock of the build folder ``tmp`` (its `.lock` file beside it) while building: a folder whose
    lock nobody holds is a build that is gone (`remove_stale_builds`)."""
    lock_path = tmp.with_name(tmp.name + ".lock")
    with writing(lock_path):
        lock_path.parent.mkdir(parents=True, exist_ok=True)
        handle = open(lock_path, "w")  # noqa: SIM115 - held for the build
    try:
        fcntl.flock(handle, fcntl.LOCK_EX)
        yield
    finally:
        lock_path.unlink(missing_ok=True)  # still held: no other build takes it in between
        handle.close()


def remove_stale_builds(cache_root: str | Path) -> list[Path]:
    """Remove the build folders (`.tmp-*`) under ``cache_root`` whose builds are gone: killed, or stopped by a
    full disk or a SIGBUS before they could clean up. A build in progress, here or in another process, holds its
    folder's lock and is left alone. Returns the folders removed."""
    root = Path(cache_root)
    removed: list[Path] = []
    if not root.is_dir():
        return removed
    for tmp in sorted(root.glob(f"{TMP_PREFIX}*")):
        if tmp.name.endswith(".lock") or not tmp.is_dir():
            continue
        lock_path = tmp.with_name(tmp.name + ".lock")
        try:
            handle = open(lock_path, "a")  # noqa: SIM115 - closed below
        except OSError:
            continue
        with handle:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                continue  # being built
            shutil.rmtree(tmp, ignore_errors=True)
            with contextlib.suppress(OSError):
                lock_path.unlink()
        removed.append(tmp)
    return removed
