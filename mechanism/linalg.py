"""Small dense and block-tridiagonal linear solves written as plain array operations.

XLA's LU on many tiny systems costs tens of microseconds each on a CPU; these unrolled,
pivot-free eliminations vectorise over batch axes instead. They are meant for symmetric
positive-definite systems (stiffness matrices of clamped structures), where no pivoting is needed.
"""

import jax
import jax.numpy as jnp


def spd_solve(a, b):
    """Solves a x = b by Gauss-Jordan elimination without pivoting (a SPD), unrolled.

    Args:
        a: (n, n) matrix, n small (it is unrolled).
        b: (n, r) right-hand sides.
    """
    n = a.shape[-1]
    m = jnp.concatenate([a, b], axis=-1)
    eye = jnp.eye(n)
    for k in range(n):  # masks, not scatters: they stay elementwise under vmap
        row = m[k] / m[k, k]
        col = m[:, k] * (1.0 - eye[k])
        m = m - col[:, None] * row[None, :]
        m = m + eye[k][:, None] * (row - m[k])[None, :]
    return m[:, n:]


def block_tridiagonal_solve(diag, upper, rhs):
    """Solves a symmetric block-tridiagonal system by block elimination along the chain.

    Args:
        diag: (m, k, k) diagonal blocks A_ii.
        upper: (m - 1, k, k) blocks A_i,i+1 (A_i+1,i = A_i,i+1^T).
        rhs: (m, k, r) right-hand sides.

    Returns:
        (m, k, r) solution.
    """
    m, k = diag.shape[0], diag.shape[1]
    upper_padded = jnp.concatenate([upper, jnp.zeros((1, k, k))], axis=0)
    lower_prev = jnp.concatenate([jnp.zeros((1, k, k)), upper], axis=0)  # A_i-1,i

    def forward(carry, blocks):
        c_prev, z_prev = carry
        d, u, l, b = blocks
        s = d - l.T @ c_prev
        y = spd_solve(s, jnp.concatenate([u, b - l.T @ z_prev], axis=-1))
        c, z = y[:, :k], y[:, k:]
        return (c, z), (c, z)

    init = (jnp.zeros((k, k)), jnp.zeros((k, rhs.shape[-1])))
    unroll = m <= 16  # short chains: unrolled, no loop overhead
    _, (c, z) = jax.lax.scan(forward, init, (diag, upper_padded, lower_prev, rhs), unroll=unroll)

    def backward(x_next, blocks):
        c_i, z_i = blocks
        x = z_i - c_i @ x_next
        return x, x

    _, x = jax.lax.scan(backward, jnp.zeros_like(z[0]), (c, z), reverse=True, unroll=unroll)
    return x
