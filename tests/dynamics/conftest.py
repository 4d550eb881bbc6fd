"""Fixtures of the dynamics tests (the small dataset itself is in ``tests/conftest.py``)."""

import pytest
import torch


@pytest.fixture
def seeded():
    torch.manual_seed(0)
