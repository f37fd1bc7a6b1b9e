"""Foot contact cleanup: a foot that is on the ground stays where it was put down.

Sampled edits slide planted feet (several times as often as real mocap: model card,
"Design choices, measured"). After an edit, a foot is planted where its ball (the contact
point of the 28 keypoints) is within ``CONTACT_MARGIN`` of the lowest its source ever goes,
for two frames or more; there the ball is held at its mean horizontal position, and the ankle
takes the same shift, so the foot stays rigid and the leg follows in pose fitting. A contact
that would need a shift over ``MAX_SHIFT`` is left as it is: that foot travels along the
ground (a shuffle), and pinning it would tear it off the leg. The shift fades in and out over
``FADE_SECONDS`` around each contact and is scaled by the edit's own weight, so frames the
edit does not touch (weight 0) are never moved. Heights are left alone. Blender world (Z up,
metres); no bpy.
"""

from __future__ import annotations

import numpy as np

from . import keypoints as kp
from .skeleton import refit_rest_keypoints

#: (ball, ankle) keypoints of each foot.
FEET = ((kp.KEYPOINT_INDEX["left_foot"], kp.KEYPOINT_INDEX["left_ankle"]),
        (kp.KEYPOINT_INDEX["right_foot"], kp.KEYPOINT_INDEX["right_ankle"]))
#: The keypoints a clip stands on, and their lowest height on the ReFit body at rest.
STANDING = [kp.KEYPOINT_INDEX[n] for n in ("left_ankle", "right_ankle", "left_foot", "right_foot")]
REST_FEET_HEIGHT = float(refit_rest_keypoints()[STANDING, 2].min())
CONTACT_MARGIN = 0.04   # m above the source's lowest ball height (the ReFit body's ball rests ~2.5 cm up)
MAX_SHIFT = 0.15         # m
FADE_SECONDS = 0.1


def ground_height(source: np.ndarray) -> float:
    """The lowest the source's balls of the feet reach: the floor as this clip has it."""
    return float(np.asarray(source)[:, [ball for ball, _ in FEET], 2].min())


def standing_lift(joints: np.ndarray) -> float:
    """How far to raise a clip (metres, world Z) so its feet stand where the training clips'
    do: the lower foot's 10th-percentile height at the ReFit body's rest height."""
    return REST_FEET_HEIGHT - float(np.percentile(np.asarray(joints)[:, STANDING, 2].min(1), 10))


def lock_feet(joints: np.ndarray, ground: float, fps: float, weight: np.ndarray) -> np.ndarray:
    """(T, 28, 3) with planted feet held still, where ``weight`` in [0, 1] allows it: (T,)
    for both feet, or (T, 2) for the left and the right foot."""
    out = np.array(joints, dtype=np.float64)
    weight = np.asarray(weight, np.float64)
    weight = np.broadcast_to(weight[:, None] if weight.ndim == 1 else weight, (len(out), len(FEET)))
    fade = max(int(round(FADE_SECONDS * fps)), 1)
    for (ball, ankle), w in zip(FEET, weight.T):
        contact = (out[:, ball, 2] < ground + CONTACT_MARGIN) & (w > 0)
        shift = _holding_shift(out[:, ball, :2], contact, fade) * w[:, None]
        out[:, ball, :2] += shift
        out[:, ankle, :2] += shift
    return out


def _holding_shift(xy: np.ndarray, contact: np.ndarray, fade: int) -> np.ndarray:
    """(T, 2) the shift that holds ``xy`` at its mean over each contact of 2+ frames, faded out
    over ``fade`` frames either side; where fades meet, the stronger one wins."""
    shift = np.zeros_like(xy)
    strength = np.zeros(len(xy))
    for first, last in _runs(contact):
        held = xy[first:last + 1].mean(axis=0)
        if last == first or np.linalg.norm(held - xy[first:last + 1], axis=-1).max() > MAX_SHIFT:
            continue   # one low frame is not a contact; a long slide is a shuffle
        idx = np.arange(max(first - fade, 0), min(last + fade, len(xy) - 1) + 1)
        ramp = 1.0 - np.maximum(first - idx, idx - last).clip(min=0) / (fade + 1)
        stronger = ramp > strength[idx]
        idx, ramp = idx[stronger], ramp[stronger]
        shift[idx] = ramp[:, None] * (held - xy[np.clip(idx, first, last)])
        strength[idx] = ramp
    return shift


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) of each run of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1))
