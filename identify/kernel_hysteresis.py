"""The hysteretic variable z of the Bouc-Wen family over a displacement increment (numba kernels).

dz/ds = A (1 - (1 - g + g sgn(ds z)) |z|^n), z normalised to [-1, 1] (Bouc-Wen with beta + gamma = A,
g = gamma / A). For n = 1 and 2 the update is the exact flow over the increment (exp, tanh/tan:
``z_flow1``, ``z_flow2``), otherwise backward Euler (``z_update``); ``z_step`` picks by n.
"""

from __future__ import annotations

import numpy as np

from pzdrig.numba_cache import cached_njit


@cached_njit(inline="always")
def _abs_pow(z, n):
    a = abs(z)
    if n == 2.0:
        return a * a
    if n == 1.0:
        return a
    return a ** n


@cached_njit
def z_update(z0, ds, big_a, gamma_frac, n):
    """Backward-Euler step of dz/ds = A (1 - (1 - g + g sgn(ds z)) |z|^n); returns (z1, dz1/dds)."""
    if ds == 0.0:
        return z0, big_a * (1.0 - _abs_pow(z0, n))
    for sign in (1.0, -1.0):
        k = big_a * ((1.0 - gamma_frac) + gamma_frac * sign)  # beta + gamma*sign
        z = z0 + ds * (big_a - k * _abs_pow(z0, n))
        if sign > 0.0 and z * ds < 0.0:
            z = 0.0
        for _ in range(6):
            p = _abs_pow(z, n)
            h = z - z0 - ds * (big_a - k * p)
            dp = n * p / z if z != 0.0 else (1.0 if n == 1.0 else 0.0)
            dh = 1.0 + ds * k * dp
            if dh < 1e-3:
                dh = 1e-3
            z_new = z - h / dh
            if abs(z_new - z) < 1e-12:
                z = z_new
                break
            z = z_new
        if (z * ds >= 0.0) == (sign > 0.0) or sign < 0.0:
            # |z| <= 1 holds for the exact flow from any |z0| <= 1; clamp a diverged Newton iterate
            z = min(max(z, -1.0), 1.0)
            p = _abs_pow(z, n)
            g = big_a - k * p
            dp = n * p / z if z != 0.0 else 0.0
            dz_dds = g / max(1.0 + ds * k * dp, 1e-3)
            return z, dz_dds
    return z0, 0.0


@cached_njit
def _loading_flow(z0, s, big_a):
    """dz/ds = A (1 - z^2), z0 in (-1, 1) after a sign change or z0 >= 0, s >= 0: exact (tanh)."""
    zc = min(max(z0, -1.0 + 1e-15), 1.0 - 1e-15)
    return np.tanh(np.arctanh(zc) + big_a * s)


@cached_njit
def z_flow2(z0, ds, big_a, gamma_frac):
    """Exact flow of dz/ds = A (1 - (1 - g + g sgn(ds z)) z^2) (n = 2) over ds; returns (z1, dz/ds at z1).

    Loading (ds z >= 0): z = tanh(atanh z0 + A s). Unloading (ds z < 0) with K = A (1 - 2 g):
    tanh (K > 0), tan (K < 0) or linear (K = 0) until z crosses zero, then loading.
    """
    if ds == 0.0:
        return z0, big_a * (1.0 - z0 * abs(z0))
    sign = 1.0 if ds > 0.0 else -1.0
    s = abs(ds)
    z = z0 * sign  # mirror so that the step is a positive increment
    k = big_a * (1.0 - 2.0 * gamma_frac)
    if z < 0.0:  # unloading: dz/ds = A - K z^2
        if k < 0.0:
            q = np.sqrt(-k / big_a)
            rate = np.sqrt(-big_a * k)
            s_zero = -np.arctan(z * q) / rate
            if s < s_zero:
                z1 = np.tan(np.arctan(z * q) + rate * s) / q
                return z1 * sign, big_a - k * z1 * z1
        elif k > 0.0:
            zs = np.sqrt(big_a / k)
            rate = np.sqrt(big_a * k)
            zc = max(z / zs, -1.0 + 1e-15)
            s_zero = -np.arctanh(zc) / rate
            if s < s_zero:
                z1 = zs * np.tanh(np.arctanh(zc) + rate * s)
                return z1 * sign, big_a - k * z1 * z1
        else:
            s_zero = -z / big_a
            if s < s_zero:
                z1 = z + big_a * s
                return z1 * sign, big_a
        s = s - s_zero
        z = 0.0
    z1 = _loading_flow(z, s, big_a)
    return z1 * sign, big_a * (1.0 - z1 * z1)


@cached_njit
def z_flow1(z0, ds, big_a, gamma_frac):
    """Exact flow for n = 1: loading z = 1 - (1 - z0) exp(-A s); unloading (K = A (1 - 2 g))
    z = (z0 + A/K) exp(K s) - A/K (linear if K = 0) until z crosses zero."""
    if ds == 0.0:
        return z0, big_a * (1.0 - abs(z0))
    sign = 1.0 if ds > 0.0 else -1.0
    s = abs(ds)
    z = z0 * sign
    k = big_a * (1.0 - 2.0 * gamma_frac)
    if z < 0.0:
        if abs(k) > 1e-12 * big_a:
            s_zero = np.log(big_a / (big_a + k * z)) / k
            if s < s_zero:
                z1 = (z + big_a / k) * np.exp(k * s) - big_a / k
                return z1 * sign, big_a + k * z1
        else:
            s_zero = -z / big_a
            if s < s_zero:
                return (z + big_a * s) * sign, big_a
        s = s - s_zero
        z = 0.0
    z1 = 1.0 - (1.0 - min(z, 1.0)) * np.exp(-big_a * s)
    return z1 * sign, big_a * (1.0 - z1)


@cached_njit
def z_step(z0, ds, big_a, gamma_frac, n):
    """z after a displacement increment ds, and dz/ds there: exact for n = 1 and 2, backward Euler otherwise."""
    if n == 2.0:
        return z_flow2(z0, ds, big_a, gamma_frac)
    if n == 1.0:
        return z_flow1(z0, ds, big_a, gamma_frac)
    return z_update(z0, ds, big_a, gamma_frac, n)

