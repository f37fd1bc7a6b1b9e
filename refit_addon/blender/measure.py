"""An edit measured on the armature's own bones (core/rigspace.py on sampled Blender motion)."""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from ..core import keypoints as kp
from ..core import rigspace
from ..core.rigmaps import detect_rig_map
from .read import sample_motion

#: The bones whose heads stand on the ground: ankles and toes.
FEET = ("left_ankle", "right_ankle", "left_foot", "right_foot")


def edit_in_bones(obj, source, result, edits: Sequence, moves_of: Callable[[str], np.ndarray],
                  rig_map=None) -> rigspace.RigSpaceReport:
    """Rig-space measures of ``result`` against ``source`` (actions of ``obj``) over the edits'
    frames; ``moves_of(text)`` (28,) is what the instruction moves, 0 on kept keypoints."""
    rig_map = rig_map or detect_rig_map([b.name for b in obj.pose.bones])
    start, end = (int(round(f)) for f in source.frame_range)
    frames = np.arange(start, end + 1)
    src = sample_motion(obj, frames, action=source)
    new = sample_motion(obj, frames, action=result)
    keys = [k for k in rig_map.bones if k in kp.KEYPOINT_NAMES[:kp.NUM_BODY_JOINTS]]
    sel = [src.bone_names.index(rig_map.bones[k]) for k in keys]
    local_src = rigspace.basis_rotations(src.pose_matrices, src.rest_matrices, src.parents)[:, sel]
    local_new = rigspace.basis_rotations(new.pose_matrices, new.rest_matrices, new.parents)[:, sel]
    edited = np.zeros(len(frames), bool)
    kept = np.zeros((len(frames), len(keys)), bool)
    for first, last, text in edits:
        inside = (frames >= first) & (frames <= last)
        edited |= inside
        moves = moves_of(text)
        kept[inside] = [moves[kp.KEYPOINT_INDEX[k]] == 0 for k in keys]
    feet = [src.bone_names.index(rig_map.bones[k]) for k in FEET if k in rig_map.bones]
    axes = np.tile([0.0, 1.0, 0.0], (len(keys), 1))      # a Blender bone's own axis is its local Y
    fps = obj.users_scene[0].render.fps / obj.users_scene[0].render.fps_base
    return rigspace.rig_space_report(local_src, local_new, axes, kept, edited, src.world_heads()[:, feet],
                                     new.world_heads()[:, feet], fps)
