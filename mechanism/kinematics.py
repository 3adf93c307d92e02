"""Rigid inverse and forward kinematics of the 6-PSS platform (pose <-> slider inputs).

A pose is [x, y, z in mm relative to home, rx, ry, rz in rad]; the platform centre sits at
[x, y, z0 + z] and the platform is rotated by Rz(rz) . Ry(ry) . Rx(rx). Slider i moves the base end
of limb i to B_i + s_i a_i; the rigid limb keeps its length L = 2 l_f + l_s.

Every public function takes one pose (shape (6,)) or a batch (shape (..., 6)) and maps over the
leading axes with `vmap`; `jax.vmap` over designs works as well (see `design.stack_designs`).
"""

import jax
import jax.numpy as jnp

from . import geometry
from .core import batching, implicit, linalg, pytree
from .core.newton import SolverConfig, newton
from .core.rotation import euler_to_matrix
from .core.solution import Result, Solution, combine, flag
from .design import Design, drawing


FK_CONFIG = SolverConfig(tol=1e-11, max_iterations=50, max_backtracks=12, refresh="always")
"""Rigid FK's default numerics: residual in mm of limb length, full Newton."""

CHUNK = 64  # poses per vmapped chunk: the closed-form IK and the 6x6 FK are cheap per pose


@pytree.dataclass
class ForwardKinematics(Solution):
    """Result of `rigid_fk` (batched like the inputs): the statistics of `solution.Solution`
    (residual: max_i | |limb_i| - L | in mm; result OUTSIDE_STROKE where an input lies beyond
    the strokes) and `pose` [mm, mm, mm, rad, rad, rad], shape (..., 6)."""

    pose: jax.Array


def platform_points_world(design: Design, pose):
    """Platform attachment points p + Rot M_i in the base frame, mm, shape (6, 3), one pose."""
    centre = jnp.stack([pose[0], pose[1], geometry.home_height(design) + pose[2]])
    return centre[None, :] + geometry.platform_points(design) @ euler_to_matrix(pose[3:]).T


def ik_one(design: Design, pose):
    """Closed-form rigid IK of one pose: slider inputs (6,) mm, per-limb real-solution flags (6,),
    and the discriminant of each limb's quadratic (6,) mm^2 (negative: the limb cannot reach).
    Where a limb cannot reach, its input is the slider position closest to reach (finite)."""
    w = geometry.base_points(design) - platform_points_world(design, pose)
    a = geometry.slider_directions(design)
    b = jnp.sum(a * w, axis=-1)
    c = jnp.sum(w * w, axis=-1) - geometry.limb_lengths(design)**2
    disc = b * b - c
    real = (disc >= 0) & jnp.isfinite(disc)
    root = jnp.sqrt(jnp.where(real, disc, 0.0))
    # Roots -b +- root; the small one as c / (large one) avoids cancellation.
    large = b + jnp.where(b >= 0, 1.0, -1.0) * root
    small = -c / jnp.where(large == 0, 1.0, large)
    small = jnp.where(large == 0, 0.0, small)
    return jnp.where(real, small, -b), real, disc


def limb_length_error(design: Design, inputs, pose):
    """|limb_i| - L_i in mm (6,) for slider inputs (mm) and a pose: the rigid FK residual."""
    ends = geometry.base_points(design) + inputs[:, None] * geometry.slider_directions(design)
    vectors = platform_points_world(design, pose) - ends
    return jnp.sqrt(jnp.sum(vectors**2, axis=-1)) - geometry.limb_lengths(design)


def home_inputs(design: Design):
    """The drawing's home inputs (6,) mm: rigid IK of the drawing (`design.drawing`) at pose 0
    (zero for the paper's designs)."""
    return ik_one(drawing(design), jnp.zeros(6))[0]


def _home_residual(pose, args):
    design, inputs, offset = args
    return limb_length_error(design, inputs, pose) - offset


def as_built_home(design: Design, iterations: int = 6):
    """The as-built home: the rigid pose (6,) [mm, rad] of the as-built geometry at the drawing's
    home inputs (`home_inputs`), where every limb is straight and stress-free (`limb`).

    Solved as limb_length_error(as built, q0, pose) = limb_length_error(drawing, q0, 0) (the
    drawing's own round-off at home, ~1e-15 mm) by `iterations` Newton steps from 0 (quadratic
    from errors of 0.01 mm: 1e-16 mm after 3), differentiable by the implicit function theorem;
    exactly 0 for zero error fields (and zero, untraced, for a drawing: `design.as_built`).
    """
    if not design.as_built:
        return jnp.zeros(6)
    nominal = drawing(design)
    inputs = home_inputs(design)
    offset = limb_length_error(nominal, inputs, jnp.zeros(6))
    fixed = jax.lax.stop_gradient((design, inputs, offset))

    def step(pose, _):
        r = _home_residual(pose, fixed)
        jac = jax.jacfwd(lambda p: _home_residual(p, fixed))(pose)
        return pose - jnp.linalg.solve(jac, r), None

    pose = jax.lax.scan(step, jnp.zeros(6), None, length=iterations)[0]
    return implicit.implicit_root(_home_residual, pose, implicit.dense_tangent_solve,
                                  (design, inputs, offset), jnp.asarray(True))


def stroke_flag(design: Design, inputs):
    """OUTSIDE_STROKE where some input (mm, (..., 6)) lies beyond the strokes, else 0."""
    return flag(~jnp.all(within_stroke(design, inputs), axis=-1), Result.OUTSIDE_STROKE)


def extension_flag(design: Design, extensions):
    """OUTSIDE_EXTENSION where some strut extension (mm, (..., 6)) lies beyond the PZT stroke
    [`design.extension_min`, `design.extension_max`], else 0."""
    return flag(~jnp.all(within_extension(design, extensions), axis=-1),
                Result.OUTSIDE_EXTENSION)


def fk_one(design: Design, inputs, initial_pose, config: SolverConfig = FK_CONFIG):
    """Rigid FK of one set of inputs by `newton.newton` (dense Jacobian by autodiff, additive
    steps), differentiable in design and inputs (implicit function theorem)."""
    fixed = jax.lax.stop_gradient((design, inputs))

    def residual(x):
        return limb_length_error(*fixed, x), None

    def linearise(x, _):
        return jax.jacfwd(lambda y: residual(y)[0])(x)

    x0 = jax.lax.stop_gradient(jnp.asarray(initial_pose, dtype=jnp.float64))
    it = newton(residual, linearise, lambda jac, r, _: -jnp.linalg.solve(jac, r),
                lambda x, dx, lam: x + lam * dx, x0, config)
    finite = jnp.all(jnp.isfinite(it.x))
    pose = implicit.implicit_root(lambda y, a: limb_length_error(*a, y),
                                  jnp.where(finite, it.x, x0), implicit.dense_tangent_solve,
                                  (design, inputs), it.converged)
    result = combine(it.result, stroke_flag(fixed[0], fixed[1]))
    return ForwardKinematics(it.converged, result, it.iterations, it.residual, pose)


def jacobian_one(design: Design, pose):
    """d(inputs)/d(pose) of one pose (6, 6): mm/mm and mm/rad columns."""
    return jax.jacfwd(lambda q: ik_one(design, q)[0])(pose)


def condition_one(design: Design, pose, length_scale):
    """The dimensionless 2-norm condition number of one pose's Jacobian (see `condition_number`)."""
    jac = jacobian_one(design, pose)
    jac = jac.at[:, 3:].divide(length_scale)
    # sigma^2 from the eigenvalues of J^T J by Jacobi rotations, not LAPACK's SVD: a batched
    # SVD under vmap blocks the CPU's intra-op threads and hung a 512-pose program on 2 devices
    # (the same kernels as `modes._MODES`); the squaring costs digits only past 1e7.
    w = linalg.symmetric_eigenvalues(jac.T @ jac)
    return jnp.where(w[0] > 0, jnp.sqrt(w[-1] / jnp.where(w[0] > 0, w[0], 1.0)), jnp.inf)


_ik_batch = batching.batched(ik_one, "kinematics.rigid_ik", CHUNK)
_fk_batch = batching.batched(fk_one, "kinematics.rigid_fk", CHUNK)
_jacobian_batch = batching.batched(jacobian_one, "kinematics.jacobian", CHUNK)
_condition_batch = batching.batched(condition_one, "kinematics.condition_number", CHUNK)


def rigid_ik(design: Design, pose):
    """Closed-form rigid inverse kinematics: pose -> slider inputs.

    s_i is the root of |B_i + s_i a_i - (p + Rot M_i)| = L with the smallest |s_i|.

    Args:
        design: The mechanism.
        pose: [x, y, z in mm relative to home, rx, ry, rz in rad], shape (6,) or (..., 6).

    Returns:
        (inputs, real): slider inputs in mm, shape (..., 6), and per-limb flags, True where the
        limb has a real solution. Where it has none, the input is the slider position that brings
        the limb end closest to reach (finite) and the flag is False.

    Raises:
        ValueError: for a pose of the wrong shape or with non-finite values.
    """
    poses, lead = batching.as_batch("pose", pose)
    inputs, real, _ = _ik_batch(design, (poses,), lead=lead)
    return inputs, real


def rigid_fk(design: Design, inputs, initial_pose=None, config: SolverConfig = FK_CONFIG):
    """Rigid forward kinematics: slider inputs -> pose, by Newton on the six loop closures.

    Args:
        design: The mechanism.
        inputs: Slider inputs in mm, shape (6,) or (..., 6).
        initial_pose: Starting pose (default: home), shape broadcastable to the inputs'.
        config: Newton tolerance (mm on limb length) and iteration caps (default `FK_CONFIG`).

    Returns:
        ForwardKinematics(converged, result, iterations, residual, pose). Result codes
        (`solution.Result`): MAX_ITERATIONS, NONFINITE, LINE_SEARCH_STALLED (no assembly near
        the start), OUTSIDE_STROKE (an input beyond the strokes: the pose is still solved).
    """
    flat, lead = batching.as_batch("inputs", inputs)
    start = jnp.zeros_like(flat) if initial_pose is None else \
        batching.broadcast_batch("initial_pose", initial_pose, lead)
    return _fk_batch(design, (flat, start), (config,), lead)


def jacobian(design: Design, pose):
    """Inverse-kinematic Jacobian d(inputs)/d(pose), rows limbs, columns [x, y, z, rx, ry, rz].

    Units: mm/mm in the first three columns, mm/rad in the last three. Shape (..., 6, 6).
    """
    poses, lead = batching.as_batch("pose", pose)
    return _jacobian_batch(design, (poses,), lead=lead)


def condition_number(design: Design, pose, length_scale=None):
    """2-norm condition number of the Jacobian, made dimensionless.

    The rotation columns are divided by `length_scale` (mm; default the platform radius r), so that
    a rotation counts as the displacement it causes at the platform rim. inf at a singularity.
    Shape (...).
    """
    poses, lead = batching.as_batch("pose", pose)
    scale = design.platform_radius if length_scale is None else jnp.asarray(length_scale)
    scales = jnp.broadcast_to(scale, poses.shape[:1])
    return _condition_batch(design, (poses, scales), lead=lead)


def within_stroke(design: Design, inputs):
    """Per-limb flags, True where stroke_min <= input <= stroke_max (inputs in mm, shape (..., 6))."""
    inputs = jnp.asarray(inputs)
    return (inputs >= design.stroke_min) & (inputs <= design.stroke_max)


def within_extension(design: Design, extensions):
    """Per-limb flags, True where extension_min <= extension <= extension_max (mm, (..., 6))."""
    extensions = jnp.asarray(extensions)
    return (extensions >= design.extension_min) & (extensions <= design.extension_max)


def stroke_share(design: Design, extensions):
    """|e - e_mid| / half the PZT stroke, elementwise (dimensionless): <= 1 inside the stroke
    [`design.extension_min`, `design.extension_max`] (extensions in mm, (..., 6))."""
    half = 0.5 * (design.extension_max - design.extension_min)
    return jnp.abs(extensions - 0.5 * (design.extension_max + design.extension_min)) / half
