import numpy as np
import pytest


@pytest.fixture
def rng():
    return np.random.default_rng(0)


# A small camera keeps the tests quick; the geometry is the paper's.
SMALL = {"sensor_resolution": (80, 48)}


def import_open3d():
    """open3d, or a skip that names the system package it needs.

    Without ``libusb-1.0-0`` open3d raises an ImportError (not ModuleNotFoundError), which
    ``importorskip`` would pass on as an error at collection.
    """
    return pytest.importorskip(
        "open3d", exc_type=ImportError,
        reason="open3d is missing or cannot load (it needs the system library libusb-1.0-0: "
               "apt-get install -y libusb-1.0-0)",
    )
