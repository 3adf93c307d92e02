"""One limb as a 3D solid in CalculiX against the beam model: its stiffness and the hinges'
stress concentration at the fillets.

The solid: `mechanism.verify.solid_mesh` (the limb's geometry, fillets, clamp bosses, materials and
its C3D10 mesh).

Loading (`LimbMotion`): the limb's two end motions in a mechanism pose relative to its straight,
stress-free home, in the limb's local frame (`limb.LimbMesh.axes`: x from the slider end to the
platform end): the slider end translates along a_i without turning, the platform end translates
and turns with the platform. CalculiX: `*STATIC` with NLGEOM, the motions imposed on the
reference nodes (translations) and on the rigid bodies' rotation nodes (rotation vectors:
CalculiX's RIGID MPCs turn by exp([w]x), Rodrigues' formula; its nonlinmpc.f). The beam model
(`beam_limb`): the same limb as a frame of the mechanism's corotational elements
(`limb.limb_mesh`, `frame_solve.solve_frame`), both end nodes held at the same motions.

What is compared (`compare_limb`, `SolidComparison`):
- stiffness, two ways: (1) the end reactions (force N, moment N*mm about the end point, local
  axes) of both models under the worst pose's motions: |F_solid - F_beam| / |F_beam| of the
  force and of the moment vector at each end, and of the axial and the transverse force apart;
  (2) the linear end stiffness about the straight home (`STIFFNESS_TERMS`: axial, shear, their
  coupling, bending, torsion; `solid_stiffness` against `beam_stiffness`);
- stress: the solid's peak von Mises stress (nodal: CalculiX's extrapolated, averaged values)
  within each shoulder's zone (`JUNCTION_ZONE`) against the beam's nominal von Mises stress of
  the hinge section (|N| / A + |M| r_f / I, torsion |T| r_f / J, `BeamLimb.nominal_stress`) at
  the peak's axial position: the stress concentration factor Kt of each shoulder; and the
  limb's, the solid's peak over the beam's peak hinge stress (`Equilibrium.hinge_stress`): the
  factor by which the beam model's stress check understates the solid's peak.

Units: mm, N, MPa, rad; float64. Needs gmsh (the Python package) and CalculiX's `ccx`
(`calculix_solid_available`); importing this module needs neither.
"""

import dataclasses
import os
import shutil
import tempfile
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..beams import beam, frame as frame_mod
from ..beams.frame_solve import solve_frame
from ..compliant import limb
from ..core.rotation import euler_to_matrix, exp_so3, left_jacobian_inverse, log_so3
from ..design import Design, drawing
from ..kinematics import as_built_home, home_inputs
from .calculix import CALCULIX_TIMEOUT_S, read_dat_blocks, run_ccx
from .solid_mesh import (
    FILLET_SIZE,
    HINGE_MATERIAL,
    STRUT_MATERIAL,
    SolidMesh,
    limb_solid_mesh,
    mesh_inp,
)


JUNCTION_ZONE = 1.0
"""The zone of a shoulder, where its peak stress is read, in hinge radii: the nodes within
rho + this many r_f of the shoulder plane along x into the hinge (the fillet and a little of the
shaft; the hinge's nominal stress changes by 2 % over r_f there, the chosen design at its worst
pose) and within rho + 2 r_f of it, at most b / 2, on the boss's or strut's side (the clamp
faces, b away, lie outside)."""

BEAM_MODEL = beam.BeamModel()
"""The beam model's element theory: the mechanism's default (Timoshenko, bowing)."""


def calculix_solid_available() -> bool:
    """True where both gmsh (the Python package) and CalculiX's `ccx` are there."""
    import importlib.util

    return importlib.util.find_spec("gmsh") is not None and shutil.which("ccx") is not None



# ---------------------------------------------------------------------------------------------
# The end motions
# ---------------------------------------------------------------------------------------------


class LimbMotion(NamedTuple):
    """The end motions of one limb from its straight, stress-free home, in its local frame.

    Attributes:
        translations: (2, 3) mm, of the slider end (x = 0) and the platform end (x = L).
        rotations: (2, 3) rotation vectors, rad (the slider end's is zero in the mechanism).
        axes: (3, 3) the limb's local frame in the base frame (columns x, y, z).
        limb: Which limb (0-based).
    """

    translations: np.ndarray
    rotations: np.ndarray
    axes: np.ndarray
    limb: int


def limb_motion(design: Design, inputs, centre, rotation, limb_index: int) -> LimbMotion:
    """Limb `limb_index`'s end motions at slider inputs (6,) mm and a platform centre (3,) mm
    and rotation (3, 3) (an `equilibrium.Equilibrium`'s inputs, centre and rotation)."""
    mesh = limb.limb_mesh(design)
    i = int(limb_index)
    axes = np.asarray(mesh.axes[i])
    s0 = np.asarray(home_inputs(design))[i]
    a = np.asarray(mesh.slider_directions[i])
    m = np.asarray(mesh.platform_points[i])
    home = np.asarray(as_built_home(design))      # zero for a drawing
    home_rotation = np.asarray(euler_to_matrix(home[3:]))
    home_centre = home[:3] + np.array([0.0, 0.0, float(mesh.home_height)])
    rotation = np.asarray(rotation, np.float64)
    slider = (float(np.asarray(inputs)[i]) - s0) * a
    platform = (np.asarray(centre, np.float64) + rotation @ m
                - (home_centre + home_rotation @ m))
    turn = np.asarray(log_so3(jnp.asarray(axes.T @ rotation @ home_rotation.T @ axes)))
    return LimbMotion(np.stack([axes.T @ slider, axes.T @ platform]),
                      np.stack([np.zeros(3), turn]), axes, i)


class WorstPose(NamedTuple):
    """The worst pose of a set: `pose` (6,) [mm, rad], its index, the `limb` (0-based) and
    hinge (0 base, 1 platform) of the highest peak hinge stress `hinge_stress` (MPa) of the
    beam model, that limb's `motion`, the equilibrium's `inputs` (6,) mm and the limb's end
    `reactions` (2, 6) [N, N*mm] in the mechanism's solve (as `BeamLimb.reactions`: the wrench
    on the limb at its slider and platform ends, moments about the end points, local axes)."""

    pose: np.ndarray
    index: int
    limb: int
    hinge: int
    hinge_stress: float
    motion: LimbMotion
    inputs: np.ndarray
    reactions: np.ndarray


def worst_pose(design: Design, poses, load) -> WorstPose:
    """The pose among `poses` (n, 6) [mm, rad] whose compliant inverse under the wrench `load`
    [N, N*mm] has the highest peak hinge stress (`Equilibrium.hinge_stress`), and the end motions
    of the limb that carries it. ValueError where no solve converged."""
    from ..compliant.equilibrium import solve_inverse

    poses = np.asarray(poses, np.float64).reshape(-1, 6)
    eq = solve_inverse(design, poses, load)
    stress = np.where(np.asarray(eq.converged)[:, None, None], np.asarray(eq.hinge_stress),
                      -np.inf)
    if not np.isfinite(stress.max()):
        raise ValueError("no compliant inverse converged on the poses given")
    k, i, h = (int(v) for v in np.unravel_index(int(np.argmax(stress)), stress.shape))
    pick = jax.tree_util.tree_map(lambda x: x[k], (eq.limbs, eq.inputs, eq.centre, eq.rotation,
                                                   eq.extensions))
    motion = limb_motion(design, *(np.asarray(x) for x in pick[1:4]), i)
    mesh = limb.limb_mesh(design, eq.model)
    nodal = np.asarray(limb.nodal_forces(limb.element_forces(mesh, *pick)[0]))[i]
    lever = np.asarray(pick[3]) @ np.asarray(mesh.platform_points[i])
    far = np.concatenate([nodal[-1, :3], nodal[-1, 3:] - np.cross(lever, nodal[-1, :3])])
    axes = motion.axes
    reactions = np.stack([np.concatenate([axes.T @ w[:3], axes.T @ w[3:]])
                          for w in (nodal[0], far)])
    return WorstPose(poses[k], k, i, h, float(stress[k, i, h]), motion, np.asarray(pick[1]),
                     reactions)


# ---------------------------------------------------------------------------------------------
# The beam model of the limb
# ---------------------------------------------------------------------------------------------


class BeamLimb(NamedTuple):
    """The beam model's limb under imposed end motions (local frame).

    Attributes:
        reactions: (2, 6) the wrench the supports apply to the limb at the slider end and at
            the platform end: force (N) and moment (N*mm) about the end point.
        junction_stress: (4,) nominal von Mises stress (MPa) of the hinge sections at the
            shoulders x = 0, l_f, L - l_f, L (`beam.natural_stress` at that element end).
        hinge_stress: (2,) peak von Mises stress of the base and platform hinge, MPa (as
            `Equilibrium.hinge_stress`).
        section_x, section_stress: (m,) the nominal von Mises stress (MPa) of the hinge
            section along both hinges, sampled at x (mm; 0 .. l_f, then L - l_f .. L): the
            elements' axial force and torque, their end moments interpolated linearly.
        converged: Newton converged.
        elements_per_hinge, elements_per_strut: The mesh.
    """

    reactions: np.ndarray
    junction_stress: np.ndarray
    hinge_stress: np.ndarray
    section_x: np.ndarray
    section_stress: np.ndarray
    converged: bool
    elements_per_hinge: int
    elements_per_strut: int

    def nominal_stress(self, x, junction: int):
        """The beam's nominal hinge stress (MPa) at x (mm) in the hinge next to shoulder
        `junction` (0 .. 3), x clipped into that hinge (the shoulder's value beyond it)."""
        half = len(self.section_x) // 2
        xs, ss = ((self.section_x[:half], self.section_stress[:half]) if junction < 2 else
                  (self.section_x[half:], self.section_stress[half:]))
        return float(np.interp(np.clip(x, xs[0], xs[-1]), xs, ss))


_SAMPLES = 41  # nominal stress samples per hinge element


def _section_stress(f, props, xi):
    """Nominal von Mises stress (MPa) at the fractions xi (k,) along an element with natural
    forces f (7,): the internal bending moment -(1 - xi) m1 + xi m2 of its end moments."""
    m = -(1.0 - xi)[:, None] * f[None, 2:4] + xi[:, None] * f[None, 5:7]
    sigma = jnp.abs(f[0]) / props.area + jnp.sqrt(jnp.sum(m * m, axis=1)) * (
        props.outer_radius / props.inertia)
    tau = jnp.abs(f[4]) * props.outer_radius / props.torsion
    return jnp.sqrt(sigma**2 + 3.0 * tau**2)


def _end_stress(f, props, end):
    """Nominal von Mises stress (MPa) at node `end` (0 or 1) of an element with natural forces f
    (7,): `beam.natural_stress` with that end's bending moment only."""
    m = f[2:4] if end == 0 else f[5:7]
    sigma = jnp.abs(f[0]) / props.area + jnp.sqrt(m @ m) * props.outer_radius / props.inertia
    tau = jnp.abs(f[4]) * props.outer_radius / props.torsion
    return jnp.sqrt(sigma**2 + 3.0 * tau**2)


def _limb_frame(design: Design, elements_per_hinge, elements_per_strut, model):
    """One limb as a `frame.Frame` along the local x axis (the mechanism's elements, default
    its mesh sizes): (frame, node fractions (n,), elements per hinge, per strut)."""
    nh = design.elements_per_hinge if elements_per_hinge is None else int(elements_per_hinge)
    ns = design.elements_per_strut if elements_per_strut is None else int(elements_per_strut)
    # the drawing's elements: one limb stands for all six (an as-built mesh is each limb's own)
    limb_mesh = limb.limb_mesh(drawing(dataclasses.replace(design, elements_per_hinge=nh,
                                                           elements_per_strut=ns)), model)
    fractions = np.asarray(limb_mesh.fractions)
    x = fractions * float(design.limb_length)
    nodes = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    n = len(nodes)
    connectivity = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
    axes = jnp.broadcast_to(jnp.eye(3), (n - 1, 3, 3))
    return (frame_mod.Frame(jnp.asarray(nodes), connectivity, axes, limb_mesh.props), fractions,
            nh, ns)


def beam_limb(design: Design, motion: LimbMotion, elements_per_hinge: int = None,
              elements_per_strut: int = None, model: beam.BeamModel = BEAM_MODEL
              ) -> BeamLimb:
    """One limb of `design` as the mechanism's beams (`limb.limb_mesh`: the same elements,
    default the design's mesh sizes), both end nodes held at `motion`, solved by Newton
    (`frame_solve.solve_frame`, from the straight chord between the moved ends)."""
    frame, fractions, nh, ns = _limb_frame(design, elements_per_hinge, elements_per_strut, model)
    props = frame.props
    nodes = np.asarray(frame.nodes)
    n = len(nodes)
    t = np.asarray(motion.translations, np.float64)
    positions = nodes + (1 - fractions)[:, None] * t[0] + fractions[:, None] * t[1]
    rotations = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    rotations[0] = np.asarray(exp_so3(jnp.asarray(motion.rotations[0])))
    rotations[-1] = np.asarray(exp_so3(jnp.asarray(motion.rotations[1])))
    fixed = np.zeros((n, 6), bool)
    fixed[[0, -1]] = True                     # solve_frame holds fixed dofs at their start
    zero = np.zeros((n, 3))
    sol = solve_frame(frame, fixed, zero, zero,
                      initial=frame_mod.FrameState(jnp.asarray(positions), jnp.asarray(rotations)))
    kin = frame_mod.element_kinematics(frame, sol.state)
    g = np.asarray(frame_mod.assemble_forces(frame, kin)).reshape(n, 6)
    _, natural = jax.vmap(beam.closed_form_forces)(kin, props)
    stress = np.asarray(jax.vmap(beam.natural_stress)(natural, props))
    hinge = jax.tree_util.tree_map(lambda x: x[0], props)   # every hinge element's
    ends = ((0, 0), (nh - 1, 1), (nh + ns, 0), (n - 2, 1))   # (element, end) at the shoulders
    junction = np.array([float(_end_stress(natural[e], hinge, k)) for e, k in ends])
    xi = np.linspace(0.0, 1.0, _SAMPLES)
    x_nodes = fractions * float(design.limb_length)
    hinge_elements = list(range(nh)) + list(range(n - 1 - nh, n - 1))
    section_x = np.concatenate([x_nodes[e] + xi * (x_nodes[e + 1] - x_nodes[e])
                                for e in hinge_elements])
    section_stress = np.concatenate([np.asarray(_section_stress(natural[e], hinge,
                                                                jnp.asarray(xi)))
                                     for e in hinge_elements])
    return BeamLimb(np.stack([g[0], g[-1]]), junction,
                    np.array([stress[:nh].max(), stress[-nh:].max()]), section_x,
                    section_stress, bool(sol.converged), nh, ns)


# ---------------------------------------------------------------------------------------------
# The solid in CalculiX
# ---------------------------------------------------------------------------------------------


# Reference and rotation nodes of the two rigid clamps (numbers above the mesh's).
def _clamp_nodes(mesh: SolidMesh):
    n = len(mesh.nodes)
    return (n + 1, n + 2), (n + 3, n + 4)


def _deck_model(design: Design, mesh: SolidMesh, name: str, what: str) -> list:
    """The model part of a deck: the mesh, the clamps' rigid bodies, the two materials."""
    (ref0, rot0), (ref1, rot1) = _clamp_nodes(mesh)
    x0, x1 = (float(x) for x in mesh.clamps)
    out = [f"** {name}: one hexaflex limb as a solid, {what} (written by mechanism.verify.solid)",
           "** units mm, N, MPa; limb along x; clamps' reference nodes at x = 0 and x = L",
           mesh_inp(mesh).rstrip("\n"),
           "*NODE, NSET=CLAMPS",
           f"{ref0}, {x0:.12g}, 0, 0", f"{rot0}, {x0:.12g}, 0, 0",
           f"{ref1}, {x1:.12g}, 0, 0", f"{rot1}, {x1:.12g}, 0, 0",
           "*NSET, NSET=REFS", f"{ref0}, {rot0}, {ref1}, {rot1}",
           f"*RIGID BODY, NSET=END0, REF NODE={ref0}, ROT NODE={rot0}",
           f"*RIGID BODY, NSET=END1, REF NODE={ref1}, ROT NODE={rot1}"]
    for mat, m, used in ((HINGE_MATERIAL, design.hinge_material, not np.all(mesh.strut)),
                         (STRUT_MATERIAL, design.strut_material, np.any(mesh.strut))):
        if not used:
            continue
        out += [f"*MATERIAL, NAME={mat}", "*ELASTIC",
                f"{float(m.youngs_modulus):.12g}, {float(m.poisson_ratio):.12g}",
                f"*SOLID SECTION, ELSET={mat}, MATERIAL={mat}"]
    return out


def _clamp_boundary(mesh: SolidMesh, translations, rotations) -> list:
    """*BOUNDARY lines holding both clamps at translations (2, 3) mm and rotation vectors
    (2, 3) rad."""
    out = ["*BOUNDARY"]
    for k, (ref, rot) in enumerate(_clamp_nodes(mesh)):
        for dof in range(3):
            out.append(f"{ref}, {dof + 1}, {dof + 1}, {float(translations[k][dof]):.12g}")
            out.append(f"{rot}, {dof + 1}, {dof + 1}, {float(rotations[k][dof]):.12g}")
    return out


def calculix_solid_deck(design: Design, mesh: SolidMesh, motion: LimbMotion,
                        name: str = "hexaflex") -> str:
    """A CalculiX input deck: the limb solid (`mesh_inp`), two materials, its end faces rigid
    bodies on reference nodes at x = 0 and x = L (the beam's clamps), `motion` imposed on them,
    one *STATIC step with NLGEOM. Prints the clamps' reactions (.dat: RF of the reference nodes,
    N; of the rotation nodes, the moments N*mm conjugate to the rotation vectors) and writes the
    nodal stresses S (.frd)."""
    out = _deck_model(design, mesh, name, "under imposed end motions")
    # One increment, cut back where it fails; up to 20 iterations before ccx judges convergence.
    out += ["*STEP, NLGEOM, INC=100", "*CONTROLS, PARAMETERS=TIME INCREMENTATION", "20, 40",
            "*STATIC", "1.0, 1.0, 1e-5, 1.0"]
    out += _clamp_boundary(mesh, motion.translations, motion.rotations)
    out += ["*NODE PRINT, NSET=REFS", "RF, U", "*EL FILE", "S", "*END STEP"]
    return "\n".join(out) + "\n"


STIFFNESS_STEP = 1e-3
"""The small motions of the linear stiffness cases (`calculix_stiffness_deck`): mm and rad."""

STIFFNESS_TERMS = ("axial", "shear", "coupling", "bending", "torsion")
"""The independent terms of a straight, axisymmetric limb's end stiffness (its platform end
moving, its slider end clamped; local axes): axial k_xx (N/mm), shear k_yy = k_zz (N/mm, end
rotations held), coupling k_rz,y = -k_ry,z (N*mm/mm: the end moment per shear motion), bending
k_ry,ry = k_rz,rz (N*mm/rad, end translations held) and torsion k_rx,rx (N*mm/rad)."""


def calculix_stiffness_deck(design: Design, mesh: SolidMesh, name: str = "hexaflex") -> str:
    """A CalculiX deck of the limb's linear end stiffness (no NLGEOM) about its straight home:
    four linear *STATIC steps, the slider-end clamp held, the platform-end clamp moved by
    `STIFFNESS_STEP` along x, along y, about z and about x (all else held); prints the clamps'
    reactions of each step (`STIFFNESS_TERMS`)."""
    out = _deck_model(design, mesh, name, "linear end stiffness")
    zero = np.zeros((2, 3))
    for dof, turn in ((0, False), (1, False), (2, True), (0, True)):
        motion = [zero.copy(), zero.copy()]
        motion[int(turn)][1, dof] = STIFFNESS_STEP
        out += ["*STEP", "*STATIC"] + _clamp_boundary(mesh, motion[0], motion[1])
        out += ["*NODE PRINT, NSET=REFS", "RF", "*END STEP"]
    return "\n".join(out) + "\n"


def _read_block(dat: str, header: str) -> dict:
    """The last block titled `header` of a CalculiX .dat file: {node: (3,) values}."""
    blocks = read_dat_blocks(dat, header)
    return blocks[-1] if blocks else {}


def _read_frd_stress(path: str, n_nodes: int) -> np.ndarray:
    """The last nodal stress block (STRESS: SXX, SYY, SZZ, SXY, SYZ, SZX) of a CalculiX .frd
    file, (n_nodes, 6) MPa; NaN where a node has none."""
    stress = np.full((n_nodes, 6), np.nan)
    with open(path) as f:
        lines = f.read().splitlines()
    starts = [k for k, line in enumerate(lines) if line.startswith(" -4  STRESS")]
    if not starts:
        return stress
    for line in lines[starts[-1] + 1:]:
        if line.startswith(" -3"):
            break
        if line.startswith(" -1"):
            node = int(line[3:13])
            if 1 <= node <= n_nodes:
                stress[node - 1] = [float(line[13 + 12 * j: 25 + 12 * j]) for j in range(6)]
    return stress


def von_mises(stress):
    """Von Mises stress (MPa) of stresses (..., 6) ordered xx, yy, zz, xy, yz, zx (MPa)."""
    s = np.asarray(stress, np.float64)
    d = (s[..., 0] - s[..., 1]) ** 2 + (s[..., 1] - s[..., 2]) ** 2 + (s[..., 2] - s[..., 0]) ** 2
    return np.sqrt(0.5 * d + 3.0 * np.sum(s[..., 3:] ** 2, axis=-1))


class SolidLimb(NamedTuple):
    """The solid limb solved in CalculiX.

    Attributes:
        reactions: (2, 6) the clamps' wrench on the limb at x = 0 and x = L: force (N), moment
            (N*mm) about the reference node (NaN where not converged).
        junction_stress: (4,) peak nodal von Mises stress (MPa) in each shoulder's zone
            (`JUNCTION_ZONE`), shoulders at x = 0, l_f, L - l_f, L.
        junction_location: (4, 3) where each peak sits, mm (local frame, undeformed).
        mid_stress: (2,) peak nodal von Mises stress (MPa) in a slice r_f / 4 thick across
            the middle of each hinge, far from the shoulders (against the beam's nominal
            stress there: the check that the solid's stresses are read right).
        mid_location: (2, 3) where those peaks sit, mm.
        peak_stress: The peak nodal von Mises stress of the whole limb bar the clamp bosses'
            outer halves, MPa.
        n_elements, n_nodes: The mesh.
        seconds: ccx's wall-clock time, s.
        converged: ccx finished without error and printed the reactions and stresses.
        result: "converged" or why not.
    """

    reactions: np.ndarray
    junction_stress: np.ndarray
    junction_location: np.ndarray
    mid_stress: np.ndarray
    mid_location: np.ndarray
    peak_stress: float
    n_elements: int
    n_nodes: int
    seconds: float
    converged: bool
    result: str


def _moment_from_conjugate(w, g):
    """The physical moment m (3,) N*mm from the generalised force g conjugate to the rotation
    vector w (3,) rad of a rigid body turning by exp([w]x): g = J_l(w)^T m, J_l the left
    Jacobian of SO(3) (`rotation.left_jacobian_inverse`)."""
    inverse = np.asarray(left_jacobian_inverse(jnp.asarray(w, jnp.float64)))
    return inverse.T @ np.asarray(g)


def solve_solid_limb(design: Design, mesh: SolidMesh, motion: LimbMotion,
                     workdir=None) -> SolidLimb:
    """Runs `calculix_solid_deck` in `workdir` (default a temporary folder, removed after) and
    reads the reactions and stresses back; a failed run is flagged (`converged` False, NaN
    reactions and stresses), never silent."""
    n_nodes, n_elements = len(mesh.nodes), len(mesh.elements)
    folder = tempfile.mkdtemp(prefix="hexaflex_solid_") if workdir is None else str(workdir)
    n_junctions = len(mesh.junctions)
    try:
        ok, dat, seconds = run_ccx(calculix_solid_deck(design, mesh, motion), folder)
        frd = os.path.join(folder, "hexaflex.frd")
        failed = None
        if not ok:
            failed = (f"ccx failed or timed out (limit {CALCULIX_TIMEOUT_S} s)")
        rf = _read_block(dat, " forces (fx,fy,fz)")
        (ref0, rot0), (ref1, rot1) = _clamp_nodes(mesh)
        if failed is None and not all(k in rf for k in (ref0, rot0, ref1, rot1)):
            failed = "ccx printed no reactions"
        stress = _read_frd_stress(frd, n_nodes) if os.path.exists(frd) else None
        if failed is None and (stress is None or np.isnan(stress).any()):
            failed = "ccx wrote no stresses for every node"
    finally:
        if workdir is None:
            shutil.rmtree(folder, ignore_errors=True)
    if failed is not None:
        n_mid = n_junctions // 2
        return SolidLimb(np.full((2, 6), np.nan), np.full(n_junctions, np.nan),
                         np.full((n_junctions, 3), np.nan), np.full(n_mid, np.nan),
                         np.full((n_mid, 3), np.nan), float("nan"),
                         n_elements, n_nodes, seconds, False, failed)
    reactions = np.stack([
        np.concatenate([rf[ref], _moment_from_conjugate(np.asarray(w, float), rf[rot])])
        for (ref, rot), w in zip(((ref0, rot0), (ref1, rot1)), motion.rotations, strict=True)])
    vm = von_mises(stress)
    x = mesh.nodes[:, 0]
    rf_, rho = float(design.hinge_radius), mesh.fillet_radius
    outside = min(2 * rf_ + rho, 0.5 * mesh.boss_length)   # onto the boss's or strut's side
    inside = rho + JUNCTION_ZONE * rf_         # reach into the hinge
    peaks, where = np.zeros(n_junctions), np.zeros((n_junctions, 3))
    for j, xj in enumerate(mesh.junctions):
        into_hinge = 1.0 if j in (0, 2) else -1.0    # the hinge lies at +x of x = 0, L - l_f
        u = (x - xj) * into_hinge
        zone = (u >= -outside) & (u <= inside)
        k = np.flatnonzero(zone)[np.argmax(vm[zone])]
        peaks[j], where[j] = vm[k], mesh.nodes[k]
    mids = 0.5 * (mesh.junctions[0::2] + mesh.junctions[1::2])      # the hinges' middles
    mid, mid_where = np.zeros(len(mids)), np.zeros((len(mids), 3))
    for j, xm in enumerate(mids):
        zone = np.flatnonzero(np.abs(x - xm) <= 0.125 * rf_)
        k = zone[np.argmax(vm[zone])]
        mid[j], mid_where[j] = vm[k], mesh.nodes[k]
    half = 0.5 * mesh.boss_length
    body = (x >= mesh.clamps[0] - half) & (x <= mesh.clamps[1] + half)
    return SolidLimb(reactions, peaks, where, mid, mid_where, float(vm[body].max()),
                     n_elements, n_nodes, seconds, True, "converged")


class LimbStiffness(NamedTuple):
    """A limb's linear end stiffness about its straight home (`STIFFNESS_TERMS`).

    Attributes:
        terms: (5,) axial N/mm, shear N/mm, coupling N*mm/mm, bending and torsion N*mm/rad
            (NaN where not converged).
        seconds: Wall-clock time of the solve, s.
        converged: The solve finished and gave every term.
        result: "converged" or why not.
    """

    terms: np.ndarray
    seconds: float
    converged: bool
    result: str


def solid_stiffness(design: Design, mesh: SolidMesh, workdir=None) -> LimbStiffness:
    """The solid limb's linear end stiffness in CalculiX (`calculix_stiffness_deck`)."""
    t0 = time.perf_counter()
    ok, dat, _ = run_ccx(calculix_stiffness_deck(design, mesh), workdir)
    blocks = read_dat_blocks(dat, " forces (fx,fy,fz)")
    _, (ref1, rot1) = _clamp_nodes(mesh)
    seconds = time.perf_counter() - t0
    if not ok or len(blocks) != 4 or not all(ref1 in b and rot1 in b for b in blocks):
        return LimbStiffness(np.full(5, np.nan), seconds, False,
                             "ccx failed, timed out or printed no reactions")
    h = STIFFNESS_STEP
    terms = np.array([blocks[0][ref1][0], blocks[1][ref1][1], blocks[1][rot1][2],
                      blocks[2][rot1][2], blocks[3][rot1][0]]) / h
    return LimbStiffness(terms, seconds, True, "converged")


def beam_stiffness(design: Design, elements_per_hinge: int = None,
                   elements_per_strut: int = None, model: beam.BeamModel = BEAM_MODEL
                   ) -> LimbStiffness:
    """The beam model's linear end stiffness of a limb (`STIFFNESS_TERMS`): its tangent at the
    straight home (`frame.assemble_tangent`) condensed onto the platform end, the slider end
    clamped."""
    t0 = time.perf_counter()
    frame = _limb_frame(design, elements_per_hinge, elements_per_strut, model)[0]
    k = np.asarray(frame_mod.assemble_tangent(frame, frame_mod.rest_state(frame)))
    n = k.shape[0]
    inner, end = np.arange(6, n - 6), np.arange(n - 6, n)
    k_end = k[np.ix_(end, end)] - k[np.ix_(end, inner)] @ np.linalg.solve(
        k[np.ix_(inner, inner)], k[np.ix_(inner, end)])
    terms = np.array([k_end[0, 0], k_end[1, 1], k_end[5, 1], k_end[5, 5], k_end[3, 3]])
    return LimbStiffness(terms, time.perf_counter() - t0, True, "converged")


# ---------------------------------------------------------------------------------------------
# The comparison and the studies
# ---------------------------------------------------------------------------------------------


class SolidComparison(NamedTuple):
    """The solid limb against the beam model under the same end motions (see the module
    docstring for the definitions).

    Attributes:
        fillet_radius, size_hinge, size_fillet, size_strut: rho and the element sizes, mm.
        hinge_length: The solid's l_f between shoulders, mm (the design's, or a drawing's:
            `lengthened`).
        n_elements, n_nodes: The solid's mesh.
        solid_reactions, beam_reactions: (2, 6) [N, N*mm] at the slider and platform ends.
        force_difference, moment_difference: (2,) |solid - beam| / |beam| of the force and of
            the moment vector at each end.
        axial_difference: (2,) (F_solid,x - F_beam,x) / |F_beam,x|, signed, at each end.
        transverse_difference, moment_ratio: (2,) |F_solid,yz| / |F_beam,yz| - 1 and
            |M_solid| / |M_beam| - 1, signed (+: the solid is the stiffer), at each end.
        solid_stiffness, beam_stiffness: (5,) the linear end stiffness terms
            (`STIFFNESS_TERMS`) of both models, None where not asked for.
        stiffness_terms_difference: (5,) (solid - beam) / beam of those terms, or None.
        stiffness_difference: The largest of `force_difference`, `moment_difference` and
            |`stiffness_terms_difference`|: the stiffness goal's measure.
        solid_stress: (4,) the solid's peak von Mises stress at each shoulder, MPa.
        peak_x: (4,) where along the limb each peak lies (x, mm; in the fillets).
        beam_stress: (4,) the beam's nominal von Mises stress of the hinge section (radius
            r_f) at `peak_x`, MPa (`BeamLimb.nominal_stress`; the moment falls along the hinge).
        kt: (4,) stress concentration factors solid_stress / beam_stress.
        limb_kt: The solid's peak over the beam's peak hinge stress (what multiplies the
            allowable check).
        mid_ratio: (2,) the solid's peak stress across the middle of each hinge over the beam's
            nominal stress there (1 where the stresses are read right).
        solid_peak_stress: The solid's peak von Mises stress, MPa (`SolidLimb.peak_stress`).
        beam_hinge_stress: The beam's peak hinge stress, MPa (max of `BeamLimb.hinge_stress`).
        mesh_seconds, ccx_seconds: Wall-clock times, s (ccx: both runs where the stiffness
            was asked for).
        converged: Every solve converged.
        result: "converged" or why not.
    """

    fillet_radius: float
    size_hinge: float
    size_fillet: float
    size_strut: float
    hinge_length: float
    n_elements: int
    n_nodes: int
    solid_reactions: np.ndarray
    beam_reactions: np.ndarray
    force_difference: np.ndarray
    moment_difference: np.ndarray
    axial_difference: np.ndarray
    transverse_difference: np.ndarray
    moment_ratio: np.ndarray
    solid_stiffness: np.ndarray | None
    beam_stiffness: np.ndarray | None
    stiffness_terms_difference: np.ndarray | None
    stiffness_difference: float
    solid_stress: np.ndarray
    peak_x: np.ndarray
    beam_stress: np.ndarray
    kt: np.ndarray
    limb_kt: float
    mid_ratio: np.ndarray
    solid_peak_stress: float
    beam_hinge_stress: float
    mesh_seconds: float
    ccx_seconds: float
    converged: bool
    result: str

    def summary(self) -> dict:
        """A JSON-ready dict of the fields (arrays as lists)."""
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                for k, v in self._asdict().items()}

    def shoulder_kt(self) -> dict:
        """The Kt of the equivalent shoulder pairs (clamp side: shoulders 0 and 3, strut side: 1
        and 2; the same section forces by the limb's symmetry at the worst pose): each pair's
        mean, half the larger pair's spread, and `kt_matched`, the clamp side's with the solid's
        end moments scaled to the beam's (what the same fillet gives on a hinge lengthened to
        the beam's bending stiffness, to first order)."""
        clamp = float(np.mean(self.kt[[0, 3]]))
        return {"kt_clamp_side": clamp, "kt_strut_side": float(np.mean(self.kt[[1, 2]])),
                "kt_pair_spread": float(max(abs(self.kt[0] - self.kt[3]),
                                            abs(self.kt[1] - self.kt[2])) / 2),
                "kt_matched": clamp / (1.0 + float(np.mean(self.moment_ratio)))}

    def axial_excess(self, design: Design) -> dict:
        """The solid's axial compliance beyond the beam model's (the first linear stiffness
        term): in all (mm/N), per shoulder (four), and as the extra length of each of the
        design's two hinges that would give it (mm); None and NaN without the stiffness."""
        if self.solid_stiffness is None:
            return {"mm_per_N": None, "per_shoulder_mm_per_N": float("nan"),
                    "hinge_length_mm": float("nan")}
        extra = float(1.0 / self.solid_stiffness[0] - 1.0 / self.beam_stiffness[0])
        area = np.pi * float(design.hinge_radius) ** 2
        return {"mm_per_N": extra, "per_shoulder_mm_per_N": extra / 4,
                "hinge_length_mm": extra / 2 * float(design.hinge_material.youngs_modulus) * area}


def _relative(a, b):
    """|a - b| / |b| over the last axis."""
    return np.linalg.norm(a - b, axis=-1) / np.linalg.norm(b, axis=-1)


def compare(solid: SolidLimb, beam_result: BeamLimb, mesh: SolidMesh,
            stiffness: tuple = None) -> SolidComparison:
    """`SolidComparison` of a solved solid and beam limb, and where given of their linear
    stiffnesses `stiffness` = (solid's, beam's) `LimbStiffness`."""
    s, b = solid.reactions, beam_result.reactions
    force, moment = _relative(s[:, :3], b[:, :3]), _relative(s[:, 3:], b[:, 3:])
    axial = (s[:, 0] - b[:, 0]) / np.abs(b[:, 0])
    transverse = (np.linalg.norm(s[:, 1:3], axis=1) / np.linalg.norm(b[:, 1:3], axis=1) - 1)
    moment_ratio = np.linalg.norm(s[:, 3:], axis=1) / np.linalg.norm(b[:, 3:], axis=1) - 1
    differences = [force, moment]
    converged = solid.converged and beam_result.converged
    result = solid.result if not solid.converged else (
        "converged" if beam_result.converged else "the beam model did not converge")
    terms = (None, None, None)
    seconds = solid.seconds
    if stiffness is not None:
        k_solid, k_beam = stiffness
        terms = (k_solid.terms, k_beam.terms, (k_solid.terms - k_beam.terms) / k_beam.terms)
        differences.append(np.abs(terms[2]))
        seconds += k_solid.seconds
        if converged and not k_solid.converged:
            converged, result = False, f"linear stiffness: {k_solid.result}"
    peak = float(np.max(beam_result.hinge_stress))
    peak_x = solid.junction_location[:, 0]
    nominal = np.array([beam_result.nominal_stress(x, j) if np.isfinite(x) else np.nan
                        for j, x in enumerate(peak_x)])
    mid_nominal = np.array([beam_result.nominal_stress(w[0], 2 * j) if np.isfinite(w[0])
                            else np.nan for j, w in enumerate(solid.mid_location)])
    return SolidComparison(
        mesh.fillet_radius, mesh.size_hinge, mesh.size_fillet, mesh.size_strut,
        float(mesh.junctions[1] - mesh.junctions[0]) if len(mesh.junctions) else float("nan"),
        solid.n_elements, solid.n_nodes, s, b, force, moment, axial, transverse, moment_ratio,
        *terms,
        float(np.max(np.concatenate(differences))), solid.junction_stress, peak_x, nominal,
        solid.junction_stress / nominal,
        solid.peak_stress / peak, solid.mid_stress / mid_nominal, solid.peak_stress, peak,
        mesh.seconds, seconds, converged, result)


def compare_limb(design: Design, motion: LimbMotion, fillet_radius: float, size_hinge: float,
                 size_strut: float, size_fillet: float = None, beam_result: BeamLimb = None,
                 stiffness: bool = False, workdir=None,
                 solid_design: Design = None) -> SolidComparison:
    """Meshes the limb (`limb_solid_mesh`), solves it in CalculiX under `motion`
    (`solve_solid_limb`) and compares it with the beam model (`beam_result`, default
    `beam_limb` on the design's mesh); with `stiffness`, also the linear end stiffnesses
    (`solid_stiffness`, `beam_stiffness`: a second ccx run). Sizes and radius in mm. The
    solid is `solid_design`'s limb where given (a drawing's other dimensions, `lengthened`; the
    same limb length L), the beam model always `design`'s."""
    beam_result = beam_limb(design, motion) if beam_result is None else beam_result
    built = design if solid_design is None else solid_design
    if abs(float(built.limb_length) - float(design.limb_length)) > 1e-9 * float(
            design.limb_length):
        raise ValueError("solid_design must have the design's limb length 2 l_f + l_s")
    mesh = limb_solid_mesh(built, fillet_radius, size_hinge, size_strut,
                           size_fillet=size_fillet)
    solved = solve_solid_limb(built, mesh, motion, workdir)
    pair = None
    if stiffness:
        pair = (solid_stiffness(built, mesh), beam_stiffness(design))
    return compare(solved, beam_result, mesh, pair)


def lengthened(design: Design, delta: float) -> Design:
    """`design` with each hinge `delta` (mm) longer between its shoulders and the strut 2 delta
    shorter (the same limb length L): a drawing that gives back the bending compliance a
    fillet takes from a hinge (the fillets make the hinge act shorter)."""
    return dataclasses.replace(design, hinge_length=float(design.hinge_length) + float(delta),
                               strut_length=float(design.strut_length) - 2.0 * float(delta))


def compensating_lengthening(design: Design, moment_ratio: float) -> float:
    """How much longer (mm) each hinge must be drawn (`lengthened`) to give back the bending
    compliance its fillets take, to first order, from the solid's end moments `moment_ratio`
    (|M_solid| / |M_beam| - 1 under the same end motions; `SolidComparison.moment_ratio`): the
    limb is driven by its end motions, its hinges' end moments go as 1 / l_f for a given end
    rotation and the rotation as 1 / (l_s + l_f) for a given end offset."""
    lf, ls = float(design.hinge_length), float(design.strut_length)
    m = float(moment_ratio)
    return m / (1.0 + m) / (1.0 / lf - 1.0 / (ls + lf))


def mesh_study(design: Design, motion: LimbMotion, fillet_radius: float, sizes,
               beam_result: BeamLimb = None, stiffness: bool = False) -> list:
    """`compare_limb` at each (size_hinge, size_fillet, size_strut) of `sizes` (mm; size_fillet
    None: the default), one fillet radius (mm): the mesh-convergence study."""
    beam_result = beam_limb(design, motion) if beam_result is None else beam_result
    return [compare_limb(design, motion, fillet_radius, h, s, f, beam_result, stiffness)
            for h, f, s in sizes]


def fillet_sweep(design: Design, motion: LimbMotion, fillets, size_hinge: float,
                 size_strut: float, fillet_size_ratio: float = FILLET_SIZE,
                 beam_result: BeamLimb = None, stiffness: bool = False) -> list:
    """`compare_limb` for each fillet radius of `fillets` (mm), with `size_hinge` and
    `size_strut` (mm) and fillet elements of `fillet_size_ratio` fillet radii (at most
    `size_hinge`)."""
    beam_result = beam_limb(design, motion) if beam_result is None else beam_result
    return [compare_limb(design, motion, rho, size_hinge, size_strut,
                         min(size_hinge, fillet_size_ratio * rho) if rho > 0 else None,
                         beam_result, stiffness) for rho in fillets]


def smallest_fillet(results, kt_limit: float):
    """The smallest fillet radius (mm) of a converged `fillet_sweep` whose limb Kt is at most
    `kt_limit`, or None where none is."""
    ok = [r.fillet_radius for r in results if r.converged and r.limb_kt <= kt_limit]
    return min(ok) if ok else None
