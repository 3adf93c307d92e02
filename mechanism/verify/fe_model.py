"""The mechanism as both FE codes mesh it (`opensees`, `calculix`): its geometry and materials,
the pose read back from node positions (Kabsch), the results (`FESolution`, `FEModes`), the
error ratio of a pose, and the FE-driven inverse (`fe_inverse`: Broyden on full FE solves).
"""

from collections.abc import Callable
from typing import NamedTuple

import jax
import numpy as np

from ..beams import beam
from ..compliant import limb
from ..core.rotation import euler_to_matrix, matrix_to_euler
from ..design import N_LIMBS, Design
from ..kinematics import as_built_home, home_inputs, jacobian, rigid_ik


SPOKE_STIFFNESS = {"opensees": 1e5, "calculix": 1e5}  # spoke modulus over the strut's


class FESolution(NamedTuple):
    """An FE solve: pose [mm from home, rad], slider inputs (mm), `converged`, `iterations` (outer
    iterations of an inverse; 1 for forward), `residual` (max |pose - target| in mm/rad for an
    inverse; for an OpenSees forward solve its last displacement-increment norm, nan for
    CalculiX, which prints none to its .dat file) and wall-clock `seconds`."""

    pose: np.ndarray
    inputs: np.ndarray
    converged: bool
    iterations: int
    residual: float
    seconds: float


class FEModes(NamedTuple):
    """An FE modal analysis: the lowest natural frequencies (n_modes,) in Hz, ascending (NaN where
    not found), `converged` (the static solve converged and the eigensolver returned n_modes
    positive eigenvalues) and wall-clock `seconds` (static solve and eigensolve)."""

    frequencies_hz: np.ndarray
    converged: bool
    seconds: float


class FEGeometry(NamedTuple):
    """The limb meshes as numpy arrays (computed once per design, outside the FE timings)."""

    fractions: np.ndarray   # (6, n_e + 1) node positions along each limb (as built)
    axes: np.ndarray        # (6, 3, 3) limb frames
    dirs: np.ndarray        # (6, 3) slider directions
    s0: np.ndarray          # (6,) rigid-IK inputs of the drawing's home, mm
    starts: np.ndarray      # (6, 3) slider ends at home, mm
    ends: np.ndarray        # (6, 3) platform ends at (as-built) home, mm
    z0: float               # the drawing's home height of the platform centre, mm
    centre: np.ndarray      # (3,) the platform centre at (as-built) home, mm
    home_rotation: np.ndarray  # (3, 3) the platform's rotation there
    area: np.ndarray        # (6, n_e) mm^2, each limb's (as built: each hinge's radius)
    axial_area: np.ndarray  # (6, n_e) mm^2: EA / E (as built: the struts' stiffness errors)
    inertia: np.ndarray     # (6, n_e) mm^4
    torsion: np.ndarray     # (6, n_e) mm^4
    hinge: bool             # (n_e,) True for hinge elements


def fe_geometry(design: Design) -> FEGeometry:
    """The limbs straight between their ends at (as-built) home, each strut l_s + dL_i long
    (`Design.limb_length_errors`: the FE model draws the as-built strut, with its own
    stiffness)."""
    mesh = limb.limb_mesh(design, beam.PLAIN_COROTATIONAL)
    dirs = np.asarray(mesh.slider_directions)
    s0 = np.asarray(home_inputs(design))
    z0 = float(mesh.home_height)
    home = np.asarray(as_built_home(design))
    rotation = np.asarray(euler_to_matrix(home[3:]))
    centre = home[:3] + np.array([0.0, 0.0, z0])
    nh = design.elements_per_hinge
    lengths = np.asarray(mesh.props.length)
    n_e = lengths.size
    hinge = np.array([e < nh or e >= n_e - nh for e in range(n_e)])
    errors = np.asarray(design.limb_length_errors) if design.as_built else np.zeros(N_LIMBS)
    props = jax.tree_util.tree_map(np.asarray, mesh.props)   # each limb's: (6, n_e, ...)
    props = props._replace(**{f: np.broadcast_to(getattr(props, f), (N_LIMBS, n_e))
                              for f in ("area", "inertia", "torsion")})
    e_mod = np.where(hinge, float(design.hinge_material.youngs_modulus),
                     float(design.strut_material.youngs_modulus))
    axial = np.broadcast_to(props.natural_stiffness[..., 0, 0] * lengths / e_mod, (N_LIMBS, n_e))
    per_limb = lengths[None, :] + errors[:, None] * np.where(hinge, 0.0, 1.0 / (n_e - 2 * nh))
    fractions = np.concatenate([np.zeros((N_LIMBS, 1)), np.cumsum(per_limb, axis=1)], axis=1)
    fractions = (fractions / fractions[:, -1:] if design.as_built
                 else np.broadcast_to(np.asarray(mesh.fractions), fractions.shape))
    return FEGeometry(fractions, np.asarray(mesh.axes), dirs, s0,
                     np.asarray(mesh.base_points) + s0[:, None] * dirs,
                     centre + np.asarray(mesh.platform_points) @ rotation.T, z0, centre,
                     rotation, props.area, axial if design.as_built else props.area,
                     props.inertia, props.torsion, hinge)


def fit_pose(geo: FEGeometry, centre, ends):
    """Pose [mm from home, rad] from the displaced centre node (3,) and platform ends (6, 3)."""
    m = geo.ends - geo.centre
    u, _, vt = np.linalg.svd((ends - centre).T @ m)
    fix = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    rot = u @ fix @ vt @ geo.home_rotation
    return np.concatenate([centre - np.array([0.0, 0.0, geo.z0]),
                           np.asarray(matrix_to_euler(rot))])


def slider_moves(geo: FEGeometry, inputs):
    """(6, 3) displacement of each slider end from home, mm."""
    return (np.asarray(inputs, float) - geo.s0)[:, None] * geo.dirs


def fe_materials(design: Design):
    """(E, G, nu) of the hinge and of the strut material, MPa, MPa, 1: two tuples of floats."""
    h, s = design.hinge_material, design.strut_material
    return ((float(h.youngs_modulus), float(h.shear_modulus), float(h.poisson_ratio)),
            (float(s.youngs_modulus), float(s.shear_modulus), float(s.poisson_ratio)))


def error_ratio(achieved, target, platform_radius):
    """Max error ratio of an achieved pose against its target (dimensionless): max over
    components of |achieved - target| / max over components of |target|, rotations (rad)
    multiplied by `platform_radius` (mm) so that all six are lengths."""
    scale = np.array([1.0, 1.0, 1.0] + [float(platform_radius)] * 3)
    size = np.max(np.abs(np.asarray(target) * scale))
    if size == 0.0:
        raise ValueError("error ratio of the home pose is undefined (target is zero)")
    return float(np.max(np.abs((np.asarray(achieved) - target) * scale)) / size)


def fe_inverse(forward: Callable[..., FESolution], design: Design, pose, load=None,
               pose_tol: float = 1e-9, max_iterations: int = 30) -> FESolution:
    """Slider inputs (6,) mm that put the loaded platform on `pose` [mm, rad] in an FE code.

    `forward(design, inputs, load, geo=...)` is one full FE solve (`opensees_forward`,
    `calculix_forward`). Quasi-Newton on the inputs from rigid IK, s <- s - J (pose(s) - pose),
    J starting as d(rigid IK)/d(pose) with Broyden updates, until max |pose(s) - pose| <
    pose_tol (mm and rad). `seconds` counts the FE solves only.
    """
    pose = np.asarray(pose, float)
    geo = fe_geometry(design)
    inputs = np.asarray(rigid_ik(design, pose)[0], float)
    jac = np.asarray(jacobian(design, pose))
    error, converged, previous, seconds = np.inf, False, None, 0.0
    for it in range(1, max_iterations + 1):
        fe = forward(design, inputs, load, geo=geo)
        seconds += fe.seconds
        if not fe.converged:
            break
        diff = fe.pose - pose
        error = float(np.max(np.abs(diff)))
        if error < pose_tol:
            converged = True
            break
        if it == max_iterations:
            break
        if previous is not None:  # Broyden's update of the inverse Jacobian
            ds, dpose = inputs - previous[0], diff - previous[1]
            jac = jac + np.outer(ds - jac @ dpose, dpose) / (dpose @ dpose)
        previous = (inputs, diff)
        inputs = inputs - jac @ diff
    # The inputs returned are those of the returned pose and residual.
    return FESolution(fe.pose, inputs, converged, it, error, seconds)
