"""Shared fixtures: Warp on the CPU backend with a kernel cache inside the run."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parents[1] / ".warp-cache"))


@pytest.fixture(scope="session", autouse=True)
def _warp_cpu():
    from warpfibre.solve.operator import init_warp

    init_warp()
    yield


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
