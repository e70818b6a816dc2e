"""Compiled per-ray loops of the simulator (numba): one pass over the rays instead of ~25
numpy passes, each over all 69,440 rays of a scan (measured: 7.3 ms -> ~1 ms per scan).

Both kernels are plain float64 arithmetic in ray order, compiled once and cached on disk
(``cache=True``), with numpy's error model (x / 0 gives inf or nan, not an exception).
"""

from __future__ import annotations

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


@_jit
def finish_hits_kernel(t_raw_n, tri_n, o_g3, u_n3, normals_f3, plane_d_f, max_range, refine,
                       t_out_n, tri_out_n, cos_out_n):
    """Per ray: float64 range (refined from the hit triangle's plane when ``refine``, see
    ``synth.sensor.raycast``), triangle id (-1: miss or beyond ``max_range``) and n . u (0 if none).
    Ray i has origin ``o_g3[i // (N / G)]``."""
    n = len(t_raw_n)
    per_origin = n // len(o_g3)
    for i in range(n):
        f = tri_n[i]
        t_out_n[i], tri_out_n[i], cos_out_n[i] = np.inf, -1, 0.0
        if f < 0:
            continue
        g = i // per_origin
        nx, ny, nz = normals_f3[f, 0], normals_f3[f, 1], normals_f3[f, 2]
        denom = nx * u_n3[i, 0] + ny * u_n3[i, 1] + nz * u_n3[i, 2]
        t = np.float64(t_raw_n[i])
        if refine:
            t_ref = (plane_d_f[f] - (nx * o_g3[g, 0] + ny * o_g3[g, 1] + nz * o_g3[g, 2])) / denom
            if abs(t_ref - t) <= 2e-4 + 1e-5 * t:  # never far from the engine's (wrong id)
                t = t_ref
        if t <= max_range:
            t_out_n[i], tri_out_n[i], cos_out_n[i] = t, f, denom


@_jit
def returns_kernel(range_n, tri_n, cos_n, reflectivity_f, min_range, max_range,
                   inv_falloff, drop_probability, low_return_drop, inv_threshold,
                   dither_width, gain, uniform_2n, ray_out_m, tri_out_m, range_out_m,
                   intensity_out_m):
    """Steps 5-6 of ``synth.sensor.model`` for rays whose true range lies in [min, max]: strength,
    drop (``uniform_2n[0]``), dithered 8-bit intensity (``uniform_2n[1]``). Writes the kept
    returns in ray order and returns their count."""
    m = 0
    for i in range(len(range_n)):
        r = range_n[i]
        if not (r >= min_range and r <= max_range):
            continue
        fall = r * inv_falloff
        strength = reflectivity_f[tri_n[i]] * abs(cos_n[i]) / (1.0 + fall * fall)
        weak = min(max(1.0 - strength * inv_threshold, 0.0), 1.0)
        if uniform_2n[0, i] < drop_probability + (1.0 - drop_probability) * low_return_drop * weak:
            continue
        level = np.rint((uniform_2n[1, i] - 0.5) * dither_width + gain * strength)
        intensity_out_m[m] = np.uint8(min(max(level, 0.0), 255.0))
        ray_out_m[m], tri_out_m[m], range_out_m[m] = i, tri_n[i], r
        m += 1
    return m


@_jit
def column_directions_kernel(R_c33, dirs_cl3, out_r3):
    """World directions of every ray, column by column: out[c * L + l] = R_c @ dirs[c, l]
    (one rotation per column, or ``R_c33`` of length 1 for all columns)."""
    n_cols, n_lasers = dirs_cl3.shape[0], dirs_cl3.shape[1]
    for c in range(n_cols):
        R = R_c33[c if len(R_c33) > 1 else 0]
        for k in range(n_lasers):
            x, y, z = dirs_cl3[c, k, 0], dirs_cl3[c, k, 1], dirs_cl3[c, k, 2]
            r = c * n_lasers + k
            out_r3[r, 0] = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z
            out_r3[r, 1] = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z
            out_r3[r, 2] = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z


@_jit
def pack_rays_kernel(o_g3, u_n3, offset_3, out_n6):
    """Open3D's float32 ray rows (origin - offset, direction); ray i has origin
    ``o_g3[i // (N / G)]``."""
    n = len(u_n3)
    per_origin = n // len(o_g3)
    for i in range(n):
        g = i // per_origin
        for j in range(3):
            out_n6[i, j] = o_g3[g, j] - offset_3[j]
            out_n6[i, 3 + j] = u_n3[i, j]
