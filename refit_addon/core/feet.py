"""Foot contact cleanup: a foot that is on the ground stays where it was put down.

Sampled edits slide planted feet (several times as often as real mocap: model card,
"Design choices, measured"). After an edit, a foot is planted where its ball (the contact
point of the 28 keypoints) is within ``CONTACT_MARGIN`` of the lowest its source ever goes,
for two frames or more, and not swinging (``put_down``: a foot swinging low, as an old man's
does, passes that height at walking speed); over that contact the ball is held at its mean
horizontal position, and the ankle takes the same shift, so the foot stays rigid and the leg
follows in pose fitting. A foot the edit puts down that stays down into frames the lock may
not move (the unedited source after a range; before it, one the edit lifts) is held where
those frames have it: the fade at the range's end then blends two feet in one place instead
of sliding one from the edit's plant to the source's (model card, "Design choices,
measured"); one inside the range that is down while the edit fades, where the motion faded
into has that foot down too, is held so that the faded foot stands still. A contact that
would need a shift over ``MAX_SHIFT`` is left as it is: that foot travels along the ground
(a shuffle), and pinning it would tear it off the leg. A held foot the body has moved on
from, further from the hip than the leg reaches, lifts its heel about the ball (``_heel_lifted``),
as a foot does before it leaves the ground. The shift fades in and out over
``FADE_SECONDS`` around each contact and is scaled by the edit's own weight, so frames the
edit does not touch (weight 0) are never moved. A foot the edit puts under the floor (its
ball below the lowest the source's go) is raised onto it, the ankle with it: no other
height changes but a lifted heel's. ``put_down`` is also what the foot-sliding measure
(core/rigspace.py) counts as a planted foot. Blender world (Z up, metres); no bpy.
"""

from __future__ import annotations

import numpy as np

from . import keypoints as kp
from .skeleton import refit_rest_keypoints

#: (ball, ankle) keypoints of each foot.
FEET = ((kp.KEYPOINT_INDEX["left_foot"], kp.KEYPOINT_INDEX["left_ankle"]),
        (kp.KEYPOINT_INDEX["right_foot"], kp.KEYPOINT_INDEX["right_ankle"]))
#: (hip, knee) keypoints of the leg above each foot of FEET.
LEGS = ((kp.KEYPOINT_INDEX["left_hip"], kp.KEYPOINT_INDEX["left_knee"]),
        (kp.KEYPOINT_INDEX["right_hip"], kp.KEYPOINT_INDEX["right_knee"]))
#: The keypoints a clip stands on, and their lowest height on the ReFit body at rest.
STANDING = [kp.KEYPOINT_INDEX[n] for n in ("left_ankle", "right_ankle", "left_foot", "right_foot")]
REST_FEET_HEIGHT = float(refit_rest_keypoints()[STANDING, 2].min())
CONTACT_MARGIN = 0.04   # m above the source's lowest ball height (the ReFit body's ball rests ~2.5 cm up)
MAX_SHIFT = 0.6          # m: a longer glide is a shuffle (model card, "Design choices, measured")
SWING_SPEED = 1.0        # m/s along the ground for SWING_SECONDS or more, SWING_LIFT up:
SWING_SECONDS = 0.2      # a swing, even near the ground (model card, "Design choices, measured")
SWING_LIFT = 0.015       # m above the point's lowest
FADE_SECONDS = 0.1
REACH_SLACK = 0.01                  # m past thigh + shin a held ankle may be before its heel lifts ...
MAX_TOE_PITCH = np.radians(80.0)    # ... up to this pitch of ball -> ankle over the ground


def ground_height(source: np.ndarray) -> float:
    """The lowest the source's balls of the feet reach: the floor as this clip has it."""
    return float(np.asarray(source)[:, [ball for ball, _ in FEET], 2].min())


def standing_lift(joints: np.ndarray) -> float:
    """How far to raise a clip (metres, world Z) so its feet stand where the training clips'
    do: the lower foot's 10th-percentile height at the ReFit body's rest height."""
    return REST_FEET_HEIGHT - float(np.percentile(np.asarray(joints)[:, STANDING, 2].min(1), 10))


def lock_feet(joints: np.ndarray, ground: float, fps: float, weight: np.ndarray,
              fade: np.ndarray | None = None, reference: np.ndarray | None = None) -> np.ndarray:
    """(T, 28, 3) with planted feet held still, where ``weight`` in [0, 1] allows it: (T,)
    for both feet, or (T, 2) for the left and the right foot. ``fade`` (T,) is the edit's fade
    and ``reference`` (T, 28, 3) what it fades into: a contact inside the range that lasts into
    the fade, where the reference has that foot down too, is held so that the fade does not
    slide the foot from one plant to the other (``_holding_shift``)."""
    out = np.array(joints, dtype=np.float64)
    legs = [np.median(np.linalg.norm(out[:, knee] - out[:, hip], axis=-1))
            + np.median(np.linalg.norm(out[:, ankle] - out[:, knee], axis=-1))
            for (_, ankle), (hip, knee) in zip(FEET, LEGS)]   # thigh + shin, before any hold
    weight = np.asarray(weight, np.float64)
    weight = np.broadcast_to(weight[:, None] if weight.ndim == 1 else weight, (len(out), len(FEET)))
    ramp = max(int(round(FADE_SECONDS * fps)), 1)
    fading = np.zeros(len(out), bool) if fade is None else (np.asarray(fade) > 0) & (np.asarray(fade) < 1)
    for (ball, ankle), (hip, _), leg, w in zip(FEET, LEGS, legs, weight.T):
        contact = put_down(out[:, ball, 2] - ground, horizontal_speed(out[:, ball], fps), fps, CONTACT_MARGIN)
        anchor, anchored = None, np.zeros(len(out), bool)
        if reference is not None and fading.any():
            anchor = np.asarray(reference, np.float64)[:, ball]
            anchored = fading & put_down(anchor[:, 2] - ground, horizontal_speed(anchor, fps), fps, CONTACT_MARGIN)
        shift = _holding_shift(out[:, ball, :2], contact, w > 0, ramp, anchor, anchored, fade)
        out[:, ball, :2] += shift * w[:, None]
        out[:, ankle, :2] += shift * w[:, None]
        out[:, ankle] = _heel_lifted(out[:, ball], out[:, ankle], out[:, hip], leg + REACH_SLACK, w > 0)
        sunk = (ground - out[:, ball, 2]).clip(min=0.0) * w   # under the floor: raised onto it
        out[:, ball, 2] += sunk
        out[:, ankle, 2] += sunk
    return out


def _heel_lifted(ball: np.ndarray, ankle: np.ndarray, hip: np.ndarray, reach: float,
                 movable: np.ndarray) -> np.ndarray:
    """(T, 3) the ankle, pitched up about the ball on each ``movable`` frame where it is further
    than ``reach`` from a hip ahead of the ball, just far enough to be in reach or as far as
    MAX_TOE_PITCH: a held foot the body has moved on from rolls onto its toes, as a foot does
    before it leaves the ground (a hold the leg cannot follow had the pose fit drag the pelvis
    and the other foot towards it: model card, "Design choices, measured"). A foot ahead of
    the hip is left as it is (a heel strikes first)."""
    d, v = ball - hip, ankle - ball
    r, flat = np.linalg.norm(v, axis=-1), np.linalg.norm(v[:, :2], axis=-1)
    back = np.zeros_like(v)
    back[:, :2] = v[:, :2] / flat.clip(min=1e-9)[:, None]      # the ankle's side of the ball, along the ground
    # |ball + r (cos p back + sin p up) - hip|^2 = |d|^2 + r^2 + A cos p + B sin p
    a, b = 2 * r * (d * back).sum(-1), 2 * r * d[:, 2]
    c = reach ** 2 - (d * d).sum(-1) - r ** 2
    radius = np.hypot(a, b)
    ahead = (d * back).sum(-1) > 0                              # the hip is on the toes' side of the ball
    over = movable & ahead & (np.linalg.norm(ankle - hip, axis=-1) > reach) & (flat > 1e-6)
    pitch = np.arctan2(v[:, 2], flat)
    turn = np.arctan2(b, a)
    gap = np.arccos((c / radius.clip(min=1e-12)).clip(-1.0, 1.0))   # pi where no pitch reaches
    wrapped = np.angle(np.exp(1j * (pitch - turn)))                 # pitch - turn in (-pi, pi]
    lifted = np.minimum(pitch + gap - wrapped, MAX_TOE_PITCH)       # the first pitch above this one in reach
    over &= lifted > pitch
    out = np.array(ankle)
    out[over] = ball[over] + r[over, None] * (np.cos(lifted[over])[:, None] * back[over]
                                               + np.sin(lifted[over])[:, None] * np.array([0.0, 0.0, 1.0]))
    return out


def horizontal_speed(points: np.ndarray, fps: float) -> np.ndarray:
    """(T, ...) m/s of points (T, ..., 3) along the ground, by central differences."""
    points = np.asarray(points, np.float64)
    if len(points) < 2:
        return np.zeros(points.shape[:-1])
    return np.linalg.norm(np.gradient(points[..., :2], axis=0), axis=-1) * fps


def put_down(height: np.ndarray, speed: np.ndarray, fps: float, margin: float) -> np.ndarray:
    """(T,) where a foot point is down: under ``margin`` (height (T,) above the ground) and not
    in a swing, which is SWING_SECONDS or more faster than SWING_SPEED along the ground, at
    some point SWING_LIFT or more above the lowest the point goes. A foot swinging low, as an
    old man's does, passes that height at walking speed; one that travels as fast without
    leaving the ground is sliding."""
    height, fast = np.asarray(height, np.float64), np.asarray(speed) >= SWING_SPEED
    swing = np.zeros_like(fast)
    for first, last in runs(fast):
        if last - first + 1 >= SWING_SECONDS * fps and height[first:last + 1].max() - height.min() >= SWING_LIFT:
            swing[first:last + 1] = True
    return (height < margin) & ~swing


def _holding_shift(xy: np.ndarray, contact: np.ndarray, movable: np.ndarray, fade: int,
                   anchor: np.ndarray | None = None, anchored: np.ndarray | None = None,
                   fade_weight: np.ndarray | None = None) -> np.ndarray:
    """(T, 2) the shift that holds ``xy`` still over each contact of 2+ frames that has
    ``movable`` frames, faded out over ``fade`` frames either side; where fades meet, the
    stronger one wins.

    A contact is held at the mean of its movable frames, except one that the edit puts down
    (or lifts) and that runs on into frames that may not move: that one is held where those
    frames have it, so the step lands where the source's foot stands. A foot the edit never
    lifts (a wider stance, held from before the range to after it or to the clip's end) keeps
    the edit's place. One that is down while the edit fades (``fade_weight`` in (0, 1)) where the
    motion faded into, ``anchor``, has the foot down too (``anchored``) is held so that the
    faded foot stands still: where the fade has it at the contact's frame deepest in the fade,
    which is the edit's place for a contact that ends as the fade begins and nearly the
    anchor's for one that lasts to its end."""
    shift = np.zeros_like(xy)
    strength = np.zeros(len(xy))
    for first, last in runs(contact):
        span = slice(first, last + 1)
        fixed = ~movable[span]
        if fixed.all():
            continue
        put_down_in_edit = fixed[-1] and not fixed[0] and first > 0
        lifted_in_edit = fixed[0] and not fixed[-1] and last < len(xy) - 1
        held = np.repeat(xy[span][fixed if put_down_in_edit or lifted_in_edit else ~fixed].mean(axis=0)[None],
                         last - first + 1, axis=0)
        at_anchor = anchored[span] & ~fixed if anchored is not None else np.zeros(len(fixed), bool)
        if at_anchor.any() and not fixed.any():
            deepest = np.flatnonzero(at_anchor)[np.argmin(fade_weight[span][at_anchor])]
            w, a = fade_weight[span][:, None], anchor[span, :2]
            still = a[deepest] + w[deepest] * (held[0] - a[deepest])     # the faded foot's place
            held = np.where(at_anchor[:, None], a + (still - a) / w.clip(min=1e-6), still)
        if last == first or np.linalg.norm(held - xy[span], axis=-1).max() > MAX_SHIFT:
            continue   # one low frame is not a contact; a long slide is a shuffle
        idx = np.arange(max(first - fade, 0), min(last + fade, len(xy) - 1) + 1)
        ramp = 1.0 - np.maximum(first - idx, idx - last).clip(min=0) / (fade + 1)
        stronger = ramp > strength[idx]
        idx, ramp = idx[stronger], ramp[stronger]
        inside = np.clip(idx, first, last)
        shift[idx] = ramp[:, None] * (held[inside - first] - xy[inside])
        strength[idx] = ramp
    return shift


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) of each run of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1))
