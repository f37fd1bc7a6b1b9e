"""The options of an edit, checked once: what the API, the batch script and the panel hand the engine.

Plain Python (no numpy, no torch), so the UI and the batch script can build and check them
before anything heavy is imported. ``EditOptions`` is frozen: a job holds one, the engine takes
it, and the result's provenance records it as it is (``to_dict``).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass

#: Sampler name -> denoising steps per window. "ddim" (10 steps) is the add-on's default;
#: "ddpm" is the paper's 100-step sampler, the engine API's default (``ENGINE_DEFAULTS``).
SAMPLERS = {"ddim": 10, "ddpm": 100}
#: The largest seed: torch's generators take a signed 64-bit integer.
MAX_SEED = 2 ** 63 - 1
#: The largest guidance: past 3 every measure gets worse, and at 10 a fine-grained edit misses
#: its target by about twice as much (model card, "Guidance").
MAX_GUIDANCE = 10.0


@dataclass(frozen=True)
class EditOptions:
    seed: int = 0                    # another seed, another take; the same seed, the same result
    sampler: str = "ddim"            # a key of SAMPLERS
    guidance: float = 3.0            # classifier-free guidance scale w (appendix C.1)
    foot_lock: bool = True           # planted feet stay where they were put down, above the floor (core/feet.py)
    keep_other_parts: bool = True    # parts the instruction does not name keep the source's pose (core/parts.py)
    continue_path: bool = False      # frames after a range follow from where the edit left the body (engine.py)
    allow_travel: bool = False       # an edit may move an in-place motion (a walk cycle) off the spot (engine.py)
    style_pace: bool = True          # a style plays the source at its real walks' pace first (engine.py)

    def __post_init__(self):
        if isinstance(self.seed, bool) or not isinstance(self.seed, numbers.Integral) or not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"seed must be a whole number from 0 to {MAX_SEED}, got {self.seed!r}")
        if not isinstance(self.sampler, str) or self.sampler not in SAMPLERS:
            raise ValueError(f"sampler must be 'ddim' (fast, 10 steps) or 'ddpm' (the paper's 100 steps), "
                             f"not {self.sampler!r}")
        if isinstance(self.guidance, bool) or not isinstance(self.guidance, numbers.Real) \
                or not math.isfinite(self.guidance) or not 0 <= self.guidance <= MAX_GUIDANCE:
            raise ValueError(f"guidance must be a number from 0 to {MAX_GUIDANCE:g} (3 is the default), "
                             f"got {self.guidance!r}")
        for name in ("foot_lock", "keep_other_parts", "continue_path", "allow_travel", "style_pace"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "guidance", float(self.guidance))

    @property
    def steps(self) -> int:
        return SAMPLERS[self.sampler]

    def to_dict(self) -> dict:
        return asdict(self)


#: The engine API's defaults (``edit_keypoints``, ``Editor.edit``): the paper's sampler.
ENGINE_DEFAULTS = EditOptions(sampler="ddpm")
#: The panel's and the batch script's defaults: an animator's locomotion edit that ends
#: mid-clip carries the rest of the clip along (the API keeps its promise: frames outside
#: every range are the source's).
ADDON_DEFAULTS = EditOptions(continue_path=True)


def check_edits(edits, span: tuple[int, int], where: str = "the action") -> list[tuple[int, int, str]]:
    """Edits as sorted (first, last, text) inside ``span`` (inclusive frames), or ValueError
    saying what to fix. Each edit is (first, last, text) or anything with those attributes."""
    if edits is None or isinstance(edits, (str, bytes)) or not hasattr(edits, "__iter__"):
        raise ValueError(f"edits must be a list of (first frame, last frame, instruction), got {edits!r}")
    out = []
    for n, edit in enumerate(edits, start=1):
        if all(hasattr(edit, a) for a in ("first", "last", "text")):
            first, last, text = edit.first, edit.last, edit.text
        else:
            try:
                first, last, text = edit
            except (TypeError, ValueError):
                raise ValueError(f"edit {n} must be (first frame, last frame, instruction), got {edit!r}") from None
        if not isinstance(text, str):
            raise ValueError(f"edit {n}: the instruction must be text, got {text!r}")
        text = text.strip()
        if not text:
            raise ValueError(f"the edit over frames {first}-{last} has no instruction: type what to change")
        for frame in (first, last):
            if isinstance(frame, bool) or not isinstance(frame, numbers.Real) or not math.isfinite(frame) \
                    or int(frame) != frame:
                raise ValueError(f"edit {text!r}: frames must be whole numbers, got {first!r}-{last!r}")
        first, last = int(first), int(last)
        if first > last:
            raise ValueError(f"edit {text!r}: first frame {first} is after last frame {last}")
        if first < span[0] or last > span[1]:
            raise ValueError(f"edit {text!r} covers frames {first}-{last}, outside {where}'s frames "
                             f"{span[0]}-{span[1]}")
        out.append((first, last, text))
    out.sort()
    for (a0, a1, at), (b0, b1, bt) in zip(out, out[1:]):
        if b0 <= a1:
            raise ValueError(f"edits {at!r} ({a0}-{a1}) and {bt!r} ({b0}-{b1}) overlap: give each frame at most "
                             "one instruction")
    return out
