"""sin, cos and atan2 in float32 from plain arithmetic, so XLA:CPU vectorises them.

XLA:CPU emits ``jnp.sin``, ``jnp.cos`` and ``jnp.arctan2`` as scalar libm calls,
and one such call makes LLVM leave the whole fused loop around it scalar: in the
chase-ball step that was every loop touching the robot's pose. These versions
use only multiply, add, divide, compare and select (Cephes' single-precision
polynomials: Moshier, *Methods and Programs for Mathematical Functions*, 1989),
which XLA fuses and vectorises like any other arithmetic.

Accuracy (``tests/test_trig.py``, against float64 NumPy on dense grids): sin and
cos within 2 float32 ulps of the true value (absolute error < 1.2e-7) for
|x| <= 100 (Cody-Waite reduction; error grows for |x| >= 1e4); atan2 within
3e-7 rad everywhere, exact at the axes, atan2(0, 0) = 0, NaN in -> NaN out. Every
lane runs the same operations, so results do not depend on batch size or
vector width.
"""
from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

_F = np.float32
# pi/2 split in three (Cephes sinf's DP1..DP3, doubled): j * _P1 is exact for |j| < 2**12.
_P1, _P2, _P3 = _F(1.5703125), _F(4.837512969970703125e-4), _F(7.54978995489188216e-8)
_S = (_F(-1.9515295891e-4), _F(8.3321608736e-3), _F(-1.6666654611e-1))
_C = (_F(2.443315711809948e-5), _F(-1.388731625493765e-3), _F(4.166664568298827e-2))
_A = (_F(8.05374449538e-2), _F(-1.38776856032e-1), _F(1.99777106478e-1), _F(-3.33329491539e-1))


def sincos(x):
    """(sin x, cos x) of a float32 array (one argument reduction for both)."""
    x = jnp.asarray(x, jnp.float32)
    j = jnp.floor(x * _F(2.0 / math.pi) + _F(0.5))          # nearest quadrant
    r = ((x - j * _P1) - j * _P2) - j * _P3                # r in [-pi/4, pi/4]
    z = r * r
    s = r + r * z * ((_S[0] * z + _S[1]) * z + _S[2])
    c = _F(1.0) - _F(0.5) * z + z * z * ((_C[0] * z + _C[1]) * z + _C[2])
    q = j - _F(4.0) * jnp.floor(j * _F(0.25))              # quadrant in {0, 1, 2, 3}
    swap = (q == _F(1.0)) | (q == _F(3.0))
    sin_abs, cos_abs = jnp.where(swap, c, s), jnp.where(swap, s, c)
    sin = jnp.where(q >= _F(2.0), -sin_abs, sin_abs)
    cos = jnp.where((q == _F(1.0)) | (q == _F(2.0)), -cos_abs, cos_abs)
    return sin, cos


def atan2(y, x):
    """Four-quadrant arctangent of float32 arrays ``y``, ``x`` (like ``jnp.arctan2``;
    atan2(+-0, x) = +-0 for x >= 0, and +-pi for x < 0)."""
    y = jnp.asarray(y, jnp.float32)
    x = jnp.asarray(x, jnp.float32)
    ax, ay = jnp.abs(x), jnp.abs(y)
    hi, lo = jnp.maximum(ax, ay), jnp.minimum(ax, ay)
    a = lo / jnp.where(hi > _F(0.0), hi, _F(1.0))          # in [0, 1]
    big = a > _F(0.4142135623730950)                       # tan(pi/8)
    t = jnp.where(big, (a - _F(1.0)) / (a + _F(1.0)), a)
    z = t * t
    p = (((_A[0] * z + _A[1]) * z + _A[2]) * z + _A[3]) * z * t + t
    r = jnp.where(big, _F(math.pi / 4) + p, p)             # atan(a), in [0, pi/4]
    r = jnp.where(ay > ax, _F(math.pi / 2) - r, r)
    r = jnp.where(x < _F(0.0), _F(math.pi) - r, r)
    # The sign of y (so atan2(-0, -1) = -pi); NaN inputs give NaN (r is NaN).
    return jnp.where(jnp.signbit(y), -r, r)
