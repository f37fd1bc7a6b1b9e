"""ReFit's main job: a character walks, and two instructions change parts of the walk.

Builds the demo character (the ReFit body, skinned), keys a procedural walk on it, edits it
with time-variant instructions through ``refit_addon.api.edit_action``, then saves the scene,
a before/after stick plot and a contact sheet of the skinned character (Workbench renders,
source above result at four frames of each edit) and prints a summary:

    python scripts/demo.py [--frames 150] [--edit "20:70:raise the right hand higher" ...]
                           [--out demo_out] [--seed 0] [--sampler ddim|ddpm] [--weights FILE]

The default edits are set on the 150-frame walk and scale with --frames; --edit replaces
them. Without the editing model's weights (refit_addon/weights/refit_editor.safetensors, or
--weights) the demo says so and re-fits the walk without edits, end to end.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from refit_addon.core.options import SAMPLERS  # noqa: E402
from refit_batch import parse_edit  # noqa: E402  (scripts/, beside this file)

FPS = 30
DEFAULT_FRAMES = 150
DEFAULT_EDITS = ((20, 70, "raise the right hand higher"), (71, 150, "walk in a masculine way"))

SOURCE_COLOR = "#adb5bd"                  # the source: a wide light "ghost" behind the result
KEPT_COLOR = "#343a40"                    # the result outside every edit
EDIT_COLORS = ("#e8590c", "#7048e8", "#0c8599", "#c2255c")


def default_edits(n_frames: int) -> list[tuple[int, int, str]]:
    """DEFAULT_EDITS moved to a walk of n_frames (frames 1..n), keeping their share of it (and
    the last one ending on the last frame)."""
    scale = n_frames / DEFAULT_FRAMES
    return [(max(1, round(first * scale)), n_frames if last == DEFAULT_FRAMES else round((last + 1) * scale) - 1,
             text) for first, last, text in DEFAULT_EDITS]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=DEFAULT_FRAMES, help=f"walk length at {FPS} fps")
    p.add_argument("--edit", dest="edits", action="append", type=parse_edit, default=[],
                   metavar="FIRST:LAST:TEXT", help="an instruction over frames FIRST..LAST (repeatable)")
    p.add_argument("--out", type=Path, default=Path("demo_out"), help="folder for the .blend and the .png")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sampler", choices=list(SAMPLERS), help="ddim: 10 steps (default), ddpm: the paper's 100, about 10x slower")
    p.add_argument("--weights", type=Path, help="editing model to use instead of the shipped one")
    return p


# ---------------------------------------------------------------------------------------------
# The picture


def _limb_sides():
    """Indices of the body's bones (child joint, parent joint) on the left side, and the rest."""
    from refit_addon.core import keypoints as kp

    bones = [(j, p) for j, p in enumerate(kp.BODY_PARENTS) if p >= 0]
    left = [b for b in bones if kp.KEYPOINT_NAMES[b[0]].startswith("left_")]
    return left, [b for b in bones if b not in left]


def _draw_figure(ax, joints, axes, color, *, far_side: str | None, ghost: bool):
    """A stick figure of (28, 3) keypoints on world ``axes`` ((h, sign), v); the far side lighter.

    ``ghost``: the source pose, wide and light, drawn behind the result.
    """
    import matplotlib.colors as mcolors
    import matplotlib.patches as mpatches

    from refit_addon.core import keypoints as kp

    (h_axis, h_sign), v_axis = axes
    xy = np.stack([h_sign * joints[:, h_axis], joints[:, v_axis]], -1)
    width, z = (6.0, 1) if ghost else (2.4, 3)
    pale = tuple(0.5 + 0.5 * c for c in mcolors.to_rgb(color))
    left, rest = _limb_sides()
    for bones, side in ((left, "left"), (rest, "right")):
        far = side == far_side
        for j, p in bones:
            ax.plot(*xy[[p, j]].T, color=pale if far else color, lw=width, solid_capstyle="round",
                    zorder=z - far)
    head = kp.KEYPOINT_INDEX["head"]
    eyes = [kp.KEYPOINT_INDEX["left_eye"], kp.KEYPOINT_INDEX["right_eye"]]
    center = (xy[head] + xy[eyes].mean(0)) / 2 + (0.0, 0.03)
    ax.add_patch(mpatches.Circle(center, 0.095, fc=color if ghost else "white", ec=color,
                                 lw=width / 2 if ghost else width, zorder=z + 0.5))


def _edit_color(frame: int, edits) -> str:
    for i, e in enumerate(edits):
        if e.first <= frame <= e.last:
            return EDIT_COLORS[i % len(EDIT_COLORS)]
    return KEPT_COLOR


def _snapshot_frames(frames: np.ndarray, source: np.ndarray, edited: np.ndarray, edits) -> list[int]:
    """Frames to draw: where each edit changes the body most, one before and after; else evenly spaced."""
    change = np.linalg.norm(edited - source, axis=-1).mean(-1)           # (T,)
    picks = []
    for e in edits:  # away from the range's ends, where the edit fades in and out
        margin = (e.last - e.first) // 10
        inside = np.flatnonzero((frames >= e.first + margin) & (frames <= e.last - margin))
        picks.append(int(frames[inside[np.argmax(change[inside])]]))
    if edits and edits[0].first - frames[0] >= 5:
        picks.append(int(frames[0] + (edits[0].first - frames[0]) // 2))
    if edits and frames[-1] - edits[-1].last >= 5:
        picks.append(int(edits[-1].last + (frames[-1] - edits[-1].last + 1) // 2))
    if len(picks) < 3:
        picks += [int(f) for f in np.linspace(frames[0], frames[-1], 6)[1:-1]]
    return sorted(set(picks))[:6]


def plot_before_after(path: Path, frames: np.ndarray, source: np.ndarray, edited: np.ndarray, edits,
                      title: str, subtitle: str) -> list[int]:
    """Save the before/after picture: side and front views at a few frames, heights over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from refit_addon.core import keypoints as kp

    shots = _snapshot_frames(frames, source, edited, edits)
    pelvis, wrist = kp.KEYPOINT_INDEX["pelvis"], kp.KEYPOINT_INDEX["right_wrist"]
    top = max(2.0, float(max(source[..., 2].max(), edited[..., 2].max())) + 0.15)
    plt.rcParams.update({"font.size": 10, "axes.titlesize": 10, "font.family": "DejaVu Sans"})
    index = [int(np.flatnonzero(frames == f)[0]) for f in shots]
    # Each panel is centred between the two pelvises, all panels at one scale wide enough for both.
    drift = np.abs(source[index, pelvis, :2] - edited[index, pelvis, :2]).max()
    half_width = min(0.85 + drift / 2, 1.6)
    width = 2.5 * max(len(shots), 4) + 1
    panel = (width - 1) / len(shots) * (top + 0.05) / (2 * half_width)      # inches, at equal aspect
    height = 2 * panel + 5.2
    fig = plt.figure(figsize=(width, height), facecolor="white")
    below = lambda inches: 1 - inches / height  # noqa: E731  (figure fraction, from the top)
    grid = fig.add_gridspec(4, len(shots), height_ratios=[panel, panel, 1.6, 1.6], hspace=0.3, wspace=0.08,
                            top=below(1.45), bottom=0.5 / height)
    # Side view from the character's right (forward to the right), front view facing it.
    views = (("side view", ((1, -1.0), 2), "left"), ("front view", ((0, 1.0), 2), None))
    for row, (label, axes, far) in enumerate(views):
        h_axis, h_sign = axes[0]
        pelvises = h_sign * np.stack([source[index, pelvis, h_axis], edited[index, pelvis, h_axis]])
        for col, (frame, i) in enumerate(zip(shots, index)):
            color = _edit_color(frame, edits)
            ax = fig.add_subplot(grid[row, col])
            mid = pelvises[:, col].mean()
            _draw_figure(ax, source[i], axes, SOURCE_COLOR, far_side=far, ghost=True)
            _draw_figure(ax, edited[i], axes, color, far_side=far, ghost=False)
            ax.axhline(0.0, color="#ced4da", lw=1.5, zorder=0)
            ax.set_xlim(mid - half_width, mid + half_width)
            ax.set_ylim(-0.05, top)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([] if col else [0, 0.5, 1.0, 1.5, 2.0])
            for side in ("top", "right", "bottom") + (("left",) if col else ()):
                ax.spines[side].set_visible(False)
            if col == 0:
                ax.set_ylabel(f"{label}\nheight (m)")
            if row == 0:
                ax.set_title(f"frame {frame}", color=color, fontweight="bold")

    curves = ((wrist, "right wrist height (m)"), (pelvis, "pelvis height (m)"))
    for row, (joint, label) in enumerate(curves):
        ax = fig.add_subplot(grid[2 + row, :])
        for k, e in enumerate(edits):
            c = EDIT_COLORS[k % len(EDIT_COLORS)]
            ax.axvspan(e.first - 0.5, e.last + 0.5, color=c, alpha=0.12, lw=0)
            if row == 0:
                ax.text((e.first + e.last) / 2, 1.02, textwrap.shorten(f'"{e.text}"', 48), color=c,
                        ha="center", va="bottom", fontweight="bold", transform=ax.get_xaxis_transform())
        for frame in shots:
            ax.axvline(frame, color="#dee2e6", lw=1, ls=":", zorder=0)
        ax.plot(frames, source[:, joint, 2], color=SOURCE_COLOR, lw=2, ls="--", label="source walk")
        ax.plot(frames, edited[:, joint, 2], color=KEPT_COLOR, lw=2, label="ReFit result")
        for k, e in enumerate(edits):
            inside = (frames >= e.first) & (frames <= e.last)
            ax.plot(frames[inside], edited[inside, joint, 2], color=EDIT_COLORS[k % len(EDIT_COLORS)], lw=2.2)
        ax.set_xlim(frames[0], frames[-1])
        ax.set_ylabel(label)
        ax.spines[["top", "right"]].set_visible(False)
        ax.grid(axis="y", color="#f1f3f5")
        if row == 1:
            ax.set_xlabel(f"frame ({FPS} fps)")
    legend = [Line2D([], [], color=SOURCE_COLOR, lw=2.5, label="source walk")]
    legend += [Line2D([], [], color=EDIT_COLORS[k % len(EDIT_COLORS)], lw=2.5, label=f"edited: {e.text}")
               for k, e in enumerate(edits)]
    legend.append(Line2D([], [], color=KEPT_COLOR, lw=2.5, label="ReFit result outside the edits" if edits
                         else "ReFit re-fit"))
    fig.suptitle(title, fontsize=15, fontweight="bold", y=below(0.1), va="top")
    fig.text(0.5, below(0.45), subtitle, ha="center", va="top", fontsize=11, color="#495057")
    fig.legend(handles=legend, loc="upper center", ncol=len(legend), frameon=False, bbox_to_anchor=(0.5, below(0.75)))
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return shots


# ---------------------------------------------------------------------------------------------


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.frames < 2:
        parser.error("--frames must be at least 2")
    import bpy

    from refit_addon import api
    from refit_addon.blender import character, preview
    from refit_addon.core import engine
    from refit_addon.core import keypoints as kp

    timings: dict[str, float] = {}

    def stage(name, start):
        timings[name] = time.perf_counter() - start

    edits = args.edits or default_edits(args.frames)
    weights = args.weights or engine.EDITOR_PATH
    if not weights.exists():
        shown = weights.relative_to(ROOT) if weights.is_relative_to(ROOT) else weights
        print(f"ReFit demo: the editing model is not trained yet ({shown} missing): "
              "re-fitting the walk without edits")
        edits = []

    bpy.ops.wm.read_homefile(use_empty=True)
    t = time.perf_counter()
    obj = character.build_refit_character("ReFit")
    stage("build", t)
    t = time.perf_counter()
    source = character.apply_walk(obj, args.frames, fps=FPS)
    stage("walk", t)
    try:
        if edits:
            t = time.perf_counter()
            engine.default_editor(weights)
            stage("load model", t)
        result = api.edit_action(obj, edits, seed=args.seed, sampler=args.sampler, weights=weights)
    except (ValueError, RuntimeError) as err:  # a bad request, a model that does not load, missing packages
        print(f"demo: error: {err}", file=sys.stderr)
        return 1
    timings.update({k.removesuffix("_s"): v for k, v in result.timings.items()})

    args.out.mkdir(parents=True, exist_ok=True)
    blend, png = args.out / "refit_demo.blend", args.out / "refit_demo.png"
    frames = np.arange(result.frame_range[0], result.frame_range[1] + 1)
    before = character.read_keypoints(obj, source, frames)
    after = character.read_keypoints(obj, result.action, frames)
    fit = f"fit error {result.fit_error_cm:.2f} cm"
    if result.edits:
        subtitle = f"{len(result.edits)} instructions, edited by ReFit; {fit}"
    else:
        subtitle = f"re-fit without edits: the editing model is not trained yet; {fit}"
    t = time.perf_counter()
    plot_before_after(png, frames, before, after, result.edits,
                      f"ReFit demo: a {args.frames}-frame walk at {FPS} fps", subtitle)
    stage("plot", t)
    sheet = args.out / "refit_demo_sheet.png"
    if result.edits:
        t = time.perf_counter()
        preview.contact_sheet(obj, source, result.action, [(e.first, e.last, e.text) for e in result.edits], sheet)
        stage("render", t)
    t = time.perf_counter()
    bpy.context.scene.frame_set(int(frames[0]))
    bpy.ops.wm.save_as_mainfile(filepath=str(blend.resolve()), check_existing=False)
    stage("save", t)

    body = next(c for c in obj.children if c.type == 'MESH')
    wrist, pelvis = kp.KEYPOINT_INDEX["right_wrist"], kp.KEYPOINT_INDEX["pelvis"]
    print("ReFit demo")
    print(f"  character  {obj.name}: {len(obj.data.bones)} bones, {len(body.data.vertices)}-vertex skinned body")
    print(f"  motion     {args.frames} frames at {FPS} fps (frames {frames[0]}-{frames[-1]}), action {source.name!r}")
    for e in result.edits:
        inside = (frames >= e.first) & (frames <= e.last)
        dw, dp = (float((after[inside, j, 2] - before[inside, j, 2]).mean()) for j in (wrist, pelvis))
        print(f"  edit       {e.first}-{e.last} {e.text!r}: mean height change right wrist {dw:+.3f} m, "
              f"pelvis {dp:+.3f} m")
    if not result.edits:
        print("  edits      none applied (re-fit)")
    for reading in result.readings:
        print(f"  read       {reading.summary()}")
    for note in result.notes:
        print(f"  parts      {note}")
    for warning in result.warnings:
        print(f"  warning    {warning}")
    print(f"  result     action {result.action.name!r}, fit error {result.fit_error_cm:.2f} cm mean, "
          f"{result.max_fit_error_cm:.2f} cm max")
    print("  time       " + " | ".join(f"{k} {v:.2f} s" for k, v in timings.items()))
    print(f"  wrote      {blend}\n             {png}" + (f"\n             {sheet}" if result.edits else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
