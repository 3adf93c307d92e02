"""Our compliant model against OpenSees (an independent FE code), where openseespy is installed."""

import numpy as np
import pytest

import mechanism as mech
from mechanism import opensees

pytestmark = pytest.mark.skipif(not opensees.available(),
                                reason="openseespy (with libblas3/liblapack3) not installed")

LOAD = np.array([0.0, 0.0, -27.0, 0.0, 0.0, 0.0])


def test_home_deflection_matches_opensees():
    # Same mesh (2 elements per hinge, 1 per strut), shear-rigid elements on both sides. What may
    # differ: our bowing term (OpenSees' corotational elements have a linear local strain) and the
    # compliance of OpenSees' stiff platform spokes; both far below 0.5 % here.
    design = mech.paper_design("a")
    fe = opensees.solve_forward(design, np.zeros(6), LOAD)
    ours = mech.solve_forward(design, np.zeros(6), load=LOAD, shear=False)
    assert fe.converged and bool(ours.converged)
    assert float(fe.pose[2]) == pytest.approx(float(ours.pose[2]), rel=5e-3)
    np.testing.assert_allclose(fe.pose[[0, 1, 3, 4, 5]], 0.0, atol=1e-9)


def test_inverse_inputs_match_opensees():
    # A rotated, displaced pose: the inputs agree to the element difference at this mesh (the
    # bowing term's O(h^2) share, a few um at 2 elements per hinge).
    design = mech.paper_design("a")
    pose = np.array([1.0, -0.5, 0.8, 0.01, -0.02, 0.01])
    fe = opensees.solve_inverse(design, pose, LOAD)
    ours = mech.solve_inverse(design, pose, load=LOAD, shear=False)
    assert fe.converged and fe.residual < 1e-9
    np.testing.assert_allclose(fe.inputs, np.asarray(ours.inputs), atol=5e-3)
