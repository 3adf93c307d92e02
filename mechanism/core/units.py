"""Unit system of the toolkit and conversions at its user-facing edges.

Internally every length is in mm, force in N, stress and modulus in MPa (= N/mm^2), angle in rad,
time in s; so mass is in tonnes (t = N s^2 / mm) and density in t/mm^3. Degrees, kg and kg/m^3
appear only where people read or type numbers: the paper's tables, plot labels, configs.
"""

import numpy as np


DEG = np.pi / 180.0  # rad per degree
KG = 1e-3            # t per kg
KG_PER_M3 = 1e-12    # t/mm^3 per kg/m^3


def deg_to_rad(angle_deg):
    """Degrees -> rad (works on floats, numpy and JAX arrays)."""
    return angle_deg * DEG


def rad_to_deg(angle_rad):
    """rad -> degrees (works on floats, numpy and JAX arrays)."""
    return angle_rad / DEG


def pose_from_degrees(pose_deg):
    """Converts the paper's pose rows [x, y, z in mm, rx, ry, rz in deg] to the internal pose.

    Args:
        pose_deg: Array of shape `(..., 6)`: position in mm relative to home, rotation angles in deg.

    Returns:
        numpy array of shape `(..., 6)`: [x, y, z in mm, rx, ry, rz in rad].
    """
    pose = np.array(pose_deg, dtype=np.float64)
    if pose.shape[-1:] != (6,):
        raise ValueError(f"a pose has 6 components [x, y, z, rx, ry, rz], got shape {pose.shape}")
    pose[..., 3:] *= DEG
    return pose


def pose_to_degrees(pose):
    """Inverse of `pose_from_degrees`: [mm, mm, mm, rad, rad, rad] -> [mm, mm, mm, deg, deg, deg]."""
    out = np.array(pose, dtype=np.float64)
    if out.shape[-1:] != (6,):
        raise ValueError(f"a pose has 6 components [x, y, z, rx, ry, rz], got shape {out.shape}")
    out[..., 3:] /= DEG
    return out
