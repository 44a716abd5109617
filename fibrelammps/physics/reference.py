"""Independent numpy references for the discrete fibre model (used by the validation tests
and the benchmarks): discrete beam theory for a bead chain with elastic joints."""

from __future__ import annotations

import numpy as np


def cantilever_tip(n_beads: int, segment_length: float, K: float, load: float, moment_law=None,
                   tol: float = 1e-13) -> np.ndarray:
    """Equilibrium of a discrete cantilever under a dead transverse tip load.

    Beads 0 and 1 are clamped along +x; joints at beads 1..N-2 carry M = moment_law(alpha)
    (default K*alpha); a load ``load`` (uN) along +y acts on bead N-1; bonds inextensible.

    Returns
    -------
    (N, 2) array of bead positions (mm).
    """
    law = moment_law or (lambda a: K * a)
    nb = n_beads - 1
    phi = np.zeros(nb)  # bond angles, phi[0] = 0 (clamped)
    for _ in range(100000):
        x = np.concatenate([[0.0], np.cumsum(segment_length * np.cos(phi))])
        new = phi.copy()
        for j in range(1, nb):
            arm = x[-1] - x[j]  # lever arm of the tip load about joint j
            # invert the moment law for the joint angle (monotone): bisection
            target = load * arm
            lo, hi = 0.0, np.pi
            for _ in range(80):
                mid = 0.5 * (lo + hi)
                if law(mid) < abs(target):
                    lo = mid
                else:
                    hi = mid
            new[j] = new[j - 1] + np.sign(target) * 0.5 * (lo + hi)
        if np.max(np.abs(new - phi)) < tol:
            phi = new
            break
        phi = 0.5 * phi + 0.5 * new  # damped fixed point
    x = np.concatenate([[0.0], np.cumsum(segment_length * np.cos(phi))])
    y = np.concatenate([[0.0], np.cumsum(segment_length * np.sin(phi))])
    return np.column_stack([x, y])


def cantilever_linear_tip(n_beads: int, segment_length: float, EI: float, load: float) -> float:
    """Small-load tip deflection of the discrete cantilever: (P l^3/EI) sum_{k=1}^{N-2} k^2."""
    k = np.arange(1, n_beads - 1)
    return load * segment_length**3 / EI * float(np.sum(k**2))


def bending_operator(n_beads: int) -> np.ndarray:
    """C^T C with C the (N-2) x N second-difference matrix (joint angle ~ C y / l)."""
    C = np.zeros((n_beads - 2, n_beads))
    for j in range(n_beads - 2):
        C[j, j:j + 3] = [1.0, -2.0, 1.0]
    return C.T @ C


def lowest_bending_mode(n_beads: int, segment_length: float, K: float, zeta: float):
    """Decay rate (1/s) and shape of the slowest transverse bending mode of a free chain.

    Linearised overdamped dynamics zeta dy/dt = -(K/l^2) C^T C y; the two zero modes
    (translation, rotation) are skipped.
    """
    w, v = np.linalg.eigh(bending_operator(n_beads))
    k = 2  # first two eigenvalues are zero
    return K * w[k] / (zeta * segment_length**2), v[:, k]


def chain_energy_forces(x: np.ndarray, K: float, k_bond: float, l: float):
    """Energy and forces of an open chain: E = K/2 sum alpha^2 + k/2 sum (r - l)^2."""
    b = x[1:] - x[:-1]
    r = np.linalg.norm(b, axis=1)
    e = 0.5 * k_bond * np.sum((r - l) ** 2)
    f = np.zeros_like(x)
    fb = (k_bond * (r - l) / r)[:, None] * b
    f[:-1] += fb
    f[1:] -= fb
    d1 = -b[:-1]  # from joint to previous bead
    d2 = b[1:]  # from joint to next bead
    r1, r2 = r[:-1], r[1:]
    c = np.einsum("ij,ij->i", d1, d2) / (r1 * r2)
    s = np.linalg.norm(np.cross(d1, d2), axis=1) / (r1 * r2)
    alpha = np.arctan2(s, -c)
    e += 0.5 * K * np.sum(alpha**2)
    ratio = np.where(alpha < 1e-4, 1 + alpha**2 / 6, alpha / np.maximum(s, 1e-300))
    a = (K * ratio)[:, None]
    f1 = a * (c[:, None] * d1 / (r1**2)[:, None] - d2 / (r1 * r2)[:, None])
    f3 = a * (c[:, None] * d2 / (r2**2)[:, None] - d1 / (r1 * r2)[:, None])
    f[:-2] += f1
    f[2:] += f3
    f[1:-1] -= f1 + f3
    return e, f


def relax_chain(x0: np.ndarray, K: float, k_bond: float, l: float, zeta: float, times: np.ndarray) -> np.ndarray:
    """Overdamped relaxation zeta dx/dt = F(x) of a free chain, by an implicit stiff solver."""
    from scipy.integrate import solve_ivp

    shape = x0.shape

    def rhs(_t, y):
        return chain_energy_forces(y.reshape(shape), K, k_bond, l)[1].ravel() / zeta

    sol = solve_ivp(rhs, (0.0, float(times[-1])), x0.ravel(), t_eval=times, method="LSODA", rtol=1e-10, atol=1e-13)
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol.y.T.reshape(len(times), *shape)
