"""Natural frequencies and mode shapes of the mechanism about an equilibrium; the platform's
dynamic compliance.

The modes are those of the tangent stiffness at a solved equilibrium (`equilibrium`: the bent
hinges and the stress stiffening of the load are in) with the mass at that configuration
(`mass`): K phi = omega^2 M phi over the limbs' interior nodes and the rigid platform (and the
sliders where they are springs), K the exact tangent (`limb.exact_tangents`), M the limbs'
consistent masses, the platform disc's and the payload's. Units: frequencies in Hz, K in N/mm
(N, N*mm/rad blocks), M in t (= N s^2 / mm).

Choices (the defaults):
- Sliders are clamped at their inputs (locked actuators). With `actuator_stiffness` (N/mm) each
  slider is a spring along its rail carrying its slider mass (`slider_kg`) and the limb's end.
- Dead forces add no stiffness. A moment about fixed axes adds [M]x / 2, which is skew: the
  modes use the symmetric part of the tangent, which is the limbs' alone.
- Frequencies are sqrt(lambda) / (2 pi); a lambda <= 0 (an unstable equilibrium) gives
  -sqrt(-lambda) / (2 pi), negative, and the result code UNSTABLE.
- Derivatives (`eigenmodes`): d lambda_i = phi_i^T (dK - lambda_i dM) phi_i for M-normalised
  phi_i, exact for a simple eigenvalue. Where two eigenvalues are equal (the paper's designs are
  three-fold symmetric: their lateral pair at home), one eigenvalue alone is not differentiable
  and this rule gives basis-dependent derivatives for each; their sum (and any symmetric
  function of the cluster: the mean, `smooth_min` with its equal weights) is exact. Use
  `smooth_min` (or the pair's mean) of the frequencies as an objective, never `frequencies[0]`
  alone. Mode shapes carry no derivatives.
"""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..beams.beam import BeamModel
from ..core import batching, linalg, pytree, smooth
from ..core.newton import SolverConfig
from ..core.solution import Result, Solution, combine, flag
from ..core.units import KG
from ..design import N_LIMBS, Design
from . import limb as limb_mod, mass as mass_mod
from .equilibrium import Equilibrium, solve_forward


@pytree.dataclass
class Modes(Solution):
    """The lowest natural modes about an equilibrium (batched like it).

    The statistics of `solution.Solution` are the equilibrium's, with NONFINITE where a
    frequency is not finite and UNSTABLE where the tangent is not positive definite.

    Attributes:
        frequencies_hz: (..., n_modes) ascending, Hz (negative: unstable, see the module).
        platform_shapes: (..., n_modes, 6) the platform's motion in each mode [mm, rad], the mode
            scaled so that its largest nodal translation is 1 mm (and positive).
        nodal_shapes: (..., n_modes, 6, n_e + 1, 6) every limb node's motion, slider end (zero
            where clamped) to platform end, [mm, rad], the same scaling.
        modal_mass: (..., n_modes) phi^T M phi of the scaled shapes, t.
        platform_participation: (..., n_modes) the platform's (and payload's) share of each
            mode's kinetic energy, 0..1: near 1 a platform mode, near 0 a limb (strut) mode.
        compliance: (..., 6, 6) the platform's static compliance K^-1 at the equilibrium
            (sliders as in the modes): mm/N, rad/N, mm/(N*mm), rad/(N*mm) blocks; no
            derivatives.
        equilibrium: The `Equilibrium` the modes are about.
    """

    frequencies_hz: jax.Array
    platform_shapes: jax.Array
    nodal_shapes: jax.Array
    modal_mass: jax.Array
    platform_participation: jax.Array
    compliance: jax.Array
    equilibrium: Equilibrium


def eigenmodes(k, m, n_modes: int):
    """The lowest `n_modes` eigenpairs of K phi = lambda M phi (K symmetric, M symmetric
    positive definite, (N, N)): lambda (n_modes,) ascending and phi (N, n_modes) with
    phi^T M phi = I, and every eigenpair (lambda (N,), phi (N, N)) without derivatives.
    Differentiable: d lambda_i = phi_i^T (dK - lambda_i dM) phi_i (exact for a simple eigenvalue;
    see the module docstring for repeated ones); phi carries no derivatives. Its LAPACK calls
    form one chain (Cholesky, triangular solves, eigh, triangular solve): see `_MODES`."""
    k = 0.5 * (k + k.T)
    m = 0.5 * (m + m.T)
    k0, m0 = jax.lax.stop_gradient(k), jax.lax.stop_gradient(m)
    lower = jnp.linalg.cholesky(m0)
    half = jax.scipy.linalg.solve_triangular(lower, k0, lower=True)
    a = jax.scipy.linalg.solve_triangular(lower, half.T, lower=True)   # L^-1 K L^-T
    w_all, y = jnp.linalg.eigh(0.5 * (a + a.T))
    phi_all = jax.scipy.linalg.solve_triangular(lower.T, y, lower=False)
    w, phi = w_all[:n_modes], phi_all[:, :n_modes]
    dk, dm = k - k0, m - m0
    lam = w + jnp.einsum("ni,nm,mi->i", phi, dk, phi) - w * jnp.einsum("ni,nm,mi->i", phi, dm, phi)
    return lam, phi, (w_all, phi_all)


def hertz(lam):
    """Frequencies (Hz) of eigenvalues lambda = omega^2 (1/s^2): sign(lambda) sqrt(|lambda|) /
    (2 pi)."""
    root = jnp.sqrt(jnp.abs(lam) + 1e-300)
    return jnp.sign(lam) * root / (2 * jnp.pi)


def smooth_min(frequencies, temperature=1.0):
    """-T log(sum(exp(-f / T))) over the last axis: a smooth lower bound of the minimum, below
    it by at most T ln(n) (T in the frequencies' unit, Hz); a symmetric function, so its
    derivative is exact at repeated frequencies (`eigenmodes`). `core.smooth.smooth_min`."""
    return smooth.smooth_min(frequencies, temperature, axis=-1)


def _numbering(n_e: int):
    """Node numbers of the full system: platform 0, limb l's interior node j (1 .. n_e - 1)
    1 + l (n_e - 1) + j - 1, its slider end 1 + 6 (n_e - 1) + l. Returns (element dofs
    (6, n_e, 12), node numbers (6, n_e + 1), node count)."""
    inner = n_e - 1
    nodes = np.zeros((N_LIMBS, n_e + 1), int)
    for l in range(N_LIMBS):
        nodes[l, 0] = 1 + N_LIMBS * inner + l
        nodes[l, 1:n_e] = 1 + l * inner + np.arange(inner)
        nodes[l, n_e] = 0
    pair = np.stack([nodes[:, :-1], nodes[:, 1:]], axis=-1)              # (6, n_e, 2)
    dofs = (6 * pair[..., None] + np.arange(6)).reshape(N_LIMBS, n_e, 12)
    return dofs, nodes, 1 + N_LIMBS * inner + N_LIMBS


def _reduction(n_e: int, directions, springs: bool):
    """P (full dofs, kept dofs): the platform's and the interior nodes' dofs kept, the sliders'
    dropped (clamped) or (springs) one each along its rail, the last six columns."""
    _, _, n_nodes = _numbering(n_e)
    inner = 6 * (1 + N_LIMBS * (n_e - 1))
    n_red = inner + (N_LIMBS if springs else 0)
    p = jnp.zeros((6 * n_nodes, n_red)).at[np.arange(inner), np.arange(inner)].set(1.0)
    if springs:
        rows = inner + 6 * np.arange(N_LIMBS)[:, None] + np.arange(3)[None, :]
        cols = np.broadcast_to(inner + np.arange(N_LIMBS)[:, None], (N_LIMBS, 3))
        p = p.at[rows, cols].set(directions)
    return p


def _assemble(blocks, dofs, size):
    return jnp.zeros((size, size)).at[dofs[..., :, None], dofs[..., None, :]].add(blocks)


def mechanism_matrices(design: Design, eq: Equilibrium, payload_kg=0.0):
    """The full system's tangent and mass (6 N, 6 N) at one solved equilibrium, every node free
    (platform, interior nodes, slider ends; `_numbering`), and the platform's rigid-body mass
    (6, 6): K in N/mm (N, N*mm/rad blocks), M in t (t*mm, t*mm^2). For the modal solve and
    tests (a rigid translation of every node gives the total moving mass)."""
    n_e = design.elements_per_hinge * 2 + design.elements_per_strut
    dofs, _, n_nodes = _numbering(n_e)
    mesh = limb_mod.limb_mesh(design, eq.model)
    state = (eq.limbs, eq.inputs, eq.centre, eq.rotation, eq.extensions)
    _, h = limb_mod.exact_tangents(mesh, *state)
    kin = limb_mod.element_kinematics(mesh, *state)
    m_limbs = mass_mod.limb_masses(mass_mod.limb_element_masses(design, eq.model), kin)
    platform = mass_mod.platform_mass(design, eq.rotation, payload_kg)
    size = 6 * n_nodes
    k = _assemble(h, dofs, size)
    m = _assemble(m_limbs, dofs, size).at[:6, :6].add(platform)
    return k, m, platform


def _modes_one(design, eq, payload_kg, actuator_stiffness, slider_kg, n_modes, springs):
    n_e = design.elements_per_hinge * 2 + design.elements_per_strut
    _, nodes, n_nodes = _numbering(n_e)
    k_full, m_full, platform = mechanism_matrices(design, eq, payload_kg)
    mesh = limb_mod.limb_mesh(design, eq.model)
    p = _reduction(n_e, mesh.slider_directions, springs)
    k, m = p.T @ k_full @ p, p.T @ m_full @ p
    if springs:
        sliders = np.arange(N_LIMBS) + k.shape[0] - N_LIMBS
        k = k.at[sliders, sliders].add(actuator_stiffness)
        m = m.at[sliders, sliders].add(slider_kg * KG)
    lam, phi, (w_all, phi_all) = eigenmodes(k, m, n_modes)
    freq = hertz(lam)

    # Shapes: every node's motion; the platform ends move with the platform's lever.
    full = jax.lax.stop_gradient(p @ phi).reshape(n_nodes, 6, n_modes)
    shapes = jnp.moveaxis(full[nodes], -1, 0)                               # (n, 6, n_e+1, 6)
    lever = limb_mod.platform_end(mesh, eq.centre, eq.rotation) - eq.centre[None]  # (6, 3)
    end = shapes[:, :, -1]
    shapes = shapes.at[:, :, -1, :3].add(jnp.cross(end[..., 3:], lever[None]))
    moves = jnp.linalg.norm(shapes[..., :3], axis=-1).reshape(n_modes, -1)
    biggest = jnp.argmax(moves, axis=1)
    flat = shapes[..., :3].reshape(n_modes, -1, 3)
    pick = flat[jnp.arange(n_modes), biggest]
    sign = jnp.sign(pick[jnp.arange(n_modes), jnp.argmax(jnp.abs(pick), axis=1)])
    scale = sign / jnp.max(moves, axis=1)
    platform_phi = jax.lax.stop_gradient(phi[:6].T)                         # (n, 6)
    participation = jnp.einsum("ni,ij,nj->n", platform_phi, jax.lax.stop_gradient(platform),
                               platform_phi)
    # K^-1 = Phi W^-1 Phi^T over every mode: from the eigendecomposition, not an LU solve of its
    # own (an independent LAPACK call beside the eigh is what hung, `_MODES`); no derivatives
    compliance = (phi_all[:6] / w_all[None, :]) @ phi_all[:6].T

    finite = jnp.all(jnp.isfinite(freq))
    converged = eq.converged & finite
    result = combine(eq.result, flag(eq.converged & ~finite, Result.NONFINITE),
                     flag(converged & (lam[0] <= 0.0), Result.UNSTABLE))
    return Modes(converged, result, eq.iterations, eq.residual, freq,
                 scale[:, None] * platform_phi, scale[:, None, None, None] * shapes,
                 scale**2, participation, compliance, eq)


# One pose per chunk: under a vmap, jaxlib's (0.10.2) CPU LAPACK kernels split the batch over the
# intra-op thread pool and block their worker until it is done, so two independent batched calls
# in flight together (the eigendecomposition and an LU solve of the compliance, as it was) can
# hold both workers of a 2-core pool and wait for each other for ever (measured: the batched
# modal solve hung at 64 poses, every worker in ParallelBatchMap; a lax.map of single poses ran
# 40 times clean; a finite-difference check vmapping over designs hung too). So the modal
# solve's LAPACK calls form one chain (`eigenmodes`, the compliance from the eigenpairs), and
# the bucket program runs single poses; a user's own vmap batches them, one call at a time.
_MODES = batching.batched(_modes_one, "modes.at", chunk=1)


def _flat(eq: Equilibrium):
    lead = jnp.shape(eq.converged)
    n = int(np.prod(lead, dtype=int))
    return jax.tree_util.tree_map(lambda a: jnp.reshape(a, (n,) + jnp.shape(a)[len(lead):]),
                                  eq), lead, n


def _scalar_batch(name, value, lead, positive=False):
    xnp = jnp if batching.is_traced(value) else np
    value = xnp.asarray(value, dtype=xnp.float64)
    if not batching.is_traced(value):
        if not np.all(np.isfinite(value)) or np.any(value < 0) or (positive and np.any(value <= 0)):
            raise ValueError(f"{name} must be finite and {'positive' if positive else '>= 0'}, "
                             f"got {value}")
    return xnp.broadcast_to(value, tuple(lead)).reshape(-1)


def modes_at(design: Design, eq: Equilibrium, payload_kg=0.0, n_modes: int = 12,
             actuator_stiffness=None, slider_kg=0.0) -> Modes:
    """The lowest natural modes about an equilibrium already solved (`solve_forward`,
    `solve_inverse`, `solve_micro` with the same design), batched like `eq`.

    Args:
        design: The mechanism; its materials must have densities (`Material.density`).
        eq: The equilibrium (one or a batch); its element theory (`eq.model`) sets the masses'
            (shear, rotary inertia).
        payload_kg: A point mass at the platform centre, kg (scalar or broadcast to `eq`); its
            weight is not added to the load: solve the equilibrium under it.
        n_modes: How many of the lowest modes (static).
        actuator_stiffness: None (the default): sliders clamped at their inputs. A stiffness
            along each rail, N/mm (> 0, scalar or broadcast): each slider a spring carrying
            `slider_kg`.
        slider_kg: Each slider's own moving mass, kg (with `actuator_stiffness` only).

    Returns:
        `Modes` (check `.converged` and `.result`); differentiable in the design, the
        equilibrium's inputs and load (through its implicit derivatives), the payload and the
        actuator stiffness, as the module docstring says.
    """
    mass_mod.check_densities(design)
    n_e = design.elements_per_hinge * 2 + design.elements_per_strut
    dofs = 6 * (1 + N_LIMBS * (n_e - 1)) + (N_LIMBS if actuator_stiffness is not None else 0)
    if not (isinstance(n_modes, int) and 1 <= n_modes <= dofs):
        raise ValueError(f"n_modes must be an int in 1 .. {dofs} (the system's dofs), got "
                         f"{n_modes!r}")
    if actuator_stiffness is None and not (np.ndim(slider_kg) == 0 and not batching.is_traced(
            slider_kg) and float(slider_kg) == 0.0):
        raise ValueError("slider_kg needs actuator_stiffness: clamped sliders do not move")
    flat, lead, _ = _flat(eq)
    payload = _scalar_batch("payload_kg", payload_kg, lead)
    springs = actuator_stiffness is not None
    stiffness = _scalar_batch("actuator_stiffness", 1.0 if not springs else actuator_stiffness,
                              lead, positive=True)
    slider = _scalar_batch("slider_kg", slider_kg, lead)
    return _MODES(design, (flat, payload, stiffness, slider), (n_modes, springs), lead)


REDUCED_BOUND = 0.005
"""The largest relative error of the reduced (platform-condensed) first frequency against the
full modal solve at which a loop may use it (`reduced_frequencies`): 0.5 %. Measured by
`experiments.design_cost` with the paper's 2.752 kg payload on (a), (b) and the committed designs
at 576 poses each: at most 0.012 % (without a payload 1.3-11 %: there the reduction does not
serve); checked by tests/test_certification.py."""


class ReducedModes(NamedTuple):
    """The platform-condensed (Guyan) modes at a batch of equilibria (`reduced_frequencies`).

    Attributes:
        frequencies_hz: (n, n_modes) ascending, Hz (negative where unstable), differentiable.
        converged: (n,) the equilibrium converged, the Jacobi sweeps reached round-off and every
            frequency is finite.
        result: (n,) `solution.Result` bits (the equilibrium's, NONFINITE, UNSTABLE).
        residual: (n,) the Jacobi solves' relative off-diagonal residual.
        limb_share: (n,) the limbs' share of the first mode's kinetic energy (0..1).
        scaled_stiffness: (n, 2) the two smallest eigenvalues of the condensed platform
            stiffness (`equilibrium.stiffness_at`'s, symmetric part, sliders held) with its
            rotations scaled by the platform radius r, N/mm, differentiable (exact for the
            pair's symmetric functions where they are equal).
    """

    frequencies_hz: jax.Array
    converged: jax.Array
    result: jax.Array
    residual: jax.Array
    limb_share: jax.Array
    scaled_stiffness: jax.Array


def _element_shapes(nodes):
    """Nodal motions (6, n_e + 1, 6, k) -> the elements' increment vectors (6, n_e, 12, k)."""
    return jnp.concatenate([nodes[:, :-1], nodes[:, 1:]], axis=2)


def _reduced_one(design, eq, payload_kg, n_modes):
    """The reduced modes at one equilibrium. Values from the closed-form tangent (the Newton
    solves', `beam.closed_form_tangent`) condensed onto the platform (static modes T of the
    interior nodes) and the masses carried by T; derivatives of
    each eigenvalue with its platform shape phi and full shape U = T phi held (no derivative of
    the tangent is formed): d(phi^T K_G phi) = U^T dK U (T minimises the energy for a given
    platform motion), d(phi^T M_G phi) = U^T dM U - 2 Z^T dK U with K_ii Z = (M U)_i (the
    static modes' own change, by one adjoint solve), so d lambda = (U + 2 lambda Z)^T dK U -
    lambda U^T dM U, contracting the tangents' derivatives with the fixed shapes. Exact for a
    simple
    eigenvalue (and a repeated pair's symmetric functions), as `eigenmodes`."""
    sg = jax.lax.stop_gradient
    mesh = limb_mod.limb_mesh(design, eq.model)
    state = (eq.limbs, eq.inputs, eq.centre, eq.rotation, eq.extensions)
    kin = limb_mod.element_kinematics(mesh, *state)
    h_live = limb_mod.closed_form_tangents(mesh, kin)
    h_live = 0.5 * (h_live + jnp.swapaxes(h_live, -1, -2))
    h = sg(h_live)
    m_e = mass_mod.limb_masses(mass_mod.limb_element_masses(design, eq.model), kin)
    platform = mass_mod.platform_mass(design, eq.rotation, payload_kg)
    n_e = h.shape[1]

    def factor(h_l):
        diag = jnp.concatenate([h_l[:-1, 6:, 6:] + h_l[1:, :6, :6], h_l[-1:, 6:, 6:]])
        k_pp, s_inv, c = linalg.chain_factor(diag, h_l[1:, :6, 6:])
        inner = linalg.chain_back(c, jnp.zeros(c.shape[:1] + (6, 6)), jnp.eye(6))
        return k_pp, s_inv, c, jnp.concatenate([jnp.zeros((1, 6, 6)), inner, jnp.eye(6)[None]])

    k_l, s_inv, c, nodes = jax.vmap(factor)(h)                  # nodes (6, n_e + 1, 6, 6)
    t = _element_shapes(nodes)                                  # (6, n_e, 12, 6)
    m0, p0 = sg(m_e), sg(platform)
    k = jnp.sum(k_l, axis=0)
    k = 0.5 * (k + k.T)
    m = jnp.einsum("leai,leab,lebj->ij", t, m0, t) + p0
    m = 0.5 * (m + m.T)
    wm, vm, off_m = linalg.jacobi_eigh(m)
    inv_half = (vm / jnp.sqrt(wm)[None, :]) @ vm.T                        # M^-1/2
    w, y, off = linalg.jacobi_eigh(inv_half @ k @ inv_half)
    phi = (inv_half @ y)[:, :n_modes]                                     # phi^T M phi = I
    w = w[:n_modes]
    # the stiffness's two smallest, rotations scaled by r
    scale = jnp.concatenate([jnp.ones(3), jnp.full(3, 1.0 / design.platform_radius)])
    ws, vs, off_s = linalg.jacobi_eigh(k * sg(scale)[:, None] * sg(scale)[None, :])
    ws, shapes_s = ws[:2], sg(scale)[:, None] * vs[:, :2]                 # platform motions

    u = jnp.einsum("lnai,ik->lnak", t, phi)                               # (6, n_e, 12, k)
    mu = jnp.einsum("leab,lebk->leak", m0, u)
    load = jnp.zeros((N_LIMBS, n_e + 1, 6, n_modes))
    load = load.at[:, :-1].add(mu[:, :, :6]).at[:, 1:].add(mu[:, :, 6:])
    z_inner = jax.vmap(lambda s_l, c_l, b_l: linalg.chain_back(
        c_l, linalg.chain_reduce(s_l, c_l, b_l)[1], jnp.zeros((6, n_modes))))(
        s_inv, c, load[:, 1:])
    z_nodes = jnp.concatenate([jnp.zeros((N_LIMBS, 1, 6, n_modes)), z_inner,
                               jnp.zeros((N_LIMBS, 1, 6, n_modes))], axis=1)
    z = _element_shapes(z_nodes)
    v_s = jnp.einsum("lnai,ik->lnak", t, shapes_s)
    a = jnp.concatenate([u + 2.0 * w[None, None, None, :] * z, v_s], axis=-1)
    b = jnp.concatenate([u, v_s], axis=-1)
    q_k = jnp.einsum("lnak,lnab,lnbk->k", a, h_live - h, b)
    q_m = (jnp.einsum("leak,leab,lebk->k", u, m_e - m0, u)
           + jnp.einsum("ik,ij,jk->k", phi, platform - p0, phi))
    lam = w + q_k[:n_modes] - w * q_m
    quad = jnp.einsum("ik,i,ij,j,jk->k", vs[:, :2], scale, sg(k), scale, vs[:, :2])
    scaled = ws + q_k[n_modes:] + quad - sg(quad)             # and the radius's own derivative
    freq = hertz(lam)
    share = 1.0 - phi[:, 0] @ p0 @ phi[:, 0]
    residual = jnp.maximum(jnp.maximum(off, off_m), off_s)
    finite = jnp.all(jnp.isfinite(freq))
    converged = eq.converged & finite & (residual < 1e-10)
    result = combine(eq.result, flag(eq.converged & ~converged, Result.NONFINITE),
                     flag(converged & (lam[0] <= 0.0), Result.UNSTABLE))
    return freq, converged, result, residual, share, scaled


@functools.partial(batching.jit, static_argnames=("n_modes",))
def _reduced_flat(design, eq, payload, n_modes):
    return jax.vmap(_reduced_one, in_axes=(None, 0, 0, None))(design, eq, payload, n_modes)


def reduced_frequencies(design: Design, eq: Equilibrium, payload_kg=0.0,
                        n_modes: int = 2) -> ReducedModes:
    """The lowest natural frequencies of the platform-condensed (Guyan) problem at equilibria
    already solved: a 6x6 eigenproblem per pose, K the loaded tangent condensed onto the platform
    (as `equilibrium.stiffness_at`, symmetric part, sliders clamped) and M the limbs' consistent
    masses carried by their static response to the platform's motion (Guyan 1965, "Reduction of
    stiffness and mass matrices", AIAA J. 3(2) 380) plus the platform's and the payload's.

    A Rayleigh-Ritz reduction: each frequency is an upper bound of the full model's (`modes_at`)
    in the same mesh (up to the closed-form tangent's difference from the exact one, ~4e-5 of
    its entries at local rotations of 0.04 rad, `beam.closed_form_tangent`), close where the
    limbs' own modes lie far above (their inertia forces are what it leaves out). Its error
    against `modes_at` is measured (`REDUCED_BOUND`, experiments/README.md); use `modes_at`
    wherever a frequency is reported or certified. The eigenproblems are solved by Jacobi
    rotations (`linalg.jacobi_eigh`: no LAPACK, so it batches under vmap in one program); the
    derivatives hold the shapes (`_reduced_one`), exact for simple eigenvalues and for symmetric
    functions of a repeated pair.

    Args:
        design: The mechanism (materials with densities).
        eq: Equilibria (`solve_inverse`, `solve_forward`, `solve_micro`), any batch shape.
        payload_kg: A point mass at the platform centre, kg (scalar or broadcast to `eq`).
        n_modes: How many of the lowest (1 .. 6, static).
    """
    mass_mod.check_densities(design)
    if not (isinstance(n_modes, int) and 1 <= n_modes <= 6):
        raise ValueError(f"n_modes must be an int in 1 .. 6 (the platform's dofs), got "
                         f"{n_modes!r}")
    flat, lead, _ = _flat(eq)
    payload = _scalar_batch("payload_kg", payload_kg, lead)
    out = _reduced_flat(design, flat, payload, n_modes)
    return ReducedModes(*(jnp.reshape(a, tuple(lead) + jnp.shape(a)[1:]) for a in out))


def solve_modes(design: Design, inputs, load=None, payload_kg=0.0, n_modes: int = 12,
                extensions=None, config: SolverConfig = SolverConfig(),
                model: BeamModel = BeamModel(), actuator_stiffness=None,
                slider_kg=0.0) -> Modes:
    """The lowest natural modes of the mechanism about the equilibrium of slider inputs (and
    strut extensions) under a platform load: `solve_forward`, then `modes_at`.

    Args:
        design: The mechanism (materials with densities).
        inputs: Slider inputs in mm, (6,) or (..., 6).
        load: Platform wrench [N, N*mm] of the equilibrium (`solve_forward`); zero by default.
            A payload's weight is not added: pass it here ([0, 0, -9.81 * payload_kg, ...] N
            for a payload on a horizontal platform).
        payload_kg, n_modes, actuator_stiffness, slider_kg: As in `modes_at`.
        extensions, config, model: As in `solve_forward`.

    Returns:
        `Modes`, batched like the inputs, with `.equilibrium`.
    """
    mass_mod.check_densities(design)
    eq = solve_forward(design, inputs, load, extensions, config, model)
    return modes_at(design, eq, payload_kg, n_modes, actuator_stiffness, slider_kg)


def frequency_response(modes: Modes, frequencies_hz, damping=0.01):
    """The platform's dynamic compliance (pose per wrench) over a frequency grid, from the
    modes with modal damping:

        H(w) = sum_k s_k s_k^T / (m_k (w_k^2 - w^2 + 2 i zeta w_k w)) + R,

    s_k the platform shapes, m_k the modal masses, w_k = 2 pi f_k, and R = C - sum_k s_k s_k^T /
    (m_k w_k^2) the static residual of the modes left out (C the static compliance): exact at
    w = 0, and the truncation's error above is what the left-out modes would add dynamically.

    Args:
        modes: `Modes` (one or a batch).
        frequencies_hz: (n_f,) Hz.
        damping: The modal damping ratio zeta (> 0, dimensionless), default 0.01.

    Returns:
        Complex (..., n_f, 6, 6): mm/N, rad/N, mm/(N*mm), rad/(N*mm) blocks (rows the pose,
        columns the wrench).
    """
    if not (np.ndim(damping) == 0 and float(damping) > 0):
        raise ValueError(f"damping must be a positive ratio, got {damping!r}")
    f = jnp.asarray(frequencies_hz, jnp.float64)
    if f.ndim != 1:
        raise ValueError(f"frequencies_hz must be a 1D grid, got shape {f.shape}")
    w = 2 * jnp.pi * f
    wk = 2 * jnp.pi * modes.frequencies_hz
    s = modes.platform_shapes
    outer = jnp.einsum("...ki,...kj->...kij", s, s) / modes.modal_mass[..., None, None]
    static = modes.compliance - jnp.sum(outer / (wk**2)[..., None, None], axis=-3)
    denom = (wk[..., None, :] ** 2 - w[:, None] ** 2
             + 2j * damping * wk[..., None, :] * w[:, None])                 # (..., n_f, k)
    return jnp.einsum("...fk,...kij->...fij", 1.0 / denom, outer) + static[..., None, :, :]
