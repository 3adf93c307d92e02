"""Rotation matrices of the pose convention: Rot = Rz(rz) . Ry(ry) . Rx(rx), angles in rad.

Matrices are built as sums of constant matrices times scalars, not element by element: the
same values, in a few traced operations instead of tens (these functions are called in every
element of every solve, and tracing is most of a warm first call).
"""

import jax.numpy as jnp
import numpy as np


# _SKEW[i, j, k]: [v]x = sum_k _SKEW[:, :, k] v_k (minus the Levi-Civita symbol).
_SKEW = np.zeros((3, 3, 3))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _SKEW[_i, _j, _k], _SKEW[_j, _i, _k] = -1.0, 1.0


def _axis_rotation(axis, angle):
    """Rotation by `angle` (rad) about coordinate axis `axis`: cos on the other two diagonal
    entries, +-sin off them, 1 on the axis (exactly these values)."""
    k = _SKEW[:, :, axis]
    one = np.zeros((3, 3))
    one[axis, axis] = 1.0
    return one + jnp.cos(angle) * (np.eye(3) - one) + jnp.sin(angle) * k


def rot_x(angle):
    """Rotation by `angle` (rad) about the x axis, shape (3, 3)."""
    return _axis_rotation(0, angle)


def rot_y(angle):
    """Rotation by `angle` (rad) about the y axis, shape (3, 3)."""
    return _axis_rotation(1, angle)


def rot_z(angle):
    """Rotation by `angle` (rad) about the z axis, shape (3, 3)."""
    return _axis_rotation(2, angle)


def euler_to_matrix(angles):
    """Platform rotation Rz(rz) . Ry(ry) . Rx(rx) from angles = [rx, ry, rz] in rad, shape (3, 3)."""
    return rot_z(angles[2]) @ rot_y(angles[1]) @ rot_x(angles[0])


def matrix_to_euler(rotation):
    """Angles [rx, ry, rz] in rad with euler_to_matrix(angles) = rotation, for |ry| < pi/2."""
    ry = jnp.arcsin(jnp.clip(-rotation[2, 0], -1.0, 1.0))
    rx = jnp.arctan2(rotation[2, 1], rotation[2, 2])
    rz = jnp.arctan2(rotation[1, 0], rotation[0, 0])
    return jnp.stack([rx, ry, rz])


def skew(v):
    """Skew matrix [v]x with [v]x w = v x w, shape (3, 3)."""
    return v[0] * _SKEW[:, :, 0] + v[1] * _SKEW[:, :, 1] + v[2] * _SKEW[:, :, 2]


def vee(m):
    """Axial vector of the skew part of a 3x3 matrix: vee([v]x) = v."""
    return 0.5 * jnp.stack([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])


_SMALL = 1e-6  # squared angle (rad^2) below which series replace the closed forms


def exp_so3(phi):
    """Rotation matrix exp([phi]x) of a rotation vector phi (rad), Rodrigues' formula.

    Smooth to every order at phi = 0 (series in |phi|^2 there), so Hessians of functions of
    exp_so3 are exact at zero rotation.
    """
    t2 = jnp.dot(phi, phi)
    small = t2 < _SMALL
    t2s = jnp.where(small, 1.0, t2)
    t = jnp.sqrt(t2s)
    a = jnp.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - jnp.cos(t)) / t2s)
    k = skew(phi)
    return jnp.eye(3) + a * k + b * (k @ k)


def log_so3(rotation):
    """Rotation vector (rad) of a rotation matrix, for angles below pi; smooth at the identity.

    Uses theta = atan2(|w|, (tr - 1) / 2) with w = vee(R), so no arccos with its singular
    derivative at zero; for small |w| a series in |w|^2 of theta / sin(theta).
    """
    w = vee(rotation)
    s2 = jnp.dot(w, w)
    c = 0.5 * (jnp.trace(rotation) - 1.0)
    # The series only near the identity (c > 0): near pi, |w| = sin(theta) is small as well.
    small = (s2 < _SMALL) & (c > 0)
    s = jnp.sqrt(jnp.where(small | (s2 == 0), 1.0, s2))
    # theta / sin(theta) with sin(theta) = |w|: asin(s)/s series near identity (c > 0).
    factor = jnp.where(small, 1.0 + s2 / 6.0 + 3.0 * s2 * s2 / 40.0, jnp.arctan2(s, c) / s)
    return factor * w


def left_jacobian_inverse(phi):
    """J_l(phi)^-1, with exp(phi + J_l^-1 dpsi) = exp(dpsi) exp(phi) to first order, (3, 3):
    I - [phi]x / 2 + (1 / t^2 - (1 + cos t) / (2 t sin t)) [phi]x^2, t = |phi| < pi (series at 0)."""
    t2 = jnp.dot(phi, phi)
    small = t2 < _SMALL
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    c = jnp.where(small, 1.0 / 12.0 + t2 / 720.0,
                  1.0 / t**2 - (1.0 + jnp.cos(t)) / (2.0 * t * jnp.sin(t)))
    k = skew(phi)
    return jnp.eye(3) - 0.5 * k + c * (k @ k)


def align(a, b):
    """The smallest rotation taking unit vector a onto unit vector b (a . b > -1), shape (3, 3)."""
    v = jnp.cross(a, b)
    c = jnp.dot(a, b)
    k = skew(v)
    return jnp.eye(3) + k + (k @ k) / (1.0 + c)
