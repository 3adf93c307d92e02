"""Random designs and poses for derivative checks, and what is checked on them: the compliant
quantities (forward pose, corrected inputs, peak hinge stress, platform stiffness) and the rigid
workspace volume against central differences (`core.gradcheck`), and the benchmark's objective,
sum(corrected^2) over poses, with its reverse-mode gradient. `experiments.check_gradients` runs
the checks over many cases, the tests over a few; units mm, N, rad."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .. import reference
from ..compliant.equilibrium import solve_forward, solve_inverse, stiffness_at
from ..core import batching, gradcheck
from ..core.newton import SolverConfig
from ..core.units import DEG
from ..design import Material, paper_design
from . import workspace as workspace_mod


TOL = SolverConfig(tol=1e-8)   # tighter than the default 1e-7 N: less FD noise
LOAD = reference.paper_load()   # N, N*mm
BAR = 1e-6                           # the bar on the relative error
FLOOR = 1e-4                         # errors relative to >= 1e-4 of the output's largest derivative
QUANTITIES = ("forward_pose", "corrected", "peak_hinge_stress", "stiffness")


def random_design(rng, layout):
    """The paper's structure with every float parameter perturbed (radii and lengths by up to
    +-5 %, angles by up to 2 deg, Young's moduli by up to 10 %)."""
    d = paper_design(layout)
    deg = np.pi / 180
    scale = lambda x, f=0.05: float(x) * (1 + rng.uniform(-f, f))  # noqa: E731
    return dataclasses.replace(
        d, platform_radius=scale(d.platform_radius), base_radius=scale(d.base_radius),
        alpha=float(d.alpha) + rng.uniform(-2, 2) * deg,
        platform_offsets=np.asarray(d.platform_offsets) + rng.uniform(-1, 1, 6) * deg,
        slider_angles=np.asarray(d.slider_angles) + rng.uniform(-2, 2, 6) * deg,
        slider_tilts=rng.uniform(-2, 2, 6) * deg,
        hinge_radius=scale(d.hinge_radius), hinge_length=scale(d.hinge_length),
        strut_radius=scale(d.strut_radius), strut_length=scale(d.strut_length, 0.02),
        hinge_material=Material(scale(d.hinge_material.youngs_modulus, 0.1), 0.3,
                                     d.hinge_material.yield_strength,
                                     scale(d.hinge_material.density)),
        strut_material=Material(scale(d.strut_material.youngs_modulus, 0.1), 0.33,
                                     d.strut_material.yield_strength,
                                     scale(d.strut_material.density)))


def cases(n, seed=0):
    """n random (design, pose, load) cases, alternating structures (a) and (b); loads 27 N down
    plus up to 3 N and 30 N mm in every component."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        design = random_design(rng, "ab"[i % 2])
        pose = workspace_mod.random_poses(design, 1, rng, 1.5, 1.0 * DEG, batch=1)[0]
        load = LOAD + np.concatenate([rng.uniform(-3, 3, 3), rng.uniform(-30, 30, 3)])
        out.append((design, pose, load))
    return out


def mechanism_quantities(params):
    """The compliant quantities at one (design, pose, inputs, load) point."""
    design, pose, inputs, load = params
    inverse = solve_inverse(design, pose, load=load, config=TOL)
    forward = solve_forward(design, inputs, load=load, config=TOL)
    return {"forward_pose": forward.pose,
            "corrected": inverse.corrected,
            "peak_hinge_stress": jnp.max(inverse.hinge_stress),
            "stiffness": stiffness_at(design, forward)}


def workspace_volume(design):
    """Rigid ray-cast workspace volume (mm^3), zero orientation, a coarse 6 x 12 ray grid."""
    return workspace_mod.workspace(design, n_theta=6, n_phi=12).volume


def check_mechanism(case, mode="forward"):
    """`gradcheck.check_gradients` of `mechanism_quantities` at one (design, pose, load) case (the
    inputs from its inverse solve), in `mode` ("forward" or "reverse"): its report."""
    design, pose, load = case
    inputs = np.asarray(solve_inverse(design, pose, load=load, config=TOL).inputs)
    return gradcheck.check_gradients(mechanism_quantities, (design, pose, inputs, load),
                                     mode=mode, floor=FLOOR)


def check_workspace(design):
    """`gradcheck.check_gradients` of the coarse rigid `workspace_volume` (mm^3): its report."""
    return gradcheck.check_gradients(workspace_volume, design, floor=FLOOR)


def corrected_objective(design, poses):
    """sum(corrected^2) over the poses (mm^2) at the paper's load, and the converged flags."""
    eq = solve_inverse(design, poses, load=LOAD)
    return jax.numpy.sum(eq.corrected ** 2), eq.converged


@batching.jit
def objective_value(design, poses):
    """`corrected_objective`'s value alone (mm^2), compiled."""
    return corrected_objective(design, poses)[0]


objective_gradient = batching.jit(jax.grad(corrected_objective, has_aux=True))
