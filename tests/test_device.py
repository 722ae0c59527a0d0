"""Device resolution (fbconstrain.device): names the spec field, not a CLI flag; still importable from fb.train."""

import pytest
import torch

from fbconstrain.device import DEVICES, resolve_device
from fbconstrain.errors import SpecError


def test_auto_and_cpu_resolve_and_bad_names_are_spec_errors():
    assert DEVICES == ("auto", "cpu", "cuda")
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(SpecError, match="unknown device 'gpu'") as err:
        resolve_device("gpu")
    assert "--" not in str(err.value)


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_cuda_without_a_device_names_the_spec_field():
    with pytest.raises(SpecError) as err:
        resolve_device("cuda")
    assert str(err.value).startswith("device='cuda' was asked for") and "--" not in str(err.value)


def test_the_old_import_path_still_works():
    from fbconstrain.fb.train import resolve_device as old

    assert old is resolve_device
