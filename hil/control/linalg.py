"""Small dense linear algebra on plain lists for the per-cycle path (no numpy temporaries).

The 3-DOF cases (Fig 11's arm) sum the same products with ``sum()`` over a tuple instead of a
generator: the same floats (on CPython >= 3.12 too, where ``sum()`` of floats is compensated),
without a generator frame per element.
"""
from __future__ import annotations


def clip(x: float, b: float) -> float:
    """``max(-b, min(b, x))``, the same float (NaN and signed zeros included: min and max keep their
    first argument unless the next one compares less / greater), without the builtins' argument
    parsing (~0.25 us each on CPython 3.11, the per-cycle path's largest single cost)."""
    m = x if x < b else b
    return m if m > -b else -b


def matvec(a: list[list[float]], x: list[float]) -> list[float]:
    """A x (plain lists; the 2-DOF case written out: the per-cycle path)."""
    if len(x) == 2:
        r0, r1 = a
        return [r0[0] * x[0] + r0[1] * x[1], r1[0] * x[0] + r1[1] * x[1]]
    if len(x) == 3:
        x0, x1, x2 = x
        r0, r1, r2 = a
        return [sum((r0[0] * x0, r0[1] * x1, r0[2] * x2)), sum((r1[0] * x0, r1[1] * x1, r1[2] * x2)),
                sum((r2[0] * x0, r2[1] * x1, r2[2] * x2))]
    rn = range(len(x))
    return [sum(row[j] * x[j] for j in rn) for row in a]


def tmatvec(a: list[list[float]], x: list[float]) -> list[float]:
    """A^T x (plain lists)."""
    if len(x) == 2:
        r0, r1 = a
        return [r0[0] * x[0] + r1[0] * x[1], r0[1] * x[0] + r1[1] * x[1]]
    if len(x) == 3:
        x0, x1, x2 = x
        r0, r1, r2 = a
        return [sum((r0[0] * x0, r1[0] * x1, r2[0] * x2)), sum((r0[1] * x0, r1[1] * x1, r2[1] * x2)),
                sum((r0[2] * x0, r1[2] * x1, r2[2] * x2))]
    rn = range(len(x))
    return [sum(a[j][i] * x[j] for j in rn) for i in rn]


def frobenius2(a: list[list[float]]) -> float:
    """Sum of the squared entries."""
    if len(a) == 3:
        (p, q, r), (s, t, u), (v, w, z) = a
        return sum((p * p, q * q, r * r, s * s, t * t, u * u, v * v, w * w, z * z))
    return sum(v * v for row in a for v in row)


def invert(a: list[list[float]]) -> list[list[float]] | None:
    """Inverse of a small square matrix (plain lists), None when singular."""
    n = len(a)
    if n == 1:
        return None if a[0][0] == 0.0 else [[1.0 / a[0][0]]]
    if n == 2:
        (p, q), (r, s) = a
        det = p * s - q * r
        if det == 0.0:
            return None
        inv = 1.0 / det
        return [[s * inv, -q * inv], [-r * inv, p * inv]]
    m = [list(row) + [1.0 if i == j else 0.0 for j in range(n)] for i, row in enumerate(a)]
    for col in range(n):
        piv, big = col, abs(m[col][col])        # the first row of the largest |pivot|, as max() picks it
        for r in range(col + 1, n):
            v = abs(m[r][col])
            if v > big:
                piv, big = r, v
        if m[piv][col] == 0.0:
            return None
        m[col], m[piv] = m[piv], m[col]
        pr = m[col]
        inv = 1.0 / pr[col]
        # scale the pivot row, clear the column in the others: only the columns right of ``col``
        # (the ones left of it, and ``col`` itself, are never read again: the same result)
        rest = range(col + 1, 2 * n)
        for k in rest:
            pr[k] = pr[k] * inv
        for r in range(n):
            row = m[r]
            f = row[col]
            if r != col and f != 0.0:
                for k in rest:
                    row[k] = row[k] - f * pr[k]
    return [row[n:] for row in m]
