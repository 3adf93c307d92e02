"""hexaflex mechanism models: design data, rigid kinematics, workspace, compliant solves.

Importing this package turns on float64 in JAX (`jax_enable_x64`): every model here is float64;
it also adds the toolkit's XLA option to XLA_FLAGS (`batching.XLA_FLAGS`: no CPU fusion emitters,
for every program of the process, unless XLA_FLAGS sets that option already).
Units inside: mm, N, MPa, rad, s, so mass in t and density in t/mm^3 (degrees, kg and kg/m^3 only
at the edges, `units`).

Module map (module: the concept it holds):
    units          unit system, degree conversions at the edges
    reference      the seed paper's published tables (reference values, never model outputs)
    pytree         frozen dataclasses as JAX pytrees (designs, results)
    design         `Material`, `Design` (with its as-built error fields), the paper's designs,
                   `design_margins` (validity rules)
    design_file    designs as JSON files with units (`save_design`, `load_design`)
    geometry       design -> attachment points (as built), slider directions, limb lengths,
                   home height
    rotation       rotation matrices, exp/log maps of SO(3)
    section        beam cross-sections
    beam           one 3D beam element: linear and corotational, its consistent mass,
                   `BeamModel` (element theory)
    frame          a general frame of beams: assembly (tangent, mass)
    frame_solve    static equilibrium of a frame (Newton, load steps), differentiable
    limb           the six limbs as beam meshes; element forces, tangents, stresses per limb
    condensation   the limbs' tangents condensed onto sliders and platform; the Newton increment
    equilibrium    the mechanism's forward, inverse and micro (strut PZT) solves (Newton on
                   values, then the differentiable outputs), platform stiffness, strain energy
    mass           the limbs' consistent masses, the rigid platform's and a payload's
    modes          natural frequencies and mode shapes about an equilibrium (differentiable),
                   the platform-condensed (Guyan) reduced problem, the platform's dynamic
                   compliance (FRF)
    macro_micro    macro-micro positioning: sliders by a macro law, PZT extensions for the rest
    prbm           the micro stage's pseudo-rigid-body 6-SPS model (spring joints)
    linear_model   the paper's small-displacement stiffness model (Eq. 1-7)
    kinematics     rigid inverse and forward kinematics, Jacobian, conditioning
    workspace      constant-orientation workspace: ray casting, volume, sections; the
                   stress-limited workspace under a load
    maps           correction, hinge-stress, PZT-stroke and first-frequency maps over
                   workspace sections
    tolerance      manufacturing tolerances, the as-built pose error: first order, Monte Carlo
    measurements   measured poses of a built machine as JSON files with units
    calibration    the as-built machine identified from measurements (Levenberg-Marquardt,
                   optimistix), its identifiability; which poses to measure (D-optimal)
    clearance      clearances and collisions of the parts (limbs, platform, base, carriages):
                   smooth, differentiable, conservative
    newton         the one Newton-Raphson driver and `SolverConfig`
    solution       result codes (`Result`, `describe`) and the statistics every result carries
    implicit       implicit differentiation of converged solves (the one rule)
    batching       the one batching path: buckets, shard_map over a device mesh, chunks;
                   one CPU device per core (`use_cpu_cores`)
    linalg         small unrolled linear solves (Gauss-Jordan, block chains), small symmetric
                   eigenproblems by Jacobi rotations (no LAPACK)
    gradcheck      automatic derivatives against finite differences
    progress       progress bars on long loops (tqdm, where installed)
    cache          the persistent caches: compiled programs (`enable_compilation_cache`)
                   and traced ones, stored by jax.export under their names (`stored`)
    fe             the mechanism in OpenSees and CalculiX (independent checks)
    solid_mesh     one limb as a 3D solid: hinge shafts, fillets, strut, clamp bosses, meshed
                   into second-order tetrahedra (gmsh)
    solid          that solid in CalculiX (C3D10, NLGEOM) against the beam model: end
                   stiffness, stress concentration at the fillets, mesh and fillet studies
    collision      the parts' distances by python-fcl (the clearances' independent check)
    realtime       corrected inverse kinematics for controllers: rigid IK plus a fitted
                   correction per cell of the translation box, a numpy evaluator, JSON files
    realtime_c     the generated C99 source of a fitted corrected inverse (libm only)
    export         the mechanism as a solid model: STL (trimesh), STEP (build123d)
    plot           the library's figures: designs, the deformed mechanism, workspaces and
                   sections, section maps, home deflection, Newton's convergence, mode
                   shapes, frequency responses
"""

import os

import jax


jax.config.update("jax_enable_x64", True)

from . import batching as _batching  # noqa: E402


_batching.use_toolkit_xla_flags()   # before JAX's backend starts: see batching.XLA_FLAGS

from . import (  # noqa: E402, F401
    batching,
    beam,
    cache,
    calibration,
    clearance,
    condensation,
    design,
    design_file,
    equilibrium,
    export,
    frame,
    frame_solve,
    geometry,
    implicit,
    kinematics,
    limb,
    linalg,
    linear_model,
    macro_micro,
    maps,
    mass,
    measurements,
    modes,
    newton,
    prbm,
    progress,
    realtime,
    reference,
    rotation,
    section,
    solution,
    tolerance,
    units,
    workspace,
)
from .beam import PLAIN_COROTATIONAL as PLAIN_COROTATIONAL, BeamModel as BeamModel  # noqa: E402
from .cache import enable_compilation_cache as enable_compilation_cache  # noqa: E402
from .calibration import (  # noqa: E402
    Calibration as Calibration,
    calibrate as calibrate,
    calibration_poses as calibration_poses,
)
from .design import (  # noqa: E402
    Design as Design,
    Material as Material,
    design_margins as design_margins,
    paper_design as paper_design,
    stack_designs as stack_designs,
)
from .design_file import load_design as load_design, save_design as save_design  # noqa: E402
from .equilibrium import (  # noqa: E402
    Equilibrium as Equilibrium,
    energy as energy,
    platform_stiffness as platform_stiffness,
    solve_forward as solve_forward,
    solve_inverse as solve_inverse,
    solve_micro as solve_micro,
    stiffness_at as stiffness_at,
)
from .export import export_geometry as export_geometry  # noqa: E402
from .frame_solve import FrameSolution as FrameSolution, solve_frame as solve_frame  # noqa: E402
from .kinematics import (  # noqa: E402
    ForwardKinematics as ForwardKinematics,
    condition_number as condition_number,
    jacobian as jacobian,
    rigid_fk as rigid_fk,
    rigid_ik as rigid_ik,
    within_stroke as within_stroke,
)
from .linear_model import linear_forward as linear_forward, linear_inverse as linear_inverse  # noqa: E402,E501
from .macro_micro import MacroMicro as MacroMicro, solve_macro_micro as solve_macro_micro  # noqa: E402,E501
from .measurements import (  # noqa: E402
    Measurements as Measurements,
    load_measurements as load_measurements,
    save_measurements as save_measurements,
)
from .modes import (  # noqa: E402
    Modes as Modes,
    frequency_response as frequency_response,
    modes_at as modes_at,
    solve_modes as solve_modes,
)
from .newton import SolverConfig as SolverConfig  # noqa: E402
from .solution import Result as Result, Solution as Solution, describe as describe  # noqa: E402
from .units import pose_from_degrees as pose_from_degrees, pose_to_degrees as pose_to_degrees  # noqa: E402
from .workspace import (  # noqa: E402
    Workspace as Workspace,
    workspace_volume as workspace_volume,
    workspace_volume_monte_carlo as workspace_volume_monte_carlo,
)


if os.environ.get(cache.ENV):
    enable_compilation_cache()
