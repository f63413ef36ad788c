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


@pytest.fixture
def fake(monkeypatch):
    """`pipeline.models.load_models` gives the contract-keeping fake segmenter of
    fakes.py (unsure on the loop city's short way), so CLI tests run fast."""
    import skyroute.pipeline.models as models
    from fakes import FakeSegmenter, unsure_on_short_way

    seg = FakeSegmenter(unsure_on_short_way())
    monkeypatch.setattr(models, "load_models", lambda inpainter="pconv", **k:
                        models.Models(segmenter=seg, amodal=seg))
    return seg


@pytest.fixture
def city(tmp_path):
    """The 64² loop city of fakes.py as a PNG: `(path, labels)`."""
    from fakes import loop_city
    from skyroute.io.images import write_png

    lab, img = loop_city()
    write_png(tmp_path / "city.png", img)
    return tmp_path / "city.png", lab
