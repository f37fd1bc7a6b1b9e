"""Speed edits re-time the source at the rate asked, so the source's own poses show it.

Training asks a speed instruction for the source played faster or slower (the targets are
re-timings of the source, training/adjustments.py ``warp_times``), but the network's own
speed edits glide the feet instead of stepping (model card, "Design choices, measured";
README, "Feet on the ground"). For an instruction that reads as a speed (core/understanding.py),
the engine plays the source at a rate: the one the known speed instruction it reads as asks
for (``played_at``), or, where it reads as none, the speed the network chose, measured as
training measures it (the mean keypoint speed, within ``SPEED_RANGE``; ``speed_edit``). Every
pose is the source's, so a planted foot stays planted and nothing changes shape. The rate
ramps in and out with the edit's fade, as the training's speed profiles do. Playing faster
takes source frames from after the range; a motion that repeats at its end (a walk) runs on
past it a cycle at a time (``continued``), and where one that does not has too few for at
least half the change (``largest_rate``), the network's own edit stands.

Where the range fades back into the source, the re-timed frames and the source's own are a
different moment of the motion, and blending them slides the feet (a step half done, blended
with the next). The rate is moved to the nearest one, at least half as far from 1, at which
the two line up (``phase_matched``: a walk a whole number of steps ahead or behind); where
none does, the one nearest to it, and the edit says so. Blender world; no bpy.
"""

from __future__ import annotations

import numpy as np

from .feet import STANDING

#: The slowest and fastest rate: the training's speed amounts (training/adjustments.py).
SPEED_RANGE = (0.5, 2.0)
#: Two frames are the same moment of a motion when their feet, relative to the pelvis, are
#: this close on average (m); the rates tried for it are this far apart.
PHASE_M, RATE_STEP = 0.03, 0.01
#: A motion repeats at its end where its last CYCLE_SECONDS meet a cycle earlier within
#: CYCLE_M (m, relative to the pelvis; one real stride is not the next: 4.8 cm on CMU 006_01).
CYCLE_SECONDS, CYCLE_M = 0.5, 0.06


def speed_edit(source: np.ndarray, edited: np.ndarray, fps: float, first: int, profile: np.ndarray,
               fading: np.ndarray) -> tuple[np.ndarray, float, bool] | None:
    """(the range re-timed (T, 28, 3), its rate, whether it meets the source in step) for the
    range from ``first`` whose ramp is ``profile`` (T,) and whose fade-out frames are
    ``fading``: the source at the rate ``edited`` (the network's edit) plays it, in step where
    it fades out if a rate in reach is; None where the clip has too few frames after the range
    to play it at least half as much faster."""
    span = slice(first, first + len(profile))
    return played_at(source, fps, first, speed_factor(source[span], edited[span], fps, profile), profile, fading)


def played_at(source: np.ndarray, fps: float, first: int, asked: float, profile: np.ndarray,
              fading: np.ndarray) -> tuple[np.ndarray, float, bool] | None:
    """``speed_edit`` at the rate ``asked``: the source's range played at it (in step where
    it fades out if a rate in reach is), its rate and whether in step; None where the clip has
    too few frames after the range to play it at least half as much faster."""
    if asked > 1:   # playing faster may need frames past the clip's end
        source = continued(source, fps, int(np.ceil((SPEED_RANGE[1] - 1) * len(profile))))
    fastest = largest_rate(len(source), first, profile)
    if asked > 1 and fastest - 1 < (asked - 1) / 2:
        return None
    rate, in_step = phase_matched(source, first, min(asked, fastest), profile, fading, fastest)
    return retimed(source, first, rate, profile), rate, in_step


def stride_period(source: np.ndarray, fps: float) -> int | None:
    """Frames in one cycle of a motion that repeats at its end (a walk: one stride), or None:
    the shortest lag, 0.6-2 s, at which its last CYCLE_SECONDS meet themselves one lag earlier
    within CYCLE_M, relative to the pelvis, the feet and the whole body alike (a body standing
    still on its feet while it waves does not repeat)."""
    source = np.asarray(source, np.float64)
    body = source - source[:, :1]
    tail = max(int(round(CYCLE_SECONDS * fps)), 1)

    def gap(lag: int) -> float:
        apart = np.linalg.norm(body[-tail:] - body[-tail - lag:-lag], axis=-1)
        return float(max(apart[:, STANDING].mean(), apart.mean()))

    gaps = {lag: gap(lag) for lag in range(int(0.6 * fps), int(2.0 * fps) + 1) if lag + tail <= len(body)}
    lag = next((lag for lag in gaps if gaps[lag] <= CYCLE_M), None)
    while lag is not None and gaps.get(lag + 1, np.inf) < gaps[lag]:
        lag += 1                                           # down to the best match near it
    return lag


def continued(source: np.ndarray, fps: float, extra: int) -> np.ndarray:
    """``source`` with ``extra`` frames more where it repeats at its end (``stride_period``):
    each new frame the one a cycle earlier, carried as far along the ground as the last cycle
    went, so a speed-up has source poses to play past the clip's end; ``source`` where it
    does not repeat. One stride is not the last one exactly: the difference at the seam fades
    out over the first cycle, so the motion runs on without a pop."""
    source = np.asarray(source, np.float64)
    period = stride_period(source, fps) if extra > 0 else None
    if period is None:
        return source
    step = np.zeros(3)
    step[:2] = source[-1, 0, :2] - source[-1 - period, 0, :2]
    seam = source[-1] - (source[-1 - period] + step)
    out = np.concatenate([source, np.zeros((extra,) + source.shape[1:])])
    for j, t in enumerate(range(len(source), len(out))):
        out[t] = out[t - period] + step + max(1.0 - (j + 1) / period, 0.0) * seam
    return out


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
    own frames on ``fading`` (frame indices, where the range fades out) within PHASE_M, else
    within CYCLE_M (as near as one stride of a real walk comes to the next: a walk run on past
    the clip's end, ``continued``, meets it no nearer); where none does, the one that comes
    nearest, not in step (the fade blends the two moments, and the nearer they are, the less
    the feet slide); ``rate`` itself where nothing fades."""
    source = np.asarray(source, np.float64)
    fading = np.asarray(fading, int)
    if not len(fading) or abs(rate - 1.0) < RATE_STEP:
        return rate, True
    body = source[:, STANDING] - source[:, :1]          # where the body is does not say which moment
    half = 1.0 + (rate - 1.0) / 2           # a match nearer 1 would undo most of the change
    low, high = (SPEED_RANGE[0], half) if rate < 1 else (half, min(SPEED_RANGE[1], fastest))
    candidates = np.arange(low, high + RATE_STEP / 2, RATE_STEP)
    candidates = candidates[np.argsort(np.abs(candidates - rate))]      # nearest the asked rate first
    gaps = np.array([np.linalg.norm(retimed(body, first, c, profile)[fading - first] - body[fading], axis=-1).mean()
                     for c in candidates])
    for within in (PHASE_M, CYCLE_M):
        if (gaps <= within).any():
            return float(candidates[np.argmax(gaps <= within)]), True
    return float(candidates[np.argmin(gaps)]), False


def largest_rate(n_frames: int, first: int, profile: np.ndarray) -> float:
    """The fastest rate at which the source from ``first`` does not run out within the range
    (``profile`` (T,) its ramp): playing faster needs frames the clip does not have."""
    ramped = float(np.sum(np.asarray(profile, np.float64)[1:]))
    room = (n_frames - 1 - first) - (len(profile) - 1)      # source frames after the range
    return 1.0 + room / ramped if ramped > 1e-9 else 1.0
