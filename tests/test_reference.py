import numpy as np

from mechanism import reference


def test_paper_load_is_27_n_along_minus_z():
    # Section IV of the paper: a 27 N load along -z at the platform centre, no moment (typed
    # here from the paper's text, not from data/paper_tables.json)
    load = reference.paper_load()
    assert load.shape == (6,) and load.dtype == np.float64
    np.testing.assert_array_equal(load, [0.0, 0.0, -27.0, 0.0, 0.0, 0.0])
    load[2] = 0.0   # a fresh copy: changing one does not change the next
    assert reference.paper_load()[2] == -27.0
