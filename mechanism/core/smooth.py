"""Smooth minimum and maximum by log-sum-exp: the one implementation behind the frequency,
clearance and objective bounds.

smooth_min(x, T) = -T log(sum(exp(-x / T))) lies below min(x) by at most T ln(n), and
smooth_max(x, T) = T log(sum(exp(x / T))) above max(x) by at most T ln(n) (n the number of
entries reduced); both are symmetric in the entries, so their derivatives are exact where
entries tie. T carries the entries' unit (Hz, mm, ...).
"""

import jax
import jax.numpy as jnp


def smooth_min(x, temperature, axis=None):
    """-T log(sum(exp(-x / T))) over `axis` (None: every entry), in x's unit: a lower bound of
    the minimum, by at most T ln(n)."""
    return -temperature * jax.nn.logsumexp(-jnp.asarray(x) / temperature, axis=axis)


def smooth_max(x, temperature, axis=None):
    """T log(sum(exp(x / T))) over `axis` (None: every entry), in x's unit: an upper bound of
    the maximum, by at most T ln(n)."""
    return temperature * jax.nn.logsumexp(jnp.asarray(x) / temperature, axis=axis)
