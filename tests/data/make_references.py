"""Regenerate the force-style references in this folder (run from the repo root):

    python tests/data/make_references.py

angle_fibre_bend.json: energies from the closed form E = K alpha^2/2 (alpha from atan2 of
the bond vectors) and forces by central finite differences of that energy: independent of
the plugin's analytic gradient.
"""

import json
from pathlib import Path

import numpy as np

K = 4669.895503627922  # EI/l of the paper's fibre, nJ/rad^2


def energy(x):
    e = 0.0
    for j in range(1, len(x) - 1):
        a, b = x[j - 1] - x[j], x[j + 1] - x[j]
        alpha = np.arctan2(np.linalg.norm(np.cross(a, b)), -(a @ b))
        e += 0.5 * K * alpha**2
    return e


def fd_forces(x, h=1e-7):
    f = np.zeros_like(x)
    for i in range(len(x)):
        for d in range(3):
            xp, xm = x.copy(), x.copy()
            xp[i, d] += h
            xm[i, d] -= h
            f[i, d] = -(energy(xp) - energy(xm)) / (2 * h)
    return f


def chain(angles, l=0.1, seed=0):
    rng = np.random.default_rng(seed)
    t = np.array([1.0, 0.0, 0.0])
    pts = [np.zeros(3)]
    for k in range(len(angles) + 1):
        pts.append(pts[-1] + l * t * (1 + 0.01 * rng.normal()))
        if k < len(angles):
            axis = np.cross(t, rng.normal(size=3))
            axis /= np.linalg.norm(axis)
            a = angles[k]
            t = t * np.cos(a) + np.cross(axis, t) * np.sin(a)
    return np.array(pts) + 0.4


CASES = {
    "near_straight": [1e-6, 2e-6],
    "small": [0.01, 0.03, 0.02],
    "breakage_range": [0.5, 0.3, 0.45],
    "large": [1.2, 2.0],
}

if __name__ == "__main__":
    out = {"style": "angle fibre/bend", "K": K, "units": "mm, uN, nJ", "cases": {}}
    for name, angles in CASES.items():
        x = chain(angles)
        h = 1e-9 if name == "near_straight" else 1e-7
        out["cases"][name] = {"positions": x.tolist(), "energy": energy(x), "forces": fd_forces(x, h).tolist()}
    path = Path(__file__).with_name("angle_fibre_bend.json")
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}")
