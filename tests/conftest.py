import os
import tempfile

import numpy as np
import pytest

# keep the compiled kernels of a test run in one place, away from the user's cache when asked
os.environ.setdefault("EPLAB_CACHE_DIR", os.path.join(tempfile.gettempdir(), "eplab-test-cache"))

from eplab.pendulum import Model, Resonance


@pytest.fixture
def model41():
    """The paper's 4:1 model at eps = 0.05, truncated at degree N = 5."""
    return Model(Resonance.parse("4:1"), 0.05, 5)


@pytest.fixture
def energy_start(model41):
    """The energy-drift start point: z = 0, phi = 1.55, p_phi = 0, p_z > 0 from H2 = 5."""
    return model41.on_h2_surface(5.0, 0.0, 1.55, 0.0)


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
