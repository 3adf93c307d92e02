import numpy as np
import pytest

import mechanism as mech


def test_pose_degrees_roundtrip():
    row = [1.0, -2.0, 0.5, 3.0, -1.0, 90.0]
    pose = mech.pose_from_degrees(row)
    np.testing.assert_allclose(pose[3:], np.deg2rad(row[3:]), rtol=1e-15)
    np.testing.assert_allclose(pose[:3], row[:3])
    np.testing.assert_allclose(mech.pose_to_degrees(pose), row, rtol=1e-14)


def test_pose_degrees_batched_and_bad_shape():
    rows = np.ones((4, 6))
    assert mech.pose_from_degrees(rows).shape == (4, 6)
    with pytest.raises(ValueError, match="6 components"):
        mech.pose_from_degrees([1.0, 2.0, 3.0])
