"""The one rotation module: conversions between matrices, quaternions, axis-angle, 6D, Euler.

Every function works on torch tensors (differentiable) and numpy arrays alike: numpy inputs
are converted to float64 torch tensors and come back as numpy. Quaternions are (w, x, y, z).
Rotation matrices act on column vectors: v' = R @ v.
"""

from __future__ import annotations

import functools

import numpy as np
import torch


def _array_api(fn):
    """Let a torch implementation take and return numpy arrays too."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if any(isinstance(a, np.ndarray) for a in args):
            dtype = next(a.dtype for a in args if isinstance(a, np.ndarray))
            targs = [torch.from_numpy(np.ascontiguousarray(a, dtype=np.float64))
                     if isinstance(a, np.ndarray) else a for a in args]
            out = fn(*targs, **kwargs)
            keep = dtype if np.issubdtype(dtype, np.floating) else np.float64
            return out.detach().numpy().astype(keep, copy=False)
        return fn(*args, **kwargs)

    return wrapper


@_array_api
def axis_angle_to_matrix(aa: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors -> (..., 3, 3). Rodrigues, with a Taylor series near zero."""
    theta2 = (aa * aa).sum(-1, keepdim=True)[..., None]  # (..., 1, 1)
    theta = torch.sqrt(theta2.clamp_min(1e-12))
    small = theta2 < 1e-8
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / theta2.clamp_min(1e-12))
    x, y, z = aa.unbind(-1)
    zero = torch.zeros_like(x)
    k = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(aa.shape[:-1] + (3, 3))
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand_as(k)
    return eye + a * k + b * (k @ k)


@_array_api
def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternions (w, x, y, z), any norm -> (..., 3, 3)."""
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    m = torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], -1)
    return m.reshape(q.shape[:-1] + (3, 3))


@_array_api
def matrix_to_quaternion(m: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 4) unit quaternions with w >= 0 (Shepperd's method, branch-free)."""
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    # Four candidate solutions, each accurate when its diagonal term is the largest.
    cands = torch.stack([
        torch.stack([1 + m00 + m11 + m22, m21 - m12, m02 - m20, m10 - m01], -1),
        torch.stack([m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20], -1),
        torch.stack([m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21], -1),
        torch.stack([m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22], -1),
    ], -2)  # (..., 4, 4)
    diag = torch.stack([m00 + m11 + m22, m00, m11, m22], -1)
    best = diag.argmax(-1)
    q = torch.gather(cands, -2, best[..., None, None].expand(best.shape + (1, 4))).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.where(q[..., :1] < 0, -q, q)


@_array_api
def matrix_to_axis_angle(m: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 3) rotation vectors with angle in [0, pi]."""
    q = matrix_to_quaternion(m)
    vec = q[..., 1:]
    sin_half = vec.norm(dim=-1, keepdim=True)
    angle = 2 * torch.atan2(sin_half, q[..., :1])
    scale = torch.where(sin_half < 1e-8, 2.0 / q[..., :1].clamp_min(1e-8), angle / sin_half.clamp_min(1e-12))
    return vec * scale


@_array_api
def rotation_6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt (Zhou et al. 2019); the 6D are the first two columns."""
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / a1.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    b2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = b2 / b2.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], -1)


@_array_api
def matrix_to_rotation_6d(m: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6): the first two columns."""
    return torch.cat([m[..., :, 0], m[..., :, 1]], -1)


_AXIS = {"X": 0, "Y": 1, "Z": 2}


def euler_to_matrix(angles, order: str):
    """(..., 3) angles in radians applied intrinsically in ``order`` (BVH/Blender 'XYZ' ...).

    ``angles[..., i]`` is the angle about axis ``order[i]``; R = R_order[0] @ R_order[1] @ R_order[2],
    which is how BVH channel lists and Blender's intrinsic Euler modes read.
    """
    is_np = isinstance(angles, np.ndarray)
    a = torch.from_numpy(np.asarray(angles, dtype=np.float64)) if is_np else angles
    out = None
    for i, axis in enumerate(order.upper()):
        aa = torch.zeros(a.shape[:-1] + (3,), dtype=a.dtype, device=a.device)
        aa[..., _AXIS[axis]] = a[..., i]
        r = axis_angle_to_matrix(aa)
        out = r if out is None else out @ r
    return out.numpy() if is_np else out


@_array_api
def quaternion_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a * b of (..., 4) quaternions."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], -1)


def make_sign_continuous(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip quaternion signs along ``axis`` (time) so consecutive quaternions have dot >= 0.

    q and -q are the same rotation, but interpolating keyframes between them spins the bone
    the long way round; this removes those flips, including at the +-180 degree wrap.
    """
    q = np.moveaxis(np.array(q, dtype=np.float64), axis, 0)
    for t in range(1, q.shape[0]):
        dot = (q[t] * q[t - 1]).sum(-1, keepdims=True)
        q[t] = np.where(dot < 0, -q[t], q[t])
    return np.moveaxis(q, 0, axis)


def slerp(q0: np.ndarray, q1: np.ndarray, t) -> np.ndarray:
    """Spherical interpolation of (..., 4) quaternions, shortest path; t broadcasts."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    dot = (q0 * q1).sum(-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot).clip(max=1.0)
    omega = np.arccos(dot)
    so = np.sin(omega)
    t = t[..., None] if t.ndim == q0.ndim - 1 or (t.ndim and t.shape[-1] != 1) else t
    near = so < 1e-6
    w0 = np.where(near, 1 - t, np.sin((1 - t) * omega) / np.where(near, 1, so))
    w1 = np.where(near, t, np.sin(t * omega) / np.where(near, 1, so))
    out = w0 * q0 + w1 * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3, 3) smallest rotation taking direction a onto direction b (numpy)."""
    a = a / np.linalg.norm(a, axis=-1, keepdims=True).clip(1e-12)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True).clip(1e-12)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1, keepdims=True)
    c = (a * b).sum(-1, keepdims=True)
    angle = np.arctan2(s, c)
    # Opposite directions: any axis orthogonal to a.
    ortho = np.cross(a, np.where(np.abs(a[..., :1]) < 0.9, [1.0, 0, 0], [0, 1.0, 0]))
    axis = np.where(s < 1e-9, ortho, axis)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True).clip(1e-12)
    return axis_angle_to_matrix(axis * angle)


@_array_api
def matrix_to_euler(m: torch.Tensor, order: str) -> torch.Tensor:
    """(..., 3, 3) -> (..., 3) angles in radians, the inverse of ``euler_to_matrix(angles, order)``.

    ``order`` names three distinct axes (Tait-Bryan, as BVH uses). The middle angle lies in
    [-pi/2, pi/2]; in gimbal lock (middle angle +-pi/2) the last angle is set to 0.
    """
    i, j, k = (_AXIS[a] for a in order.upper())
    sign = 1.0 if (j - i) % 3 == 1 else -1.0  # +1 for the cyclic orders XYZ, YZX, ZXY
    cos_middle = torch.hypot(m[..., i, i], m[..., i, j])
    middle = torch.atan2(sign * m[..., i, k], cos_middle)
    locked = cos_middle < 1e-9
    first = torch.where(locked, torch.atan2(sign * m[..., k, j], m[..., j, j]),
                        torch.atan2(-sign * m[..., j, k], m[..., k, k]))
    last = torch.where(locked, torch.zeros_like(middle), torch.atan2(-sign * m[..., i, j], m[..., i, i]))
    return torch.stack([first, middle, last], -1)


def euler_to_matrix_numpy(angles: np.ndarray, order: str) -> np.ndarray:
    """``euler_to_matrix`` for numpy arrays without torch, for bulk loading (BVH parsing).

    Same convention and result; built from cos/sin directly because torch's per-op overhead
    (and its OpenMP threads on small CPU boxes) makes many small conversions ~10x slower.
    """
    angles = np.asarray(angles, dtype=np.float64)
    out = None
    for i, axis in enumerate(order.upper()):
        a = _AXIS[axis]
        b, c = (a + 1) % 3, (a + 2) % 3
        cos, sin = np.cos(angles[..., i]), np.sin(angles[..., i])
        r = np.zeros(angles.shape[:-1] + (3, 3))
        r[..., a, a] = 1.0
        r[..., b, b] = cos
        r[..., c, c] = cos
        r[..., b, c] = -sin
        r[..., c, b] = sin
        out = r if out is None else out @ r
    return out
