import numpy as np
import pytest


@pytest.fixture
def rng():
    return np.random.default_rng(0)


# A small camera keeps the tests quick; the geometry is the paper's.
SMALL = {"sensor_resolution": (80, 48)}
