"""Devices the torch tests run on: the CPU always; CUDA cases are listed everywhere and
skipped, with the reason, on a machine without a GPU (so a report shows what did not run)."""

import pytest
import torch

DEVICES = [
    "cpu",
    pytest.param("cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(),
                                                  reason="no CUDA device on this machine")),
]
