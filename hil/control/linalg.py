"""Small dense linear algebra on plain lists for the per-cycle path (no numpy temporaries)."""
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
    rn = range(len(x))
    return [sum(row[j] * x[j] for j in rn) for row in a]


def tmatvec(a: list[list[float]], x: list[float]) -> list[float]:
    """A^T x (plain lists)."""
    if len(x) == 2:
        r0, r1 = a
        return [r0[0] * x[0] + r1[0] * x[1], r0[1] * x[0] + r1[1] * x[1]]
    rn = range(len(x))
    return [sum(a[j][i] * x[j] for j in rn) for i in rn]


def frobenius2(a: list[list[float]]) -> float:
    """Sum of the squared entries."""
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
        piv = max(range(col, n), key=lambda r: abs(m[r][col]))
        if m[piv][col] == 0.0:
            return None
        m[col], m[piv] = m[piv], m[col]
        inv = 1.0 / m[col][col]
        m[col] = [x * inv for x in m[col]]
        for r in range(n):
            if r != col and m[r][col] != 0.0:
                f = m[r][col]
                m[r] = [x - f * y for x, y in zip(m[r], m[col])]
    return [row[n:] for row in m]
