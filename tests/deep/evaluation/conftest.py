"""torch on one thread in these tests: the adversary's and the agent's one-observation forwards and small
updates are many times slower on several threads on the shared 2-core machine, and no test here depends on
the thread count."""

import pytest
import torch


@pytest.fixture(autouse=True)
def one_torch_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
