"""SE(3) and SO(3) utilities in float64.

Poses are 4x4 homogeneous matrices ``T_44`` mapping points of a local frame into a parent frame:
``p_parent = R @ p_local + t``. Euler angles follow the convention of NCLT and the Oxford
RobotCar SDK: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from leader.errors import GeometryError

F64 = NDArray[np.float64]


def as_points(points: ArrayLike, name: str = "points") -> F64:
    """Return ``points`` as a finite float64 (N, 3) array or raise GeometryError."""
    pts_n3 = np.asarray(points, dtype=np.float64)
    if pts_n3.ndim != 2 or pts_n3.shape[1] != 3:
        raise GeometryError(f"{name}: expected shape (N, 3), got {pts_n3.shape}")
    if not np.all(np.isfinite(pts_n3)):
        raise GeometryError(f"{name}: contains NaN or infinite values")
    return pts_n3


def make_pose(R_33: ArrayLike, t_3: ArrayLike) -> F64:
    """Assemble a 4x4 pose from a rotation matrix and a translation vector."""
    T_44 = np.eye(4)
    T_44[:3, :3] = np.asarray(R_33, dtype=np.float64)
    T_44[:3, 3] = np.asarray(t_3, dtype=np.float64).reshape(3)
    return T_44


def invert(T_44: ArrayLike) -> F64:
    """Inverse of a rigid transform, using the transpose of its rotation."""
    T = np.asarray(T_44, dtype=np.float64)
    R_t = T[:3, :3].T
    return make_pose(R_t, -R_t @ T[:3, 3])


def transform(T_44: ArrayLike, points_n3: ArrayLike) -> F64:
    """Apply a rigid transform to (N, 3) points."""
    T = np.asarray(T_44, dtype=np.float64)
    pts = np.asarray(points_n3, dtype=np.float64)
    # A contiguous rotation operand: a transposed view is slow under threaded OpenBLAS.
    return pts @ np.ascontiguousarray(T[:3, :3].T) + T[:3, 3]


def rot_x(angle: float) -> F64:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> F64:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> F64:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


#: Below this cos(pitch) roll is not observable and is set to 0.
GIMBAL_LOCK_COS = 1e-12


def euler_to_matrix(roll: float, pitch: float, yaw: float) -> F64:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the NCLT / Oxford SDK convention."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def matrix_to_euler(R_33: ArrayLike) -> tuple[float, float, float]:
    """Inverse of :func:`euler_to_matrix`: (roll, pitch, yaw) with pitch in [-pi/2, pi/2].

    Pitch comes from atan2 (arcsin loses half the digits near +-pi/2) and yaw from the first two
    rows given roll, which reproduces R to rounding for every pitch, gimbal lock included.
    """
    R = np.asarray(R_33, dtype=np.float64)
    cos_pitch = float(np.hypot(R[2, 1], R[2, 2]))
    pitch = float(np.arctan2(-R[2, 0], cos_pitch))
    # gimbal lock: roll and yaw are coupled, put everything into yaw
    roll = float(np.arctan2(R[2, 1], R[2, 2])) if cos_pitch > GIMBAL_LOCK_COS else 0.0
    sr, cr = np.sin(roll), np.cos(roll)
    yaw = float(np.arctan2(sr * R[0, 2] - cr * R[0, 1], cr * R[1, 1] - sr * R[1, 2]))
    return roll, pitch, yaw


def pose_from_xyzrpy(x: float, y: float, z: float, roll: float, pitch: float, yaw: float) -> F64:
    """Pose from a translation and NCLT/Oxford-convention Euler angles."""
    return make_pose(euler_to_matrix(roll, pitch, yaw), (x, y, z))


def xyzrpy_from_pose(T_44: ArrayLike) -> tuple[float, float, float, float, float, float]:
    """(x, y, z, roll, pitch, yaw) of a pose; inverse of :func:`pose_from_xyzrpy`."""
    T = np.asarray(T_44, dtype=np.float64)
    roll, pitch, yaw = matrix_to_euler(T[:3, :3])
    return float(T[0, 3]), float(T[1, 3]), float(T[2, 3]), roll, pitch, yaw


def skew(v_3: ArrayLike) -> F64:
    """Cross-product matrix [v]x."""
    x, y, z = np.asarray(v_3, dtype=np.float64)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def axis_angle_to_matrix(axis_3: ArrayLike, angle: float) -> F64:
    """Rodrigues' formula exp(angle [axis]x) for a unit axis (:func:`so3_exp`)."""
    return so3_exp(np.asarray(axis_3, dtype=np.float64) * angle)[0]


def rotation_angle_deg(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """Geodesic angle in degrees between two rotations, |log(Ra^T Rb)| (:func:`so3_log`, an
    atan2: arccos((tr - 1) / 2) alone cannot resolve angles below ~1e-6 deg)."""
    Ra, Rb = np.asarray(R_a, dtype=np.float64), np.asarray(R_b, dtype=np.float64)
    return float(np.degrees(np.linalg.norm(relative_rotvecs(Ra[None], Rb[None])[0])))


def pose_error(T_est: ArrayLike, T_gt: ArrayLike) -> tuple[float, float]:
    """(translation error in metres, rotation error in degrees) between two poses."""
    A = np.asarray(T_est, dtype=np.float64)
    B = np.asarray(T_gt, dtype=np.float64)
    return float(np.linalg.norm(A[:3, 3] - B[:3, 3])), rotation_angle_deg(A[:3, :3], B[:3, :3])


def project_to_so3(M_33: ArrayLike) -> F64:
    """Nearest rotation matrix (Frobenius norm) via SVD, with det = +1."""
    U, _, Vt = np.linalg.svd(np.asarray(M_33, dtype=np.float64))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def is_rotation(R_33: ArrayLike, tol: float = 1e-9) -> bool:
    """True when R is orthonormal with determinant +1 within ``tol``."""
    R = np.asarray(R_33, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        return False
    return bool(np.abs(R.T @ R - np.eye(3)).max() <= tol and abs(np.linalg.det(R) - 1.0) <= tol)


def random_rotation(rng: np.random.Generator) -> F64:
    """Uniformly distributed rotation (from a random unit quaternion)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return quaternion_to_matrix(q)


def random_pose(rng: np.random.Generator, translation_scale: float = 10.0) -> F64:
    """Uniform rotation and Gaussian translation with the given scale."""
    return make_pose(random_rotation(rng), rng.normal(scale=translation_scale, size=3))


def quaternion_to_matrix(q_4: ArrayLike) -> F64:
    """Rotation matrix of a (w, x, y, z) quaternion (normalised first)."""
    w, x, y, z = np.asarray(q_4, dtype=np.float64) / np.linalg.norm(q_4)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion(R_33: ArrayLike) -> F64:
    """(w, x, y, z) unit quaternion with w >= 0 of a rotation matrix."""
    R = np.asarray(R_33, dtype=np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s,
                      (R[1, 0] - R[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.empty(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def interpolate_pose(T_a: ArrayLike, T_b: ArrayLike, alpha: float) -> F64:
    """Pose between T_a (alpha = 0) and T_b (alpha = 1): SLERP on rotation, linear translation."""
    A = np.asarray(T_a, dtype=np.float64)
    B = np.asarray(T_b, dtype=np.float64)
    qa, qb = matrix_to_quaternion(A[:3, :3]), matrix_to_quaternion(B[:3, :3])
    if np.dot(qa, qb) < 0:
        qb = -qb
    dot = float(np.clip(np.dot(qa, qb), -1.0, 1.0))
    theta = np.arccos(dot)
    if theta < 1e-9:
        q = qa + alpha * (qb - qa)
    else:
        q = (np.sin((1 - alpha) * theta) * qa + np.sin(alpha * theta) * qb) / np.sin(theta)
    t = (1 - alpha) * A[:3, 3] + alpha * B[:3, 3]
    return make_pose(quaternion_to_matrix(q), t)


_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


@_jit
def _exp_into(wx: float, wy: float, wz: float, out_33: F64) -> None:
    """Rodrigues: exp([w]x) = I + a K + b K^2, K^2 = w w^T - theta^2 I, a = sin(t) / t,
    b = (1 - cos t) / t^2 (Taylor series below 1e-4 rad). Zero gives the identity exactly."""
    theta2 = wx * wx + wy * wy + wz * wz
    theta = np.sqrt(theta2)
    if theta < 1e-4:
        a, b = 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0
    else:
        a, b = np.sin(theta) / theta, (1.0 - np.cos(theta)) / theta2
    out_33[0, 0] = 1.0 + b * (wx * wx - theta2)
    out_33[1, 1] = 1.0 + b * (wy * wy - theta2)
    out_33[2, 2] = 1.0 + b * (wz * wz - theta2)
    out_33[0, 1], out_33[1, 0] = b * wx * wy - a * wz, b * wx * wy + a * wz
    out_33[0, 2], out_33[2, 0] = b * wx * wz + a * wy, b * wx * wz - a * wy
    out_33[1, 2], out_33[2, 1] = b * wy * wz - a * wx, b * wy * wz + a * wx


@_jit
def _so3_exp_kernel(w_n3: F64, out_n33: F64) -> None:
    for i in range(len(w_n3)):
        _exp_into(w_n3[i, 0], w_n3[i, 1], w_n3[i, 2], out_n33[i])


@_jit
def _interpolate_kernel(A_m44: F64, B_m44: F64, alpha_m: F64, w_m3: F64, out_m44: F64) -> None:
    E = np.empty((3, 3))
    for i in range(len(alpha_m)):
        a = alpha_m[i]
        _exp_into(a * w_m3[i, 0], a * w_m3[i, 1], a * w_m3[i, 2], E)
        for r in range(3):
            for c in range(3):
                out_m44[i, r, c] = A_m44[i, r, 0] * E[0, c] + A_m44[i, r, 1] * E[1, c] \
                    + A_m44[i, r, 2] * E[2, c]
            out_m44[i, r, 3] = (1.0 - a) * A_m44[i, r, 3] + a * B_m44[i, r, 3]
        out_m44[i, 3, 0], out_m44[i, 3, 1], out_m44[i, 3, 2], out_m44[i, 3, 3] = 0, 0, 0, 1


def so3_exp(w_n3: ArrayLike) -> F64:
    """(N, 3, 3) rotations of rotation vectors (Rodrigues; Taylor series below 1e-4 rad)."""
    w = np.ascontiguousarray(w_n3, dtype=np.float64).reshape(-1, 3)
    out = np.empty((len(w), 3, 3))
    _so3_exp_kernel(w, out)
    return out


def so3_log(R_n33: ArrayLike) -> F64:
    """(N, 3) rotation vectors (angle in [0, pi]) of rotations; exact near 0 and near pi."""
    R = np.asarray(R_n33, dtype=np.float64)
    v = 0.5 * np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0],
                        R[:, 1, 0] - R[:, 0, 1]], axis=1)  # sin(theta) * axis
    sin = np.linalg.norm(v, axis=1)
    cos = 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0)
    theta = np.arctan2(sin, cos)
    scale = np.where(sin > 1e-12, theta / np.where(sin > 1e-12, sin, 1.0), 1.0 + theta**2 / 6)
    w = scale[:, None] * v
    near_pi = cos < -0.99  # sin is inaccurate there: axis from the symmetric part
    if near_pi.any():
        Rp, thp = R[near_pi], theta[near_pi]
        B = 0.5 * (Rp + Rp.transpose(0, 2, 1)) - cos[near_pi, None, None] * np.eye(3)
        k = np.argmax(np.einsum("nii->ni", B), axis=1)
        axis = B[np.arange(len(B)), :, k]  # (1 - cos) a a_k: the k-th column
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        sign = np.where(np.einsum("ij,ij->i", axis, v[near_pi]) < 0, -1.0, 1.0)
        w[near_pi] = (sign * thp)[:, None] * axis
    return w


def relative_rotvecs(R_a_m33: ArrayLike, R_b_m33: ArrayLike) -> F64:
    """(M, 3) rotation vectors log(R_a^T R_b): the shortest turn from each R_a to its R_b."""
    Ra, Rb = np.asarray(R_a_m33, dtype=np.float64), np.asarray(R_b_m33, dtype=np.float64)
    return so3_log(np.matmul(Ra.transpose(0, 2, 1), Rb))


def interpolate_poses_between(T_a_m44: ArrayLike, T_b_m44: ArrayLike, alpha_m: ArrayLike,
                              rotvec_m3: ArrayLike | None = None) -> F64:
    """(M, 4, 4) poses a fraction ``alpha_m`` from T_a to T_b: rotation R_a exp(alpha w) with
    w = log(R_a^T R_b) (the geodesic, i.e. SLERP; pass ``rotvec_m3`` = w when it is cached),
    translation linear. The vectorised :func:`interpolate_pose`; alpha = 0 gives R_a exactly."""
    A, B = np.asarray(T_a_m44, dtype=np.float64), np.asarray(T_b_m44, dtype=np.float64)
    a = np.asarray(alpha_m, dtype=np.float64)
    w = relative_rotvecs(A[:, :3, :3], B[:, :3, :3]) if rotvec_m3 is None else rotvec_m3
    out = np.empty((len(a), 4, 4))
    _interpolate_kernel(np.ascontiguousarray(A), np.ascontiguousarray(B),
                        np.ascontiguousarray(a), np.ascontiguousarray(w, dtype=np.float64), out)
    return out
