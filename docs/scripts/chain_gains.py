#!/usr/bin/env python3
"""The gains of the generated chains' law at t = 0 (docs/payload-and-size.md, "The m = 4 design").

For a chain of m integrators x'_j = x_{j+1}, x'_m = b·v (b: the dead zone's slope, 1.2 to the
right in the generated plants), with θ = 0 and ε̂ = 0 (the initial estimates) the law of
spec/tong-li.md §4 is linear in (y, x̂, y_r, …, y_r^(m)). This builds α_1 … α_m exactly as the
law does (H_j the derivative of α_{j-1} along the known field), in 40-digit arithmetic, and prints
per design: a_j = ∂α_j/∂y, G_j = c_j + (3/2 + τ/2)a_{j-1}² + τ/2, ∂v/∂y, the closed loop's
eigenvalues (plant and observer, b = 1.2) and |e/y_r| at ω = 1 rad/s (the reference's frequency).

Usage: python3 docs/scripts/chain_gains.py   (needs mpmath)
"""
from math import comb

import mpmath as mp

mp.mp.dps = 40


def observer(m, p):
    """k_1..k_m of (s + p)^m."""
    return [comb(m, j) * p**j for j in range(1, m + 1)]


def law(m, c, tau, k):
    """v = α_m as coefficients over [y, x̂_1..x̂_m, y_r, y_r', …, y_r^(m)]; a_j; G_j."""
    n, r = 2 * m + 2, m + 1
    alpha = [mp.mpf(0)] * n
    alpha[0], alpha[r], alpha[r + 1] = -(c[0] + 1), c[0] + 1, mp.mpf(1)
    chi_prev = [mp.mpf(0)] * n
    chi_prev[0], chi_prev[r] = mp.mpf(1), mp.mpf(-1)
    a, g = [alpha[0]], []
    for j in range(2, m + 1):
        ay = alpha[0]
        chi = [-x for x in alpha]
        chi[j] += 1  # χ_j = x̂_j - α_{j-1}
        h = [mp.mpf(0)] * n
        h[0] += k[j - 1]
        h[1] -= k[j - 1]
        h[2] -= ay  # a_y·x̂_2 stands for a_y·y'
        for q in range(1, j):  # ∂α/∂x̂_q · (x̂_{q+1} + k_q (y - x̂_1))
            co = alpha[q]
            h[q + 1] -= co
            h[0] -= co * k[q - 1]
            h[1] += co * k[q - 1]
        for q in range(m):  # ∂α/∂y_r^(q) · y_r^(q+1)
            h[r + q + 1] -= alpha[r + q]
        gj = c[j - 1] + (mp.mpf(3) / 2 + mp.mpf(tau) / 2) * ay**2 + mp.mpf(tau) / 2
        alpha = [-chi_prev[i] - gj * chi[i] - h[i] for i in range(n)]
        chi_prev = chi
        g.append(gj)
        if j < m:
            a.append(alpha[0])
    return alpha, a, g


def closed_loop(m, v, k, b, s=None):
    """The plant + observer matrix; with s, also the response of y to y_r = e^{st}."""
    n, r = 2 * m, m + 1
    A, B = mp.zeros(n, n), mp.zeros(n, 1)
    rv = sum(v[r + q] * s**q for q in range(m + 1)) if s is not None else 0
    for q in range(m - 1):
        A[q, q + 1] = 1
    for row, gain in ((m - 1, b), (n - 1, 1)):
        A[row, 0] += gain * v[0]
        for q in range(m):
            A[row, m + q] += gain * v[q + 1]
        B[row] += gain * rv
    for q in range(m):
        if q < m - 1:
            A[m + q, m + q + 1] += 1
        A[m + q, 0] += k[q]
        A[m + q, m] -= k[q]
    return A, B


def report(name, m, c, tau, p, b=mp.mpf("1.2")):
    k = observer(m, p)
    v, a, g = law(m, [mp.mpf(c)] * m, tau, k)
    A, _ = closed_loop(m, v, k, b)
    ev = sorted(mp.eig(A, left=False, right=False), key=lambda z: mp.re(z))
    s = mp.mpc(0, 1)
    A, B = closed_loop(m, v, k, b, s)
    x = mp.lu_solve(s * mp.eye(2 * m) - A, B)
    fmt = lambda xs: ", ".join(mp.nstr(x, 3) for x in xs)
    print(f"{name}: m = {m}, c = {c}, tau = {tau}, observer (s + {p})^{m}, b = {b}")
    print(f"  a_j = {fmt(a)};  G_j = {fmt(g)};  dv/dy = {mp.nstr(v[0], 3)}")
    print(f"  slowest eigenvalue {mp.nstr(mp.re(ev[-1]), 3)}, fastest {mp.nstr(mp.re(ev[0]), 3)};"
          f"  |e/y_r| at 1 rad/s = {mp.nstr(abs(x[0] - 1), 3)}")


if __name__ == "__main__":
    report("m <= 3 gains", 3, 3, 1, 4)
    report("m <= 3 gains", 4, 3, 1, 4)
    for p in (0.5, 1, 2, 4):
        report("m = 4 design family", 4, "0.01", "0.1", p)
