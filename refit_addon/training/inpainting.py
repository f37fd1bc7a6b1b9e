"""The inpainting baseline of appendix C.2 (MDM-BP), run on ReFit's own network.

MDM-style body-part editing: during sampling, the joints outside the edit mask are replaced
by the source, noised to the current step's level, after every step, so only the masked
joints are generated; in the final ``release_steps`` noise levels (20 in the paper) the
constraint is lifted and the whole body may adapt. The network, windows, context frames,
canonicalization, classifier-free guidance and noise without travel (``pose_noise``) are the
editor's own (``InpaintingEditor`` reuses ``Editor.edit`` and overrides only the per-window
sampling loop); there is no body-part coordinator: the baseline is the network with masking
alone.

In the residual space the network works in, "the source" is residual 0 when the window is
placed where the source is (the first window of a run, whose context is the source). Later
windows are placed by the context already produced, so the held value is the source
expressed in that frame: with the release disabled, the joints outside the mask come out
exactly the source's, whatever the edit did to the body's position or facing.
"""

from __future__ import annotations

import numpy as np
import torch

from ..core.engine import Editor
from ..core.model import GuidedDenoiser, pose_noise

RELEASE_STEPS = 20   # appendix C.2: the constraint is released in the final 20 diffusion steps


class InpaintingEditor(Editor):
    """An editor whose sampler keeps the joints outside ``mask`` on the source."""

    def __init__(self, editor: Editor, mask: np.ndarray, release_steps: int = RELEASE_STEPS):
        vars(self).update(vars(editor))   # the same loaded networks, text encoder and lock
        self.held = torch.from_numpy(np.repeat(np.asarray(mask) <= 0, 3))   # (84,) features held
        self.release_steps = int(release_steps)

    def _sample_window(self, out10, source10, a, text_emb, progress, sched, guidance, generator):
        """Editor._sample_window with the mask held (no coordinator)."""
        c, held = self.context, self.held
        src, src_n, ctx_res, ctx_tf = self._window_inputs(out10, source10, a)
        known = (self._normalized(ctx_tf.apply(src)) - src_n) / self.residual_scale   # the source, where this window goes

        steps = sched.timesteps.tolist()
        x = pose_noise(src_n.shape, generator)
        x[..., held] = sched.add_noise(known, x, steps[0])[..., held]
        x[:, :c] = ctx_res
        text = text_emb[None]
        denoiser = GuidedDenoiser(self.denoiser, src_n, progress, text, torch.zeros_like(text), guidance)
        for t, prev in zip(steps, steps[1:] + [-1]):
            out = denoiser(x, t)
            x = sched.step(out, t, x, noise=pose_noise(x.shape, generator) if sched.stochastic else None)
            if t >= self.release_steps:        # x is now at noise level prev (-1: clean)
                noise = torch.randn(x.shape, generator=generator)
                x[..., held] = sched.add_noise(known, noise, prev)[..., held]
            x[:, :c] = ctx_res
        return self._window_motion(x, src_n, ctx_tf)


def inpaint(editor: Editor, joints, fps: float, edits, mask: np.ndarray, *, seed: int = 0,
            sampler: str = "ddim", guidance: float = 3.0, release_steps: int = RELEASE_STEPS,
            foot_lock: bool = True) -> np.ndarray:
    """``editor.edit`` as the inpainting baseline: joints with ``mask`` (28,) = 0 held on the source
    while sampling (and, as in every edit, planted feet held still unless ``foot_lock`` is off).
    ReFit's part hold after sampling (core/parts.py) is not part of the baseline."""
    return InpaintingEditor(editor, mask, release_steps).edit(joints, fps, edits, seed=seed, sampler=sampler,
                                                              guidance=guidance, foot_lock=foot_lock,
                                                              keep_other_parts=False)
