"""Fixtures of the dynamics tests (the small dataset itself is in ``tests/conftest.py``)."""

import pytest
import torch


@pytest.fixture
def seeded():
    """Seed 0 on one thread: the small fits' numerics depend on the thread count (the latent test missed its
    3 km/h by 0.2 with 2 threads when run alone, and passed when an earlier test had left torch on 1)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    yield
    torch.set_num_threads(threads)
