"""Rig-space measures of edits on six rigs: what an animator sees on the bones, beside the keypoints.

For each rig and instruction, the edit runs through ``api.edit_action`` (the add-on's path:
read, engine, pose fit, write), then source and result actions are sampled back from Blender
and compared bone by bone (``core/rigspace.py``):

- kept: angle of each mapped bone of a part the instruction does not name to the source's
  local rotation, on the edited frames (the target is 0);
- twist: turn of each edited bone about its own axis against the source;
- flips: frame steps beyond the source's largest step on that bone + 45 degrees;
- sliding: share of frames a planted foot or toe bone slides, source and result;
- fit: mean keypoint distance of the written pose to the engine's keypoints.

``--speed-reference`` adds, under each row, the sliding of that source only re-timed (played
0.5 to 2 times as fast from the range's first frame): what a speed edit that kept the
source's own steps would read.

Rigs: the ReFit body, an SMPL-X-named and a Mixamo-named and a Rigify-named copy of it with
other bone rolls, Blender's import of a Bandai Namco BVH and of a CMU ``CC_Base_*`` BVH (both
from --data, test-split or held-out takes). Runs on the bpy module:

    python scripts/benchmark_rigspace.py [--data ../shared/data] [--sampler ddim] [--json out.json]

``--repo PATH`` measures another checkout's ``refit_addon`` (a baseline) with the same rigs; one
older than the measures themselves needs ``core/rigspace.py`` and ``blender/measure.py``
copied in (they only read, and change nothing the edit does).
"""

from __future__ import annotations

import argparse
import json
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: (rig, clip or None, frames to use or None, [(first, last, text)]) in the clip's scene frames.
CASES = (
    ("ReFit body", None, None, [(10, 40, "raise the right hand higher")]),
    ("ReFit body", None, None, [(30, 110, "walk like an old man")]),
    ("SMPL-X names", None, None, [(20, 70, "raise the left hand above your head")]),
    ("Mixamo names", None, None, [(10, 40, "raise the right hand higher")]),
    ("Rigify names", None, None, [(30, 110, "walk like an old man")]),
    ("Bandai BVH", "dataset-1_bye_proud_001", (1, 150), [(20, 80, "raise the right hand higher")]),
    ("Bandai BVH", "dataset-2_walk_normal_001", (1, 150), [(20, 120, "walk like an old man")]),
    ("CMU CC_Base BVH", "005_05", (1, 240), [(40, 120, "raise your right hand above your head")]),
    ("CMU CC_Base BVH", "006_01", (1, 240), [(40, 200, "walk like an old man")]),
    ("Bandai BVH", "dataset-2_walk_normal_001", (1, 150), [(20, 120, "walk sadly")]),
    ("Bandai BVH", "dataset-2_walk_normal_001", (1, 150), [(20, 120, "walk slower")]),
    ("CMU CC_Base BVH", "006_01", (1, 240), [(40, 200, "walk faster")]),
)

SMPLX_NAMES = None   # filled from the repo's keypoints: ReFit bone -> SMPL-X joint name
MIXAMO = {"Pelvis": "Hips", "Spine1": "Spine", "Spine2": "Spine1", "Spine3": "Spine2", "Neck": "Neck",
          "Head": "Head"}
RIGIFY = {"Pelvis": "DEF-spine", "Spine1": "DEF-spine.001", "Spine2": "DEF-spine.002", "Spine3": "DEF-spine.003",
          "Neck": "DEF-spine.004", "Head": "DEF-spine.006"}
_LIMBS = {"Hip": ("UpLeg", "thigh"), "Knee": ("Leg", "shin"), "Ankle": ("Foot", "foot"), "Foot": ("ToeBase", "toe"),
          "Collar": ("Shoulder", "shoulder"), "Shoulder": ("Arm", "upper_arm"), "Elbow": ("ForeArm", "forearm"),
          "Wrist": ("Hand", "hand")}
for _side, _long in (("L", "Left"), ("R", "Right")):
    for _refit, (_mixamo, _rigify) in _LIMBS.items():
        MIXAMO[f"{_side}_{_refit}"] = f"{_long}{_mixamo}"
        RIGIFY[f"{_side}_{_refit}"] = f"DEF-{_rigify}.{_side}"


def _bvh(data: Path, stem: str, out: Path) -> Path:
    archive, member = (("cmu-iclone.tar.xz", f"cmu-iclone/{stem}.bvh") if stem[0].isdigit()
                       else ("bandai-namco.tar.xz", f"/{stem}.bvh"))
    path = out / f"{stem}.bvh"
    if path.exists():
        return path
    with tarfile.open(data / archive, "r:xz") as tf:
        for m in tf:
            if m.name.endswith(member):
                path.write_bytes(tf.extractfile(m).read())
                return path
    raise FileNotFoundError(f"{stem}.bvh not in {data / archive}")


def build_rig(name: str, clip: str | None, data: Path, tmp: Path):
    """The armature object, its source action animated, the scene set to its frames."""
    import bpy

    from refit_addon.blender import character
    from refit_addon.core import keypoints as kp

    if clip is not None:
        path = _bvh(data, clip, tmp)
        bpy.ops.import_anim.bvh(filepath=str(path), global_scale=0.01, update_scene_fps=True,
                                update_scene_duration=True)
        return bpy.context.active_object
    obj = character.build_refit_character(name.split()[0], with_mesh=False)
    if name != "ReFit body":   # other bone rolls: the rest frames differ from the ReFit body's
        bpy.ops.object.mode_set(mode='EDIT')
        for i, eb in enumerate(obj.data.edit_bones):
            eb.roll += np.radians(90.0 + 30.0 * (i % 3))
        bpy.ops.object.mode_set(mode='OBJECT')
    character.apply_walk(obj, 150)
    renames = {"SMPL-X names": dict(zip(character.refit_body().names, kp.KEYPOINT_NAMES)),
               "Mixamo names": {k: "mixamorig:" + v for k, v in MIXAMO.items()},
               "Rigify names": RIGIFY}.get(name, {})
    for old, new in renames.items():
        obj.pose.bones[old].name = new
    return obj


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--sampler", default="ddim")
    ap.add_argument("--continue-path", action="store_true",
                    help="edits that end mid-clip carry the rest of the clip along (the panel's default)")
    ap.add_argument("--repo", type=Path, default=ROOT, help="the checkout whose refit_addon is measured")
    ap.add_argument("--json", type=Path, help="also write the rows here")
    ap.add_argument("--only", help="run only rigs whose name contains this")
    ap.add_argument("--speed-reference", action="store_true",
                    help="also the sliding of each source only played faster or slower (SPEEDS): what a "
                         "speed edit that kept the source's own steps would read")
    ap.add_argument("--real-walks", type=int, default=4, metavar="N",
                    help="also the foot sliding of N real Bandai walks per style, for reference (0: none)")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(args.repo.resolve()))

    import bpy
    import torch

    torch.set_num_threads(1)
    from refit_addon import api
    from refit_addon.core import engine
    from refit_addon.core.parts import read_instructions
    from refit_addon.blender.measure import edit_in_bones

    editor = engine.default_editor()

    def moves_of(text):
        return read_instructions(editor.parts, editor.text, [text])[0][0]

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for rig_name, clip, frame_range, edits in CASES:
            if args.only and args.only not in rig_name:
                continue
            if clip is not None and not args.data.exists():
                print(f"{rig_name}: skipped, no data at {args.data}")
                continue
            bpy.ops.wm.read_homefile(use_empty=True)
            obj = build_rig(rig_name, clip, args.data, Path(tmp))
            source = obj.animation_data.action
            start = time.perf_counter()
            extra = {"continue_path": True} if args.continue_path else {}
            result = api.edit_action(obj, edits, sampler=args.sampler, frame_range=frame_range, **extra)
            seconds = time.perf_counter() - start
            report = edit_in_bones(obj, source, result.action, edits, moves_of)
            row = {"rig": rig_name, "clip": clip, "edit": edits[0][2], **vars(report),
                   "fit_cm": result.fit_error_cm, "seconds": seconds}
            rows.append(row)
            print(f"{rig_name:<16} {edits[0][2][:34]:<34} {report.row()}, fit {result.fit_error_cm:.2f} cm, "
                  f"{seconds:.1f} s", flush=True)
            if args.speed_reference:
                shares = retimed_sliding(obj, source, edits[0][:2])
                print(" " * 17 + "the source played at " + ", ".join(
                    f"{factor:g}x {100 * share:.1f}%" for factor, share in zip(SPEEDS, shares)), flush=True)
    if args.real_walks and args.data.exists():
        print("\nFoot sliding of real Bandai walks (dataset-2, their ankles and balls), by style:")
        for style, shares in real_walk_sliding(args.data, args.real_walks).items():
            print(f"  {style:<10} " + " ".join(f"{100 * v:.1f}%" for v in shares))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


#: Speed factors of ``--speed-reference`` (the training's speed amounts, training/adjustments.py).
SPEEDS = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0)


def retimed_sliding(obj, source, span: tuple[int, int]) -> list[float]:
    """Foot sliding (the rig's foot and toe bones, as ``edit_in_bones`` measures it) of the
    source's own motion from the span's first frame played at each of SPEEDS, over the span's
    length (fewer frames where the clip runs out), contact read on the frames before it and the
    re-timed motion after it too."""
    from refit_addon.blender.measure import FEET
    from refit_addon.blender.read import sample_motion
    from refit_addon.core import rigspace
    from refit_addon.core.retime import retimed
    from refit_addon.core.rigmaps import detect_rig_map

    rig_map = detect_rig_map([b.name for b in obj.pose.bones])
    start, end = (int(round(f)) for f in source.frame_range)
    motion = sample_motion(obj, np.arange(start, end + 1), action=source)
    heads = motion.world_heads()[:, [motion.bone_names.index(rig_map.bones[k]) for k in FEET if k in rig_map.bones]]
    fps = obj.users_scene[0].render.fps / obj.users_scene[0].render.fps_base
    first, last = span[0] - start, span[1] - start
    ground = float(heads[..., 2].min())           # as rig_space_report takes it
    shares = []
    for factor in SPEEDS:
        played = int((len(heads) - 1 - first) / factor) + 1                      # before the clip runs out
        motion = np.concatenate([heads[:first], retimed(heads, first, factor, np.ones(played))])
        frames = np.arange(len(motion))
        within = (frames >= first) & (frames <= first + min(last - first, played - 1))
        shares.append(rigspace.foot_sliding(motion, fps, ground, within))
    return shares


def real_walk_sliding(data: Path, per_style: int) -> dict[str, list[float]]:
    """What the sliding measure gives real takes: a style's own gait, not an artefact."""
    from refit_addon.core import keypoints as kp
    from refit_addon.core import rigspace
    from refit_addon.core.datasets import iter_clips
    from refit_addon.core.rigmaps import KeypointRig

    feet = [kp.KEYPOINT_INDEX[n] for n in ("left_ankle", "right_ankle", "left_foot", "right_foot")]
    out: dict[str, list[float]] = {}
    for info, motion in iter_clips(data):
        if not info.name.startswith("dataset-2_walk_"):
            continue
        style = info.name.split("_")[2]
        if len(out.setdefault(style, [])) >= per_style:
            if len(out) >= 7 and all(len(v) >= per_style for v in out.values()):
                break
            continue
        rig = KeypointRig.from_skeleton(motion.skeleton)
        rot, pos = motion.world_transforms()
        k = rig.keypoints_from_world(rot, pos, motion.skeleton.names)[:, feet]
        out[style].append(rigspace.foot_sliding(k, motion.fps, float(k[..., 2].min())))
    return out


if __name__ == "__main__":
    raise SystemExit(main())
