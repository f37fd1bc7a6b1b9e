"""Speed edits re-time the source: the network says how much faster, the source's own poses show it.

Training asks a speed instruction for the source played faster or slower (the targets are
re-timings of the source, training/adjustments.py ``warp_times``), but the network's own
speed edits glide the feet instead of stepping (model card, "Design choices, measured";
README, "Feet on the ground"). For an instruction that reads as a speed (core/understanding.py),
the engine keeps the speed the network chose, measured as training measures it (the mean
keypoint speed, within ``SPEED_RANGE``), and plays the source at that rate: every pose is the
source's, so a planted foot stays planted and nothing changes shape. The rate ramps in and
out with the edit's fade, as the training's speed profiles do. Playing faster takes source
frames from after the range; where the clip has too few for at least half the change
(``largest_rate``), the network's own edit stands.

Where the range fades back into the source, the re-timed frames and the source's own are a
different moment of the motion, and blending them slides the feet (a step half done, blended
with the next). The rate is moved to the nearest one, at least half as far from 1, at which
the two line up (``phase_matched``: a walk a whole number of steps ahead or behind); where
none does (too few frames after the range to play a whole step more), the one nearest to it,
and the edit says so. Blender world; no bpy.
"""

from __future__ import annotations

import numpy as np

from .feet import STANDING

#: The slowest and fastest rate: the training's speed amounts (training/adjustments.py).
SPEED_RANGE = (0.5, 2.0)
#: Two frames are the same moment of a motion when their feet, relative to the pelvis, are
#: this close on average (m); the rates tried for it are this far apart.
PHASE_M, RATE_STEP = 0.03, 0.01


def speed_edit(source: np.ndarray, edited: np.ndarray, fps: float, first: int, profile: np.ndarray,
               fading: np.ndarray) -> tuple[np.ndarray, float, bool] | None:
    """(the range re-timed (T, 28, 3), its rate, whether it meets the source in step) for the
    range from ``first`` whose ramp is ``profile`` (T,) and whose fade-out frames are
    ``fading``: the source at the rate ``edited`` (the network's edit) plays it, in step where
    it fades out if a rate in reach is; None where the clip has too few frames after the range
    to play it at least half as much faster."""
    span = slice(first, first + len(profile))
    asked = speed_factor(source[span], edited[span], fps, profile)
    fastest = largest_rate(len(source), first, profile)
    if asked > 1 and fastest - 1 < (asked - 1) / 2:
        return None
    rate, in_step = phase_matched(source, first, min(asked, fastest), profile, fading, fastest)
    return retimed(source, first, rate, profile), rate, in_step


def mean_speed(joints: np.ndarray, fps: float) -> float:
    """Mean keypoint speed (m/s) of (T, 28, 3): the quantity a speed instruction changes."""
    joints = np.asarray(joints, np.float64)
    if len(joints) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(joints, axis=0), axis=-1).mean() * fps)


def speed_factor(source: np.ndarray, edited: np.ndarray, fps: float, profile: np.ndarray) -> float:
    """The rate at which ``edited`` plays ``source`` (both (T, 28, 3), one range): the ratio of
    their mean keypoint speeds, undone of the ramp ``profile`` (T,) in [0, 1] the rate follows,
    within SPEED_RANGE."""
    base = mean_speed(source, fps)
    if base < 1e-6:                        # a still body has no pace to change
        return 1.0
    ratio = mean_speed(edited, fps) / base
    share = float(np.mean(profile)) if len(profile) else 0.0
    factor = 1.0 + (ratio - 1.0) / share if share > 1e-6 else 1.0
    return float(np.clip(factor, *SPEED_RANGE))


def retimed(source: np.ndarray, first: int, factor: float, profile: np.ndarray) -> np.ndarray:
    """(len(profile), 28, 3) the source from frame ``first`` played ``factor`` times as fast,
    the rate 1 + (factor - 1) * profile on each frame; the clip's last frame holds where the
    source runs out."""
    source = np.asarray(source, np.float64)
    rate = 1.0 + (factor - 1.0) * np.asarray(profile, np.float64)
    times = first + np.concatenate([[0.0], np.cumsum(rate[1:])])
    times = np.clip(times, 0, len(source) - 1)
    lo = np.floor(times).astype(int)
    hi = np.minimum(lo + 1, len(source) - 1)
    frac = (times - lo)[:, None, None]
    return (1 - frac) * source[lo] + frac * source[hi]


def phase_matched(source: np.ndarray, first: int, rate: float, profile: np.ndarray, fading: np.ndarray,
                  fastest: float = SPEED_RANGE[1]) -> tuple[float, bool]:
    """(rate, in step): the rate nearest ``rate``, in SPEED_RANGE, at most ``fastest`` and at
    least half as far from 1, at which the re-timed source from ``first`` meets the source's
    own frames on ``fading`` (frame indices, where the range fades out) within PHASE_M; where
    none does, the one that comes nearest, not in step (the fade blends the two moments, and
    the nearer they are, the less the feet slide); ``rate`` itself where nothing fades."""
    source = np.asarray(source, np.float64)
    fading = np.asarray(fading, int)
    if not len(fading) or abs(rate - 1.0) < RATE_STEP:
        return rate, True
    body = source[:, STANDING] - source[:, :1]          # where the body is does not say which moment
    half = 1.0 + (rate - 1.0) / 2           # a match nearer 1 would undo most of the change
    low, high = (SPEED_RANGE[0], half) if rate < 1 else (half, min(SPEED_RANGE[1], fastest))
    candidates = np.arange(low, high + RATE_STEP / 2, RATE_STEP)
    gaps = []
    for candidate in candidates[np.argsort(np.abs(candidates - rate))]:
        played = retimed(body, first, candidate, profile)[fading - first]
        gaps.append((float(np.linalg.norm(played - body[fading], axis=-1).mean()), float(candidate)))
        if gaps[-1][0] <= PHASE_M:
            break
    return (gaps[-1][1], True) if gaps[-1][0] <= PHASE_M else (min(gaps)[1], False)


def largest_rate(n_frames: int, first: int, profile: np.ndarray) -> float:
    """The fastest rate at which the source from ``first`` does not run out within the range
    (``profile`` (T,) its ramp): playing faster needs frames the clip does not have."""
    ramped = float(np.sum(np.asarray(profile, np.float64)[1:]))
    room = (n_frames - 1 - first) - (len(profile) - 1)      # source frames after the range
    return 1.0 + room / ramped if ramped > 1e-9 else 1.0
