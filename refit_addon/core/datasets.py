"""The shared mocap clips (Bandai Namco, CMU/iClone), read straight from their .tar.xz archives.

The archives stay packed beside the project (``../shared/data``, never in the repository):
``tarfile`` streams their members in archive order, so nothing is unpacked to disk. A folder
holding an unpacked copy (``<data_dir>/bandai-namco/...``) is used instead when present,
which is faster for repeated runs.

Each clip comes with a ``ClipInfo``: labels parsed from the file name (Bandai:
``dataset-N_{content}_{style}_{take}``; the JSON beside each file holds the same labels as
indices, so it is not read) or from ``cmu_index.csv`` (CMU), and the license its use
inherits. Neither dataset says which actor performed a Bandai clip, so there is no actor
field; for CMU the subject number is the performer.
"""

from __future__ import annotations

import csv
import io
import tarfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable, Iterator

from .bvh import BvhMotion, read_bvh, read_frame_info

BANDAI = "bandai-namco"
CMU = "cmu-iclone"
DATASETS = (BANDAI, CMU)
DEFAULT_DATA_DIR = "../shared/data"
LICENSES = {BANDAI: "CC BY-NC 4.0", CMU: "CMU mocap terms"}
_CMU_INDEX = f"{CMU}/cmu_index.csv"


@dataclass(frozen=True)
class ClipInfo:
    """What is known about one clip without looking at its poses."""

    dataset: str            # "bandai-namco" or "cmu-iclone"
    name: str               # file stem: "dataset-1_walk_normal_001", "005_01"
    path: str               # member path inside the archive (= path under data_dir when unpacked)
    content: str            # Bandai content label; CMU: the description's category ("dance", ...)
    style: str | None       # Bandai style label; None for CMU
    take: int               # Bandai take number; CMU: the trial number
    subject: int | None     # CMU subject (the performer); None for Bandai
    trial: int | None       # CMU trial; None for Bandai
    description: str        # CMU index line; Bandai: "{content} {style}"
    license: str            # "CC BY-NC 4.0" (Bandai) or "CMU mocap terms"
    fps: float
    n_frames: int           # frames as delivered by iter_clips (CMU: after dropping frame 0)


def _members(data_dir: Path, dataset: str, wanted=lambda path: True) -> Iterator[tuple[str, bytes]]:
    """(member path, bytes) of the files of ``dataset`` that ``wanted`` accepts."""
    folder = data_dir / dataset
    archive = data_dir / f"{dataset}.tar.xz"
    if folder.is_dir():
        for file in sorted(folder.rglob("*")):
            path = file.relative_to(data_dir).as_posix()
            if file.is_file() and wanted(path):
                yield path, file.read_bytes()
    elif archive.is_file():
        with tarfile.open(archive, mode="r|xz") as tar:  # stream: no seeking, no unpacking
            for member in tar:
                if member.isfile() and wanted(member.name):
                    yield member.name, tar.extractfile(member).read()
    else:
        raise FileNotFoundError(f"neither {archive} nor an unpacked {folder} exists")


def _cmu_index(data_dir: Path) -> dict[tuple[int, int], str]:
    """(subject, trial) -> description, from cmu_index.csv (an early member of its archive)."""
    found = next(_members(data_dir, CMU, lambda path: path == _CMU_INDEX), None)
    if found is None:
        raise FileNotFoundError(f"{_CMU_INDEX} is missing from {data_dir}")
    _, data = found
    rows = csv.DictReader(io.StringIO(data.decode("utf-8")))
    return {(int(r["Subject"]), int(r["Trial #"])): r["Motion Description"] for r in rows}


def _clip_info(dataset: str, path: str, data: bytes, cmu_index: dict[tuple[int, int], str]) -> ClipInfo:
    name = Path(path).stem
    n_frames, fps = read_frame_info(io.BytesIO(data))
    if dataset == BANDAI:
        _, content, style, take = name.split("_")
        return ClipInfo(dataset, name, path, content, style, int(take), None, None, f"{content} {style}",
                        LICENSES[dataset], fps, n_frames)
    subject, trial = (int(part) for part in name.split("_"))
    description = cmu_index.get((subject, trial), "")
    return ClipInfo(dataset, name, path, description.split(" - ")[0], None, trial, subject, trial, description,
                    LICENSES[dataset], fps, n_frames - 1)


def _dataset_of(name: str) -> str:
    """Which dataset a file stem belongs to: Bandai stems start with "dataset-N_"."""
    return BANDAI if name.startswith("dataset-") else CMU


def _read_motion(dataset: str, data: bytes) -> BvhMotion:
    if dataset == CMU:
        # Frame 0 is documented as a T-pose the converter prepended (in this copy it reads as
        # an ordinary frame, so dropping it costs 1/60 s). Root channels add to the root OFFSET.
        return read_bvh(io.BytesIO(data), root_position="relative", drop_first_frame=True)
    return read_bvh(io.BytesIO(data), root_position="absolute")


def _iter_raw(data_dir, datasets: Iterable[str], names) -> Iterator[tuple[ClipInfo, bytes]]:
    data_dir = Path(data_dir)
    remaining = None if names is None else set(names)
    for dataset in datasets:
        if dataset not in DATASETS:
            raise ValueError(f"unknown dataset {dataset!r}; known: {', '.join(DATASETS)}")
        if remaining is not None and not any(_dataset_of(name) == dataset for name in remaining):
            continue  # spare decompressing an archive that holds none of the names
        cmu_index = _cmu_index(data_dir) if dataset == CMU else {}
        for path, data in _members(data_dir, dataset, lambda path: path.endswith(".bvh")
                                   and (remaining is None or Path(path).stem in remaining)):
            yield _clip_info(dataset, path, data, cmu_index), data
            if remaining is not None:
                remaining.discard(Path(path).stem)
                if not remaining:
                    return


def list_clips(data_dir=DEFAULT_DATA_DIR, datasets: Iterable[str] = DATASETS,
               names: Iterable[str] | None = None) -> list[ClipInfo]:
    """Every clip's ClipInfo, from file names and BVH headers only (no motion parsing).

    An xz archive cannot be listed without decompressing it, so this costs the decompression
    (about 8 s for Bandai Namco, under 1 s for CMU) but none of the parsing.
    """
    return [info for info, _ in _iter_raw(data_dir, datasets, names)]


def iter_clips(data_dir=DEFAULT_DATA_DIR, datasets: Iterable[str] = DATASETS,
               names: Iterable[str] | None = None) -> Iterator[tuple[ClipInfo, BvhMotion]]:
    """Yield (ClipInfo, BvhMotion) for each clip, in archive order, parsed in Blender world.

    ``names`` keeps only those file stems (the stream stops once all are found). CMU clips
    lose frame 0 and read their root position relative to the root OFFSET (feet on the floor).
    """
    for info, data in _iter_raw(data_dir, datasets, names):
        motion = _read_motion(info.dataset, data)
        yield replace(info, fps=motion.fps, n_frames=motion.n_frames), motion
