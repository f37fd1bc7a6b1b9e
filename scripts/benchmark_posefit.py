"""Pose-fitting accuracy and speed on held-out real clips (test split, never trained on).

For each clip, two targets:
- the ReFit body: the clip's poses retargeted onto it (posefit.retarget_to_refit), so the
  target is reachable and the figure measures the fitter, not a proportion mismatch;
- the clip's own skeleton (Bandai / CMU iClone BVH), keypoints straight from its FK.
Each is fitted with the shipped initializer + 120 Adam steps (with and without the retries
of badly fitted frames), and with the baseline: Adam alone from the rest pose, same steps,
no retries. Segments of 300 frames at the clip's own rate. Beside the keypoint error, the
fitted bones against the clip's own (core/rigspace.py): what keypoints alone leave free.

    python scripts/benchmark_posefit.py --data ../shared/data --clips 12
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from refit_addon.core.datasets import iter_clips  # noqa: E402
from refit_addon.core.posefit import fit_pose, load_initializer, retarget_to_refit  # noqa: E402
from refit_addon.core.rigmaps import KeypointRig, refit_keypoint_rig  # noqa: E402
from refit_addon.core.rigspace import angle_deg, keypoint_rig_report  # noqa: E402
from refit_addon.core.splits import split_of  # noqa: E402

FRAMES = 300


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data")
    ap.add_argument("--clips", type=int, default=12, help="held-out clips per dataset")
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    initializer = load_initializer()
    refit = refit_keypoint_rig()
    rows: dict[tuple[str, str], list] = {}
    counts: dict[str, int] = {}
    for info, motion in iter_clips(args.data):
        if split_of(info.dataset, info.name) != "test":
            continue
        if counts.get(info.dataset, 0) >= args.clips or motion.n_frames < 30:
            continue
        counts[info.dataset] = counts.get(info.dataset, 0) + 1
        rig = KeypointRig.from_skeleton(motion.skeleton)
        rot, pos = motion.world_transforms()
        start = (motion.n_frames - FRAMES) // 2 if motion.n_frames > FRAMES else 0
        rot, pos = rot[start:start + FRAMES], pos[start:start + FRAMES]
        own = rig.keypoints_from_world(rot, pos, motion.skeleton.names)
        deltas = torch.from_numpy(retarget_to_refit(rig, rot, motion.skeleton.names))
        on_refit = refit.keypoints_from_deltas(deltas, torch.from_numpy(own[:, 0])).numpy()
        index = {b: i for i, b in enumerate(motion.skeleton.names)}
        own_deltas = rot[:, [index[b] for b in rig.bone_names]] @ np.swapaxes(rig.rest_rotations, -1, -2)
        for body, target_rig, target, truth in (("ReFit body", refit, on_refit, deltas.numpy()),
                                                (info.dataset, rig, own, own_deltas)):
            for method, init, retry in (("MLP + Adam (+ retries)", initializer, 3.0),
                                        ("MLP + Adam, no retries", initializer, None),
                                        ("Adam from rest (baseline)", None, None)):
                fit = fit_pose(target_rig, target, initializer=init, steps=args.steps, retry_cm=retry)
                bones = keypoint_rig_report(target_rig, truth, fit.deltas, np.zeros(truth.shape[:2], bool),
                                            np.ones(len(target), bool), target, fit.keypoints, motion.fps)
                rows.setdefault((body, method), []).append(
                    (fit.error.mean() * 100, fit.error.max() * 100, fit.seconds, len(target),
                     float(angle_deg(fit.deltas, truth).mean()), bones.twist_max_deg, bones.flips,
                     bones.sliding_source, bones.sliding_result))
        print(f"  {info.name}: {len(own)} frames", flush=True)

    print(f"\nPose fitting, {args.steps} Adam steps, held-out clips ({', '.join(f'{k}: {v}' for k, v in counts.items())}), "
          f"{args.threads} threads")
    print("In the bones, against the clip's own rotations: mean angle of a fitted bone's world rotation, the\n"
          "largest twist about a bone's own axis (mean over clips), flips (frame steps beyond the clip's largest\n"
          "+ 45 degrees, all clips), foot sliding of the clip's and the fitted ankles and balls (mean share).")
    print(f"{'target rig':<14} {'method':<27} {'mean cm':>8} {'max cm':>8} {'s / 300 frames':>15} "
          f"{'angle deg':>10} {'twist deg':>10} {'flips':>6} {'sliding %':>14}")
    for (body, method), vals in rows.items():
        v = np.array(vals)
        frames = v[:, 3]
        mean_cm = float((v[:, 0] * frames).sum() / frames.sum())
        per300 = float((v[:, 2] / frames * FRAMES).mean())
        sliding = f"{100 * v[:, 7].mean():.1f} -> {100 * v[:, 8].mean():.1f}"
        print(f"{body:<14} {method:<27} {mean_cm:8.3f} {v[:, 1].max():8.2f} {per300:15.3f} "
              f"{v[:, 4].mean():10.1f} {v[:, 5].mean():10.1f} {int(v[:, 6].sum()):6d} {sliding:>14}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
