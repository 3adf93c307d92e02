"""One status convention for every solve: `converged`, a `result` code, `iterations`, `residual`.

The result code is a bit set (`Result`), one integer per solve (per pose in a batch), so that
conditions that hold together are all reported: an input beyond its stroke and a hinge over its
yield strength, say. 0 is SUCCESSFUL: the equations were solved and the answer is physical.

Solver bits (the equations were not solved; `converged` is False and derivatives are zero):
    MAX_ITERATIONS       the iteration cap was reached above the tolerance;
    NONFINITE            a residual or an iterate became NaN or infinite (bad input inside jit);
    LINE_SEARCH_STALLED  the last step's line search ran out of halvings without lowering the
                         residual: Newton is stuck (no equilibrium near, or a singular tangent).
Physics bits (the equations were solved, `converged` is True, derivatives are kept; the answer is
flagged as not physical):
    UNREACHABLE          rigid IK has no real solution for some limb at this pose;
    OUTSIDE_STROKE       a slider input lies beyond the design's strokes;
    OUTSIDE_EXTENSION    a strut's PZT extension lies beyond its stroke (the micro stage cannot
                         make it);
    OVER_STRESS          a hinge or strut is above its material's yield strength;
    UNSTABLE             the tangent stiffness at the equilibrium is not positive definite (a
                         modal solve found a mode of zero or negative stiffness: a buckled,
                         unstable equilibrium);
    UNIDENTIFIABLE       a calibration's measurements cannot identify some combinations of its
                         freed parameters (`calibration.Calibration.unidentifiable`);
    NOT_BRACKETED        a search found no limit within its range (`capacity.critical_load`:
                         neither a loss of stability nor the allowable stress within
                         `max_factor`): no number is returned as if it were one.

The model is optimistix's `RESULTS` (`optimistix/_solution.py`); a bit set instead of an
enumeration because the physics conditions are independent of each other.
"""

import enum

import jax
import jax.numpy as jnp
import numpy as np

from . import pytree


class Result(enum.IntFlag):
    """Bits of a solve's `result` code (see the module docstring)."""

    SUCCESSFUL = 0
    MAX_ITERATIONS = 1
    NONFINITE = 2
    LINE_SEARCH_STALLED = 4
    UNREACHABLE = 8
    OUTSIDE_STROKE = 16
    OVER_STRESS = 32
    OUTSIDE_EXTENSION = 64
    UNSTABLE = 128
    UNIDENTIFIABLE = 256
    NOT_BRACKETED = 512


SOLVER_FAILURES = Result.MAX_ITERATIONS | Result.NONFINITE | Result.LINE_SEARCH_STALLED

_SENTENCES = {
    Result.MAX_ITERATIONS: "the iteration cap was reached before the residual met the tolerance "
                           "(raise SolverConfig.max_iterations, or load in more steps)",
    Result.NONFINITE: "a residual or iterate became non-finite (check the inputs for NaN or inf)",
    Result.LINE_SEARCH_STALLED: "the line search could not lower the residual: no equilibrium "
                                "near the start, or a singular tangent",
    Result.UNREACHABLE: "rigid IK has no real solution for some limb (the pose is out of reach)",
    Result.OUTSIDE_STROKE: "a slider input lies beyond the design's strokes",
    Result.OVER_STRESS: "a hinge or strut is stressed above its material's yield strength",
    Result.OUTSIDE_EXTENSION: "a strut's PZT extension lies beyond its stroke (the micro stage "
                              "cannot make it)",
    Result.UNSTABLE: "the tangent stiffness is not positive definite: the equilibrium is "
                     "unstable (a mode of zero or negative stiffness)",
    Result.UNIDENTIFIABLE: "the measurements cannot identify some combinations of the freed "
                           "parameters (`Calibration.unidentifiable` names them)",
    Result.NOT_BRACKETED: "no limit was found within the search's range (raise its range: "
                          "the value lies above it)",
}


def describe(code) -> str | list:
    """The sentence(s) saying what a result code means: one string for a scalar code, a (nested)
    list of strings for an array of codes."""
    array = np.asarray(code)
    if array.ndim:
        return [describe(c) for c in array]
    value = Result(int(array))
    if value == Result.SUCCESSFUL:
        return "successful: converged, inputs within their strokes, stresses below yield"
    return "; ".join(text for bit, text in _SENTENCES.items() if value & bit)


def flag(condition, bit: Result):
    """`bit` where `condition` holds, else 0 (int32, shaped like `condition`)."""
    return jnp.where(condition, jnp.int32(bit), jnp.int32(0))


def combine(*codes):
    """The bitwise union of result codes."""
    out = jnp.int32(0)
    for c in codes:
        out = out | jnp.asarray(c, jnp.int32)
    return out


@pytree.dataclass
class Solution:
    """Statistics that every solve's result carries (batched like its poses or inputs).

    Attributes:
        converged: The equations were solved to the tolerance (no solver bit in `result`).
        result: int32 bit set of `Result` codes; 0 is successful (`describe` says it in words).
        iterations: Newton iterations used (summed over load steps where there are several).
        residual: Max abs of the residual at the returned state, in the solve's units.
    """

    converged: jax.Array
    result: jax.Array
    iterations: jax.Array
    residual: jax.Array

    @property
    def successful(self):
        """True where the result code is 0: converged and physical."""
        return self.result == 0

    def describe(self):
        """`describe(self.result)`: what the result code says, in words."""
        return describe(self.result)
