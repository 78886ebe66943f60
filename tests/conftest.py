"""Fixtures shared across the test folders."""

import pytest
import torch


@pytest.fixture
def one_torch_thread():
    """One intra-op thread, as in the evaluator process (2 spin-waiting threads on a busy
    2-core machine make tiny convolutions up to 100x slower). Used by the evaluation modules
    (``pytestmark = pytest.mark.usefixtures("one_torch_thread")``)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
