"""Fixed train / val / test splits of the shared mocap, by take.

A take (one BVH file) and its mirrored copy always land in the same split. The rule is a
hash of the file name, so it never changes as code or data order changes. On top of it, one
content x style combination and one CMU clip are held out of training entirely, to measure
generalization to a combination / a motion the model has never seen.
"""

from __future__ import annotations

import hashlib

#: Never trained on: Bandai content x style combinations (file stem without the take) and whole clips.
HELD_OUT_COMBINATIONS = frozenset({("bandai-namco", "dataset-2_wave-left-hand_exhausted")})
HELD_OUT_CLIPS = frozenset({("cmu-iclone", "005_05")})

VAL_SHARE = 0.08
TEST_SHARE = 0.12


def _unit_hash(text: str) -> float:
    """A stable number in [0, 1) from a string."""
    return int(hashlib.sha1(text.encode()).hexdigest()[:8], 16) / 2 ** 32


def split_of(dataset: str, name: str) -> str:
    """'train', 'val' or 'test' for one take; ``name`` is the file stem ("dataset-2_walk_normal_001")."""
    if (dataset, name.rsplit("_", 1)[0]) in HELD_OUT_COMBINATIONS or (dataset, name) in HELD_OUT_CLIPS:
        return "test"
    u = _unit_hash(f"{dataset}/{name}")
    if u < TEST_SHARE:
        return "test"
    if u < TEST_SHARE + VAL_SHARE:
        return "val"
    return "train"
