"""The matrix exponential of the plant's small matrices, with numpy alone, the same bits on
every machine.

Written by hand because importing scipy.linalg, whose ``expm`` the plant used, was a large part
of every ``tvc sim``'s start-up, for a few dozen exponentials of 7 x 7 matrices (docs/speed.md).
Its products and its linear solve are written out too (:func:`matmul`, :func:`_solve`): numpy's
``@`` and ``linalg.solve`` hand them to BLAS and LAPACK, whose kernels, chosen by CPU, sum in
another order on another machine (docs/testing.md, "Same results on every machine"). Here every
entry is a sum in a fixed order of elementwise products, each correctly rounded, which any
machine computes alike.

Scaling and squaring with a Pade approximant (Higham 2005), after balancing: the plant's
matrices are far from normal (in SI units the stiff shaft couples motor and nozzle angles with
entries a million times the spectral radius), and balancing by exact powers of two brings the
norm, and with it the number of squarings and their rounding errors, down to the spectral scale
(docs/model.md, The plant: more accurate than scipy's ``expm`` on these matrices).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ['expm', 'matmul']

# Higham (2005), "The scaling and squaring method for the matrix exponential revisited",
# SIAM J. Matrix Anal. Appl. 26(4), Table 2.3: the largest 1-norm for which the [m/m] Pade
# approximant is accurate to double precision, and the approximants' coefficients (eq. 2.8)
_THETA = ((3, 1.495585217958292e-2), (5, 2.539398330063230e-1), (7, 9.504178996162932e-1),
          (9, 2.097847961257068e0))
_THETA_13 = 5.371920351148152e0
_B = {
    3: (120.0, 60.0, 12.0, 1.0),
    5: (30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0),
    7: (17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0),
    9: (17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0,
        110880.0, 3960.0, 90.0, 1.0),
    13: (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
         129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
         40840800.0, 960960.0, 16380.0, 182.0, 1.0),
}


def expm(a) -> np.ndarray:
    """exp(A) of a square matrix, or of each of a stack of them (shape (..., n, n)): balanced
    (when that lowers its norm), then scaled and squared with a Pade approximant (Higham 2005,
    Algorithm 2.3). A stack is computed in one pass per approximant, each matrix exactly as a
    call of its own computes it (the plant's 63 matrices in a fraction of 63 calls)."""
    a = np.asarray(a, dtype=float)
    if a.ndim < 2 or a.shape[-1] != a.shape[-2]:
        raise ValueError(f'expm: a square matrix is needed, not shape {a.shape}')
    if not np.all(np.isfinite(a)):
        raise ValueError('expm: the matrix has non-finite entries')
    if a.size == 0:
        return np.zeros_like(a)
    stack = a.reshape((-1,) + a.shape[-2:])
    scale = _balancing(stack)
    balanced = stack * (1.0 / scale)[:, :, None] * scale[:, None, :]       # D^-1 A D
    use = _norms1(balanced) < _norms1(stack)
    out = _expm(np.where(use[:, None, None], balanced, stack))
    out[use] = out[use] * scale[use][:, :, None] * (1.0 / scale[use])[:, None, :]  # D exp D^-1
    return out.reshape(a.shape)


def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b of two stacks of matrices (..., n, k) and (..., k, m), each entry summed in the
    order of k: the same bits on every machine, unlike BLAS."""
    out = a[..., :, 0:1] * b[..., 0:1, :]
    for j in range(1, a.shape[-1]):
        out = out + a[..., :, j:j + 1] * b[..., j:j + 1, :]
    return out


def _norms1(stack: np.ndarray) -> np.ndarray:
    """The 1-norm of each matrix of a stack (its columns summed row by row, in order)."""
    b = np.abs(stack)
    total = b[..., 0, :]
    for i in range(1, b.shape[-2]):
        total = total + b[..., i, :]
    return np.max(total, axis=-1)


def _balancing(stack: np.ndarray) -> np.ndarray:
    """The diagonals D (k, n), in powers of two, that make each row and column of D^-1 A D
    about equal in norm, of each matrix of ``stack`` (Parlett and Reinsch 1969, as LAPACK's
    dgebal without permutations). Every matrix takes the steps it would take alone: a pass
    that changes nothing leaves a matrix as it was, so the others' further passes do not
    touch it."""
    k, n = stack.shape[0], stack.shape[-1]
    b = np.abs(stack)
    b[:, np.arange(n), np.arange(n)] = 0.0
    scale = np.ones((k, n))
    changed = np.ones(k, dtype=bool)
    while changed.any():
        changed[:] = False
        for i in range(n):
            c = np.zeros(k)
            r = np.zeros(k)
            for j in range(n):        # in the order of a sum of its own: the same roundings
                c += b[:, j, i]
                r += b[:, i, j]
            live = (c != 0.0) & (r != 0.0)
            total, f = c + r, np.ones(k)
            while (grow := live & (c < r / 2.0)).any():
                c[grow] *= 2.0
                r[grow] /= 2.0
                f[grow] *= 2.0
            while (shrink := live & (c >= r * 2.0)).any():
                c[shrink] /= 2.0
                r[shrink] *= 2.0
                f[shrink] /= 2.0
            update = live & (c + r < 0.95 * total)
            if update.any():
                changed |= update
                scale[update, i] *= f[update]
                b[update, :, i] *= f[update, None]
                b[update, i, :] /= f[update, None]
    return scale


def _expm(a: np.ndarray) -> np.ndarray:
    """exp of each matrix of the stack ``a`` (k, n, n): grouped by the approximant and the
    squarings their norms need, each group in one pass."""
    ident = np.eye(a.shape[-1])
    plans = [_plan(float(norm)) for norm in _norms1(a)]
    out = np.empty_like(a)
    for plan in set(plans):
        idx = [i for i, p in enumerate(plans) if p == plan]
        m, squarings = plan
        if m < 13:
            out[idx] = _pade(a[idx], m, ident)
            continue
        x = _pade13(a[idx] / 2.0 ** squarings, ident)
        for _ in range(squarings):
            x = matmul(x, x)
        out[idx] = x
    return out


def _plan(norm: float) -> tuple[int, int]:
    """(Pade degree, squarings) for a matrix of this 1-norm."""
    for m, theta in _THETA:
        if norm <= theta:
            return m, 0
    return 13, max(0, math.ceil(math.log2(norm / _THETA_13)))


def _solve(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """r_m = q_m(A)^-1 p_m(A), Higham's eq. (2.2): (v - u) x = v + u for each matrix of the
    stack, by Gaussian elimination with partial pivoting (as LAPACK's dgesv, in a fixed order
    of operations: LAPACK's blocked kernels are chosen by CPU)."""
    a = v - u
    x = v + u
    k, n = a.shape[0], a.shape[-1]
    rows = np.arange(k)
    for col in range(n):
        pivot = col + np.argmax(np.abs(a[:, col:, col]), axis=1)     # first of the largest
        for m in (a, x):                                               # swap rows col, pivot
            top = m[rows, col].copy()
            m[rows, col] = m[rows, pivot]
            m[rows, pivot] = top
        for r in range(col + 1, n):
            f = a[:, r, col] / a[:, col, col]
            a[:, r, col:] = a[:, r, col:] - f[:, None] * a[:, col, col:]
            x[:, r, :] = x[:, r, :] - f[:, None] * x[:, col, :]
    for r in range(n - 1, -1, -1):                                     # back substitution
        acc = x[:, r, :]
        for c in range(r + 1, n):
            acc = acc - a[:, r, c, None] * x[:, c, :]
        x[:, r, :] = acc / a[:, r, r, None]
    return x


def _pade(a: np.ndarray, m: int, ident: np.ndarray) -> np.ndarray:
    b = _B[m]
    a2 = matmul(a, a)
    power = ident
    odd = b[1] * ident
    even = b[0] * ident
    for k in range(1, m // 2 + 1):
        power = matmul(power, a2)
        odd = odd + b[2 * k + 1] * power
        even = even + b[2 * k] * power
    return _solve(matmul(a, odd), even)


def _pade13(a: np.ndarray, ident: np.ndarray) -> np.ndarray:
    b = _B[13]
    a2 = matmul(a, a)
    a4 = matmul(a2, a2)
    a6 = matmul(a4, a2)
    u = matmul(a, matmul(a6, b[13] * a6 + b[11] * a4 + b[9] * a2)
               + b[7] * a6 + b[5] * a4 + b[3] * a2 + b[1] * ident)
    v = (matmul(a6, b[12] * a6 + b[10] * a4 + b[8] * a2)
         + b[6] * a6 + b[4] * a4 + b[2] * a2 + b[0] * ident)
    return _solve(u, v)
