"""Dense PyTorch references for the sparse ops (circular padding along azimuth)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from leader.sparse import CoordinateSpace, SparseTensor


def random_grid(seed: int, shape: tuple[int, int, int, int], density: float, channels: int,
                dtype=torch.float64, scale: int = 1):
    """Random occupied voxels of a (B, A, R, Z) grid; coords are dense indices times ``scale``."""
    gen = torch.Generator().manual_seed(seed)
    occ = torch.rand(shape, generator=gen) < density
    occ.view(-1)[0] = True
    idx_n4 = torch.nonzero(occ)
    feats = torch.randn(idx_n4.shape[0], channels, generator=gen, dtype=dtype)
    coords = idx_n4.clone()
    coords[:, 1:] *= scale
    return coords, feats


def sparse_at(coords_n4, feats_nc, period, stride):
    """A SparseTensor at ``stride`` whose stride-1 coordinates are ``coords_n4``."""
    space = CoordinateSpace(coords_n4, period)
    feats_sorted = feats_nc[space.input_order]
    if stride != 1:
        assert torch.equal(space.coords(stride), space.coords(1)), "coords must be on the grid"
    return SparseTensor(feats_sorted, space, stride)


def densify(x: SparseTensor, shape, fill=0.0):
    """(B, C, A, R, Z) dense tensor of a sparse tensor; coords divided by its stride."""
    b, a, r, z = shape
    dense = x.feats.new_full((b, x.num_channels, a, r, z), fill)
    idx = x.coords.clone()
    idx[:, 1:] = torch.div(idx[:, 1:], x.stride, rounding_mode="floor")
    dense[idx[:, 0], :, idx[:, 1], idx[:, 2], idx[:, 3]] = x.feats
    return dense


def gather_dense(dense, coords_n4, stride):
    idx = coords_n4.clone()
    idx[:, 1:] = torch.div(idx[:, 1:], stride, rounding_mode="floor")
    return dense[idx[:, 0], :, idx[:, 1], idx[:, 2], idx[:, 3]]


def _pad_amounts(k: int, d: int) -> tuple[int, int]:
    return ((k - 1) // 2 * d, (k - 1) // 2 * d) if k % 2 else (0, (k - 1) * d)


def pad_dense(x, k, d, cyclic, fill=0.0):
    """Pad azimuth circularly (or with ``fill``) and radial/height with ``fill``."""
    lo, hi = _pad_amounts(k, d)
    if cyclic:
        parts = [x[:, :, x.shape[2] - lo:]] if lo else []
        parts.append(x)
        if hi:
            reps = x
            while reps.shape[2] < hi:  # circular padding wider than the axis
                reps = torch.cat([reps, x], dim=2)
            parts.append(reps[:, :, :hi])
        x = torch.cat(parts, dim=2)
        return F.pad(x, (lo, hi, lo, hi, 0, 0), value=fill)
    return F.pad(x, (lo, hi, lo, hi, lo, hi), value=fill)


def weight_to_dense(w_kcd, k):
    cin, cout = w_kcd.shape[1:]
    return w_kcd.reshape(k, k, k, cin, cout).permute(4, 3, 0, 1, 2)


def dense_conv(x, w_kcd, k, stride, d, cyclic):
    return F.conv3d(pad_dense(x, k, d, cyclic), weight_to_dense(w_kcd, k), stride=stride,
                    dilation=d)


def dense_max_pool(x, k, stride, d, cyclic):
    xp = pad_dense(x, k, d, cyclic, fill=float("-inf"))
    return F.max_pool3d(xp, k, stride=stride, dilation=d)


def _fold(y, axis: int, shift: int, size: int, cyclic: bool):
    """out[m] = sum of y[n] with n - shift == m (mod size when cyclic), 0 <= m < size."""
    n = torch.arange(y.shape[axis]) - shift
    if cyclic:
        m = torch.remainder(n, size)
        keep = torch.ones_like(m, dtype=torch.bool)
    else:
        m, keep = n, (n >= 0) & (n < size)
    out_shape = list(y.shape)
    out_shape[axis] = size
    out = y.new_zeros(out_shape)
    return out.index_add(axis, m[keep], y.index_select(axis, torch.nonzero(keep).squeeze(1)))


def dense_conv_transpose(x, w_kcd, k, stride, d, cyclic, fine_shape):
    cin, cout = w_kcd.shape[1:]
    wt = w_kcd.reshape(k, k, k, cin, cout).permute(3, 4, 0, 1, 2)
    y = F.conv_transpose3d(x, wt, stride=stride, dilation=d)
    shift = (k - 1) // 2 * d if k % 2 else 0
    _, a, r, z = fine_shape
    y = _fold(y, 2, shift, a, cyclic)
    y = _fold(y, 3, shift, r, False)
    return _fold(y, 4, shift, z, False)
