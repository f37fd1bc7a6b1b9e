"""Rig maps: which bone of a user's rig stands for each of the 28 keypoints.

Known naming schemes are detected from bone names alone. Keypoints a rig lacks are
synthesized the way the paper's data has them (appendix B.1, hand and face pose zero):

- eyes, index1, ring1 (and the foot, for rigs without toes): rigid in the head / wrist /
  ankle frame. Their rest offset comes from the rig's own bone when it has one, otherwise
  from the ReFit body's proportions placed in the rig's rest anatomy (head up, body forward,
  hand along the forearm), scaled to the rig's size;
- spine1-3 missing from a shorter spine: interpolated evenly along pelvis..neck between the
  spine joints the rig does have;
- a missing collar: halfway between spine3 and the shoulder.

`KeypointRig` then turns a rig pose into keypoints and back into fitting parameters.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from typing import Iterable, Mapping

import numpy as np
import torch

from . import keypoints as kp
from .skeleton import refit_rest_keypoints, REFIT_BONE_NAMES

BODY_NAMES = kp.KEYPOINT_NAMES[: kp.NUM_BODY_JOINTS]
EXTRA_NAMES = kp.KEYPOINT_NAMES[kp.NUM_BODY_JOINTS:]
SPINE_CHAIN = ("pelvis", "spine1", "spine2", "spine3", "neck")
#: Keypoints a rig may lack; everything else must be mapped.
OPTIONAL = frozenset(("spine1", "spine2", "spine3", "left_collar", "right_collar",
                      "left_foot", "right_foot") + EXTRA_NAMES)
REQUIRED = tuple(n for n in BODY_NAMES if n not in OPTIONAL)


class RigMapError(ValueError):
    """A rig cannot be mapped: the message lists what is missing; ``partial`` is the closest
    scheme's map of what did match (None when nothing is to be kept)."""

    def __init__(self, message: str, partial: "RigMap | None" = None):
        super().__init__(message)
        self.partial = partial


def _sided(left: Mapping[str, tuple[str, ...]], sides: tuple[tuple[str, str], ...]) -> dict[str, tuple[str, ...]]:
    """Expand a left-side template ('{s}' = side token) into both sides."""
    out: dict[str, tuple[str, ...]] = {}
    for name, candidates in left.items():
        if "{s}" not in "".join(candidates):
            out[name] = candidates
            continue
        for side, token in sides:
            key = name.replace("left_", f"{side}_") if name.startswith("left_") else name
            out[key] = tuple(c.replace("{s}", token) for c in candidates)
    return out


_LR = (("left", "L"), ("right", "R"))
_LEFT_RIGHT = (("left", "Left"), ("right", "Right"))

#: scheme -> keypoint name -> candidate bone names (first present wins).
SCHEMES: dict[str, dict[str, tuple[str, ...]]] = {
    "ReFit body": dict(zip(BODY_NAMES, ((n,) for n in REFIT_BONE_NAMES))),
    "SMPL-X": {**{n: (n,) for n in BODY_NAMES},
               "left_eye": ("left_eye_smplhf",), "right_eye": ("right_eye_smplhf",),
               "left_index1": ("left_index1",), "left_ring1": ("left_ring1",),
               "right_index1": ("right_index1",), "right_ring1": ("right_ring1",)},
    "Bandai Namco": _sided({
        "pelvis": ("Hips",), "spine1": ("Spine",), "spine3": ("Chest",), "neck": ("Neck",),
        "head": ("Head",), "left_hip": ("UpperLeg_{s}",), "left_knee": ("LowerLeg_{s}",),
        "left_ankle": ("Foot_{s}",), "left_foot": ("Toes_{s}",), "left_collar": ("Shoulder_{s}",),
        "left_shoulder": ("UpperArm_{s}",), "left_elbow": ("LowerArm_{s}",), "left_wrist": ("Hand_{s}",),
    }, _LR),
    "CMU iClone (CC_Base)": _sided({
        "pelvis": ("CC_Base_Hip",), "spine1": ("CC_Base_Waist",), "spine2": ("CC_Base_Spine01",),
        "spine3": ("CC_Base_Spine02",), "neck": ("CC_Base_NeckTwist01",), "head": ("CC_Base_Head",),
        "left_hip": ("CC_Base_{s}_Thigh",), "left_knee": ("CC_Base_{s}_Calf",),
        "left_ankle": ("CC_Base_{s}_Foot",), "left_foot": ("CC_Base_{s}_ToeBase",),
        "left_collar": ("CC_Base_{s}_Clavicle",), "left_shoulder": ("CC_Base_{s}_Upperarm",),
        "left_elbow": ("CC_Base_{s}_Forearm",), "left_wrist": ("CC_Base_{s}_Hand",),
        "left_eye": ("CC_Base_{s}_Eye",), "left_index1": ("CC_Base_{s}_Index1",),
        "left_ring1": ("CC_Base_{s}_Ring1",),
    }, _LR),
    "CMU BVH (cgspeed)": _sided({
        "pelvis": ("Hips",), "spine1": ("LowerBack",), "spine2": ("Spine",), "spine3": ("Spine1",),
        "neck": ("Neck",), "head": ("Head",), "left_hip": ("{s}UpLeg",), "left_knee": ("{s}Leg",),
        "left_ankle": ("{s}Foot",), "left_foot": ("{s}ToeBase",), "left_collar": ("{s}Shoulder",),
        "left_shoulder": ("{s}Arm",), "left_elbow": ("{s}ForeArm",), "left_wrist": ("{s}Hand",),
    }, _LEFT_RIGHT),
    "Mixamo": _sided({
        "pelvis": ("Hips",), "spine1": ("Spine",), "spine2": ("Spine1",), "spine3": ("Spine2",),
        "neck": ("Neck",), "head": ("Head",), "left_hip": ("{s}UpLeg",), "left_knee": ("{s}Leg",),
        "left_ankle": ("{s}Foot",), "left_foot": ("{s}ToeBase",), "left_collar": ("{s}Shoulder",),
        "left_shoulder": ("{s}Arm",), "left_elbow": ("{s}ForeArm",), "left_wrist": ("{s}Hand",),
        "left_eye": ("{s}Eye",), "left_index1": ("{s}HandIndex1",), "left_ring1": ("{s}HandRing1",),
    }, _LEFT_RIGHT),
    "Rigify (DEF)": _sided({
        "pelvis": ("DEF-spine",), "spine1": ("DEF-spine.001",), "spine2": ("DEF-spine.002",),
        "spine3": ("DEF-spine.003",), "neck": ("DEF-spine.004",), "head": ("DEF-spine.006",),
        "left_hip": ("DEF-thigh.{s}",), "left_knee": ("DEF-shin.{s}",), "left_ankle": ("DEF-foot.{s}",),
        "left_foot": ("DEF-toe.{s}",), "left_collar": ("DEF-shoulder.{s}",),
        "left_shoulder": ("DEF-upper_arm.{s}",), "left_elbow": ("DEF-forearm.{s}",),
        "left_wrist": ("DEF-hand.{s}",), "left_eye": ("DEF-eye.{s}", "ORG-eye.{s}"),
        "left_index1": ("DEF-f_index.01.{s}",), "left_ring1": ("DEF-f_ring.01.{s}",),
    }, _LR),
}

#: Bone-name prefixes some exporters add (Mixamo's "mixamorig:", numbered or with "_").
_PREFIXES = {"Mixamo": re.compile(r"^mixamorig\d*[:_]")}


@dataclass(frozen=True)
class RigMap:
    """The bone standing for each keypoint a rig has; the rest is synthesized."""

    scheme: str
    bones: Mapping[str, str]  # keypoint name -> bone name

    @property
    def missing(self) -> tuple[str, ...]:
        """Keypoints without a bone (synthesized, see module docstring)."""
        return tuple(n for n in kp.KEYPOINT_NAMES if n not in self.bones)

    def describe(self) -> str:
        missing = ", ".join(self.missing) or "none"
        return f"{self.scheme}: {len(self.bones)} of 28 keypoints mapped; synthesized: {missing}"


def _match(scheme: str, bone_names: list[str]) -> dict[str, str]:
    prefix = _PREFIXES.get(scheme)
    by_plain = {}
    for b in bone_names:
        plain = prefix.sub("", b) if prefix else b
        if prefix and plain == b:
            continue  # this scheme needs its prefix
        by_plain.setdefault(plain, b)
    found = {}
    for key, candidates in SCHEMES[scheme].items():
        for c in candidates:
            if c in by_plain:
                found[key] = by_plain[c]
                break
    return found


def detect_rig_map(bone_names: Iterable[str]) -> RigMap:
    """Pick the known scheme that maps the most required keypoints of this rig.

    Raises RigMapError naming the scheme that came closest and the bones it lacks.
    """
    names = list(bone_names)
    best_scheme, best = None, {}
    for scheme in SCHEMES:
        found = _match(scheme, names)
        score = (sum(n in found for n in REQUIRED), len(found))
        if best_scheme is None or score > (sum(n in best for n in REQUIRED), len(best)):
            best_scheme, best = scheme, found
    return validate_rig_map(RigMap(best_scheme, best), names)


def validate_rig_map(rig_map: RigMap, bone_names: Iterable[str]) -> RigMap:
    """Check a (possibly user-edited) map against the rig's bones; raise listing what is wrong."""
    names = set(bone_names)
    unknown = [f"{k} -> {b!r}" for k, b in rig_map.bones.items() if b not in names]
    if unknown:
        raise RigMapError("the rig map names bones this armature does not have: " + ", ".join(unknown))
    bad_keys = [k for k in rig_map.bones if k not in kp.KEYPOINT_INDEX]
    if bad_keys:
        raise RigMapError("unknown keypoint names in the rig map: " + ", ".join(bad_keys))
    missing = [n for n in REQUIRED if n not in rig_map.bones]
    if missing:
        names = SCHEMES.get(rig_map.scheme, {})
        expected = ", ".join(f"{n} ({'/'.join(names[n])})" if n in names else n for n in missing)
        raise RigMapError(
            f"cannot map this rig: closest naming scheme is {rig_map.scheme}, but it lacks bones for "
            f"{expected}. Rename those bones or set them in the rig map.", partial=rig_map)
    shared = {}
    for key, bone in rig_map.bones.items():
        shared.setdefault(bone, []).append(key)
    twice = [f"{bone!r} for {' and '.join(keys)}" for bone, keys in shared.items() if len(keys) > 1]
    if twice:
        raise RigMapError("the rig map uses one bone for two keypoints: " + "; ".join(twice)
                          + ". Give each keypoint its own bone", partial=rig_map)
    return rig_map


def rig_map_from_dict(scheme: str, bones: Mapping[str, str], bone_names: Iterable[str]) -> RigMap:
    """A user-edited map (keypoint -> bone), validated against the rig's bones."""
    return validate_rig_map(RigMap(scheme, {k: v for k, v in bones.items() if v}), bone_names)


# ---------------------------------------------------------------------------------------------


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True).clip(1e-12)


def _orthogonal(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    return _unit(v - (v @ axis) * axis)


def rest_anatomy(p: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Up, left, forward of a rest pose (any orientation: the BVH rest of Bandai lies on its side)."""
    up = _unit(p["neck"] - p["pelvis"])
    left = _orthogonal((p["left_hip"] - p["right_hip"]) + (p["left_shoulder"] - p["right_shoulder"]), up)
    forward = np.cross(left, up)
    return {"up": up, "left": left, "forward": forward}


_REFIT_REST = dict(zip(kp.KEYPOINT_NAMES, refit_rest_keypoints()))
_REFIT_ANATOMY = rest_anatomy(_REFIT_REST)


#: Body sizes relative to the ReFit body (about 1.7 m tall) that can be a person in metres.
PLAUSIBLE_SIZE = (0.3, 2.5)


def body_size(p: dict[str, np.ndarray]) -> float:
    """Pelvis-neck plus leg length of named keypoint positions: a rig's size, posture-free."""
    legs = sum(np.linalg.norm(p[f"{s}_{a}"] - p[f"{s}_{b}"])
               for s in ("left", "right") for a, b in (("hip", "knee"), ("knee", "ankle"))) / 2
    return float(np.linalg.norm(p["neck"] - p["pelvis"]) + legs)


def _synthesized_offset(name: str, p: dict[str, np.ndarray], anatomy: dict[str, np.ndarray]) -> np.ndarray:
    """Rest-world offset of a rigid keypoint from its carrier, in the ReFit body's proportions."""
    carrier = kp.KEYPOINT_NAMES[_CARRIER[name]]
    scale = body_size(p) / body_size(_REFIT_REST)
    ref = _REFIT_REST[name] - _REFIT_REST[carrier]
    ra = _REFIT_ANATOMY
    if name.endswith("eye"):
        up_ref = _unit(_REFIT_REST["head"] - _REFIT_REST["neck"])
        up = _unit(p["head"] - p["neck"])
    elif name.endswith("foot"):
        side = name.split("_")[0]
        up_ref = _unit(_REFIT_REST[f"{side}_knee"] - _REFIT_REST[f"{side}_ankle"])
        up = _unit(p[f"{side}_knee"] - p[f"{side}_ankle"])
    else:  # fingers: along the forearm
        side = name.split("_")[0]
        up_ref = _unit(_REFIT_REST[f"{side}_wrist"] - _REFIT_REST[f"{side}_elbow"])
        up = _unit(p[f"{side}_wrist"] - p[f"{side}_elbow"])
    fwd_ref, fwd = _orthogonal(ra["forward"], up_ref), _orthogonal(anatomy["forward"], up)
    side_ref, side_ax = np.cross(up_ref, fwd_ref), np.cross(up, fwd)
    coords = np.array([ref @ up_ref, ref @ fwd_ref, ref @ side_ref])
    return scale * (coords[0] * up + coords[1] * fwd + coords[2] * side_ax)


_CARRIER = {**{kp.KEYPOINT_NAMES[k]: c for k, c in kp.RIGID_EXTRAS.items()},
            "left_foot": kp.KEYPOINT_INDEX["left_ankle"], "right_foot": kp.KEYPOINT_INDEX["right_ankle"]}


@dataclass(frozen=True)
class KeypointRig:
    """A mapped rig as the fitter sees it: SMPL-X topology over the rig's mapped body bones.

    Fit joints are the mapped body keypoints in SMPL-X order; each carries its bone's world rest
    position and rotation. Keypoints are linear in joint positions (direct or interpolated) plus
    rigid offsets turned by a carrier joint's world delta rotation.
    """

    rig_map: RigMap
    joint_names: tuple[str, ...]    # keypoint names of the fit joints
    bone_names: tuple[str, ...]     # the rig bone of each fit joint
    parents: np.ndarray             # (J,) fit tree (nearest mapped SMPL-X ancestor)
    rest_positions: np.ndarray      # (J, 3) world
    rest_rotations: np.ndarray      # (J, 3, 3) world orientation of each bone at rest
    weights: np.ndarray             # (28, J) keypoint = weights @ joint positions ...
    carrier: np.ndarray             # (28,) ... + D[carrier] @ offset (carrier -1: none)
    offsets: np.ndarray             # (28, 3) rest-world rigid offsets

    @classmethod
    def from_rest(cls, rig_map: RigMap, bone_names: Iterable[str], rest_rotations: np.ndarray,
                  rest_positions: np.ndarray) -> "KeypointRig":
        """Build from a rig's world rest pose: (B, 3, 3) bone orientations, (B, 3) bone heads.

        Named passes over the mapped joints: the fit tree, the keypoints that are joints, the
        missing spine joints and collars (interpolated), the rigid keypoints (eyes, fingers,
        toe-less feet) with their rest offsets."""
        bone_names = list(bone_names)
        index = {b: i for i, b in enumerate(bone_names)}
        validate_rig_map(rig_map, bone_names)
        joints = [n for n in BODY_NAMES if n in rig_map.bones]
        j_of = {n: i for i, n in enumerate(joints)}
        bones = tuple(rig_map.bones[n] for n in joints)
        rest_pos = np.array([rest_positions[index[b]] for b in bones], dtype=np.float64)
        rest_rot = np.array([rest_rotations[index[b]] for b in bones], dtype=np.float64)
        parents = _fit_tree(joints, j_of)

        weights = np.zeros((kp.NUM_KEYPOINTS, len(joints)))
        for n in joints:
            weights[kp.KEYPOINT_INDEX[n], j_of[n]] = 1.0
        rest_kp = {n: rest_pos[j_of[n]] for n in joints}
        _interpolate_spine(weights, j_of, rest_kp, rest_pos)
        _interpolate_collars(weights, j_of, rest_kp, rest_pos)
        carrier, offsets = _rigid_keypoints(rig_map, weights, j_of, rest_kp, rest_positions, index)
        return cls(rig_map, tuple(joints), bones, parents, rest_pos, rest_rot, weights, carrier, offsets)

    @classmethod
    def from_skeleton(cls, skeleton, rig_map: RigMap | None = None) -> "KeypointRig":
        """From a core Skeleton (e.g. a BVH's), its map auto-detected unless given."""
        rot, pos = skeleton.rest_pose()
        rig_map = rig_map or detect_rig_map(skeleton.names)
        return cls.from_rest(rig_map, skeleton.names, rot, pos)

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def rest_keypoints(self) -> np.ndarray:
        """(28, 3) keypoints of the rest pose."""
        return self.weights @ self.rest_positions + self.offsets

    def keypoints_from_world(self, rotations: np.ndarray, positions: np.ndarray,
                             bone_names: Iterable[str]) -> np.ndarray:
        """Keypoints (..., 28, 3) from a rig pose: world bone rotations (..., B, 3, 3), heads (..., B, 3)."""
        index = {b: i for i, b in enumerate(bone_names)}
        sel = [index[b] for b in self.bone_names]
        rot, pos = rotations[..., sel, :, :], positions[..., sel, :]
        deltas = rot @ np.swapaxes(self.rest_rotations, -1, -2)
        return self._keypoints(deltas, pos)

    def _keypoints(self, deltas: np.ndarray, positions: np.ndarray) -> np.ndarray:
        out = np.einsum("kj,...jc->...kc", self.weights, positions)
        rigid = np.flatnonzero(self.carrier >= 0)
        out[..., rigid, :] += np.einsum("...kab,kb->...ka", deltas[..., self.carrier[rigid], :, :], self.offsets[rigid])
        return out

    def positions_from_deltas(self, deltas: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
        """Joint positions (..., J, 3) from world deltas (..., J, 3, 3) and the pelvis position (..., 3)."""
        rest = torch.as_tensor(self.rest_positions, dtype=deltas.dtype)
        parents = self.parents.copy()
        parents[0] = 0
        bones = rest - rest[parents]                                   # (J, 3) rest bone vectors
        turned = (deltas[..., parents, :, :] @ bones[:, :, None])[..., 0]  # (..., J, 3)
        anc = torch.as_tensor(_ancestors(self.parents), dtype=deltas.dtype)
        return root[..., None, :] + torch.einsum("ja,...ac->...jc", anc, turned)

    @functools.cached_property
    def _linear_form(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Keypoints = root + M @ (D[source] @ vector): every bone and rigid offset in one product.

        Joint positions are the root plus the turned rest bones on their path (ancestor matrix),
        keypoints mix joint positions (weights) and add turned rigid offsets: all linear in the
        turned vectors, so M folds it into one (28, V) matrix. The pose fit's inner loop.
        """
        parents = self.parents
        rigid = np.flatnonzero(self.carrier >= 0)
        source = np.concatenate([parents[1:], self.carrier[rigid]])
        vectors = np.concatenate([self.rest_positions[1:] - self.rest_positions[parents[1:]], self.offsets[rigid]])
        m = np.concatenate([self.weights @ _ancestors(parents)[:, 1:], np.zeros((kp.NUM_KEYPOINTS, len(rigid)))], 1)
        m[rigid, len(parents) - 1 + np.arange(len(rigid))] = 1.0
        return source, vectors, m

    @functools.cached_property
    def _linear_form_tensors(self) -> dict:
        """The linear form as torch tensors, per dtype: made once, not on every fit step."""
        return {}

    def keypoints_from_deltas(self, deltas: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
        """Keypoints (..., 28, 3) from world deltas and the pelvis position; differentiable."""
        source, vectors, m = self._linear_form
        cached = self._linear_form_tensors
        if deltas.dtype not in cached:
            cached[deltas.dtype] = (torch.as_tensor(vectors, dtype=deltas.dtype), torch.as_tensor(m, dtype=deltas.dtype))
        vectors, m = cached[deltas.dtype]
        turned = (deltas[..., source, :, :] @ vectors[:, :, None])[..., 0]        # (..., V, 3)
        return root[..., None, :] + torch.einsum("kv,...vc->...kc", m, turned)


def _fit_tree(joints: list[str], j_of: dict[str, int]) -> np.ndarray:
    """(J,) each mapped joint's parent: its nearest mapped SMPL-X ancestor (-1 for the pelvis)."""
    parents = []
    for n in joints:
        p = kp.BODY_PARENTS[kp.KEYPOINT_INDEX[n]]
        while p != -1 and kp.KEYPOINT_NAMES[p] not in j_of:
            p = kp.BODY_PARENTS[p]
        parents.append(-1 if p == -1 else j_of[kp.KEYPOINT_NAMES[p]])
    if parents[0] != -1 or joints[0] != "pelvis":
        raise RigMapError("the pelvis must be mapped")
    return np.array(parents)


def _interpolate_spine(weights: np.ndarray, j_of: dict[str, int], rest_kp: dict, rest_pos: np.ndarray) -> None:
    """Spine joints a shorter spine lacks: evenly between the spine joints present (in place)."""
    chain = [n for n in SPINE_CHAIN if n in j_of]
    for n in SPINE_CHAIN:
        if n in j_of:
            continue
        i = SPINE_CHAIN.index(n)
        lo = max((c for c in chain if SPINE_CHAIN.index(c) < i), key=SPINE_CHAIN.index)
        hi = min((c for c in chain if SPINE_CHAIN.index(c) > i), key=SPINE_CHAIN.index)
        w = (i - SPINE_CHAIN.index(lo)) / (SPINE_CHAIN.index(hi) - SPINE_CHAIN.index(lo))
        weights[kp.KEYPOINT_INDEX[n], j_of[lo]] = 1 - w
        weights[kp.KEYPOINT_INDEX[n], j_of[hi]] = w
    for n in SPINE_CHAIN:
        rest_kp[n] = weights[kp.KEYPOINT_INDEX[n]] @ rest_pos


def _interpolate_collars(weights: np.ndarray, j_of: dict[str, int], rest_kp: dict, rest_pos: np.ndarray) -> None:
    """A missing collar: halfway between spine3 and the shoulder (in place)."""
    for side in ("left", "right"):
        collar = f"{side}_collar"
        if collar not in j_of:
            weights[kp.KEYPOINT_INDEX[collar], j_of[f"{side}_shoulder"]] = 0.5
            weights[kp.KEYPOINT_INDEX[collar]] += 0.5 * weights[kp.KEYPOINT_INDEX["spine3"]]
            rest_kp[collar] = weights[kp.KEYPOINT_INDEX[collar]] @ rest_pos


def _rigid_keypoints(rig_map: RigMap, weights: np.ndarray, j_of: dict[str, int], rest_kp: dict,
                     rest_positions: np.ndarray, index: dict[str, int]) -> tuple[np.ndarray, np.ndarray]:
    """(28,) carrier joint and (28, 3) rest-world offset of each rigid keypoint (eyes, index1,
    ring1, a toe-less foot): the rig's own bone where it has one, else synthesized."""
    anatomy = rest_anatomy(rest_kp)
    carrier = np.full(kp.NUM_KEYPOINTS, -1)
    offsets = np.zeros((kp.NUM_KEYPOINTS, 3))
    for name, c in _CARRIER.items():
        k = kp.KEYPOINT_INDEX[name]
        if name in j_of:  # a mapped foot is a joint of its own
            continue
        carrier_name = kp.KEYPOINT_NAMES[c]
        carrier[k] = j_of[carrier_name]
        weights[k, j_of[carrier_name]] = 1.0
        if name in rig_map.bones:
            offsets[k] = rest_positions[index[rig_map.bones[name]]] - rest_kp[carrier_name]
        else:
            offsets[k] = _synthesized_offset(name, rest_kp, anatomy)
    return carrier, offsets


def _ancestors(parents: np.ndarray) -> np.ndarray:
    """(J, J): m[j, a] = 1 when joint a != root lies on the path root -> j."""
    m = np.zeros((len(parents), len(parents)))
    for j in range(1, len(parents)):
        m[j] = m[parents[j]]
        m[j, j] = 1.0
    return m


def refit_keypoint_rig() -> KeypointRig:
    """The ReFit body as a KeypointRig (rest rotations identity)."""
    from .skeleton import refit_body

    return KeypointRig.from_skeleton(refit_body())
