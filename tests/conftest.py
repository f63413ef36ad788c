import os

import pytest

# As the CLI does: idle OpenMP threads wait passively, so torch is not slowed on shared cores.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


@pytest.fixture(scope="module")
def one_torch_thread():
    """One torch thread for a module's tests (restored after): tiny tensors gain nothing
    from threads, and on busy cores OpenMP threads waiting on each other made these tests
    3-30x slower. Use with `pytestmark = pytest.mark.usefixtures("one_torch_thread")`."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
