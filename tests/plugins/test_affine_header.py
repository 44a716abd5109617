"""plugins/common/fibre_affine.h: the distortion bound of the box's affine map, against numpy's SVD.

The contact style's pair list and the implicit fix's re-neighbouring both decide, from the box
map H = h h_ref^-1 alone, how far a distance can have changed since their reference:
(1 - eps) r <= |H r| <= (1 + eps) r. eps must never be below the true bound (a pair could be
missed), and it should not be far above it (a simple shear by gamma changes distances by gamma/2,
not by |H - I|_F = gamma: the rebuilds come half as often)."""

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

HEADER = Path(__file__).resolve().parents[2] / "plugins" / "common" / "fibre_affine.h"
CXX = shutil.which("g++") or shutil.which("c++")
pytestmark = pytest.mark.skipif(CXX is None, reason="no C++ compiler")

_DRIVER = r"""
#include <cstdio>
#include "%s"
int main()
{
  double H[3][3];
  while (std::scanf("%%lf %%lf %%lf %%lf %%lf %%lf %%lf %%lf %%lf", &H[0][0], &H[0][1], &H[0][2], &H[1][0],
                    &H[1][1], &H[1][2], &H[2][0], &H[2][1], &H[2][2]) == 9)
    std::printf("%%.17g\n", fibre_affine_distortion(H));
  return 0;
}
"""


@pytest.fixture(scope="module")
def distortion(tmp_path_factory):
    work = tmp_path_factory.mktemp("affine")
    src = work / "drv.cpp"
    src.write_text(_DRIVER % HEADER)
    exe = work / "drv"
    subprocess.run([CXX, "-std=c++17", "-O2", str(src), "-o", str(exe)], check=True)

    def run(Hs):
        text = "\n".join(" ".join(f"{v:.17g}" for v in H.ravel()) for H in Hs)
        out = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True).stdout
        return np.array([[float(v) for v in line.split()] for line in out.splitlines()])

    return run


def _box_maps(rng, n):
    """Maps between two upper-triangular LAMMPS boxes: shears (xy, xz, yz tilts), stretches and
    both, from 1e-6 to order one."""
    Hs = []
    for k in range(n):
        size = 10.0 ** rng.uniform(-6, 0)
        H = np.eye(3)
        iu = np.triu_indices(3, 1)
        H[iu] = size * rng.uniform(-1, 1, 3)
        if k % 3 == 0:  # the simple shear of fix deform xy
            H = np.eye(3)
            H[0, 1] = size * rng.uniform(-1, 1)
        elif k % 3 == 1:  # with stretches
            H[np.diag_indices(3)] += 0.3 * size * rng.uniform(-1, 1, 3)
        Hs.append(H)
    return Hs


def test_the_bound_holds_and_is_tight_over_box_maps(distortion):
    rng = np.random.default_rng(5)
    Hs = _box_maps(rng, 3000)
    got = distortion(Hs)[:, 0]
    s = np.array([np.linalg.svd(H, compute_uv=False) for H in Hs])
    true = np.maximum(1.0 - s[:, 2], s[:, 0] - 1.0)
    # never below the true distortion (a pair could be missed), and within round-off plus the
    # stated margin above it
    assert np.all(got >= true), (got - true).min()
    spread = np.array([np.std(np.linalg.eigvalsh(H.T @ H)) for H in Hs])
    assert np.all(got - true <= 1e-6 * 3 * spread + 1e-11), (got - true).max()
    # and never above the Frobenius bound it replaces, |H - I|_F (up to its margin)
    frob = np.array([np.linalg.norm(H - np.eye(3)) for H in Hs])
    assert np.all(got <= frob * (1 + 1e-5) + 1e-11)


@pytest.mark.parametrize("gamma", [1e-4, 1e-2, 0.04, 0.2, 0.5])
def test_a_simple_shear_changes_distances_by_half_its_strain(distortion, gamma):
    H = np.eye(3)
    H[0, 1] = gamma
    eps = distortion([H])[0, 0]
    # singular values of [[1, g], [0, 1]]: sqrt(1 + g^2/4) +- g/2
    exact = np.sqrt(1 + gamma**2 / 4) + gamma / 2 - 1
    assert exact <= eps <= exact + 1e-6 * gamma + 1e-11
    # the worst direction, found by brute force: |H r| / |r| - 1 reaches eps
    th = np.linspace(0, np.pi, 200001)
    r = np.stack([np.cos(th), np.sin(th), 0 * th])
    stretch = np.linalg.norm(H @ r, axis=0)
    assert np.max(np.abs(stretch - 1)) == pytest.approx(eps, rel=1e-5)
