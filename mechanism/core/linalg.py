"""Small dense and block-tridiagonal linear solves written as plain array operations.

XLA's LU on many tiny systems costs tens of microseconds each on a CPU; these eliminations
vectorise over batch axes instead. The unpivoted ones are unrolled and meant for symmetric
positive-definite systems (stiffness matrices of clamped structures), where no pivoting is needed.
"""

import jax
import jax.numpy as jnp


def spd_solve(a, b):
    """Solves a x = b by Gauss-Jordan elimination without pivoting (a SPD), unrolled.

    The system is first scaled symmetrically to a unit diagonal (D a D y = D b, x = D y,
    D = |diag(a)|^-1/2, 1 where a diagonal entry is 0): stiffness blocks mix N/mm and N*mm/rad
    entries five orders apart, and unscaled the elimination's round-off was measured to make a
    condensed platform stiffness noisy at 1e-11 of its size (7e-5 N*mm/rad); scaled, 1.5e-15
    (1e-8 N*mm/rad).

    Args:
        a: (n, n) matrix, n small (it is unrolled).
        b: (n, r) right-hand sides.
    """
    diag = jnp.abs(jnp.diagonal(a))
    d = 1.0 / jnp.sqrt(jnp.where(diag > 0, diag, 1.0))   # a stays finite if indefinite
    x = gauss_jordan(d[:, None] * a * d[None, :], d[:, None] * b)
    return d[:, None] * x


def gauss_jordan(a, b):
    """x with a x = b by unpivoted Gauss-Jordan elimination, unrolled (a (n, n), b (n, r); the
    units of x are those of b over a's). For small, well-scaled systems (`spd_solve` scales)."""
    n = a.shape[-1]
    m = jnp.concatenate([a, b], axis=-1)
    eye = jnp.eye(n)
    for k in range(n):  # one rank-one update per pivot, no scatters: elementwise under vmap
        row = m[k] / m[k, k]
        # rows i != k lose m_ik row; row k (m_kk row) becomes row: m_i - (m_ik - delta_ik) row
        m = m - (m[:, k] - eye[k])[:, None] * row[None, :]
    return m[:, n:]


def _row(m, k):
    return jax.lax.dynamic_index_in_dim(m, k, axis=0, keepdims=False)


def _column(m, k):
    return jax.lax.dynamic_index_in_dim(m, k, axis=1, keepdims=False)


def _entry(v, k):
    return jax.lax.dynamic_index_in_dim(v, k, axis=0, keepdims=False)


def small_solve(a, b):
    """Solves a x = b by Gauss-Jordan elimination with partial pivoting (a small, general,
    non-singular): no LAPACK call and no pivot-permutation loop, which for a 6x6 system cost more
    than the arithmetic (measured in the mechanism solves). The row operations act on a and b
    separately, so the solve is linear in b and transposable (reverse-mode derivatives). A loop
    over the pivots (`lax.fori_loop`, a scan), compiled once rather than n times: measured on 2
    cores, the first inverse's Newton program 9729 -> 8894 HLO instructions, its compile 0.2 s
    shorter, the batched inverse as fast (0.140 against 0.130-0.144 ms per pose; `gauss_jordan`
    as a loop inside the condensation's scan made it 20 % slower, so it stays unrolled).

    Args:
        a: (n, n) matrix.
        b: (n,) or (n, r) right-hand sides.
    """
    vector = b.ndim == 1
    n = a.shape[-1]
    rows = jnp.arange(n)

    def pivot(k, ax):
        a, x = ax
        # Bring the largest remaining entry of column k to row k (a swap by masks, no gather).
        p = jnp.argmax(jnp.where(rows >= k, jnp.abs(_column(a, k)), -1.0))
        swap, here = (rows == p)[:, None], (rows == k)[:, None]
        a_p = jnp.sum(jnp.where(swap, a, 0.0), axis=0)
        x_p = jnp.sum(jnp.where(swap, x, 0.0), axis=0)
        a = jnp.where(here, a_p[None, :], jnp.where(swap, _row(a, k)[None, :], a))
        x = jnp.where(here, x_p[None, :], jnp.where(swap, _row(x, k)[None, :], x))
        factor = (_column(a, k) - (rows == k))[:, None]
        pivot = _entry(a_p, k)
        return a - factor * (a_p / pivot)[None, :], x - factor * (x_p / pivot)[None, :]

    x = jax.lax.fori_loop(0, n, pivot, (a, b[:, None] if vector else b))[1]
    return x[:, 0] if vector else x


def chain_factor(diag, upper):
    """Block elimination of nodes 0 .. m-1 of a symmetric block-tridiagonal chain onto its last
    node m (a Schur complement swept along the chain).

    Args:
        diag: (m + 1, k, k) diagonal blocks A_ii (A_mm: the retained node's).
        upper: (m, k, k) blocks A_i,i+1.

    Returns:
        The retained node's condensed matrix (k, k) and the factors of the eliminated nodes:
        S_i^-1 (m, k, k) and C_i = S_i^-1 A_i,i+1 (m, k, k), S_i the partly condensed A_ii.
    """
    k = diag.shape[-1]
    eye = jnp.eye(k)

    def step(s, blocks):
        u, d_next = blocks
        y = spd_solve(s, jnp.concatenate([u, eye], axis=-1))
        c, s_inv = y[:, :k], y[:, k:]
        return d_next - u.T @ c, (s_inv, c)

    # A loop (not unrolled like the sweeps below): its body, a 6x6 elimination with 12 right-hand
    # sides, is most of the condensation's compile time; measured as fast at run time.
    s, (s_inv, c) = jax.lax.scan(step, diag[0], (upper, diag[1:]))
    return s, s_inv, c


def chain_reduce(s_inv, c, rhs):
    """Right-hand sides (m + 1, k, r) through the elimination of `chain_factor`: the retained
    node's condensed right-hand side (k, r) and the eliminated nodes' z_i = S_i^-1 b~_i (m, k, r)."""

    def step(b, blocks):
        s_inv_i, c_i, b_next = blocks
        z = s_inv_i @ b
        return b_next - c_i.T @ b, z

    b, z = jax.lax.scan(step, rhs[0], (s_inv, c, rhs[1:]), unroll=_unroll(c))
    return b, z


def chain_back(c, z, x_last):
    """Back-substitution: the eliminated nodes' unknowns x_i = z_i - C_i x_i+1 (m, k, ...) from
    the retained node's x_last (k, ...)."""

    def step(x_next, blocks):
        c_i, z_i = blocks
        x = z_i - c_i @ x_next
        return x, x

    _, x = jax.lax.scan(step, x_last, (c, z), reverse=True, unroll=_unroll(c))
    return x


def _unroll(blocks):
    return blocks.shape[0] <= 24  # short chains: unrolled, no loop overhead


def _rounds(n: int):
    """The round-robin schedule of the n (n - 1) / 2 index pairs of an even n: n - 1 rounds of
    n / 2 disjoint pairs (p < q), (n - 1, n / 2, 2)."""
    players = list(range(n))
    out = []
    for _ in range(n - 1):
        out.append([sorted((players[i], players[n - 1 - i])) for i in range(n // 2)])
        players = [players[0], players[-1], *players[1:-1]]
    return out


def jacobi_eigh(a, sweeps: int = 6):
    """Eigenvalues (n,) ascending and orthonormal eigenvectors (n, n) (columns) of a small
    symmetric matrix (n even) by Jacobi rotations, `sweeps` sweeps of the n (n - 1) / 2 pairs in
    n - 1 rounds of n / 2 disjoint pairs, whose rotations commute and are applied together (the
    parallel ordering: Golub and Van Loan, Matrix Computations, 4th ed., sec. 8.5.5). Plain array
    operations, no LAPACK call, so it runs under vmap in any program (see `modes._MODES` on LAPACK
    kernels under vmap). Convergence is quadratic: a 6x6 matrix reaches round-off in 5-6 sweeps.
    Also returns the off-diagonal part's Frobenius norm relative to the matrix's (the solve's
    residual). No derivatives (`symmetric_eigenvalues` adds them)."""
    a = jax.lax.stop_gradient(0.5 * (a + a.T))
    n = a.shape[-1]
    if n % 2:
        raise ValueError(f"jacobi_eigh needs an even size, got {n}")
    rounds = jnp.asarray(_rounds(n))                                       # (n - 1, n / 2, 2)
    eye = jnp.eye(n)

    def rotate(k, carry):
        m, v = carry
        pq = rounds[k % (n - 1)]
        p, q = pq[:, 0], pq[:, 1]
        app, aqq, apq = m[p, p], m[q, q], m[p, q]
        small = jnp.abs(apq) <= 1e-300
        tau = (aqq - app) / (2.0 * jnp.where(small, 1.0, apq))
        t = jnp.sign(tau + (tau == 0)) / (jnp.abs(tau) + jnp.sqrt(1.0 + tau**2))
        t = jnp.where(small, 0.0, t)
        c = 1.0 / jnp.sqrt(1.0 + t**2)
        rot = eye.at[p, p].set(c).at[q, q].set(c).at[p, q].set(t * c).at[q, p].set(-t * c)
        return rot.T @ m @ rot, v @ rot

    m, v = jax.lax.fori_loop(0, sweeps * (n - 1), rotate, (a, eye))
    w = jnp.diagonal(m)
    order = jnp.argsort(w)
    off = jnp.sqrt(jnp.sum((m - jnp.diag(w)) ** 2) / jnp.maximum(jnp.sum(a**2), 1e-300))
    return w[order], v[:, order], off


def symmetric_eigenvalues(a, sweeps: int = 6):
    """The eigenvalues (n,) ascending of a small symmetric matrix (`jacobi_eigh`: no LAPACK)
    with the first-order derivatives v_i^T da v_i: exact for simple eigenvalues, and for a
    symmetric function of a repeated group (its sum, a smooth minimum over it)."""
    a = 0.5 * (a + a.T)
    w, v, _ = jacobi_eigh(a, sweeps)
    return w + jnp.einsum("ni,nm,mi->i", v, a - jax.lax.stop_gradient(a), v)
