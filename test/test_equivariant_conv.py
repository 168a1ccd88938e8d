"""The backbone's convolutions cache escnn's He-init variances: the weights must be drawn exactly as R2Conv's own
initialisation draws them, on the first (uncached) build and on every later one."""
import pytest
import torch
from escnn import gspaces
from escnn import nn as enn

from eposenet_core.models.backbone import equivariant_conv, regular_fields


@pytest.mark.parametrize("kernel_size,fields", [(3, (2, 3)), (1, (3, 2)), (7, (1, 2))])
def test_cached_initialisation_draws_what_r2conv_draws(kernel_size, fields):
    gspace = gspaces.rot2dOnR2(N=4)
    in_type, out_type = regular_fields(gspace, 4 * fields[0]), regular_fields(gspace, 4 * fields[1])
    for seed in (0, 1):  # the second pass finds the variances cached
        torch.manual_seed(seed)
        reference = enn.R2Conv(in_type, out_type, kernel_size, bias=False).weights.data
        torch.manual_seed(seed)
        assert torch.equal(equivariant_conv(in_type, out_type, kernel_size).weights.data, reference)
    torch.manual_seed(2)  # the comparison can fail: another draw differs
    assert not torch.equal(equivariant_conv(in_type, out_type, kernel_size).weights.data, reference)
