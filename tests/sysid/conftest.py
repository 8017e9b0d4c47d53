from collections.abc import Iterator

import pytest
import torch

from tests.sysid import data


@pytest.fixture(autouse=True, scope="package")
def one_torch_thread() -> Iterator[None]:
    """These networks are tiny: extra intra-op threads only contend (10x slower on 2 busy cores)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="package")
def synthetic_slices() -> data.Data:
    return data.synthetic_slices()
