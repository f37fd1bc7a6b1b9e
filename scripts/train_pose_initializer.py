"""Train the pose-fitting initializer MLP on the ReFit body with poses from the shared mocap.

Poses are retargeted, not fitted: each mocap bone's world delta rotation (rotation away
from its rest orientation) is carried onto the ReFit body through rest-pose alignment
(posefit.rest_alignment), then the ReFit body's forward kinematics gives the keypoints.
That yields exact (keypoints, rotations) pairs of real poses on our own rig. Only the
train split is used; the benchmark measures on held-out takes.

    python scripts/train_pose_initializer.py --data ../shared/data --minutes 10
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from refit_addon.core.datasets import iter_clips  # noqa: E402
from refit_addon.core.posefit import (INITIALIZER_PATH, PoseInitializer, initializer_input,  # noqa: E402
                                      retarget_to_refit)
from refit_addon.core.rigmaps import KeypointRig, refit_keypoint_rig  # noqa: E402
from refit_addon.core.splits import split_of  # noqa: E402

REFIT = refit_keypoint_rig()


def collect(data_dir: Path, split: str, fps: float, limit: int | None) -> np.ndarray:
    chunks, n_clips = [], 0
    for info, motion in iter_clips(data_dir):
        if split_of(info.dataset, info.name) != split:
            continue
        step = max(1, int(round(motion.fps / fps)))
        rig = KeypointRig.from_skeleton(motion.skeleton)
        rot, _ = motion.world_transforms()
        chunks.append(retarget_to_refit(rig, rot[::step], motion.skeleton.names).astype(np.float32))
        n_clips += 1
        if limit and n_clips >= limit:
            break
    print(f"{split}: {n_clips} clips, {sum(len(c) for c in chunks)} poses", flush=True)
    return np.concatenate(chunks)


def load_poses(data_dir: Path, cache: Path, fps: float, limit: int | None) -> dict[str, np.ndarray]:
    path = cache / f"initializer_poses_{fps:g}fps{'_' + str(limit) if limit else ''}.npz"
    if path.exists():
        return dict(np.load(path))
    poses = {s: collect(data_dir, s, fps, limit) for s in ("train", "val")}
    cache.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **poses)
    return poses


def batch(deltas: torch.Tensor, generator: torch.Generator, scale_jitter: float):
    """Net input from the ReFit body in those poses (randomly resized), target rotations, keypoints,
    and the heading the input was turned by."""
    kps = REFIT.keypoints_from_deltas(deltas, torch.zeros(deltas.shape[0], 3))
    size = 1 + scale_jitter * (2 * torch.rand(kps.shape[0], 1, 1, generator=generator) - 1)
    x, heading = initializer_input(kps * size, 1.0)
    return x, heading[:, None] @ deltas, kps, heading


def evaluate(model, deltas: torch.Tensor) -> float:
    """Mean keypoint error (cm) of the MLP alone on these poses."""
    with torch.no_grad():
        kps = REFIT.keypoints_from_deltas(deltas, torch.zeros(deltas.shape[0], 3))
        x, heading = initializer_input(kps, 1.0)
        pred = heading.transpose(-1, -2)[:, None] @ model(x)
        rec = REFIT.keypoints_from_deltas(pred, torch.zeros(deltas.shape[0], 3))
        return float((rec - kps).norm(dim=-1).mean() * 100)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data")
    ap.add_argument("--cache", type=Path, default=Path(__file__).resolve().parents[1] / "cache")
    ap.add_argument("--out", type=Path, default=INITIALIZER_PATH)
    ap.add_argument("--fps", type=float, default=10.0, help="pose sampling rate from each clip")
    ap.add_argument("--minutes", type=float, default=10.0, help="training time budget")
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--scale-jitter", type=float, default=0.1, help="random body size +- share")
    ap.add_argument("--limit-clips", type=int, default=None, help="use only the first N clips per split (smoke runs)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    torch.manual_seed(args.seed)
    gen = torch.Generator().manual_seed(args.seed)

    poses = load_poses(args.data, args.cache, args.fps, args.limit_clips)
    train = torch.from_numpy(poses["train"])
    val = torch.from_numpy(poses["val"])
    model = PoseInitializer()
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    deadline = time.monotonic() + args.minutes * 60
    step, t0 = 0, time.monotonic()
    total_steps_guess = None
    while time.monotonic() < deadline:
        idx = torch.randint(len(train), (args.batch,), generator=gen)
        x, target, kps, heading = batch(train[idx], gen, args.scale_jitter)
        pred = model(x)
        # Rotations (the net's output) plus the keypoints they produce (what the fit needs).
        rec = REFIT.keypoints_from_deltas(heading.transpose(-1, -2)[:, None] @ pred, torch.zeros(len(x), 3))
        loss = (pred - target).square().sum((-1, -2)).mean() + 100 * (rec - kps).square().sum(-1).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        if step == 200:
            per_step = (time.monotonic() - t0) / 200
            total_steps_guess = int(args.minutes * 60 / per_step)
        if total_steps_guess:  # linear decay over the time budget
            for g in opt.param_groups:
                g["lr"] = args.lr * max(0.05, 1 - step / total_steps_guess)
        if step % 500 == 0:
            print(f"step {step} loss {loss.item():.4f} val {evaluate(model, val[:4096]):.2f} cm", flush=True)
    model.eval()
    val_cm = evaluate(model, val)
    print(f"done: {step} steps, val MLP-only keypoint error {val_cm:.2f} cm on {len(val)} poses")
    from safetensors.torch import save_file

    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_file({k: v.half().contiguous() for k, v in model.state_dict().items()}, str(args.out),
              metadata={"what": "ReFit pose initializer (keypoints -> 22 world delta rotations, 6D)",
                        "val_keypoint_error_cm": f"{val_cm:.3f}", "steps": str(step),
                        "train_poses": str(len(train)), "fps": str(args.fps)})
    print(f"saved {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
