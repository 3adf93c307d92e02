"""hexaflex mechanism models: design data, rigid kinematics, workspace, compliant solves.

Importing this package turns on float64 in JAX (`jax_enable_x64`): every model here is float64;
it also adds the toolkit's XLA option to XLA_FLAGS (`batching.XLA_FLAGS`: no CPU fusion emitters,
for every program of the process, unless XLA_FLAGS sets that option already).
Units inside: mm, N, MPa, rad, s, so mass in t and density in t/mm^3 (degrees, kg and kg/m^3 only
at the edges, `units`).

Module map (module: the concept it holds):
    core.pytree             frozen dataclasses as JAX pytrees (designs, results)
    core.units              unit system, degree conversions at the edges
    core.rotation           rotation matrices, exp/log maps of SO(3)
    core.linalg             small unrolled linear solves (Gauss-Jordan, block chains), small
                            symmetric eigenproblems by Jacobi rotations (no LAPACK)
    core.solution           result codes (`Result`, `describe`) and the statistics every result
                            carries
    core.newton             the one Newton-Raphson driver and `SolverConfig`
    core.implicit           implicit differentiation of converged solves (the one rule)
    core.batching           the one batching path: buckets, shard_map over a device mesh, chunks;
                            one CPU device per core (`use_cpu_cores`)
    core.cache              the persistent caches: compiled programs (`enable_compilation_cache`)
                            and traced ones, stored by jax.export under their names (`stored`)
    core.progress           progress bars on long loops (tqdm, where installed)
    core.gradcheck          automatic derivatives against finite differences
    core.smooth             log-sum-exp smooth minimum and maximum (frequencies, clearances,
                            objectives)
    reference               the seed paper's published tables (reference values, never model
                            outputs)
    design                  `Material`, `Design` (with its as-built error fields), the paper's
                            designs, `design_margins` (validity rules)
    design_file             designs as JSON files with units (`save_design`, `load_design`)
    geometry                design -> attachment points (as built), slider directions, limb lengths,
                            home height
    kinematics              rigid inverse and forward kinematics, Jacobian, conditioning
    beams.section           beam cross-sections
    beams.beam              one 3D beam element: linear and corotational, its consistent mass,
                            `BeamModel` (element theory)
    beams.frame             a general frame of beams: assembly (tangent, mass)
    beams.frame_solve       static equilibrium of a frame (Newton, load steps), differentiable
    compliant.limb          the six limbs as beam meshes; element forces, tangents, stresses per
                            limb
    compliant.condensation  the limbs' tangents condensed onto sliders and platform; the Newton
                            increment
    compliant.equilibrium   the mechanism's forward, inverse and micro (strut PZT) solves (Newton on
                            values, then the differentiable outputs), platform stiffness, strain
                            energy
    compliant.mass          the limbs' consistent masses, the rigid platform's and a payload's
    compliant.modes         natural frequencies and mode shapes about an equilibrium
                            (differentiable), the platform-condensed (Guyan) reduced problem, the
                            platform's dynamic compliance (FRF)
    compliant.macro_micro   macro-micro positioning: sliders by a macro law, PZT extensions for the
                            rest
    compliant.prbm          the micro stage's pseudo-rigid-body 6-SPS model (spring joints)
    compliant.linear_model  the paper's small-displacement stiffness model (Eq. 1-7)
    analysis.workspace      constant-orientation workspace: ray casting, volume, sections; the
                            stress-limited workspace under a load
    analysis.maps           correction, hinge-stress, PZT-stroke and first-frequency maps over
                            workspace sections
    analysis.clearance      clearances and collisions of the parts (limbs, platform, base,
                            carriages): smooth, differentiable, conservative
    analysis.collision      the parts' distances by python-fcl (the clearances' independent check)
    analysis.export         the mechanism as a solid model: STL (trimesh), STEP (build123d)
    analysis.capacity       load capacity: the load factor of a wrench at the loss of stability
                            or at the allowable stress, whichever comes first; both factors
                            differentiable in the design
    analysis.fatigue        fatigue life: the hinges' and struts' stress cycles over the stage's
                            moves, Goodman's mean-stress correction, the materials' S-N curves,
                            the fatigue-limited workspace for a life
    analysis.derivative_cases  random designs and poses for derivative checks, the checks,
                            the benchmark's objective and its gradient
    verify.fe               the mechanism in OpenSees and CalculiX (independent checks): the
                            three modules below, gathered
    verify.fe_model         the mesh both codes share, the pose read back (Kabsch), the
                            results, the FE-driven inverse (Broyden)
    verify.opensees         the mechanism in OpenSees: static solve, script, modal analysis
    verify.calculix         the mechanism in CalculiX: deck, run, the .dat reader
    verify.solid_mesh       one limb as a 3D solid: hinge shafts, fillets, strut, clamp bosses,
                            meshed into second-order tetrahedra (gmsh)
    verify.solid            that solid in CalculiX (C3D10, NLGEOM) against the beam model: end
                            stiffness, stress concentration at the fillets, mesh and fillet studies
    bench.tolerance         manufacturing tolerances, the as-built pose error: first order, Monte
                            Carlo
    bench.measurements      measured poses of a built machine as JSON files with units
    bench.calibration       the as-built machine identified from measurements (Levenberg-Marquardt,
                            optimistix), its identifiability; which poses to measure (D-optimal)
    bench.realtime          corrected inverse kinematics for controllers (`CorrectedIK`: JSON
                            files, a numpy evaluator, C source; `fit`)
    bench.realtime_eval     the stand-alone numpy evaluator of a corrected-IK file (numpy only;
                            shipped as it is)
    bench.realtime_fit      the fit: rigid IK plus a fitted correction per cell of the
                            translation box, least squares toward the least max error
    bench.realtime_c        the generated C99 source of a fitted corrected inverse (libm only)
    plot                    the library's figures: designs, the deformed mechanism, workspaces and
                            sections, section maps, home deflection, Newton's convergence, mode
                            shapes, frequency responses

The layers, bottom up: core (the solver core), the model (top level: design data, geometry,
rigid kinematics), beams, compliant (the mechanism's compliant solves), analysis (workspaces,
maps, clearances, export), verify (the independent codes), bench (tolerances, measurements,
calibration, the controller's corrected IK), plot. A module imports only from its own layer
and those below it (tests/test_layers.py). Every module stays reachable as `mech.<name>`
(`mech.workspace`, `mech.calibration`, ...), and the subpackages as `mech.core`, ...
"""

import os
import sys

import jax


jax.config.update("jax_enable_x64", True)

from .core import batching as _batching  # noqa: E402


_batching.use_toolkit_xla_flags()   # before JAX's backend starts: see batching.XLA_FLAGS

from . import design, design_file, geometry, kinematics, reference  # noqa: E402, F401
from .analysis import capacity, clearance, export, fatigue, maps, workspace  # noqa: E402, F401
from .analysis.export import export_geometry as export_geometry  # noqa: E402
from .analysis.workspace import (  # noqa: E402
    Workspace as Workspace,
    workspace_volume as workspace_volume,
    workspace_volume_monte_carlo as workspace_volume_monte_carlo,
)
from .beams import beam, frame, frame_solve, section  # noqa: E402, F401
from .beams.beam import (  # noqa: E402
    PLAIN_COROTATIONAL as PLAIN_COROTATIONAL,
    BeamModel as BeamModel,
)
from .beams.frame_solve import (  # noqa: E402
    FrameSolution as FrameSolution,
    solve_frame as solve_frame,
)
from .bench import calibration, measurements, realtime, tolerance  # noqa: E402, F401
from .bench.calibration import (  # noqa: E402
    Calibration as Calibration,
    calibrate as calibrate,
    calibration_poses as calibration_poses,
)
from .bench.measurements import (  # noqa: E402
    Measurements as Measurements,
    load_measurements as load_measurements,
    save_measurements as save_measurements,
)
from .compliant import (  # noqa: E402, F401
    condensation,
    equilibrium,
    limb,
    linear_model,
    macro_micro,
    mass,
    modes,
    prbm,
)
from .compliant.equilibrium import (  # noqa: E402
    Equilibrium as Equilibrium,
    energy as energy,
    platform_stiffness as platform_stiffness,
    solve_forward as solve_forward,
    solve_inverse as solve_inverse,
    solve_micro as solve_micro,
    stiffness_at as stiffness_at,
)
from .compliant.linear_model import (  # noqa: E402,E501
    linear_forward as linear_forward,
    linear_inverse as linear_inverse,
)
from .compliant.macro_micro import (  # noqa: E402,E501
    MacroMicro as MacroMicro,
    solve_macro_micro as solve_macro_micro,
)
from .compliant.modes import (  # noqa: E402
    Modes as Modes,
    frequency_response as frequency_response,
    modes_at as modes_at,
    solve_modes as solve_modes,
)
from .core import (  # noqa: E402, F401
    batching,
    cache,
    implicit,
    linalg,
    newton,
    progress,
    pytree,
    rotation,
    solution,
    units,
)
from .core.cache import enable_compilation_cache as enable_compilation_cache  # noqa: E402
from .core.newton import SolverConfig as SolverConfig  # noqa: E402
from .core.solution import (  # noqa: E402
    Result as Result,
    Solution as Solution,
    describe as describe,
)
from .core.units import (  # noqa: E402
    pose_from_degrees as pose_from_degrees,
    pose_to_degrees as pose_to_degrees,
)
from .design import (  # noqa: E402
    Design as Design,
    Material as Material,
    design_margins as design_margins,
    paper_design as paper_design,
    stack_designs as stack_designs,
)
from .design_file import load_design as load_design, save_design as save_design  # noqa: E402
from .kinematics import (  # noqa: E402
    ForwardKinematics as ForwardKinematics,
    condition_number as condition_number,
    jacobian as jacobian,
    rigid_fk as rigid_fk,
    rigid_ik as rigid_ik,
    within_stroke as within_stroke,
)


# The flat module paths of before the layers (`from mechanism.equilibrium import ...`) keep
# importing: each eagerly imported module is also registered under its old name.
for _module in (batching, cache, implicit, linalg, newton, progress, pytree, rotation, solution,
                units,
                beam, frame, frame_solve, section, condensation, equilibrium, limb, linear_model,
                macro_micro, mass, modes, prbm, clearance, export, maps, workspace, calibration,
                measurements, realtime, tolerance):
    sys.modules.setdefault(f"{__name__}.{_module.__name__.rsplit('.', 1)[-1]}", _module)
del _module

_LAZY = {"fe": "verify", "fe_model": "verify", "opensees": "verify", "calculix": "verify",
         "solid": "verify", "solid_mesh": "verify", "collision": "analysis",
         "gradcheck": "core", "smooth": "core", "realtime_c": "bench", "realtime_eval": "bench",
         "realtime_fit": "bench", "derivative_cases": "analysis", "plot": None}
"""Modules imported when first named (`from mechanism import fe`, `mech.fe`): those of optional
extras (OpenSees, CalculiX, gmsh, python-fcl, matplotlib's figures) and the rarely used."""


def __getattr__(name):
    layer = _LAZY.get(name)
    if name not in _LAZY:
        raise AttributeError(f"module 'mechanism' has no attribute {name!r}")
    import importlib

    return importlib.import_module(f"{__name__}.{layer}.{name}" if layer else f"{__name__}.{name}")


if os.environ.get(cache.ENV):
    enable_compilation_cache()
