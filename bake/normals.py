"""Height map to tangent-space normal map, and back (numpy only, no bpy).

Contract
--------
``height_to_normal(height, texel_size=(sx, sy), scale=1.0, filter='central', wrap=True, convention='OPENGL')``

* ``height``: ``(H, W)`` real array, row 0 = the top of the image (as OpenImageIO
  reads it), column 0 = the left. Any float/int dtype; computed in float32.
* ``height * scale`` is in world units (metres).
* ``sx``, ``sy``: world size of one texel along +u (columns, rightwards) and +v
  (upwards, i.e. towards row 0). So ∂h/∂u uses column differences divided by
  ``sx``, and ∂h/∂v uses row differences divided by ``sy`` with the sign flipped
  (row index grows downwards, v upwards).
* Result: ``(H, W, 3)`` float32 unit vectors ∝ (−∂h/∂u, −∂h/∂v, 1) for
  ``'OPENGL'`` (Blender, glTF: green up); ``'DIRECTX'`` negates green. z > 0
  always, even when the slope overflows float32 (then z is tiny but positive).
* ``wrap=True``: the map tiles (neighbours wrap around). ``wrap=False``: samples
  outside the map clamp to the border texel (texture "extend"), so the border
  sees a one-sided, halved difference.
* Filters, each normalised so a linear ramp gives its exact slope in world units:
  ``central`` [-1 0 1]/2; ``prewitt``, ``sobel``, ``scharr``: [-1 0 1]/2 across,
  smoothed along with [1 1 1]/3, [1 2 1]/4, [3 10 3]/16; ``sobel5``: [-1 -2 0 2 1]/8
  smoothed with [1 4 6 4 1]/16; ``spectral``: FFT derivative (wrap only; exact for
  band-limited periodic maps, the Nyquist bin is dropped).
* A constant height gives exactly (0, 0, 1). Non-finite heights raise ``NormalMapError``, and
  so do a texel size, scale, filter or convention outside the ranges ``bake.options``
  declares (``TEXEL_SIZE``: 1e-9 to 1e6 m; ``SCALE``: -1e6 to 1e6 m, negative inverts the
  height, 0 gives a flat map): inside them no factor overflows, so the result is always finite.

``normal_to_height(normals, texel_size, scale=1.0, convention='OPENGL')`` is the
least-squares inverse (Frankot–Chellappa: Poisson by FFT, periodic): it returns the
``(H, W)`` float32 height, in the same units as ``height`` above (world / scale),
with mean 0 (the constant is lost by differentiation).

Speed: non-spectral filters run over row chunks of ~256 K texels with float32 scratch
buffers reused through ``out=`` arguments. Inside a chunk every difference and sum is
one contiguous 1-D numpy call on the flattened rows (2-D strided views run at half the
speed); the few border columns that flat shifts get wrong are computed once up front.
Normals are interleaved in a cached chunk buffer and copied out contiguously. Chunks are
shared between threads (numpy releases the GIL). Peak extra memory is a few chunk
buffers per thread plus 2 × H × radius border values, the output aside (4096²: the
whole bake peaks at 1.06× its output). Measured by ``bumplab bench bake``: 4096² central
~80 ms, sobel ~95 ms on 2 cores, vs ~24 ms for a preallocated 256 MB ``np.copyto``.
Spectral works in float64 FFTs on the whole map (4096²: ~3 s, ~1.3 GB peak).
"""

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from . import options
from ..errors import BumpLabError

CONVENTIONS = tuple(c.upper() for c in options.CONVENTION.choices)

# Separable filters as (p, cross): the derivative along an axis is [1 0 -1] convolved
# with the binomial of order p; `cross` smooths across it ("binomial", order) or with
# explicit integer weights. Integer weights, so chunks add instead of multiplying.
_FILTERS = {
    "central": (0, ("weights", (1,))),
    "prewitt": (0, ("weights", (1, 1, 1))),
    "sobel": (0, ("binomial", 2)),
    "scharr": (0, ("weights", (3, 10, 3))),
    "sobel5": (2, ("binomial", 4)),
}
FILTERS = options.FILTER.choices

# Elements per chunk buffer (1 MiB of float32). Smaller chunks keep more in L2 but then
# each numpy call is too short for two threads to overlap (GIL hand-overs); measured on
# 2 cores, 2^18 was the best compromise for central and sobel.
_CHUNK_ELEMENTS = 1 << 18
_FLOAT32_TINY = np.float32(np.finfo(np.float32).tiny)


class NormalMapError(BumpLabError, ValueError):
    """Invalid input to a height/normal conversion (shape, non-finite values, options)."""


def _check_texel_size(texel_size):
    try:
        sx, sy = texel_size
    except (TypeError, ValueError):
        raise NormalMapError(f"texel_size must be two numbers (sx, sy), got {texel_size!r}") from None
    return _checked(options.TEXEL_SIZE, sx), _checked(options.TEXEL_SIZE, sy)


def _check_common(scale, convention):
    return _checked(options.SCALE, scale), _checked(options.CONVENTION, convention).upper()


def _checked(option, value):
    try:
        return option.check(value)
    except options.OptionError as exc:
        raise NormalMapError(str(exc)) from None


def _cross_radius(cross):
    kind, value = cross
    return value // 2 if kind == "binomial" else len(value) // 2


def _cross_sum(cross):
    kind, value = cross
    return 2 ** value if kind == "binomial" else sum(value)


def height_to_normal(height, texel_size=(1.0, 1.0), scale=1.0, filter="central", wrap=True,
                     convention="OPENGL", out=None, threads=None):
    """Tangent-space normals from a height map; see the module docstring for the contract.

    ``out``: optional C-contiguous float32 ``(H, W, 3)`` array to write into (and return),
    so repeated bakes reuse one buffer. ``threads``: worker threads for the chunks
    (default: the CPU count, at most 8; 1 runs everything in the calling thread). The
    result does not depend on it.
    """
    sx, sy = _check_texel_size(texel_size)
    scale, convention = _check_common(scale, convention)
    filter = _checked(options.FILTER, filter)
    height = np.asarray(height)
    if height.ndim != 2 or 0 in height.shape:
        raise NormalMapError(f"height must be a non-empty (H, W) array, got shape {height.shape}")
    if not np.issubdtype(height.dtype, np.number) or np.iscomplexobj(height):
        raise NormalMapError(f"height must be real numbers, got dtype {height.dtype}")
    height = np.ascontiguousarray(height, dtype=np.float32)
    rows, cols = height.shape
    out = _output(out, rows, cols)
    green = 1.0 if convention == "OPENGL" else -1.0

    if filter == "spectral":
        if not wrap:
            raise NormalMapError("the spectral filter assumes a tiling map; use wrap=True or another filter")
        return _spectral(height, sx, sy, scale, green, out)

    pairs, cross = _FILTERS[filter]
    norm = 2 ** (pairs + 1) * _cross_sum(cross)
    # Slopes are computed as A = left − right (∝ −∂h/∂u) and B = above − below
    # (∝ +∂h/∂v, v being up), so −∂h/∂v is B times a negative factor.
    kx = scale / (norm * sx)
    ky = -green * scale / (norm * sy)
    with np.errstate(over="ignore", invalid="ignore"):  # overflow is caught per chunk below
        plan = _Plan(height, out, pairs, cross, kx, ky, wrap)

    starts = list(range(0, rows, plan.chunk_rows))
    workers = _workers(len(starts)) if threads is None else max(1, min(int(threads), len(starts)))

    def work(slot):
        scratch = _Scratch(plan)
        # Overflow is detected and redone per chunk; the warnings would only be noise.
        with np.errstate(over="ignore", invalid="ignore"):
            for r0 in starts[slot::workers]:
                _filter_chunk(plan, scratch, r0, min(rows, r0 + plan.chunk_rows))

    if workers == 1:
        work(0)
    else:
        with ThreadPoolExecutor(workers) as pool:
            for future in [pool.submit(work, slot) for slot in range(workers)]:
                future.result()
    return out


def _workers(chunks):
    return max(1, min(os.cpu_count() or 1, chunks, 8))


def _output(out, rows, cols):
    if out is None:
        return np.empty((rows, cols, 3), dtype=np.float32)
    if out.shape != (rows, cols, 3) or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise NormalMapError(
            f"out must be a C-contiguous float32 array of shape {(rows, cols, 3)}, "
            f"got {out.dtype} {out.shape}"
        )
    return out


def _border_index(start, stop, size, wrap):
    index = np.arange(start, stop)
    return index % size if wrap else np.clip(index, 0, size - 1)


class _Plan:
    """What every chunk shares: inputs, filter, factors, padding."""

    def __init__(self, height, out, pairs, cross, kx, ky, wrap):
        self.height, self.out = height, out
        self.pairs, self.cross = pairs, cross
        self.kx, self.ky, self.wrap = kx, ky, wrap
        rows, cols = height.shape
        self.radius = r = max(1 + pairs // 2, _cross_radius(cross))
        self.chunk_rows = max(1, min(rows, _CHUNK_ELEMENTS // cols))
        # Narrow maps skip the flat fast path (its border columns would be most of the map).
        self.flat = cols >= 4 * r
        self.col_index = _border_index(-r, cols + r, cols, wrap)
        self.left_index = _border_index(-r, 2 * r, cols, wrap)
        self.right_index = _border_index(cols - 2 * r, cols + r, cols, wrap)
        # The map is pre-multiplied by |kx|; each slope's sign comes from the order of
        # subtraction, and B needs only |ky / kx| more.
        self.magnitude = np.float32(abs(kx))
        self.flip_a = kx < 0
        self.flip_b = ky < 0
        self.ratio = abs(ky) / abs(kx) if kx != 0 else 1.0
        if self.flat:
            self._border_columns()

    def _border_columns(self):
        # The flat path gets the r columns at each side wrong; compute them once, for all rows.
        rows, r = self.height.shape[0], self.radius
        self.border_a, self.border_b = [], []
        for index in (self.left_index, self.right_index):
            block = _fill_block(self, 0, rows, index, self.magnitude)
            a, b = np.empty((rows, r), np.float32), np.empty((rows, r), np.float32)
            _slope(block, self.pairs, self.cross, r, self.flip_a, a)
            _slope(block.T, self.pairs, self.cross, r, self.flip_b, b.T)
            self.border_a.append(a)
            self.border_b.append(b)


class _Scratch:
    """Per-thread float32 buffers for one chunk, reused across chunks."""

    def __init__(self, plan):
        n, cols, r = plan.chunk_rows, plan.height.shape[1], plan.radius
        size = (n + 2 * r) * cols
        self.window = np.empty(size, dtype=np.float32)
        self.stages = tuple(np.empty(size, dtype=np.float32) for _ in range(3))
        self.a = np.empty(n * cols, dtype=np.float32)
        self.b = np.empty(n * cols, dtype=np.float32)
        self.s = np.empty(n * cols, dtype=np.float32)
        self.t = np.empty(n * cols, dtype=np.float32)
        # Normals are interleaved here, in cache, then copied out in one contiguous pass:
        # strided stores straight into the (cold) output cost more than the extra copy.
        self.normals = np.empty((n, cols, 3), dtype=np.float32)


def _row_source(plan, r0, r1):
    """Rows r0−r .. r1+r of the map: a view inside it, wrapped or clamped copies at its ends."""
    height, r = plan.height, plan.radius
    total_rows = height.shape[0]
    if r0 - r >= 0 and r1 + r <= total_rows:
        return height[r0 - r: r1 + r]
    return height[_border_index(r0 - r, r1 + r, total_rows, plan.wrap)]


def _fill_block(plan, r0, r1, col_index, factor, dtype=np.float32):
    """A 2-D block: rows r0−r .. r1+r and the given (mapped) columns, times ``factor``."""
    height, r = plan.height, plan.radius
    row_index = _border_index(r0 - r, r1 + r, height.shape[0], plan.wrap)
    # np.ix_ copies just the block; indexing rows first would copy whole rows.
    block = height[np.ix_(row_index, col_index)].astype(dtype)
    block *= dtype(factor)
    return block


def _slope(src, pairs, cross, r, flip, out):
    """Filtered "left minus right" slope along axis 1 of the 2-D ``src`` (padded by r).

    Pass transposed views for the slope along axis 0. Used for narrow maps, the border
    columns of the flat path and the float64 overflow path; allocates as it goes.
    """
    rows, cols = out.shape
    kind, value = cross
    qr = _cross_radius(cross)
    width = cols + pairs
    c0 = r - 1 - pairs // 2
    window = src[r - qr: r + rows + qr]
    lo, hi = window[:, c0: c0 + width], window[:, c0 + 2: c0 + 2 + width]
    stage = hi - lo if flip else lo - hi
    for _ in range(pairs):
        stage = stage[:, :-1] + stage[:, 1:]
    if kind == "binomial":
        for _ in range(value):
            stage = stage[:-1] + stage[1:]
    elif len(value) > 1:
        total = stage[: rows] * value[0]
        for j, w in enumerate(value[1:], start=1):
            total += stage[j: j + rows] * w
        stage = total
    out[...] = stage


def _flat_slope(p, cols, n, r, pairs, cross, along, across, flip, out, buffers):
    """Filtered slope with 1-D (fast, contiguous) numpy calls on the flattened window.

    ``p`` holds rows r0−r .. r1+r, row length ``cols``; a shift by ``along``/``across``
    (1 or ``cols``) moves by a column or a row. Columns near the left/right edge read
    the neighbouring row and are wrong here; the caller recomputes them.
    """
    needed = (r * cols, (r + n) * cols)
    kind, value = cross
    # Each step: (ufunc, shift of the first operand, shift of the second) on the previous
    # stage. Pair sums alternate direction so that two of them stay centred.
    steps = []
    steps.append((np.subtract, -along, along) if not flip else (np.subtract, along, -along))
    for k in range(pairs):
        steps.append((np.add, 0, along) if k % 2 == 0 else (np.add, -along, 0))
    if kind == "binomial":
        for k in range(value):
            steps.append((np.add, 0, across) if k % 2 == 0 else (np.add, -across, 0))
    stage = (p, 0)
    spare = list(buffers)
    for i, (ufunc, dx, dy) in enumerate(steps):
        last = i == len(steps) - 1 and (kind == "binomial" or len(value) == 1)
        stage = _shifted_op(ufunc, stage, dx, stage, dy, out if last else spare[i % 2], needed if last else None)
    if kind == "weights" and len(value) > 1:
        w0, w1 = value[0], value[1]
        pair = _shifted_op(np.add, stage, -across, stage, across, spare[2], None)
        if w0 != 1:
            np.multiply(pair[0], np.float32(w0), out=pair[0])
        if w1 != 1:
            centre_buffer = spare[len(steps) % 2]
            np.multiply(stage[0], np.float32(w1), out=centre_buffer[: len(stage[0])])
            centre = (centre_buffer[: len(stage[0])], stage[1])
        else:
            centre = stage
        _shifted_op(np.add, pair, 0, centre, 0, out, needed)


def _shifted_op(ufunc, x, dx, y, dy, dest, span):
    """dest = ufunc(x[pos + dx], y[pos + dy]) over the available positions (within ``span``).

    A stage is (array, first position); position q of a stage is array[q − first]. With
    a ``span``, dest[0] is its first position; the few positions the inputs do not reach
    are border columns, which the caller recomputes.
    """
    (xa, x0), (ya, y0) = x, y
    lo = max(x0 - dx, y0 - dy)
    hi = min(x0 + len(xa) - dx, y0 + len(ya) - dy)
    first = lo
    if span is not None:
        first = span[0]
        lo, hi = max(lo, span[0]), min(hi, span[1])
    ufunc(xa[lo + dx - x0: hi + dx - x0], ya[lo + dy - y0: hi + dy - y0],
          out=dest[lo - first: hi - first])
    return dest[: hi - first], first


def _filter_chunk(plan, scratch, r0, r1):
    n, r = r1 - r0, plan.radius
    cols = plan.height.shape[1]
    a, b = scratch.a[: n * cols], scratch.b[: n * cols]
    a2, b2 = a.reshape(n, cols), b.reshape(n, cols)
    if plan.flat:
        p = scratch.window[: (n + 2 * r) * cols]
        np.multiply(_row_source(plan, r0, r1).reshape(-1), plan.magnitude, out=p)
        _flat_slope(p, cols, n, r, plan.pairs, plan.cross, 1, cols, plan.flip_a, a, scratch.stages)
        _flat_slope(p, cols, n, r, plan.pairs, plan.cross, cols, 1, plan.flip_b, b, scratch.stages)
        a2[:, :r], a2[:, cols - r:] = plan.border_a[0][r0:r1], plan.border_a[1][r0:r1]
        b2[:, :r], b2[:, cols - r:] = plan.border_b[0][r0:r1], plan.border_b[1][r0:r1]
    else:
        block = _fill_block(plan, r0, r1, plan.col_index, plan.magnitude)
        _slope(block, plan.pairs, plan.cross, r, plan.flip_a, a2)
        _slope(block.T, plan.pairs, plan.cross, r, plan.flip_b, b2.T)
    normals = scratch.normals[:n]
    if _normalize_into(a2, b2, plan.ratio, scratch.s[: n * cols].reshape(n, cols),
                       scratch.t[: n * cols].reshape(n, cols), normals):
        np.copyto(plan.out[r0:r1], normals)
        return
    if not np.isfinite(_row_source(plan, r0, r1)).all():
        _raise_non_finite(plan.height)
    # Finite input but a float32 slope overflowed: redo this chunk in float64.
    block = _fill_block(plan, r0, r1, plan.col_index, 1.0, np.float64)
    a64, b64 = np.empty((n, cols)), np.empty((n, cols))
    _slope(block, plan.pairs, plan.cross, r, False, a64)
    _slope(block.T, plan.pairs, plan.cross, r, False, b64.T)
    _safe_normalize(a64, b64, plan.kx, plan.ky, plan.out[r0:r1])


def _normalize_into(a, b, ratio, s, t, out):
    """out = (a, ratio·b, 1) / |(a, ratio·b, 1)|, using a, b, s, t as scratch.

    Returns False (out undefined) when a value is not finite: bad input or a slope
    that overflowed float32; the caller tells the two apart.
    """
    np.multiply(a, a, out=s)
    np.multiply(b, b, out=t)
    if ratio != 1.0:
        np.multiply(t, np.float32(ratio * ratio), out=t)
    np.add(s, t, out=s)
    np.add(s, np.float32(1.0), out=s)
    # max() propagates NaN and sees infinity; every term is >= 1 otherwise.
    if not np.isfinite(np.maximum.reduce(s, axis=None)):
        return False
    np.sqrt(s, out=s)
    np.divide(np.float32(1.0), s, out=s)
    np.multiply(a, s, out=out[..., 0])
    if ratio != 1.0:
        np.multiply(s, np.float32(ratio), out=t)
        np.multiply(b, t, out=out[..., 1])
    else:
        np.multiply(b, s, out=out[..., 1])
    np.copyto(out[..., 2], s)
    return True


def _safe_normalize(a, b, kx, ky, out):
    """Overflow-proof normalisation in float64: divide by the largest component first."""
    a = np.multiply(a, float(kx), dtype=np.float64)
    b = np.multiply(b, float(ky), dtype=np.float64)
    m = np.maximum(np.maximum(np.abs(a), np.abs(b)), 1.0)
    a /= m
    b /= m
    c = 1.0 / m
    length = np.sqrt(a * a + b * b + c * c)
    out[..., 0] = a / length
    out[..., 1] = b / length
    # A slope beyond ~1e38 would round z to 0; keep it the smallest positive float32.
    np.maximum(c / length, _FLOAT32_TINY, out=out[..., 2], casting="unsafe")


def _raise_non_finite(height):
    bad = np.argwhere(~np.isfinite(height))[0]
    raise NormalMapError(
        f"height contains NaN or infinity (first at row {bad[0]}, column {bad[1]})"
    )


def _spectral(height, sx, sy, scale, green, out):
    rows, cols = height.shape
    if not np.isfinite(height).all():
        _raise_non_finite(height)
    # Subtracting one sample keeps a constant map exactly zero through the FFT.
    centred = height.astype(np.float64) - float(height[0, 0])
    spectrum = np.fft.rfft2(centred)
    ki, kj = _wave_numbers(rows, cols)
    d_cols = np.fft.irfft2(spectrum * (1j * kj), s=(rows, cols))
    d_rows = np.fft.irfft2(spectrum * (1j * ki), s=(rows, cols))
    del spectrum
    # −∂h/∂u = −(1/sx) ∂h/∂col;  −∂h/∂v = +(1/sy) ∂h/∂row. By rows: float64 temporaries.
    step = max(1, _CHUNK_ELEMENTS // cols)
    for r0 in range(0, rows, step):
        rows_ = slice(r0, r0 + step)
        _safe_normalize(d_cols[rows_], d_rows[rows_], -scale / sx, green * scale / sy, out[rows_])
    return out


def _wave_numbers(rows, cols):
    """Angular wave numbers per texel, (rows, 1) and (1, cols//2+1), Nyquist set to 0."""
    ki = 2.0 * np.pi * np.fft.fftfreq(rows)
    kj = 2.0 * np.pi * np.fft.rfftfreq(cols)
    if rows % 2 == 0:
        ki[rows // 2] = 0.0
    if cols % 2 == 0:
        kj[-1] = 0.0
    return ki[:, None], kj[None, :]


def normal_to_height(normals, texel_size=(1.0, 1.0), scale=1.0, convention="OPENGL"):
    """Least-squares height from tangent-space normals (periodic, FFT Poisson).

    Inverse of ``height_to_normal``: returns ``(H, W)`` float32 with mean 0, in
    height units (world units / ``scale``). Normals with z <= 0 are treated as
    nearly horizontal (z clamped to 1e-3 of their length).
    """
    sx, sy = _check_texel_size(texel_size)
    scale, convention = _check_common(scale, convention)
    if scale == 0:
        raise NormalMapError("scale must be non-zero to recover a height")
    normals = np.asarray(normals, dtype=np.float64)
    if normals.ndim != 3 or normals.shape[2] < 3 or 0 in normals.shape:
        raise NormalMapError(f"normals must be (H, W, 3), got shape {normals.shape}")
    if not np.isfinite(normals[..., :3]).all():
        raise NormalMapError("normals contain NaN or infinity")
    rows, cols = normals.shape[:2]
    nx = normals[..., 0]
    ny = normals[..., 1] if convention == "OPENGL" else -normals[..., 1]
    length = np.sqrt(nx * nx + ny * ny + normals[..., 2] ** 2)
    nz = np.maximum(normals[..., 2], 1e-3 * np.maximum(length, 1e-12))
    # World slopes, then per-texel slopes along columns (+u) and rows (−v).
    slope_cols = (-nx / nz) * sx
    slope_rows = (ny / nz) * sy
    ki, kj = _wave_numbers(rows, cols)
    g_cols = np.fft.rfft2(slope_cols)
    g_rows = np.fft.rfft2(slope_rows)
    denominator = ki * ki + kj * kj
    # The mean, and Nyquist bins (zeroed wave numbers), carry no slope information.
    flat = denominator == 0
    denominator[flat] = 1.0
    spectrum = (-1j * kj * g_cols - 1j * ki * g_rows) / denominator
    spectrum[flat] = 0.0
    world = np.fft.irfft2(spectrum, s=(rows, cols))
    return (world / scale).astype(np.float32)
