"""Each sparse op equals a dense conv3d / max_pool3d / conv_transpose3d reference with circular
padding along azimuth, forward and backward (gradcheck in float64)."""

from __future__ import annotations

import itertools

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from leader.errors import SparseError
from leader.sparse import (
    BatchedSpace,
    CoordinateSpace,
    SparseTensor,
    sparse_conv,
    sparse_conv_transpose,
    sparse_max_pool,
)
from leader.sparse.kernel_map import Grouping, KernelMap
from tests.devices import DEVICES
from tests.sparse_reference import (
    dense_conv,
    dense_conv_transpose,
    dense_max_pool,
    densify,
    gather_dense,
    random_grid,
    sparse_at,
)

SHAPE = (2, 8, 5, 4)  # batch, azimuth, radial, height


@pytest.fixture(autouse=True)
def _seeded_weights():
    """Every torch.randn weight below is drawn from a fixed seed: failures reproduce."""
    torch.manual_seed(0)


def assert_output_sites(y: SparseTensor, coords_n4: torch.Tensor, stride: int) -> None:
    """The output sites are exactly the occupied cells of the stride-``stride`` grid (computed
    here from the stride-1 input coordinates), each once."""
    assert y.stride == stride
    cells = coords_n4.clone()
    cells[:, 1:] = torch.div(cells[:, 1:], stride, rounding_mode="floor") * stride
    expected = {tuple(c) for c in cells.tolist()}
    got = [tuple(c) for c in y.coords.cpu().tolist()]
    assert len(got) == len(set(got)) and set(got) == expected
CONV_CASES = [  # kernel, stride, dilation
    (3, 1, 1), (3, 1, 2), (2, 1, 1), (2, 1, 2), (2, 2, 1), (3, 2, 1), (1, 1, 1),
]


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("cyclic", [True, False])
@pytest.mark.parametrize(("kernel", "stride", "dilation"), CONV_CASES)
@pytest.mark.parametrize("in_stride", [1, 2])
def test_conv_matches_dense(kernel, stride, dilation, cyclic, in_stride, device):
    coords, feats = random_grid(kernel * 7 + stride, SHAPE, 0.35, 3, scale=in_stride)
    x = sparse_at(coords.to(device), feats.to(device), SHAPE[1] * in_stride, in_stride)
    w = torch.randn(kernel**3, 3, 2, dtype=torch.float64)
    y = sparse_conv(x, w.to(device), kernel, stride, dilation, cyclic)
    x_cpu = sparse_at(coords, feats, SHAPE[1] * in_stride, in_stride)
    ref = dense_conv(densify(x_cpu, SHAPE), w, kernel, stride, dilation, cyclic)
    assert_output_sites(y, coords, in_stride * stride)
    torch.testing.assert_close(y.feats.cpu(), gather_dense(ref, y.coords.cpu(), y.stride))


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("cyclic", [True, False])
@pytest.mark.parametrize(("kernel", "stride", "dilation"), [(2, 2, 1), (3, 2, 1), (2, 1, 1),
                                                             (3, 1, 2)])
def test_max_pool_matches_dense(kernel, stride, dilation, cyclic, device):
    coords, feats = random_grid(11 + kernel, SHAPE, 0.35, 4)
    x = sparse_at(coords.to(device), feats.to(device), SHAPE[1], 1)
    y = sparse_max_pool(x, kernel, stride, dilation, cyclic)
    x_cpu = sparse_at(coords, feats, SHAPE[1], 1)
    ref = dense_max_pool(densify(x_cpu, SHAPE, float("-inf")), kernel, stride, dilation,
                         cyclic)
    assert_output_sites(y, coords, stride)
    torch.testing.assert_close(y.feats.cpu(), gather_dense(ref, y.coords.cpu(), y.stride))


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("cyclic", [True, False])
@pytest.mark.parametrize(("kernel", "stride", "dilation"), [(2, 2, 1), (2, 1, 1), (3, 1, 1),
                                                             (2, 1, 2), (3, 2, 1)])
def test_conv_transpose_matches_dense(kernel, stride, dilation, cyclic, device):
    coords, _ = random_grid(23 + kernel, SHAPE, 0.4, 3)
    space = CoordinateSpace(coords, SHAPE[1])
    coarse_shape = (SHAPE[0], *(-(-s // stride) for s in SHAPE[1:]))
    feats = torch.randn(space.num(stride), 3, dtype=torch.float64)
    w = torch.randn(kernel**3, 3, 2, dtype=torch.float64)
    x_dev = SparseTensor(feats.to(device), CoordinateSpace(coords.to(device), SHAPE[1]), stride)
    y = sparse_conv_transpose(x_dev, w.to(device), kernel, stride, dilation, cyclic)
    assert_output_sites(y, coords, 1)
    ref = dense_conv_transpose(densify(SparseTensor(feats, space, stride), coarse_shape), w,
                               kernel, stride, dilation, cyclic, SHAPE)
    torch.testing.assert_close(y.feats.cpu(), gather_dense(ref, y.coords.cpu(), 1))


def test_defaults_are_submanifold_undilated_and_cyclic():
    """Called without stride, dilation or cyclic, each op is the dense reference with stride 1,
    dilation 1 and circular azimuth padding (what the encoder relies on)."""
    coords, feats = random_grid(2, SHAPE, 0.35, 3)
    x = sparse_at(coords, feats, SHAPE[1], 1)
    w = torch.randn(27, 3, 2, dtype=torch.float64)
    y = sparse_conv(x, w, 3)
    ref = dense_conv(densify(x, SHAPE), w, 3, 1, 1, True)
    torch.testing.assert_close(y.feats, gather_dense(ref, y.coords, 1))
    pooled = sparse_max_pool(x, 3)
    ref = dense_max_pool(densify(x, SHAPE, float("-inf")), 3, 1, 1, True)
    torch.testing.assert_close(pooled.feats, gather_dense(ref, pooled.coords, 1))
    up = sparse_conv_transpose(x, w, 3)
    ref = dense_conv_transpose(densify(x, SHAPE), w, 3, 1, 1, True, SHAPE)
    torch.testing.assert_close(up.feats, gather_dense(ref, up.coords, 1))
    # Stride 1 keeps the input's sites: a strided default would pass the value checks above
    # (a stride-2 window at an even site is the stride-1 window there), not this one.
    for out in (y, pooled, up):
        assert out.stride == 1
        assert torch.equal(out.coords, x.coords)


def _gradcheck_input(seed, channels=2):
    coords, feats = random_grid(seed, (2, 6, 4, 3), 0.4, channels)
    return coords, feats.requires_grad_(True)


@pytest.mark.parametrize(("kernel", "stride", "dilation"), [(3, 1, 1), (2, 2, 1), (3, 1, 2)])
def test_conv_gradcheck(kernel, stride, dilation):
    coords, feats = _gradcheck_input(kernel + dilation)
    w = torch.randn(kernel**3, 2, 3, dtype=torch.float64, requires_grad=True)
    space = CoordinateSpace(coords, 6)

    def f(feats_, w_):
        return sparse_conv(SparseTensor(feats_, space), w_, kernel, stride, dilation).feats

    assert torch.autograd.gradcheck(f, (feats, w))


@pytest.mark.parametrize("wrt", ["feats", "weight"])
def test_conv_gradient_of_one_operand_alone(wrt):
    """With only one operand requiring a gradient (frozen weights, or fixed inputs), the
    backward returns exactly that gradient, equal to the one computed with both."""
    coords, feats = _gradcheck_input(4)
    w = torch.randn(27, 2, 3, dtype=torch.float64)
    space = CoordinateSpace(coords, 6)
    both = [feats, w.clone().requires_grad_(True)]
    out = sparse_conv(SparseTensor(both[0], space), both[1], 3).feats
    expected = torch.autograd.grad(out.square().sum(), both)
    x = feats.detach().requires_grad_(wrt == "feats")
    w1 = w.clone().requires_grad_(wrt == "weight")
    target = x if wrt == "feats" else w1
    out = sparse_conv(SparseTensor(x, space), w1, 3).feats
    (got,) = torch.autograd.grad(out.square().sum(), [target])
    torch.testing.assert_close(got, expected[0 if wrt == "feats" else 1], rtol=0, atol=0)


def test_conv_under_cpu_bf16_autocast():
    """Under CPU bf16 autocast the convolution runs in bf16 (its sums in float32, which MKL's
    sparse product needs) and matches the float32 result to bf16 precision."""
    coords, feats = random_grid(8, SHAPE, 0.35, 8)
    w = torch.randn(27, 8, 16)
    x = sparse_at(coords, feats.float(), 8, 1)
    ref = sparse_conv(x, w, 3).feats
    with torch.autocast("cpu", dtype=torch.bfloat16):
        y = sparse_conv(x, w, 3).feats
    assert y.dtype == torch.bfloat16
    err = (y.float() - ref).abs().max() / ref.abs().max()
    assert err < 2e-2, err  # bf16 keeps 8 bits: operands rounded to ~4e-3 relative


@pytest.mark.parametrize(("kernel", "stride"), [(2, 2), (2, 1)])
def test_conv_transpose_gradcheck(kernel, stride):
    coords, _ = _gradcheck_input(5)
    space = CoordinateSpace(coords, 6)
    feats = torch.randn(space.num(stride), 2, dtype=torch.float64, requires_grad=True)
    w = torch.randn(kernel**3, 2, 3, dtype=torch.float64, requires_grad=True)

    def f(feats_, w_):
        return sparse_conv_transpose(SparseTensor(feats_, space, stride), w_, kernel,
                                     stride).feats

    assert torch.autograd.gradcheck(f, (feats, w))


@pytest.mark.parametrize(("kernel", "stride"), [(2, 2), (3, 1)])
def test_max_pool_gradcheck(kernel, stride):
    coords, feats = _gradcheck_input(9, channels=3)
    space = CoordinateSpace(coords, 6)

    def f(feats_):
        return sparse_max_pool(SparseTensor(feats_, space), kernel, stride).feats

    assert torch.autograd.gradcheck(f, (feats,))


@given(shift=st.integers(0, 7), seed=st.integers(0, 1000))
def test_cyclic_conv_commutes_with_azimuth_shift(shift, seed):
    coords, feats = random_grid(seed, SHAPE, 0.3, 3)
    w = torch.randn(27, 3, 2, dtype=torch.float64)
    y0 = sparse_conv(sparse_at(coords, feats, 8, 1), w, 3)
    moved = coords.clone()
    moved[:, 1] = (moved[:, 1] + shift) % 8
    y1 = sparse_conv(sparse_at(moved, feats, 8, 1), w, 3)
    expect = y0.coords.clone()
    expect[:, 1] = (expect[:, 1] + shift) % 8
    lookup = {tuple(c): i for i, c in enumerate(y1.coords.tolist())}
    perm = torch.tensor([lookup[tuple(c)] for c in expect.tolist()])
    assert torch.equal(y1.feats[perm], y0.feats)


def _split_scans(coords_n4, feats_nc, period):
    """Per-scan spaces (batch index 0) and features of a batch, in batch order."""
    spaces, feats = [], []
    for b in range(int(coords_n4[:, 0].max()) + 1):
        rows = coords_n4[:, 0] == b
        c = coords_n4[rows].clone()
        c[:, 0] = 0
        spaces.append(CoordinateSpace(c, period))
        feats.append(feats_nc[rows])
    return spaces, feats


@pytest.mark.parametrize("stride_in", [1, 2])
def test_batched_space_equals_space_of_the_batch(stride_in):
    """Maps concatenated from per-scan spaces (built once per scan, reused across batches)
    give the same outputs, coordinates and gradients as the space built from the batch."""
    coords, feats = random_grid(31, (3, 8, 6, 5), 0.35, 3)
    coords[:, 1:] *= stride_in
    feats.requires_grad_(True)
    spaces, parts = _split_scans(coords, feats, 8 * stride_in)
    # A scan whose maps were already built by another batch must give the same result.
    sparse_conv(SparseTensor(parts[1].detach()[spaces[1].input_order], spaces[1], stride_in),
                torch.randn(27, 3, 2, dtype=torch.float64), 3)
    batched = BatchedSpace(spaces)
    whole = CoordinateSpace(coords, 8 * stride_in)
    assert torch.equal(batched.coords(stride_in), whole.coords(stride_in))
    x_b = torch.cat(parts)[batched.input_order]
    x_w = feats[whole.input_order]
    w1 = torch.randn(27, 3, 4, dtype=torch.float64, requires_grad=True)
    w2 = torch.randn(8, 4, 2, dtype=torch.float64, requires_grad=True)
    wt = torch.randn(8, 2, 3, dtype=torch.float64, requires_grad=True)

    def net(space, x):
        y = sparse_conv(SparseTensor(x, space, stride_in), w1, 3)
        z = sparse_conv(sparse_max_pool(y, 2, 2), w2, 2, stride=1, dilation=2)
        return sparse_conv_transpose(z, wt, 2, 2), z

    (out_b, mid_b), (out_w, mid_w) = net(batched, x_b), net(whole, x_w)
    assert torch.equal(out_b.coords, out_w.coords) and torch.equal(mid_b.coords, mid_w.coords)
    torch.testing.assert_close(out_b.feats, out_w.feats)
    grads_b = torch.autograd.grad(out_b.feats.square().sum(), [feats, w1, w2, wt])
    grads_w = torch.autograd.grad(out_w.feats.square().sum(), [feats, w1, w2, wt])
    for g_b, g_w in zip(grads_b, grads_w, strict=True):
        torch.testing.assert_close(g_b, g_w)


@pytest.mark.parametrize(("kernel", "stride"), [(3, 1), (2, 2), (2, 1)])
def test_kernel_map_concat_equals_the_scans_maps_shifted(kernel, stride):
    """KernelMap.concat: per offset, the pairs of scan 0, then scan 1, ... shifted by the rows
    before them; the shifted groupings equal groupings built afresh on the batch."""
    coords, _ = random_grid(5, (4, 8, 6, 5), 0.35, 3)
    spaces, _ = _split_scans(coords, torch.zeros(len(coords), 1), 8)
    maps = [sp.conv_map(1, stride, kernel, 1, True) for sp in spaces]
    for m in maps:  # the groupings the batch shifts instead of rebuilding
        m.by_output, m.by_input  # noqa: B018
    batch = KernelMap.concat(maps)
    in_off = [0, *itertools.accumulate(m.n_in for m in maps)]
    out_off = [0, *itertools.accumulate(m.n_out for m in maps)]
    assert (batch.n_in, batch.n_out, batch.identity) == (in_off[-1], out_off[-1], maps[0].identity)
    for k in range(batch.volume):
        want_i = torch.cat([m.pairs(k)[0] + in_off[b] for b, m in enumerate(maps)])
        want_o = torch.cat([m.pairs(k)[1] + out_off[b] for b, m in enumerate(maps)])
        got_i, got_o = batch.pairs(k)
        assert torch.equal(got_i, want_i) and torch.equal(got_o, want_o), k
    for name, rows, index in (("by_output", batch.n_out, batch.out_index),
                              ("by_input", batch.n_in, batch.in_index)):
        fresh = Grouping.of(index, batch.offset_index, batch.volume, rows)
        shifted = getattr(batch, name)
        assert torch.equal(shifted.crow, fresh.crow) and torch.equal(shifted.col, fresh.col)
        # MKL's sparse products take int32 indices (int64 ones are converted on every call).
        assert shifted.crow.dtype == shifted.col.dtype == torch.int32


def test_batched_space_rejects_multi_scan_members():
    coords, _ = random_grid(3, (2, 8, 4, 3), 0.4, 1)
    with pytest.raises(SparseError, match="one scan"):
        BatchedSpace([CoordinateSpace(coords, 8)])


def test_bad_input_raises():
    coords, feats = random_grid(0, SHAPE, 0.3, 3)
    with pytest.raises(SparseError, match="duplicate"):
        CoordinateSpace(torch.cat([coords, coords[:1]]), 8)
    with pytest.raises(SparseError, match="azimuth"):
        CoordinateSpace(coords + torch.tensor([0, 8, 0, 0]), 8)
    with pytest.raises(SparseError, match="int64"):
        CoordinateSpace(coords.float(), 8)
    x = sparse_at(coords, feats, 8, 1)
    with pytest.raises(SparseError, match="weight"):
        sparse_conv(x, torch.randn(27, 4, 2, dtype=torch.float64), 3)
    with pytest.raises(SparseError, match="divide"):
        sparse_conv(x, torch.randn(8, 3, 2, dtype=torch.float64), 2, stride=16)


@pytest.mark.parametrize("device", DEVICES)
def test_max_pool_refuses_an_output_without_inputs(device):
    """A map in which output 1 has no input in its window (which well-formed maps never
    give) is refused instead of pooling -inf."""
    from leader.sparse.ops import _KernelMapMaxPool, max_pool_gathered

    kmap = KernelMap(torch.tensor([0, 1], device=device), torch.tensor([0, 0], device=device),
                     [0, 1, 2], [False, False], 2, 2)
    feats = torch.randn(2, 3, dtype=torch.float64, device=device)
    with pytest.raises(SparseError, match="no input"):
        _KernelMapMaxPool.apply(feats, kmap)
    with pytest.raises(SparseError, match="no input"):  # the path CUDA takes, run on the CPU
        max_pool_gathered(feats.cpu(), kmap.table.cpu())
    full = KernelMap(torch.tensor([0, 1], device=device), torch.tensor([0, 1], device=device),
                     [0, 1, 2], [False, False], 2, 2)
    torch.testing.assert_close(_KernelMapMaxPool.apply(feats, full), feats)


@pytest.mark.parametrize("seed", [0, 1])
def test_max_pool_gathered_path_equals_the_compiled_loop(seed):
    """The device-agnostic max-pool (what CUDA runs) equals the CPU loop, run here on the CPU:
    values, the input row of each maximum (ties: lowest offset) and the gradient."""
    from leader.sparse import cpu_kernels
    from leader.sparse.ops import max_pool_gathered, max_pool_scatter_grad

    gen = torch.Generator().manual_seed(seed)
    n_in, n_out, volume, channels = 40, 15, 8, 5
    table = torch.randint(0, n_in + 1, (n_out, volume), generator=gen)  # n_in: no input
    table[:, 3] = torch.randint(0, n_in, (n_out,), generator=gen)  # every window has one
    feats = torch.randint(-3, 4, (n_in, channels), generator=gen).double()  # many ties
    out_t, src_t = max_pool_gathered(feats, table)
    out_c, src_c = cpu_kernels.max_pool_forward(feats, table)
    assert torch.equal(out_t, out_c) and torch.equal(src_t, src_c)
    assert torch.equal(feats.gather(0, src_t), out_t)
    grad = torch.randn(n_out, channels, dtype=torch.float64, generator=gen)
    torch.testing.assert_close(max_pool_scatter_grad(grad, src_t, n_in),
                               cpu_kernels.max_pool_backward(grad, src_c, n_in))
