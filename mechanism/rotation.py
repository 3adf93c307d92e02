"""Rotation matrices of the pose convention: Rot = Rz(rz) . Ry(ry) . Rx(rx), angles in rad."""

import jax.numpy as jnp


def rot_x(angle):
    """Rotation by `angle` (rad) about the x axis, shape (3, 3)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle):
    """Rotation by `angle` (rad) about the y axis, shape (3, 3)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle):
    """Rotation by `angle` (rad) about the z axis, shape (3, 3)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_to_matrix(angles):
    """Platform rotation Rz(rz) . Ry(ry) . Rx(rx) from angles = [rx, ry, rz] in rad, shape (3, 3)."""
    return rot_z(angles[2]) @ rot_y(angles[1]) @ rot_x(angles[0])


def matrix_to_euler(rotation):
    """Angles [rx, ry, rz] in rad with euler_to_matrix(angles) = rotation, for |ry| < pi/2."""
    ry = jnp.arcsin(jnp.clip(-rotation[2, 0], -1.0, 1.0))
    rx = jnp.arctan2(rotation[2, 1], rotation[2, 2])
    rz = jnp.arctan2(rotation[1, 0], rotation[0, 0])
    return jnp.stack([rx, ry, rz])
