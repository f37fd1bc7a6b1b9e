"""What a cache holds, in numbers (``summary``) and in pictures (``plot_triplets``)."""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from ..core import keypoints as kp
from .instructions import style_key
from .motion_cache import FPS, MotionCache
from .sampler import LOCOMOTION


def _hours(frames: int) -> str:
    return f"{frames / FPS / 3600:.2f} h"


def _table(title: str, rows: dict, unit=lambda v: str(v)) -> list[str]:
    lines = [title]
    lines += [f"  {k:<36} {unit(v)}" for k, v in sorted(rows.items(), key=lambda kv: str(kv[0]))]
    return lines


def summary(cache: MotionCache, window: int = 16) -> str:
    """Counts per split, dataset, content, style and task, and hours of motion."""
    clips = cache.clips
    stats = f"lo {np.round(cache.stats.lo, 3)} hi {np.round(cache.stats.hi, 3)}" if cache.stats else "none"
    lines = [f"{len(clips)} clips, {len(cache.quats)} frames at {FPS:g} fps ({_hours(len(cache.quats))}); "
             f"{len(cache.instructions)} instructions; normalization stats (model space, m): {stats}"]
    per = defaultdict(lambda: [0, 0, 0])   # clips, frames, windows
    for c in clips:
        for key in ((("split", c.split),), (("dataset", c.dataset), ("split", c.split))):
            row = per[key]
            row[0] += 1
            row[1] += c.n_frames
            row[2] += max(0, c.n_frames - window + 1)
    lines += _table(f"clips / hours / {window}-frame windows by split and dataset:",
                    {" ".join(v for _, v in k): f"{v[0]:5d} clips  {_hours(v[1])}  {v[2]:7d} windows"
                     for k, v in per.items()})
    content, style = Counter(), Counter()
    content_frames, style_frames = Counter(), Counter()
    for c in clips:
        content[c.content] += 1
        content_frames[c.content] += c.n_frames
        if c.style:
            style[style_key(c.style)] += 1
            style_frames[style_key(c.style)] += c.n_frames
    lines += _table("content (clips, hours):", {k: f"{content[k]:5d}  {_hours(content_frames[k])}" for k in content})
    lines += _table("style (instruction style; clips, hours):",
                    {k: f"{style[k]:5d}  {_hours(style_frames[k])}" for k in style})

    pair_kind = Counter()
    for s, t, _ in cache.pairs:
        a, b = style_key(clips[s].style), style_key(clips[t].style)
        kind = "style->normal" if b == "normal" else "normal->style" if a == "normal" else "style->style"
        pair_kind[(clips[s].split, kind)] += 1
    lines += _table("task style: aligned pairs by split and direction:", {" ".join(k): v for k, v in pair_kind.items()})
    target_styles = Counter((clips[s].split, style_key(clips[t].style)) for s, t, _ in cache.pairs)
    lines += _table("task style: pairs by split and target style:", {" ".join(k): v for k, v in target_styles.items()})
    donors = Counter((clips[c].split, f"{a} {side}".strip()) for c, _, _, a, side in cache.segments)
    frames = Counter()
    for c, b, e, a, side in cache.segments:
        frames[(clips[c].split, f"{a} {side}".strip())] += e - b
    lines += _table("task body_part: donor segments (frames) by split and action:",
                    {" ".join(k): f"{donors[k]:5d} ({frames[k]} frames)" for k in donors})
    kicks = Counter((clips[c].split, side) for c, _, side in cache.kicks)
    lines += _table("task fine: kick peaks (kick_height) by split and leg:", {" ".join(k): v for k, v in kicks.items()})
    loco = Counter(c.split for c in clips if c.content in LOCOMOTION and c.n_frames >= window)
    lines += _table("task fine: locomotion clips for arm_swing by split:", dict(loco))
    lines.append("task fine: every other kind applies to every window; task keep: every window")
    return "\n".join(lines)


_COLOR = {"left": "tab:blue", "right": "tab:red"}


def _bones():
    edges = [(j, p) for j, p in enumerate(kp.KEYPOINT_PARENTS) if p >= 0]
    return [(j, p, _COLOR.get(kp.KEYPOINT_NAMES[j].split("_")[0], "black")) for j, p in edges]


def _project(points: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """A three-quarter view from the character's front left, ``centre``'s ground point in the
    middle: (..., 3) -> (..., 2)."""
    p = points - centre * np.array([1.0, 1.0, 0.0])
    yaw = np.radians(30)
    screen_x = p[..., 0] * np.cos(yaw) + p[..., 1] * np.sin(yaw)
    return np.stack([screen_x, p[..., 2]], -1)


def plot_triplets(triplets, path: Path, frames: int = 4) -> None:
    """One row per triplet, ``frames`` panels, source (grey, left) beside target (colour, right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(triplets), frames, figsize=(3.2 * frames, 3.0 * len(triplets)), squeeze=False)
    fig.subplots_adjust(hspace=0.6, left=0.03, right=0.99, top=0.96, bottom=0.02)
    bones = _bones()
    for row, tri in zip(axes, triplets):
        span = tri.adjustment.frames if tri.adjustment else (0, len(tri.source))
        shown = np.linspace(span[0], span[1] - 1, frames).round().astype(int)
        for ax, t in zip(row, shown):
            for motion, shift, grey in ((tri.source, -0.55, True), (tri.target, 0.55, False)):
                xy = _project(motion[t], motion[t, 0]) + np.array([shift, 0.0])
                for j, p, color in bones:
                    ax.plot(xy[[j, p], 0], xy[[j, p], 1], color="0.55" if grey else color, lw=1.6)
            ax.axhline(0.0, color="0.8", lw=0.8)
            ax.set_xlim(-1.5, 1.5)
            ax.set_ylim(-0.1, 2.1)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"frame {t}", fontsize=7, pad=2)
        spec = tri.adjustment
        extra = f"  [{spec.kind} {spec.side} asked {spec.asked:g}, target {spec.measured:.3g}]" if spec else ""
        row[0].set_ylabel(f"{tri.task}", fontsize=9)
        fig.text(0.01, row[0].get_position().y1 + 0.012, f"{tri.task}: \"{tri.text}\"{extra}  ({', '.join(tri.clips)})",
                 fontsize=9, ha="left", va="bottom")
    fig.savefig(path, dpi=80)
    plt.close(fig)
