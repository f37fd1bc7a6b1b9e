"""Write an editing model twice as wide, computing the same function, to train on.

The shipped step-41,936 model began so, from the step-33,151 one (`DenoiserConfig.cpu()`,
in git at fac45a5); widened, it is `DenoiserConfig.wide()`, which ``train.py --size wide`` trains:

    git show fac45a5:refit_addon/weights/refit_editor.safetensors > cache/step33151.safetensors
    python scripts/widen_editor.py --weights cache/step33151.safetensors \\
                                   --out cache/train_widened/init.safetensors [--noise 0.01]
    python scripts/train.py --cache cache/refit_data --state cache/train_widened --size wide \\
        --init-from cache/train_widened/init.safetensors --lr 1.5e-3 --total-steps 40000 --minutes 60

``refit_addon/training/widen.py`` says how (Net2WiderNet); the output keeps the input's
normalization, scheduler, window and training step, so the learning-rate schedule goes on from
there. It prints how far the widened network's prediction is from the original's on random
inputs: the noise that breaks the copies' symmetry is all of it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from refit_addon.core.engine import Editor, save_editor  # noqa: E402
from refit_addon.training.widen import widen_coordinator, widen_denoiser  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", type=Path, required=True, help="the editing model to widen")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--noise", type=float, default=0.01, help="x each tensor's spread, to break the copies' symmetry")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.out.resolve() == args.weights.resolve():
        raise SystemExit("--out must not be the input")
    editor = Editor(args.weights)
    meta = editor.metadata
    denoiser = widen_denoiser(editor.denoiser, args.noise, args.seed).eval()
    coordinator = widen_coordinator(editor.coordinator, args.noise, args.seed + 1).eval()
    generator = torch.Generator().manual_seed(args.seed)
    n = editor.window
    x, source = (torch.randn(8, n, editor.config.n_features, generator=generator) for _ in range(2))
    t, progress = torch.randint(0, 100, (8,), generator=generator), torch.rand(8, generator=generator) * 0.9
    text = torch.randn(8, editor.config.text_dim, generator=generator)
    with torch.no_grad():
        before, after = editor.denoiser(x, source, t, progress, text), denoiser(x, source, t, progress, text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_editor(args.out, denoiser, coordinator, editor.stats, editor.scheduler_config, window=editor.window,
                context=editor.context, residual_scale=meta["config"]["residual_scale"], fp16=False,
                extra={"train_steps": meta.get("train_steps", 0), "widened_from": args.weights.name})
    params = sum(p.numel() for p in denoiser.parameters()) / 1e6
    print(f"wrote {args.out}: {params:.2f}M denoiser parameters, from {args.weights.name} at step "
          f"{meta.get('train_steps', 0)}; prediction off the original's by {float((after - before).abs().mean()):.4f} "
          f"mean, {float((after - before).abs().max()):.4f} max (noise {args.noise:g})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
