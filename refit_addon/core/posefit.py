"""Pose fitting: target keypoints -> a rig's own rotations (appendix B.3, extended to any rig).

Two ways in, all frames in one batch:

- **From the source** (``source=``, every edit): the motion the edit started from says what
  keypoints cannot: a bone's twist about its own axis, and where a bone whose tail is no
  keypoint points (toes, head top, hands). The fit keeps the local rotation of every joint
  of a part the instruction does not name exactly (``SourcePose.keep``), starts each other
  joint from the source's local rotation swung onto the target keypoints (the smallest turn,
  so the twist stays the source's), and refines with Adam under a prior that holds each
  free joint near that start. Few steps are needed: the start is already close.
- **From keypoints alone** (the paper's way): a 3-layer MLP (512 hidden, LayerNorm, ReLU)
  maps pelvis-centred keypoints to the 22 joints' world delta rotations of the ReFit body
  (heading removed first, scaled by rig size, so it learns poses, not directions or body
  sizes); other rigs reuse it through rest-pose alignment, ``D_rig = D_refit @ A``. Then
  120 Adam steps (lr 0.01), and frames fitted badly are retried.

Both refine each joint's world rotation (6D) and the root position against the keypoint
error, a temporal term on the *second difference of the error* (it damps frame-to-frame fit
jitter without pulling real accelerations) and, given a ``floor`` (the lowest the source's
feet go), a one-sided penalty that keeps the fitted ankles and balls of the feet above it.

Outputs are world rotations per bone; the add-on's writer turns them into the rig's own local
pose rotations.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from . import WEIGHTS_DIR
from . import keypoints as kp
from .feet import CONTACT_MARGIN, FEET, runs
from .rigspace import angle_deg, local_deltas, world_deltas
from .rigmaps import BODY_NAMES, KeypointRig, body_size, refit_keypoint_rig, rest_anatomy
from .rotations import (matrix_to_quaternion, matrix_to_rotation_6d, quaternion_to_matrix,
                        rotation_6d_to_matrix, rotation_between, slerp)

INITIALIZER_PATH = WEIGHTS_DIR / "pose_initializer.safetensors"
#: Keypoints the floor holds up, and how much a metre below it costs against a metre of error.
FLOOR_KEYPOINTS = [kp.KEYPOINT_INDEX[n] for n in ("left_ankle", "right_ankle", "left_foot", "right_foot")]
FLOOR_WEIGHT = 100.0
#: Adam steps and rate from the source (the start is close: Adam's normalized steps at a larger
#: rate wander off an optimum by millimetres) and the weight of the prior that holds each
#: free joint near its start, in squared metres of keypoint error per unit of squared
#: Frobenius distance (a rotation of 10 degrees costs about what 1 mm of error does).
SOURCE_STEPS = 40
SOURCE_LR = 0.003
SOURCE_PRIOR = 0.03
#: A planted foot's ankle and ball count this many times another keypoint: fit errors that
#: change from frame to frame there are what an animator sees as a sliding foot.
PLANTED_WEIGHT = 10.0
#: How much further than the source's largest frame step a bone's start may turn in one frame
#: and come back (the rig-space flip measure's margin is 45 degrees) ...
MAX_EXTRA_STEP = np.radians(20.0)
#: ... when the bone comes back within this many frames (a glitch of the keypoints, not motion);
#: after the fit, any step may go this far past the source's largest (the flip measure: 45).
GLITCH_FRAMES = 3
MAX_MOTION_STEP = np.radians(40.0)
#: A bone swung further than this from the source for FAR_FRAMES frames or more starts from its
#: own previous frame instead: the smallest swing's axis is unstable there and would roll it to
#: and fro. One that only passes through keeps the smallest swing and rolls once, which the
#: snap limit spreads; going on from the frame before and back twisted it (model card).
FAR_SWING = np.radians(150.0)
FAR_FRAMES = 3


# ---------------------------------------------------------------------------------------------
# Heading and size normalization shared by training and inference


def heading_rotation(joints: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations about world Z that turn each frame to face -Y (Blender's front)."""
    i = kp.KEYPOINT_INDEX
    across = (joints[..., i["left_hip"], :] - joints[..., i["right_hip"], :]
              + joints[..., i["left_shoulder"], :] - joints[..., i["right_shoulder"], :])
    angle = torch.atan2(across[..., 1], across[..., 0])  # angle of 'left' from +X
    c, s = torch.cos(-angle), torch.sin(-angle)
    zero, one = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack([c, -s, zero, s, c, zero, zero, zero, one], -1).reshape(angle.shape + (3, 3))


def initializer_input(joints: torch.Tensor, scale: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Pelvis-centred, heading-free, size-normalized keypoints (..., 84) and the heading used."""
    heading = heading_rotation(joints)
    centred = joints - joints[..., :1, :]
    local = torch.einsum("...ab,...kb->...ka", heading, centred) / scale
    return local.flatten(-2), heading


class PoseInitializer(nn.Module):
    """84 keypoint coordinates -> 22 world delta rotations (6D) of the ReFit body."""

    def __init__(self, hidden: int = 512):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(kp.NUM_KEYPOINTS * 3, hidden), nn.LayerNorm(hidden), nn.ReLU(),
            nn.Linear(hidden, hidden), nn.LayerNorm(hidden), nn.ReLU(),
            nn.Linear(hidden, kp.NUM_BODY_JOINTS * 6),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(..., 84) -> (..., 22, 3, 3)."""
        return rotation_6d_to_matrix(self.net(x).unflatten(-1, (kp.NUM_BODY_JOINTS, 6)))


def load_initializer(path: Path = INITIALIZER_PATH) -> PoseInitializer:
    from safetensors.torch import load_file

    if not Path(path).exists():
        raise FileNotFoundError(f"pose initializer weights not found at {path}; "
                                "train them with scripts/train_pose_initializer.py")
    model = PoseInitializer()
    state = {k: v.float() for k, v in load_file(str(path)).items()}
    model.load_state_dict(state)
    return model.eval()


_REFIT = refit_keypoint_rig()


def rig_size(rig: KeypointRig) -> float:
    """Rig size relative to the ReFit body (pelvis-neck plus leg length, at rest)."""
    def size(r):
        return body_size(dict(zip(kp.KEYPOINT_NAMES, r.rest_keypoints())))
    return float(size(rig) / size(_REFIT))


def rest_alignment(rig: KeypointRig) -> np.ndarray:
    """(J, 3, 3) A with D_rig = D_refit @ A: turns each rig rest bone onto the ReFit body's.

    Each joint's bone towards the mean of its fit children is aligned exactly; the twist
    about it (and joints without children) follows the whole-body alignment of the rest
    anatomies (up, left, forward), so an A-pose, a T-pose or Bandai's on-its-side BVH rest all work.
    """
    rig_kp = dict(zip(kp.KEYPOINT_NAMES, rig.rest_keypoints()))
    ref_kp = dict(zip(kp.KEYPOINT_NAMES, _REFIT.rest_keypoints()))

    def frame(p):
        a = rest_anatomy(p)
        return np.stack([a["left"], a["forward"], a["up"]], -1)

    body = frame(ref_kp) @ frame(rig_kp).T
    children: dict[int, list[str]] = {j: [] for j in range(rig.num_joints)}
    for j, p in enumerate(rig.parents):
        if p >= 0:
            children[p].append(rig.joint_names[j])
    for k in np.flatnonzero(rig.carrier >= 0):
        children[rig.carrier[k]].append(kp.KEYPOINT_NAMES[k])
    out = np.tile(body, (rig.num_joints, 1, 1))
    for j, name in enumerate(rig.joint_names):
        if j == 0 or not children[j]:
            continue
        v_rig = np.mean([rig_kp[c] for c in children[j]], 0) - rig_kp[name]
        v_ref = np.mean([ref_kp[c] for c in children[j]], 0) - ref_kp[name]
        out[j] = rotation_between(body @ v_rig, v_ref) @ body
    return out


def retarget_to_refit(rig: KeypointRig, world_rotations: np.ndarray, bone_names) -> np.ndarray:
    """(T, 22, 3, 3) ReFit-body world deltas for a rig pose given as world bone rotations (T, B, 3, 3).

    A joint the rig lacks (a shorter spine) turns with its nearest mapped ancestor.
    """
    index = {b: i for i, b in enumerate(bone_names)}
    g = world_rotations[:, [index[b] for b in rig.bone_names]]
    d_ref = g @ np.swapaxes(rig.rest_rotations, -1, -2) @ np.swapaxes(rest_alignment(rig), -1, -2)
    j_of = {n: i for i, n in enumerate(rig.joint_names)}
    cols = []
    for name in BODY_NAMES:
        while name not in j_of:
            name = kp.KEYPOINT_NAMES[kp.BODY_PARENTS[kp.KEYPOINT_INDEX[name]]]
        cols.append(j_of[name])
    return d_ref[:, cols]


# ---------------------------------------------------------------------------------------------


@dataclass
class PoseFit:
    """A fitted pose sequence on a KeypointRig."""

    rig: KeypointRig
    deltas: np.ndarray           # (T, J, 3, 3) world rotation away from rest
    root: np.ndarray             # (T, 3) pelvis (root bone head) position
    keypoints: np.ndarray        # (T, 28, 3) keypoints of the fitted pose
    error: np.ndarray            # (T, 28) distance to the target, metres
    seconds: float

    @property
    def world_rotations(self) -> np.ndarray:
        """(T, J, 3, 3) world orientation of each fit bone."""
        return self.deltas @ self.rig.rest_rotations


@dataclass(frozen=True)
class SourcePose:
    """The motion an edit started from, on a KeypointRig's fit joints."""

    deltas: np.ndarray      # (T, J, 3, 3) world deltas of the source
    root: np.ndarray        # (T, 3) the source's pelvis position
    keep: np.ndarray        # (T, J) bool: keep this joint's local rotation (joint 0: and the root position)


def _driven(rig: KeypointRig) -> list[tuple[np.ndarray, np.ndarray, list[int]]]:
    """Per fit joint: the rest vectors its rotation turns (to child joints and rigid keypoints),
    the keypoints at their ends, and the child joints."""
    out = []
    keypoint_of = [kp.KEYPOINT_INDEX[n] for n in rig.joint_names]
    for j in range(rig.num_joints):
        children = [c for c in range(rig.num_joints) if rig.parents[c] == j]
        rigid = [k for k in np.flatnonzero(rig.carrier == j)]
        vectors = [rig.rest_positions[c] - rig.rest_positions[j] for c in children] + [rig.offsets[k] for k in rigid]
        ends = [keypoint_of[c] for c in children] + rigid
        out.append((np.array(vectors).reshape(-1, 3), np.array(ends, dtype=int), children))
    return out


def _turn_onto(a: np.ndarray, b: np.ndarray, spread: bool) -> np.ndarray:
    """(T, 3, 3) the rotation taking vectors a (T, n, 3) onto b: the best fit in least squares
    (Kabsch) when they ``spread`` out to several child joints (hips and spine; neck and
    collars), else the smallest turn of their mean. A hand's index and ring keypoints lie a
    few centimetres apart, and edited ones are too noisy to say its twist."""
    if not spread:
        return rotation_between(a.mean(1), b.mean(1))
    u, _, vt = np.linalg.svd(np.swapaxes(a, -1, -2) @ b)            # a^T b = sum_k a_k b_k^T
    d = np.sign(np.linalg.det(np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)))
    fix = np.ones(u.shape[:-1])
    fix[:, -1] = d
    return np.swapaxes(vt, -1, -2) @ (fix[..., None] * np.swapaxes(u, -1, -2))


def source_start(rig: KeypointRig, targets: np.ndarray, source: SourcePose) -> tuple[np.ndarray, np.ndarray]:
    """(T, J, 3, 3) starting deltas and (T, 3) root: the source's local rotations carried down
    the new pose, each free joint with child joints swung to point its bones the way the target
    keypoints do (a hand or the head, with rigid keypoints only, is not: edited index, ring and
    eye keypoints sit a few centimetres from their joint and jump between frames).

    Directions come from the targets alone (child keypoint - the joint's keypoint), not from
    where the joint lands: edited limbs are often a few centimetres shorter or longer than
    the rig's, and aiming a hand from an overshooting wrist turned it backwards."""
    keep = np.asarray(source.keep, bool)
    src = np.asarray(source.deltas, np.float64)
    root = np.where(keep[:, :1], source.root, targets[:, 0])
    deltas = np.empty_like(src)
    for j, (vectors, ends, children) in enumerate(_driven(rig)):
        p = rig.parents[j]
        carried = src[:, j] if p < 0 else deltas[:, p] @ np.swapaxes(src[:, p], -1, -2) @ src[:, j]
        if len(children):   # a hand or the head (rigid keypoints only) keeps the source's turn
            spread = len(children) > 1
            a = np.einsum("tab,nb->tna", carried, vectors)
            b = targets[:, ends] - targets[:, None, kp.KEYPOINT_INDEX[rig.joint_names[j]]]
            swung = _turn_onto(a, b, spread) @ carried
            carried = np.where(keep[:, j, None, None], carried, swung)
            if not spread:   # a turn near 180 degrees has no stable axis: go on from the frame before
                far = _lasting(_angle(a.mean(1), b.mean(1)) > FAR_SWING, FAR_FRAMES)
                for t in np.flatnonzero(far[1:] & ~keep[1:, j]) + 1:
                    before = carried[t - 1] if p < 0 else deltas[t, p] @ deltas[t - 1, p].T @ carried[t - 1]
                    carried[t] = _turn_onto((before @ vectors.T).T[None], b[t:t + 1], False)[0] @ before
        if not keep[:, j].all():
            carried = _limit_steps(carried, deltas[:, p] if p >= 0 else None, src[:, j],
                                   src[:, p] if p >= 0 else None, ~keep[:, j])
        deltas[:, j] = carried
    return deltas, root


def _lasting(mask: np.ndarray, frames: int) -> np.ndarray:
    """(T,) bool: ``mask`` where it holds for at least ``frames`` consecutive frames."""
    out = np.zeros_like(mask)
    for first, last in runs(mask):
        out[first:last + 1] = last - first + 1 >= frames
    return out


def _limit_steps(world: np.ndarray, parent: np.ndarray | None, src_world: np.ndarray,
                 src_parent: np.ndarray | None, free: np.ndarray) -> np.ndarray:
    """One joint's (T, 3, 3) world deltas without glitches in its local rotation
    (``_limited``, MAX_EXTRA_STEP, glitches only): the start of the fit."""
    def local(w, p):
        return w if p is None else np.swapaxes(p, -1, -2) @ w

    limited = _limited(local(world, parent), local(src_world, src_parent), free, MAX_EXTRA_STEP, glitches_only=True)
    return limited if parent is None else parent @ limited


def _limited(local: np.ndarray, src_local: np.ndarray, free: np.ndarray, extra: float,
             glitches_only: bool) -> np.ndarray:
    """(T, 3, 3) local rotations with no frame step past the source's largest plus ``extra``
    on ``free`` frames: a larger one is cut short (slerp from the frame before). With
    ``glitches_only``, only a step the bone comes back from within GLITCH_FRAMES: an edited
    keypoint that jumps for a frame would turn the bone with it, while a large step that stays
    is the edit's own fast motion (cut, it held a dancer's hand 50 cm off)."""
    limit = np.radians(angle_deg(src_local[:-1], src_local[1:]).max(initial=0.0)) + extra
    if not (np.radians(angle_deg(local[:-1], local[1:])) > limit).any():
        return local
    q = matrix_to_quaternion(local)
    wanted = q.copy()

    def turn(a, b):
        return 2 * np.arccos(np.clip(abs(np.dot(a, b)), 0.0, 1.0))

    for t in range(1, len(q)):
        if not free[t]:
            continue
        if np.dot(q[t], q[t - 1]) < 0:
            q[t] = -q[t]
        step = turn(q[t], q[t - 1])
        if step <= limit:
            continue
        if glitches_only and not any(turn(wanted[k], q[t - 1]) <= limit
                                     for k in range(t + 1, min(t + 1 + GLITCH_FRAMES, len(q)))):
            continue
        q[t] = slerp(q[t - 1], q[t], limit / step)
    return quaternion_to_matrix(q)


def without_snaps(rig: KeypointRig, deltas: np.ndarray, source: SourcePose) -> np.ndarray:
    """(T, J, 3, 3) deltas whose free joints turn no more in a frame than the source's largest
    step plus MAX_MOTION_STEP (under the flip measure's 45 degrees), their children's local
    rotations kept: the start lets an edit's fast motion through, this keeps it from snapping."""
    free = ~np.asarray(source.keep, bool)
    local, src_local = local_deltas(rig.parents, deltas), local_deltas(rig.parents, np.asarray(source.deltas))
    for j in np.flatnonzero(free.any(axis=0)):
        local[:, j] = _limited(local[:, j], src_local[:, j], free[:, j], MAX_MOTION_STEP, glitches_only=False)
    return world_deltas(rig.parents, local)


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = (a * b).sum(-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1)).clip(1e-12)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def fade_to_source(rig: KeypointRig, deltas: np.ndarray, root: np.ndarray, source: SourcePose,
                   weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, J, 3, 3) deltas and (T, 3) root that take ``weight`` (T,) of the way from the
    source to a fitted pose, in local rotations (slerp) and root position.

    An edit fades in and out at its range ends in rotations, not keypoints: a raised arm
    blended with a hanging one in positions passes the wrist through the elbow, and the
    forearm turned 160 degrees in one frame."""
    w = np.asarray(weight, np.float64)[:, None]
    local_src = local_deltas(rig.parents, np.asarray(source.deltas, np.float64))
    local_fit = local_deltas(rig.parents, deltas)
    q = slerp(matrix_to_quaternion(local_src), matrix_to_quaternion(local_fit), w[:, :, None])
    return world_deltas(rig.parents, quaternion_to_matrix(q)), (1 - w) * np.asarray(source.root) + w * root


def fit_edit(rig: KeypointRig, source_deltas: np.ndarray, source_root: np.ndarray, unfaded: np.ndarray,
             moves: np.ndarray, weight: np.ndarray, floor: float | None = None,
             progress=None) -> tuple[np.ndarray, np.ndarray, PoseFit]:
    """An engine edit on a rig whose source pose is known (``engine.EditedMotion``'s
    ``unfaded``, ``moves`` and ``weight``): the fit from the source, faded in and out on the
    bones, without snaps. -> deltas (T, J, 3, 3), root (T, 3), and the fit (its error is to
    ``unfaded``)."""
    joint_keypoints = [kp.KEYPOINT_INDEX[n] for n in rig.joint_names]
    source = SourcePose(source_deltas, source_root, np.asarray(moves)[:, joint_keypoints] == 0)
    fit = fit_pose(rig, unfaded, source=source, floor=floor, progress=progress)
    deltas, root = fade_to_source(rig, fit.deltas, fit.root, source, weight)
    return without_snaps(rig, deltas, source), root, fit


def _fit_from_source(rig: KeypointRig, target: torch.Tensor, source: SourcePose, steps: int, lr: float,
                     smoothness: float, floor: float | None, progress=None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Adam from ``source_start``: kept joints composed from their parent and the source's
    local rotation at every step, free ones in 6D under ``SOURCE_PRIOR``; -> deltas, root, error."""
    start, start_root = source_start(rig, target.double().numpy(), source)
    start = torch.from_numpy(start).float()
    keep = torch.from_numpy(np.asarray(source.keep, bool))
    src = torch.as_tensor(np.asarray(source.deltas), dtype=torch.float32)
    parents = rig.parents
    relative = {j: src[:, parents[j]].transpose(-1, -2) @ src[:, j]
                for j in range(1, rig.num_joints) if keep[:, j].any()}
    kept_root = torch.as_tensor(np.asarray(source.root), dtype=torch.float32)
    free = (~keep).float()

    def pose(param, root):
        deltas = list(rotation_6d_to_matrix(param).unbind(1))
        deltas[0] = torch.where(keep[:, 0, None, None], src[:, 0], deltas[0])
        for j, rel in relative.items():
            deltas[j] = torch.where(keep[:, j, None, None], deltas[parents[j]] @ rel, deltas[j])
        return torch.stack(deltas, 1), torch.where(keep[:, :1], kept_root, root)

    def prior(deltas):
        return SOURCE_PRIOR * ((deltas - start).square().sum((-1, -2)) * free).sum(-1).mean()

    deltas, root = _adam_fit(rig, target, matrix_to_rotation_6d(start), torch.from_numpy(start_root).float(),
                             pose, prior, steps, lr, smoothness, floor, _planted_weight(target, floor), progress)
    return deltas, root, (rig.keypoints_from_deltas(deltas, root) - target).norm(dim=-1)


def initial_deltas(rig: KeypointRig, targets: torch.Tensor, initializer: PoseInitializer | None) -> torch.Tensor:
    """(T, J, 3, 3) starting deltas: the MLP through rest alignment, or the rest pose if None."""
    t = targets.shape[0]
    if initializer is None:
        return torch.eye(3, dtype=targets.dtype).expand(t, rig.num_joints, 3, 3).clone()
    with torch.no_grad():
        x, heading = initializer_input(targets.float(), rig_size(rig))
        d_refit = heading.transpose(-1, -2)[:, None] @ initializer(x)        # (T, 22, 3, 3)
    cols = [BODY_NAMES.index(n) for n in rig.joint_names]
    align = torch.as_tensor(rest_alignment(rig), dtype=targets.dtype)
    return d_refit.to(targets.dtype)[:, cols] @ align


class _Adam:
    """Adam (Kingma & Ba 2015) as torch.optim.Adam computes it (defaults, no weight decay).

    Written out because torch.optim imports torch._dynamo when an optimizer is first built:
    2.3 s on the project's machine, paid by the first edit of every Blender session and by
    every file a batch run opens, for a fit that itself takes 1-2 s.
    """

    def __init__(self, params: list[torch.Tensor], lr: float, betas=(0.9, 0.999), eps: float = 1e-8):
        self.params, self.lr, self.betas, self.eps = params, lr, betas, eps
        self.m = [torch.zeros_like(p) for p in params]
        self.v = [torch.zeros_like(p) for p in params]
        self.t = 0

    @torch.no_grad()
    def step(self) -> None:
        self.t += 1
        b1, b2 = self.betas
        step_size = self.lr / (1 - b1 ** self.t)
        v_correction = (1 - b2 ** self.t) ** 0.5
        for p, m, v in zip(self.params, self.m, self.v):
            m.lerp_(p.grad, 1 - b1)
            v.mul_(b2).addcmul_(p.grad, p.grad, value=1 - b2)
            p.addcdiv_(m, (v.sqrt() / v_correction).add_(self.eps), value=-step_size)
            p.grad = None


def _planted_weight(target: torch.Tensor, floor: float | None) -> torch.Tensor | None:
    """(T, 28) keypoint weights: PLANTED_WEIGHT on the ankle and ball of a foot whose target
    ball is on the floor (within feet.CONTACT_MARGIN), 1 elsewhere; None without a floor."""
    if floor is None:
        return None
    weight = torch.ones(target.shape[:2])
    for ball, ankle in FEET:
        planted = target[:, ball, 2] < floor + CONTACT_MARGIN
        weight[planted, ball] = weight[planted, ankle] = PLANTED_WEIGHT
    return weight


def _adam_fit(rig: KeypointRig, target: torch.Tensor, param: torch.Tensor, root: torch.Tensor, pose, prior,
              steps: int, lr: float, smoothness: float, floor: float | None,
              weight: torch.Tensor | None = None, progress=None) -> tuple[torch.Tensor, torch.Tensor]:
    """Adam on 6D rotations (Zhou et al. 2019) and the root; ``pose(param, root)`` -> deltas, root.
    ``weight`` (T, 28): what each keypoint's error counts for (default 1). ``progress(fraction)``
    is called after every step (it may raise to stop the fit).

    The 6D parametrization is continuous and its Gram-Schmidt is elementwise, which on a CPU
    costs far less than composing a correction rotation with batched 3x3 products.
    """
    param = param.clone().requires_grad_(True)
    root = root.clone().requires_grad_(True)
    optimizer = _Adam([param, root], lr=lr)
    for i in range(steps):
        deltas, placed = pose(param, root)
        fitted = rig.keypoints_from_deltas(deltas, placed)              # (T, 28, 3)
        residual = fitted - target
        loss = (residual.square().sum(-1) if weight is None else residual.square().sum(-1) * weight).mean()
        if floor is not None:   # per frame, in the units of one keypoint's squared error
            below = (floor - fitted[:, FLOOR_KEYPOINTS, 2]).clamp(min=0)
            loss = loss + FLOOR_WEIGHT * below.square().sum(-1).mean() / kp.NUM_KEYPOINTS
        if smoothness and target.shape[0] > 2:
            jerk = residual[2:] - 2 * residual[1:-1] + residual[:-2]
            loss = loss + smoothness * jerk.square().sum(-1).mean()
        if prior is not None:
            loss = loss + prior(deltas)
        loss.backward()
        optimizer.step()
        if progress is not None:
            progress((i + 1) / steps)
    with torch.no_grad():
        deltas, placed = pose(param, root)
    return deltas.detach(), placed.detach()


def _refine(rig: KeypointRig, target: torch.Tensor, base: torch.Tensor, root: torch.Tensor,
            steps: int, lr: float, smoothness: float,
            floor: float | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Adam on each joint's world delta and on the root from ``base``; -> deltas, root, error."""
    deltas, root = _adam_fit(rig, target, matrix_to_rotation_6d(base), root,
                             lambda param, r: (rotation_6d_to_matrix(param), r), None, steps, lr, smoothness, floor)
    with torch.no_grad():
        error = (rig.keypoints_from_deltas(deltas, root) - target).norm(dim=-1)
    return deltas, root, error


def fit_pose(rig: KeypointRig, targets: np.ndarray, *, initializer: PoseInitializer | None = None,
             source: SourcePose | None = None, steps: int | None = None, lr: float | None = None,
             smoothness: float = 1.0,
             retry_cm: float | None = 3.0, floor: float | None = None, progress=None) -> PoseFit:
    """Fit rig rotations and root position to target keypoints (T, 28, 3), Blender world, metres.

    ``source``: the motion an edit started from. The fit then keeps its kept joints exactly,
    starts every other joint from it (``source_start``) and stays near that start, in
    ``steps`` (default SOURCE_STEPS) Adam steps; ``initializer`` and ``retry_cm`` are unused.

    Without it, each frame starts from the ``initializer`` (the rest pose if None) and takes
    ``steps`` (default 120). Frames still off by more than ``retry_cm`` after the batch fit,
    and by more than twice the clip's median frame (an initializer guess in the wrong basin,
    e.g. a ballet kick unlike any training pose), are fitted again with twice the steps, from
    where they are and from the nearest good frame's solution; the best is kept. Where most
    frames are off, the targets are out of the rig's reach (an edit that stretched a limb),
    not in a wrong basin, and retrying them all costs several times the fit for little.
    ``retry_cm=None`` turns retries off (the plain batch fit).

    ``floor``: a height (metres, world Z) the fitted ankles and balls of the feet are held
    above, e.g. ``feet.ground_height`` of the source; ``error`` stays the plain distance.
    ``progress(fraction)``: called after every step of the fit from the source; it may raise
    (a cancelled edit) to stop at once.
    """
    start = time.perf_counter()
    target = torch.as_tensor(np.asarray(targets), dtype=torch.float32)
    if target.ndim != 3 or target.shape[1:] != (kp.NUM_KEYPOINTS, 3):
        raise ValueError(f"targets must be (frames, 28, 3), got {tuple(target.shape)}")
    if not torch.isfinite(target).all():
        raise ValueError("targets contain NaN or infinite values")
    if source is not None:
        shapes = (np.shape(source.deltas), np.shape(source.root), np.shape(source.keep))
        expected = ((len(target), rig.num_joints, 3, 3), (len(target), 3), (len(target), rig.num_joints))
        if shapes != expected:
            raise ValueError(f"the source pose must be deltas, root, keep of shapes {expected}, got {shapes}")
        deltas, root, error = _fit_from_source(rig, target, source, SOURCE_STEPS if steps is None else steps,
                                               SOURCE_LR if lr is None else lr, smoothness, floor, progress)
        return _result(rig, deltas, root, error, start)
    steps, lr = 120 if steps is None else steps, 0.01 if lr is None else lr
    base = initial_deltas(rig, target, initializer).float()
    deltas, root, error = _refine(rig, target, base, target[:, 0], steps, lr, smoothness, floor)
    for _ in range(2 if retry_cm else 0):
        if not _retry_bad_frames(rig, target, deltas, root, error, retry_cm, 2 * steps, lr, floor):
            break
    return _result(rig, deltas, root, error, start)


def _retry_bad_frames(rig: KeypointRig, target: torch.Tensor, deltas: torch.Tensor, root: torch.Tensor,
                      error: torch.Tensor, retry_cm: float, steps: int, lr: float, floor: float | None) -> bool:
    """Fit the badly fitted frames again from where they are and from the nearest good frame's
    solution, keeping the better (in place); False when no frame improved (or none was bad),
    since another round would start from the same places again."""
    worst = error.max(dim=1).values
    limit = max(retry_cm / 100, 2 * float(worst.median()))
    bad = torch.nonzero(worst > limit).flatten()
    good = torch.nonzero(worst <= limit).flatten()
    if len(bad) == 0:
        return False
    # Both starts in one batch (the retry has no temporal term, so frames are independent):
    # a few frames' steps cost the same as twice as many.
    starts = [deltas[bad]]
    if len(good):
        starts.append(deltas[good[(bad[:, None] - good[None, :]).abs().argmin(dim=1)]])
    n = len(starts)
    d2, r2, e2 = _refine(rig, target[bad].repeat(n, 1, 1), torch.cat(starts), root[bad].repeat(n, 1),
                         steps, lr, 0.0, floor)
    e2_worst = e2.max(dim=1).values.view(n, -1)                 # (starts, bad)
    best = e2_worst.argmin(dim=0)                               # (bad,) the better start
    pick = best * len(bad) + torch.arange(len(bad))
    better = e2_worst.min(dim=0).values < error[bad].max(dim=1).values
    if not better.any():
        return False
    idx, pick = bad[better], pick[better]
    deltas[idx], root[idx], error[idx] = d2[pick], r2[pick], e2[pick]
    return True


def _result(rig: KeypointRig, deltas: torch.Tensor, root: torch.Tensor, error: torch.Tensor, start: float) -> PoseFit:
    with torch.no_grad():
        fitted = rig.keypoints_from_deltas(deltas, root)
    return PoseFit(rig, deltas.double().numpy(), root.double().numpy(), fitted.numpy(),
                   error.numpy(), time.perf_counter() - start)
