"""Coefficients of the piecewise erf of web/src/neural.js (printed as JavaScript).

erf(x) for 0 <= x < X0 is x * P(x^2) with the Taylor coefficients of erf; for X0 <= x < XMAX it is
a polynomial in u = x - c on intervals of width H centred at c, each the interpolant of erf at
Chebyshev nodes, computed with mpmath at 60 digits and rounded to binary64; for x >= XMAX erf(x)
rounds to 1. Run: python web/test/tools/gen_erf.py
"""

from __future__ import annotations

import mpmath as mp

mp.mp.dps = 60
X0 = mp.mpf("0.5")
XMAX = 6
H = mp.mpf("0.25")
TAYLOR = 12
DEG = 11


def taylor() -> list[float]:
    """c_n of erf(x) = x * sum c_n x^(2n)."""
    two = 2 / mp.sqrt(mp.pi)
    return [float(two * (-1) ** n / (mp.factorial(n) * (2 * n + 1))) for n in range(TAYLOR)]


def interval(c) -> list[float]:
    """Monomial coefficients in u of the degree-DEG Chebyshev interpolant of erf(c + u)."""
    n = DEG + 1
    h = H / 2
    nodes = [h * mp.cos(mp.pi * (k + mp.mpf(1) / 2) / n) for k in range(n)]
    # Solve the Vandermonde system at 60 digits (well within its condition number).
    a = mp.matrix([[u ** j for j in range(n)] for u in nodes])
    b = mp.matrix([mp.erf(c + u) for u in nodes])
    return [float(v) for v in mp.lu_solve(a, b)]


def check(t, pieces) -> float:
    """Largest relative error of the rounded coefficients' polynomial (exact evaluation)."""
    worst = mp.mpf(0)
    for i in range(2001):
        x = XMAX * mp.mpf(i) / 2000
        if x < X0:
            y = x * sum(mp.mpf(c) * x ** (2 * k) for k, c in enumerate(t))
        elif x < XMAX:
            j = int((x - X0) / H)
            cc = X0 + H * j + H / 2
            y = sum(mp.mpf(c) * (x - cc) ** k for k, c in enumerate(pieces[j]))
        else:
            y = mp.mpf(1)
        ref = mp.erf(x)
        if ref:
            worst = max(worst, abs(y - ref) / ref)
    return float(worst)


def main() -> None:
    t = taylor()
    m = int((XMAX - X0) / H)
    pieces = [interval(X0 + H * j + H / 2) for j in range(m)]
    print(f"// max relative error of the coefficients (exact arithmetic): {check(t, pieces):.2e}")
    print(f"const ERF_TAYLOR = new Float64Array([{', '.join(repr(c) for c in t)}]);")
    print("const ERF_PIECES = new Float64Array([")
    for p in pieces:
        print("  " + ", ".join(repr(c) for c in p) + ",")
    print("]);")


if __name__ == "__main__":
    main()
