"""Amounts that mean what they say: what an instruction naming degrees or centimetres gets.

    python scripts/evaluate_amounts.py [--data ../shared/data] [--clips 2] [--sampler ddim]

For each adjustment kind with a unit (``training/adjustments.py``: arm raise, lean, head turn
and pitch in degrees; crouch and stance in centimetres) and amounts inside and outside the
training options, the instruction is phrased as the training templates do ("raise the right
arm by 30 degrees") and applied to the procedural walk and ``--clips`` test-split Bandai
walks over frames 10 to the last but 10. The change is measured from the keypoints alone
(``adjustments.change``, over the frames the fades leave whole) and set against the amount
asked, beside the same instruction without an amount. Prints a Markdown table per kind and
the mean absolute error inside and outside the training amounts.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: kind -> (side, phrasing with {amount} in the unit's words, phrasing with no amount,
#: the amounts to ask, in the kind's unit: degrees or metres).
CASES = {
    "arm_raise": ("right", "raise the right arm by {deg} degrees", "raise the right arm higher",
                  (15.0, 30.0, 45.0, 60.0, 90.0)),
    "lean": ("", "lean forward by {deg} degrees", "lean forward", (10.0, 20.0, 30.0, 45.0)),
    "head_turn": ("", "turn the head to the left by {deg} degrees", "turn the head to the left",
                  (20.0, 40.0, 60.0, 80.0)),
    "head_pitch": ("", "look up by {deg} degrees", "look up", (15.0, 30.0, 45.0)),
    "crouch": ("", "crouch lower by {cm} centimetres", "crouch lower", (-0.05, -0.1, -0.2, -0.3)),
    "stance": ("", "widen the stance by {cm} centimetres", "widen the stance", (0.1, 0.2, 0.3)),
}


def _walks(data: Path, n: int) -> list[tuple[str, np.ndarray, float]]:
    """(name, keypoints (T, 28, 3), fps): the procedural walk and n test-split Bandai walks."""
    from refit_addon.core.datasets import iter_clips
    from refit_addon.core.procedural import walk_keypoints
    from refit_addon.core.rigmaps import KeypointRig
    from refit_addon.core.splits import split_of

    out = [("procedural walk", walk_keypoints(300, fps=30.0).astype(np.float32), 30.0)]
    if n and data.exists():
        for info, motion in iter_clips(data, ("bandai-namco",)):
            if not info.name.startswith("dataset-2_walk_") or split_of(info.dataset, info.name) != "test":
                continue
            rig = KeypointRig.from_skeleton(motion.skeleton)
            rot, pos = motion.world_transforms()
            keys = rig.keypoints_from_world(rot, pos, motion.skeleton.names).astype(np.float32)
            out.append((info.name, keys[:300], motion.fps))
            if len(out) > n:
                break
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--clips", type=int, default=2, help="test-split Bandai walks besides the procedural one")
    ap.add_argument("--sampler", default="ddim")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from refit_addon.core import engine
    from refit_addon.core.options import EditOptions
    from refit_addon.training.adjustments import KINDS, change

    editor = engine.default_editor()
    walks = _walks(args.data, args.clips)
    print(f"clips: {', '.join(name for name, _, _ in walks)}; sampler {args.sampler}\n")
    errors = {"inside": [], "outside": []}
    for kind, (side, phrasing, plain, amounts) in CASES.items():
        unit, scale = ("deg", 1.0) if KINDS[kind].unit == "deg" else ("cm", 100.0)
        print(f"### {kind}\n\n| instruction | asked {unit} | got {unit} (mean over clips) | error {unit} |")
        print("|---|---:|---:|---:|")
        for amount in (None, *amounts):
            text = plain if amount is None else phrasing.format(deg=f"{abs(amount):g}", cm=f"{abs(amount) * 100:g}")
            got = []
            for _, joints, fps in walks:
                last = len(joints) - 11
                fade = int(round(engine.BLEND_SECONDS * fps)) + 1
                edited = editor.edit(joints, fps, [(10, last, text)], EditOptions(sampler=args.sampler))
                got.append(change(kind, joints, edited, side, frames=(10 + fade, last - fade), fps=fps) * scale)
            mean = float(np.mean(got))
            if amount is None:
                print(f"| {text} | (none) | {mean:.1f} | |")
                continue
            asked = amount * scale
            inside = amount in KINDS[kind].amounts
            errors["inside" if inside else "outside"].append(abs(mean - asked))
            print(f"| {text} | {asked:g}{'' if inside else ' (not trained)'} | {mean:.1f} | {mean - asked:+.1f} |")
        print()
    for where, values in errors.items():
        print(f"mean absolute error, amounts {where} the training options: {np.mean(values):.1f} "
              f"(in each kind's unit, {len(values)} amounts)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
