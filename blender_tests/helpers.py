"""Helpers the tests share: paths, test rigs, a stand-in for the editing engine, reading results.

Plain functions and classes (the fixtures are in ``conftest.py``); nothing here imports bpy at
module level, so ``conftest`` can set Blender's user folder before anything does.
"""

from __future__ import annotations

import os
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA_DIR = Path(os.environ.get("REFIT_DATA", ROOT.parent / "shared" / "data"))
BANDAI_CLIP = "dataset-1_bye_feminine_001.bvh"
BANDAI_WALK_CLIP = "dataset-2_walk_normal_001.bvh"
CMU_WALK_CLIP = "006_01.bvh"   # a held-out CMU walk on the iClone CC_Base rig
EXTENSION_MODULE = "bl_ext.user_default.refit"
#: The smallest denoiser the engine's and the training's machinery runs (quality aside).
TINY_CONFIG = dict(d_model=32, n_layers=1, n_heads=2, ffn=64)


# ---------------------------------------------------------------------------------------------
# Test rigs


#: Rotation modes of a few ReFit-body bones, so every writer path is exercised.
ROTATION_MODES = {"L_Elbow": 'XYZ', "R_Knee": 'ZXY', "Spine2": 'AXIS_ANGLE', "R_Shoulder": 'YXZ'}


def save_tiny_editor(path, config, extra: dict | None = None):
    """A tiny randomly initialised editing model (seed 0) in the shipped checkpoint format at
    ``path``, with ``extra`` metadata; -> its Editor."""
    import torch

    from refit_addon.core.canonical import NormalizationStats
    from refit_addon.core.diffusion import SchedulerConfig
    from refit_addon.core.engine import Editor, save_editor
    from refit_addon.core.model import BodyPartCoordinator, MotionDenoiser

    torch.manual_seed(0)
    stats = NormalizationStats(np.array([-1.0, 0.0, -1.0]), np.array([1.0, 1.8, 1.0]))
    save_editor(path, MotionDenoiser(config), BodyPartCoordinator(config), stats, SchedulerConfig(),
                window=16, context=2, fp16=False, extra=extra)
    return Editor(path)


def _character(refit):
    from importlib import import_module

    return import_module(refit.package.__name__ + ".blender.character")


def build_refit_armature(refit, name: str = "Armature"):
    """The ReFit body (the demo character's armature, no mesh) with a few bones in other rotation modes."""
    obj = _character(refit).build_refit_character(name, with_mesh=False)
    for pb in obj.pose.bones:
        pb.rotation_mode = ROTATION_MODES.get(pb.name, 'QUATERNION')
    return obj


_SWINGS = {  # bone: (amplitude rad, axis index, rest offset rad)
    "L_Hip": (0.5, 0, 0.0), "R_Hip": (-0.5, 0, 0.0), "L_Knee": (0.6, 0, 0.3), "R_Knee": (0.6, 0, 0.3),
    "L_Shoulder": (0.4, 1, 0.9), "R_Shoulder": (-0.4, 1, -0.9), "L_Elbow": (0.5, 2, 0.2), "R_Elbow": (0.7, 2, -0.2),
    "Spine1": (0.1, 0, 0.0), "Spine2": (0.1, 1, 0.0), "Neck": (0.2, 2, 0.0), "Head": (0.2, 0, 0.0),
    "L_Collar": (0.1, 1, 0.0), "R_Wrist": (0.4, 2, 0.0), "L_Ankle": (0.3, 0, 0.0), "Pelvis": (0.15, 2, 0.0),
}


def animate_walk(refit, obj, frames: int = 48, start: int = 1, name: str = "walk"):
    """A procedural walk cycle keyed on every frame, in each bone's own rotation mode."""
    from importlib import import_module

    rotations = import_module(refit.package.__name__ + ".core.rotations")
    t = np.arange(frames) / 30.0
    bases = {}
    for pb in obj.pose.bones:
        amp, axis, offset = _SWINGS.get(pb.name, (0.05, 1, 0.0))
        axis_angle = np.zeros((frames, 3))
        axis_angle[:, axis] = offset + amp * np.sin(2 * np.pi * t + 0.4 * axis)
        bases[pb.name] = rotations.axis_angle_to_matrix(axis_angle)
    pelvis = np.stack([0.03 * np.sin(2 * np.pi * t), -0.8 * t, 0.03 * np.sin(4 * np.pi * t)], -1)
    return _character(refit).key_pose(obj, bases, {"Pelvis": pelvis}, start_frame=start, name=name)


def import_bvh(path: Path):
    """Blender's own BVH importer, centimetres to metres; returns the new armature."""
    import bpy

    assert bpy.ops.import_anim.bvh(filepath=str(path), global_scale=0.01, update_scene_fps=True,
                                   update_scene_duration=True) == {'FINISHED'}
    return bpy.context.active_object


# ---------------------------------------------------------------------------------------------
# The editing engine's stand-in

RIGHT_ARM = ("right_elbow", "right_wrist", "right_index1", "right_ring1")


def snapshot(obj):
    """The file's actions and the object's assigned action: what a failed request must not change."""
    import bpy

    return sorted(bpy.data.actions.keys()), obj.animation_data.action if obj and obj.animation_data else None


class StandInEngine:
    """Test double for core.engine: swings the right arm up about the shoulder inside each edit."""

    def __init__(self, refit, angle: float = 0.35):
        from importlib import import_module

        self.kp = import_module(refit.package.__name__ + ".core.keypoints")
        self.options = import_module(refit.package.__name__ + ".core.options")
        self.angle = angle
        self.calls = []

    def edit_motion(self, joints, fps, edits, options=None, *, progress=None, **overrides):
        """What the real engine's ``edit_motion`` returns: the right arm moved, nothing faded."""
        from dataclasses import replace

        if progress is not None:
            progress(0.5)
        options = replace(options or self.options.ENGINE_DEFAULTS, **overrides)
        out = self.edit_keypoints(joints, fps, edits, **options.to_dict())
        weight = np.zeros(len(joints))
        for first, last, _text in edits:
            weight[first:last + 1] = 1.0
        moves = weight[:, None] * self.kp.part_mask("right_arm")[None]
        return types.SimpleNamespace(joints=out, moves=moves, weight=weight, unfaded=out,
                                     shift=np.zeros((len(joints), 3)), kept_in_place=False, retimed=(),
                                     out_of_step=())

    def answer_with(self, monkeypatch, change) -> None:
        """Make ``edit_motion`` answer with the fields ``change(answer, joints)`` returns in place
        of its own (a carried path, a body off its path, an answer of another shape)."""
        plain = self.edit_motion

        def edit_motion(joints, *args, **kwargs):
            answer = plain(joints, *args, **kwargs)
            return types.SimpleNamespace(**{**vars(answer), **change(answer, joints)})

        monkeypatch.setattr(self, "edit_motion", edit_motion)

    def understand(self, texts):
        """Readings as the real engine's: this stand-in moves the right arm, whatever the text."""
        from importlib import import_module

        reading = import_module(self.kp.__name__.rsplit(".", 1)[0] + ".understanding").Reading
        return [reading(t, "adjustment", "the right arm", (("raise the right hand higher", 0.9),), True)
                for t in texts]

    def edit_keypoints(self, joints, fps, edits, *, seed=0, sampler="ddpm", guidance=3.0, foot_lock=True,
                       keep_other_parts=True, continue_path=False, allow_travel=False, style_pace=True):
        self.calls.append(dict(shape=joints.shape, dtype=joints.dtype, fps=fps, edits=list(edits),
                               seed=seed, sampler=sampler, guidance=guidance, foot_lock=foot_lock,
                               keep_other_parts=keep_other_parts, continue_path=continue_path,
                               allow_travel=allow_travel, style_pace=style_pace))
        out = joints.copy()
        c, s = np.cos(self.angle), np.sin(self.angle)
        turn = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=np.float32)  # the right arm (-X) goes up
        idx = [self.kp.KEYPOINT_INDEX[n] for n in RIGHT_ARM]
        pivot = self.kp.KEYPOINT_INDEX["right_shoulder"]
        for first, last, _text in edits:
            span = slice(first, last + 1)
            rel = joints[span][:, idx] - joints[span][:, pivot:pivot + 1]
            out[span, idx] = joints[span][:, pivot:pivot + 1] + rel @ turn.T
        return out


# ---------------------------------------------------------------------------------------------
# Reading results back


def fcurve_table(refit, action, slot_id) -> dict[tuple[str, int], np.ndarray]:
    """(data_path, index) -> (n, 2) keyframe co of every F-curve of an action."""
    out = {}
    for fc in refit.compat.fcurves(action, slot_id):
        co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
        fc.keyframe_points.foreach_get("co", co)
        out[(fc.data_path, fc.array_index)] = co.reshape(-1, 2)
    return out


def world_keypoints(refit, obj, action, frames=None) -> np.ndarray:
    """(T, 28, 3) world keypoints of ``action`` on ``obj`` through the detected rig map."""
    job = refit.api.prepare_edit(obj, [], action=action,
                                 frame_range=frames and (frames[0], frames[-1]))
    return job.keypoints
