import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def cfg():
    from stewart_hil.config import load_config

    return load_config()


@pytest.fixture(scope="session")
def model(cfg):
    from stewart_hil.model import Model

    return Model.from_config(cfg)


def workspace_poses(n: int, seed: int = 0, scale: float = 1.0) -> np.ndarray:
    """Random poses inside the workspace of the default platform (legs within limits)."""
    rng = np.random.default_rng(seed)
    amp = np.array([0.06, 0.06, 0.05, np.radians(8), np.radians(8), np.radians(10)]) * scale
    return rng.uniform(-1.0, 1.0, (n, 6)) * amp
