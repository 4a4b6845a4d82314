"""The parameter blocks of the force kernels' coefficient vector, and ``param``: a base parameter's
value at a control input (numba, inlined into the kernels).

``coeffs`` (float64) = the header (``identify.model_decl.HEADER_FIELDS``, HEADER = 8 entries, read
through the constants ``model_decl.H``) followed by one block per base parameter i, in the order of the
model's declaration (constants such as ``models_spencer.SPENCER.ALPHA``):

    coeffs[HEADER + BLOCK*i : HEADER + BLOCK*(i+1)] (BLOCK = 18):
        [kind, n, knots[MAX_KNOTS], values[MAX_KNOTS]] (MAX_KNOTS = 8)  kind 0 constant (values[0]),
        1 polynomial in u (values = c0, c1, c2), 2 piecewise-linear over knots (clamped outside)

The state layouts are declared per model (``ModelDecl.state``, after ``model_decl.COMMON_STATE``);
``identify.kernels.make_state(model)`` allocates one.
"""

from __future__ import annotations

from pzdrig.identify.model_decl import HEADER_FIELDS

from pzdrig.numba_cache import cached_njit

HEADER = len(HEADER_FIELDS)
BLOCK = 18
MAX_KNOTS = 8

@cached_njit(inline="always")
def param(coeffs, i, u):
    """Value of base parameter i at control input u."""
    base = HEADER + BLOCK * i
    kind = coeffs[base]
    n = int(coeffs[base + 1])
    if kind == 0.0:
        return coeffs[base + 2 + MAX_KNOTS]
    if kind == 1.0:
        acc = 0.0
        for j in range(n - 1, -1, -1):
            acc = acc * u + coeffs[base + 2 + MAX_KNOTS + j]
        return acc
    knots = base + 2
    vals = base + 2 + MAX_KNOTS
    if u <= coeffs[knots]:
        return coeffs[vals]
    for j in range(1, n):
        if u <= coeffs[knots + j]:
            u0 = coeffs[knots + j - 1]
            w = (u - u0) / (coeffs[knots + j] - u0)
            return coeffs[vals + j - 1] * (1.0 - w) + coeffs[vals + j] * w
    return coeffs[vals + n - 1]

