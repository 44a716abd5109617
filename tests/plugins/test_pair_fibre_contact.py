"""Tests of the segment-segment contact pair style ``fibre/contact`` (plugins/pair_fibre_contact).

Every force is checked against an independent numpy reference written here: closest points by
enumerating the candidates of the convex quadratic (interior critical point and the four
edges), all periodic images summed by brute force, forces spread by the lever rule.

Units: LAMMPS ``units lj`` read as g-mm-s (lengths mm, time s, force uN).
"""

from __future__ import annotations

import itertools
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

if not (shutil.which("g++") or shutil.which("c++") or os.environ.get("CXX")):
    pytest.skip("no C++ compiler: cannot build the fibre/contact plugin", allow_module_level=True)

# ---------------------------------------------------------------------------------------------
# physical parameters (paper Table 1, g-mm-s units)

L_SEG = 0.1  # segment length l, mm
D = 0.019  # fibre diameter, mm
ZETA = 3 * np.pi * 200.0 * L_SEG  # 3 pi mu l, mu = 200 Pa s = 200 g/(mm s): 188.5 uN s/mm
G_RATE = 16.65  # 1/s
K_BOND = 1.0e6  # harmonic K (E = K dr^2): stiffness 2e6 uN/mm
K_BEND = 4670.0  # cosine angle K = EI/l, uN mm
L_MAX = 0.12  # largest bond length promised to the style, mm

PAR_EPS = 1e-10  # sin^2 below which two pieces count as parallel (same rule as the style)


@pytest.fixture(scope="module")
def plugin_so():
    from fibrelammps.plugins import build_plugin

    return build_plugin("pair_fibre_contact")


# ---------------------------------------------------------------------------------------------
# box helpers


class Box:
    """Restricted triclinic box with origin 0: edge vectors a = (lx,0,0), b = (xy,ly,0), c = (xz,yz,lz)."""

    def __init__(self, lx, ly, lz, xy=0.0, xz=0.0, yz=0.0, tri=None):
        self.lx, self.ly, self.lz, self.xy, self.xz, self.yz = lx, ly, lz, xy, xz, yz
        self.tri = tri
        self.H = np.array([[lx, xy, xz], [0.0, ly, yz], [0.0, 0.0, lz]])
        self.Hinv = np.linalg.inv(self.H)

    @property
    def triclinic(self):
        if self.tri is not None:
            return self.tri
        return any(v != 0.0 for v in (self.xy, self.xz, self.yz))

    def wrap(self, X):
        lam = X @ self.Hinv.T
        img = np.floor(lam).astype(int)
        return X - img @ self.H.T, img

    def min_image(self, dX):
        lam = dX @ self.Hinv.T
        lam -= np.round(lam)
        return lam @ self.H.T


# ---------------------------------------------------------------------------------------------
# system description: positions by tag (tags 1..N, consecutive along each chain), molecule ids,
# bonds (pairs of consecutive tags) and the i_seg flags derived from them


class System:
    def __init__(self, box, X, mol, bonds, V=None):
        self.box = box
        self.X = np.asarray(X, float)  # (N,3) unwrapped positions, row k = tag k+1
        self.mol = np.asarray(mol, int)
        self.bonds = sorted({(min(a, b), max(a, b)) for a, b in bonds})
        for a, b in self.bonds:
            assert b == a + 1, "bonds must join consecutive tags"
        self.V = np.zeros_like(self.X) if V is None else np.asarray(V, float)

    @property
    def n(self):
        return len(self.X)

    @property
    def seg(self):
        s = np.zeros(self.n, int)
        for a, _ in self.bonds:
            s[a - 1] |= 1
            s[a] |= 2
        return s


def chains(fibres, box, broken=(), V=None):
    """System from a list of (N_f,3) bead arrays (one per fibre); ``broken`` = tags t whose bond
    t -> t+1 is absent although t+1 belongs to the same fibre."""
    X, mol, bonds = [], [], []
    tag = 1
    for f, beads in enumerate(fibres):
        beads = np.atleast_2d(beads)
        for k in range(len(beads)):
            X.append(beads[k])
            mol.append(f + 1)
            if k + 1 < len(beads) and tag not in broken:
                bonds.append((tag, tag + 1))
            tag += 1
    return System(box, np.array(X), mol, bonds, V=V)


def straight(centre, direction, nbeads, spacing=L_SEG):
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    k = np.arange(nbeads) - 0.5 * (nbeads - 1)
    return np.asarray(centre, float) + np.outer(k * spacing, d)


def _g(v):
    return f"{float(v):.17g}"


def write_data(path, sysm, angles=False):
    box = sysm.box
    Xw, img = box.wrap(sysm.X)
    seg = sysm.seg
    lines = ["fibre/contact test", "", f"{sysm.n} atoms", "1 atom types"]
    nb = len(sysm.bonds)
    ang = []
    if angles:
        bset = set(sysm.bonds)
        ang = [(a, a + 1, a + 2) for a, _ in sysm.bonds if (a + 1, a + 2) in bset]
    lines += [f"{max(nb, 0)} bonds", "1 bond types"]
    if angles:
        lines += [f"{len(ang)} angles", "1 angle types"]
    lines += [
        "",
        f"0 {_g(box.lx)} xlo xhi",
        f"0 {_g(box.ly)} ylo yhi",
        f"0 {_g(box.lz)} zlo zhi",
    ]
    if box.triclinic:
        lines.append(f"{_g(box.xy)} {_g(box.xz)} {_g(box.yz)} xy xz yz")
    lines += ["", "Masses", "", "1 1.0", "", "Atoms # molecular", ""]
    for k in range(sysm.n):
        x = Xw[k]
        lines.append(f"{k + 1} {sysm.mol[k]} 1 {_g(x[0])} {_g(x[1])} {_g(x[2])} {img[k, 0]} {img[k, 1]} {img[k, 2]}")
    lines += ["", "Velocities", ""]
    for k in range(sysm.n):
        v = sysm.V[k]
        lines.append(f"{k + 1} {_g(v[0])} {_g(v[1])} {_g(v[2])}")
    if nb:
        lines += ["", "Bonds", ""]
        lines += [f"{m + 1} 1 {a} {b}" for m, (a, b) in enumerate(sysm.bonds)]
    if ang:
        lines += ["", "Angles", ""]
        lines += [f"{m + 1} 1 {a} {b} {c}" for m, (a, b, c) in enumerate(ang)]
    lines += ["", "Seg", ""]
    lines += [f"{k + 1} {seg[k]}" for k in range(sysm.n)]
    Path(path).write_text("\n".join(lines) + "\n")


# ---------------------------------------------------------------------------------------------
# LAMMPS side


def comm_cutoff(d_cut, skin, l_max=L_MAX):
    """Ghost cutoff the style needs: bead-pair cutoff 2 l_max + d_cut, plus skin, plus one bond,
    plus the skin by which pairs may close between rebuilds."""
    return 3 * l_max + d_cut + 2 * skin


def input_lines(data, so, pair, *, d_cut, skin=0.02, special="0 0 1", newton="on", extra_pre=(),
                bonds="zero", angles=False, comm=None, dynamics=None):
    c = comm if comm is not None else comm_cutoff(d_cut, skin) * 1.0001
    lines = [
        "units lj",
        "atom_style molecular",
        "atom_modify map array",
        "boundary p p p",
        f"newton {newton}",
        f"comm_modify cutoff {_g(c)} vel yes",
        f"special_bonds lj {special}",
        *extra_pre,
        "fix segflags all property/atom i_seg ghost yes",
        f"read_data {data} fix segflags NULL Seg",
        f"plugin load {so}",
        f"pair_style fibre/contact {pair}",
        "pair_coeff * *",
    ]
    if bonds == "zero":
        lines += ["bond_style zero", "bond_coeff *"]
    else:
        lines += ["bond_style harmonic", f"bond_coeff 1 {_g(K_BOND)} {_g(L_SEG)}"]
    if angles:
        lines += ["angle_style cosine", f"angle_coeff 1 {_g(K_BEND)}"]
    lines += [
        f"neighbor {_g(skin)} bin",
        "neigh_modify every 1 delay 0 check yes",
        "compute cp all pair fibre/contact",
        "thermo_style custom step pe c_cp c_cp[1] c_cp[2] c_cp[3]",
        "thermo_modify norm no",
    ]
    if dynamics:
        lines += dynamics
    return lines


def pair_args(A=250.0, B=2.0, d=D, mu=0.0, d_cut=2.0 * D, l_max=L_MAX, extra=""):
    return f"{_g(A)} {_g(B)} {_g(d)} {_g(mu)} {_g(d_cut)} {_g(l_max)} {extra}".strip()


class Lmp:
    """A serial in-process LAMMPS instance with the contact style loaded."""

    def __init__(self, tmp_path, sysm, so, name="c", **kw):
        from fibrelammps._lammps import new_lammps

        self.data = Path(tmp_path) / f"{name}.data"
        write_data(self.data, sysm, angles=kw.get("angles", False))
        self.L = new_lammps()
        for line in input_lines(self.data, so, **kw):
            self.L.command(line)

    def run0(self):
        self.L.command("run 0 post no")

    def _by_tag(self, name):
        """A per-atom (n, 3) array of the owned atoms, rows by tag."""
        nl = self.L.extract_global("nlocal")
        tag = self.L.numpy.extract_atom("id")[:nl]
        out = np.zeros((self.L.get_natoms(), 3))
        out[tag - 1] = self.L.numpy.extract_atom(name)[:nl]
        return out

    def forces(self):
        return self._by_tag("f")

    def energy(self):
        from lammps import LMP_STYLE_GLOBAL, LMP_TYPE_SCALAR, LMP_TYPE_VECTOR

        e = self.L.extract_compute("cp", LMP_STYLE_GLOBAL, LMP_TYPE_SCALAR)
        vec = [self.L.extract_compute("cp", LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR)[k] for k in range(3)]
        return e, vec

    def positions(self):
        """Current (wrapped) positions, rows by tag."""
        return self._by_tag("x")

    def close(self):
        self.L.close()


def current_box(L):
    boxlo, boxhi, xy, yz, xz, *_ = L.extract_box()
    lx, ly, lz = (boxhi[k] - boxlo[k] for k in range(3))
    return Box(lx, ly, lz, xy, xz, yz), np.array(boxlo)


# ---------------------------------------------------------------------------------------------
# numpy reference


def closest_ref(P0, U, Q0, V):
    """Parameters s,t in [0,1] of the closest points of P0+sU and Q0+tV (rows are pairs).

    Candidate enumeration (interior critical point, the four edges); degenerate pieces are
    points; parallel pieces take the middle of the overlap of their projections."""
    P0, U, Q0, V = (np.atleast_2d(np.asarray(a, float)) for a in (P0, U, Q0, V))
    R = P0 - Q0
    a = np.einsum("ij,ij->i", U, U)
    b = np.einsum("ij,ij->i", U, V)
    c = np.einsum("ij,ij->i", V, V)
    d = np.einsum("ij,ij->i", U, R)
    e = np.einsum("ij,ij->i", V, R)
    tiny = 1e-24 * L_MAX**2
    pa, pc = a > tiny, c > tiny
    sa, sc = np.where(pa, a, 1.0), np.where(pc, c, 1.0)

    def dist2(s, t):
        W = R + s[:, None] * U - t[:, None] * V
        return np.einsum("ij,ij->i", W, W)

    cands = []
    for s0 in (0.0, 1.0):
        s = np.full(len(a), s0)
        t = np.where(pc, np.clip((b * s + e) / sc, 0, 1), 0.0)
        cands.append((s, t, dist2(s, t)))
    for t0 in (0.0, 1.0):
        t = np.full(len(a), t0)
        s = np.where(pa, np.clip((b * t - d) / sa, 0, 1), 0.0)
        cands.append((s, t, dist2(s, t)))
    det = a * c - b * b
    general = pa & pc & (det > PAR_EPS * a * c)
    sdet = np.where(general, det, 1.0)
    si, ti = (b * e - c * d) / sdet, (a * e - b * d) / sdet
    inside = general & (si >= 0) & (si <= 1) & (ti >= 0) & (ti <= 1)
    si, ti = np.where(inside, si, 0.0), np.where(inside, ti, 0.0)
    cands.append((si, ti, np.where(inside, dist2(si, ti), np.inf)))
    S = np.array([cc[0] for cc in cands])
    T = np.array([cc[1] for cc in cands])
    Dd = np.array([cc[2] for cc in cands])
    k = np.argmin(Dd, axis=0)
    s, t = S[k, np.arange(len(a))], T[k, np.arange(len(a))]
    # parallel convention
    par = pa & pc & ~general
    if par.any():
        s0, s1 = -d / sa, (b - d) / sa
        lo = np.maximum(0.0, np.minimum(s0, s1))
        hi = np.minimum(1.0, np.maximum(s0, s1))
        ov = par & (lo <= hi)
        sm = 0.5 * (lo + hi)
        tm = np.clip((b * sm + e) / sc, 0, 1)
        s, t = np.where(ov, sm, s), np.where(ov, tm, t)
    return s, t


def pieces(sysm, ext=0.5):
    """Contact pieces: one per bead with a forward bond (segment) or without bonds (sphere)."""
    X, seg, box = sysm.X, sysm.seg, sysm.box
    out = []
    for k in range(sysm.n):
        if seg[k] & 1:
            e = box.min_image(X[k + 1] - X[k])
            wlo = 0.0 if seg[k] & 2 else -ext
            whi = 1.0 if seg[k + 1] & 1 else 1.0 + ext
            out.append(dict(own=k, par=k + 1, x0=X[k], e=e, wlo=wlo, span=whi - wlo))
        elif seg[k] == 0:
            out.append(dict(own=k, par=None, x0=X[k], e=np.zeros(3), wlo=0.0, span=0.0))
    return out


def excluded(p, q, seg):
    """Topological exclusion of two pieces in the same image (same rule as the style)."""
    if p["par"] is None or q["par"] is None:
        return False
    a, b = sorted((p["own"], q["own"]))
    if b == a + 1:
        return True  # share bead a+1
    if b == a + 2 and (seg[a + 1] & 1):
        return True  # one bonded segment between them
    return False


def reference(sysm, A=250.0, B=2.0, Dd=D, mu=0.0, d_cut=2 * D, M=None, vreg=None, ext=0.5,
              only=None, want_pairs=False, zeta=None):
    """Per-atom forces, energy and the list of contacts of the whole periodic system.

    M: affine velocity gradient (du = M dx); vreg: friction regularisation velocity;
    only: optional predicate on (piece_p, piece_q) restricting the pairs (for min distances)."""
    seg, box = sysm.seg, sysm.box
    P = pieces(sysm, ext)
    F = np.zeros((sysm.n, 3))
    E = 0.0
    e_shift = Dd / (2 * B) * A * np.exp(-B * (2 * d_cut / Dd - 2))
    contacts = []
    M = np.zeros((3, 3)) if M is None else np.asarray(M)
    near = np.array(list(itertools.product(range(-1, 2), repeat=3)))
    for ip, p in enumerate(P):
        p0, u = p["x0"] + p["wlo"] * p["e"], p["span"] * p["e"]
        cp = p0 + 0.5 * u
        for iq in range(ip, len(P)):
            q = P[iq]
            if only is not None and not only(p, q):
                continue
            q0b, v = q["x0"] + q["wlo"] * q["e"], q["span"] * q["e"]
            # candidate images: around the nearest image of q's centre, bounding-sphere filter
            n0 = np.round(box.Hinv @ (cp - (q0b + 0.5 * v)))
            cand = n0 + near
            cqs = (q0b + 0.5 * v) + cand @ box.H.T
            reach = 0.5 * (np.linalg.norm(u) + np.linalg.norm(v)) + d_cut
            ok = np.linalg.norm(cqs - cp, axis=1) <= reach
            for n in cand[ok].astype(int):
                if ip == iq and tuple(n) <= (0, 0, 0):
                    continue  # self images: count n and -n once; never the piece itself
                q0 = q0b + box.H @ n
                cq = q0 + 0.5 * v
                if not n.any() and excluded(p, q, seg):
                    continue
                s, t = closest_ref(p0, u, q0, v)
                s, t = s[0], t[0]
                Xp, Xq = p0 + s * u, q0 + t * v
                dl = Xp - Xq
                dist = np.linalg.norm(dl)
                if dist >= d_cut:
                    continue
                if dist > 1e-12 * Dd:
                    nv = dl / dist
                else:
                    cc = cp - cq
                    nv = cc / np.linalg.norm(cc) if np.linalg.norm(cc) > 1e-12 * Dd else np.cross(u, v) / np.linalg.norm(np.cross(u, v))
                ex = np.exp(-B * (2 * dist / Dd - 2))
                fn = A * ex
                Fp = fn * nv
                wp = p["wlo"] + s * p["span"]
                wq = q["wlo"] + t * q["span"]
                if mu > 0:
                    def vel(piece, w):
                        if piece["par"] is None:
                            return sysm.V[piece["own"]]
                        return (1 - w) * sysm.V[piece["own"]] + w * sysm.V[piece["par"]]

                    du = vel(q, wq) - vel(p, wp) + M @ (Xq - Xp)
                    ut = du - (du @ nv) * nv
                    vr = vreg
                    if zeta is not None:  # stabilised: slope of F_T below 1/(2 mobility)
                        g = sum(1.0 if pc["par"] is None else (1 - w) ** 2 + w**2 for pc, w in ((p, wp), (q, wq)))
                        vr = max(vreg, 2 * mu * fn * g / zeta)
                    Fp = Fp + mu * fn * ut / np.sqrt(ut @ ut + vr**2)
                for piece, w, sgn in ((p, wp, 1.0), (q, wq, -1.0)):
                    if piece["par"] is None:
                        F[piece["own"]] += sgn * Fp
                    else:
                        F[piece["own"]] += sgn * (1 - w) * Fp
                        F[piece["par"]] += sgn * w * Fp
                E += A * Dd / (2 * B) * ex - e_shift
                contacts.append(dict(p=ip, q=iq, n=n, s=s, t=t, d=dist, Xp=Xp, Xq=Xq, F=Fp, wp=wp, wq=wq))
    if want_pairs:
        return F, E, contacts
    return F, E


def chain_pieces_frames(X, Hinv, H, first, n, ext=0.5):
    """Pieces (P0, U) of one intact chain of n beads starting at row ``first``, for many frames.

    X: (F, N, 3) wrapped positions; H, Hinv: (F, 3, 3). The chain is made continuous with
    minimum-image bond vectors."""
    B = X[:, first : first + n]
    e = B[:, 1:] - B[:, :-1]
    lam = np.einsum("fij,fkj->fki", Hinv, e)
    lam -= np.round(lam)
    e = np.einsum("fij,fkj->fki", H, lam)
    C = np.concatenate([B[:, :1], B[:, :1] + np.cumsum(e, axis=1)], axis=1)
    wlo = np.zeros(n - 1)
    whi = np.ones(n - 1)
    wlo[0] = -ext
    whi[-1] = 1.0 + ext
    P0 = C[:, :-1] + wlo[None, :, None] * e
    U = (whi - wlo)[None, :, None] * e
    return P0, U


def min_distance_frames(X, boxes, chain_a, chain_b):
    """Per-frame smallest centre-line distance between two intact chains (first, n), all images."""
    H = np.array([b.H for b in boxes])
    Hinv = np.array([b.Hinv for b in boxes])
    P0, U = chain_pieces_frames(X, Hinv, H, *chain_a)
    Q0, V = chain_pieces_frames(X, Hinv, H, *chain_b)
    F, na, nb = len(X), P0.shape[1], Q0.shape[1]
    ia, ib = np.meshgrid(np.arange(na), np.arange(nb), indexing="ij")
    ia, ib = ia.ravel(), ib.ravel()
    ca = (P0 + 0.5 * U).mean(axis=1)
    cb = (Q0 + 0.5 * V).mean(axis=1)
    ra = np.linalg.norm(P0[:, :, None, :] + U[:, :, None, :] * np.array([0.0, 1.0])[None, None, :, None] - ca[:, None, None, :], axis=-1).max(axis=(1, 2))
    rb = np.linalg.norm(Q0[:, :, None, :] + V[:, :, None, :] * np.array([0.0, 1.0])[None, None, :, None] - cb[:, None, None, :], axis=-1).max(axis=(1, 2))
    best = np.full(F, np.inf)
    for n in itertools.product(range(-1, 2), repeat=3):
        sh = np.einsum("fij,j->fi", H, np.array(n, float))
        near = np.linalg.norm(cb + sh - ca, axis=1) < ra + rb + 0.05
        if not near.any():
            continue
        fr = np.where(near)[0]
        p0 = P0[fr][:, ia].reshape(-1, 3)
        u = U[fr][:, ia].reshape(-1, 3)
        q0 = (Q0[fr][:, ib] + sh[fr][:, None, :]).reshape(-1, 3)
        v = V[fr][:, ib].reshape(-1, 3)
        s, t = closest_ref(p0, u, q0, v)
        W = p0 + s[:, None] * u - q0 - t[:, None] * v
        dist = np.sqrt(np.einsum("ij,ij->i", W, W)).reshape(len(fr), -1).min(axis=1)
        best[fr] = np.minimum(best[fr], dist)
    return best


# ---------------------------------------------------------------------------------------------
# small geometries, built around the origin (the contact region); ``place`` moves them into a box

BOXES = {
    # orthogonal box, the configuration in its middle
    "ortho": (Box(1.2, 1.1, 1.0), np.array([0.6, 0.55, 0.5])),
    # tilted box, the configuration astride the corner: contacts through the tilted y
    # boundary (and x and z) between periodic images
    "tri": (Box(1.0, 0.9, 1.1, xy=0.3, xz=-0.15, yz=0.2), np.array([0.004, 0.003, -0.002])),
}


def geometry(case, rng=None):
    """(fibres, broken) of a small test configuration around the origin."""
    ex, _, ez = np.eye(3)
    if case == "parallel":  # parallel, offset 0.7 D, beads interleaved (axial shift 0.3 l)
        return [straight([0, 0.35 * D, 0], ex, 4), straight([0.03, -0.35 * D, 0], ex, 4)], ()
    if case == "crossing":  # 60 deg, 0.6 D apart, crossing between beads
        d2 = np.array([np.cos(np.pi / 3), 0, np.sin(np.pi / 3)])
        return [straight([0.013, 0.3 * D, 0], ex, 4), straight([0, -0.3 * D, 0.021], d2, 4)], ()
    if case == "collinear":  # end to end on one axis, 0.4 D gap between the extended tips
        tip = 0.4 * D
        f1 = straight([-1.5 * L_SEG - 0.5 * tip, 0, 0], ex, 3)
        f2 = straight([1.5 * L_SEG + 0.5 * tip, 0, 0], ex, 3)
        return [f1, f2], ()
    if case == "broken":  # a straight fibre cut between beads 3 and 4: the tips touch (d = 0)
        return [straight([0, 0, 0], ex, 6)], (3,)
    if case == "end_extended":  # contact inside the l/2 extension beyond the end bead
        f1 = straight([-1.5 * L_SEG, 0.35 * D, 0], ex, 4)  # end bead at x = 0
        f2 = straight([0.3 * L_SEG, -0.35 * D, 0.01], ez, 4)
        return [f1, f2], ()
    if case == "sphere":  # spheres against a segment interior, an extended tip, a sphere
        f1 = straight([0, 0, 0], ex, 4)
        s1 = np.array([[0.012, 0.8 * D, 0.003]])
        f2 = straight([0.3, 0.3, 0.0], ex, 3)
        s2 = np.array([[0.3 + 1.5 * L_SEG + 0.01, 0.3 - 0.7 * D, 0.0]])
        s3 = np.array([[-0.3, 0.3, 0.0]])
        s4 = s3 + np.array([0.3 * D, 0.6 * D, -0.5 * D])
        return [f1, s1, f2, s2, s3, s4], ()
    if case == "random":  # two random bent chains close to each other
        return random_pair(rng), ()
    raise KeyError(case)


def random_chain(rng, nb, start, bend=0.35):
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    b = [np.asarray(start, float)]
    for _ in range(nb - 1):
        d = d + bend * rng.normal(size=3)
        d /= np.linalg.norm(d)
        b.append(b[-1] + L_SEG * rng.uniform(0.92, 1.08) * d)
    return np.array(b)


def random_pair(rng):
    c1 = random_chain(rng, int(rng.integers(2, 6)), [0, 0, 0])
    c2 = random_chain(rng, int(rng.integers(2, 6)), [0, 0, 0])
    # pick a point on each centre line and put them r apart
    k1, k2 = int(rng.integers(0, len(c1))), int(rng.integers(0, len(c2)))
    r = rng.uniform(0.3, 1.8) * D
    off = rng.normal(size=3)
    off *= r / np.linalg.norm(off)
    c2 = c2 - c2[k2] + c1[k1] + off
    return [c1 - c1[k1], c2 - c1[k1]]


def place(fibres, where):
    box, origin = BOXES[where]
    return [np.atleast_2d(f) + origin for f in fibres], box


def assert_forces(f, fr, rtol=1e-6):
    scale = np.abs(fr).max()
    assert scale > 0
    err = np.abs(f - fr).max()
    assert err <= rtol * scale, f"max force error {err:.3e} vs scale {scale:.3e}"


def torque(X, f, about):
    return np.cross(X - about, f).sum(axis=0)


# ---------------------------------------------------------------------------------------------
# 1. forces and torques against the reference


STATIC_CASES = ["parallel", "crossing", "collinear", "broken", "end_extended", "sphere"]


@pytest.mark.parametrize("where", ["ortho", "tri"])
@pytest.mark.parametrize("case", STATIC_CASES)
def test_static_force_and_torque(tmp_path, plugin_so, case, where):
    fibres, broken = geometry(case)
    fibres, box = place(fibres, where)
    sysm = chains(fibres, box, broken=broken)
    dc = 2.0 * D
    lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(d_cut=dc), d_cut=dc)
    lm.run0()
    f = lm.forces()
    e, (ncontact, noverlap, _) = lm.energy()
    lm.close()
    fr, er, con = reference(sysm, d_cut=dc, want_pairs=True)
    assert len(con) >= 1 and ncontact == len(con)
    assert_forces(f, fr)
    assert e == pytest.approx(er, rel=1e-9, abs=1e-12)
    # the law itself, from the reference distance
    for c in con:
        assert np.linalg.norm(c["F"]) == pytest.approx(250.0 * np.exp(-2.0 * (2 * c["d"] / D - 2)), rel=1e-12)
    # Newton's third law and angular momentum (unwrapped positions: every contact is
    # between the copies the construction put next to each other)
    fscale = np.abs(f).max()
    assert np.abs(f.sum(axis=0)).max() <= 1e-12 * fscale * len(f)
    c0 = sysm.X.mean(axis=0)
    lever = np.abs(sysm.X - c0).max()
    assert np.abs(torque(sysm.X, f, c0)).max() <= 1e-10 * fscale * lever
    if case == "broken":
        # touching tips: maximal force A e^{2B}, along the fibre axis, pushing the pieces apart
        assert len(con) == 1 and con[0]["d"] < 1e-12
        assert f[:3, 0].sum() == pytest.approx(-250.0 * np.exp(4.0), rel=1e-12)
        assert np.abs(f[:, 1:]).max() <= 1e-9 * fscale
    if case == "end_extended":
        c = con[0]
        assert len(con) == 1 and c["wp"] == pytest.approx(1.3, abs=1e-9)  # beyond bead 4


@pytest.mark.parametrize("where", ["ortho", "tri"])
def test_eq2_torque_single_contacts(tmp_path, plugin_so, where):
    """For one contact, the bead forces of each segment add up to F and to the torque
    (X_contact - m) x F about any point m: eq. 2's r_ij x F_ij."""
    rng = np.random.default_rng(7)
    checked = 0
    for rep in range(12):
        fibres, box = place(random_pair(rng), where)
        sysm = chains(fibres, box)
        fr, er, con = reference(sysm, want_pairs=True)
        if len(con) != 1:
            continue
        lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(), d_cut=2 * D, name=f"r{rep}")
        lm.run0()
        f = lm.forces()
        lm.close()
        assert_forces(f, fr)
        c = con[0]
        P = pieces(sysm)
        for piece, X, F in ((P[c["p"]], c["Xp"], c["F"]), (P[c["q"]], c["Xq"], -c["F"])):
            beads = [piece["own"]] + ([piece["par"]] if piece["par"] is not None else [])
            xb = sysm.X[beads]
            m = xb.mean(axis=0)
            np.testing.assert_allclose(f[beads].sum(axis=0), F, rtol=0, atol=1e-9 * np.abs(F).max())
            tq = torque(xb, f[beads], m)
            np.testing.assert_allclose(tq, np.cross(X - m, F), rtol=0, atol=1e-9 * np.abs(F).max() * L_SEG)
        checked += 1
    assert checked >= 4


@pytest.mark.parametrize("where", ["ortho", "tri"])
def test_random_pairs(tmp_path, plugin_so, where):
    rng = np.random.default_rng(11 if where == "ortho" else 12)
    ncon = 0
    for rep in range(15):
        fibres, box = place(random_pair(rng), where)
        sysm = chains(fibres, box)
        lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(), d_cut=2 * D, name=f"r{rep}")
        lm.run0()
        f = lm.forces()
        e, _ = lm.energy()
        lm.close()
        fr, er, con = reference(sysm, want_pairs=True)
        ncon += len(con)
        if not con:
            assert np.abs(f).max() == 0.0
            continue
        assert_forces(f, fr)
        assert e == pytest.approx(er, rel=1e-9)
        fscale = np.abs(f).max()
        assert np.abs(f.sum(axis=0)).max() <= 1e-12 * fscale * len(f)
        c0 = sysm.X.mean(axis=0)
        assert np.abs(torque(sysm.X, f, c0)).max() <= 1e-10 * fscale * np.abs(sysm.X - c0).max()
    assert ncon >= 15


@pytest.mark.parametrize("where", ["ortho", "tri"])
def test_two_bead_fragment_scan(tmp_path, plugin_so, where):
    """A two-bead fragment is owned by both of its beads (each takes the contacts on its half);
    slide a crossing fibre along it, the contact point running from one extended tip to the
    other and through the split: exactly one contact every time, with the reference force."""
    # the split is at w = 0.5 + 1.234567e-7 (contacts within rounding of it are ambiguous)
    W_SPLIT = 0.5 + 1.234567e-7
    ws = sorted({*np.linspace(-0.45, 1.45, 11), 0.5, W_SPLIT - 1e-11, W_SPLIT + 1e-11, 0.0, 1.0})
    box, origin = BOXES[where]
    for k, w in enumerate(ws):
        frag = np.array([[0.0, 0.0, -w * L_SEG], [0.0, 0.0, (1 - w) * L_SEG]])  # x(w) at z = 0
        long_ = straight([0.013, -0.6 * D, 0.0], [1, 0, 0], 6)
        sysm = chains([frag + origin, long_ + origin], box)
        lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(), d_cut=2 * D, name=f"s{k}")
        lm.run0()
        f = lm.forces()
        _, (ncontact, _, _) = lm.energy()
        lm.close()
        fr, er, con = reference(sysm, want_pairs=True)
        assert len(con) == 1 and ncontact == 1, (w, len(con), ncontact)
        assert con[0]["wp"] == pytest.approx(w, abs=1e-9)
        assert_forces(f, fr)


def dense_system(rng, nfib=30, box=None, maxbeads=6, p_break=0.1):
    """Random bent chains (1..maxbeads beads, some bonds broken) in a small tilted box."""
    box = box or Box(0.8, 0.7, 0.75, xy=0.25, xz=-0.1, yz=0.15)
    fibres, broken = [], []
    tag = 1
    for _ in range(nfib):
        nb = int(rng.integers(1, maxbeads + 1))
        start = rng.uniform(0, 1, 3) @ box.H.T
        fibres.append(random_chain(rng, nb, start))
        for k in range(nb - 1):
            if rng.uniform() < p_break:
                broken.append(tag + k)
        tag += nb
    return chains(fibres, box, broken=broken)


@pytest.mark.parametrize("special", ["0 0 1", "1 1 1"])
def test_dense_periodic_cell(tmp_path, plugin_so, special):
    """Many random chains, broken bonds and spheres in a small tilted periodic box: every
    force against the brute-force periodic sum. With special_bonds 1 1 1 the style's own
    exclusions do the work that the 1-2/1-3 neighbour-list exclusions do otherwise."""
    rng = np.random.default_rng(5)
    sysm = dense_system(rng)
    assert (sysm.seg == 0).any() and len(sysm.bonds) > 50
    dc = 2.5 * D
    lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(A=1665.0, d_cut=dc), d_cut=dc, special=special)
    lm.run0()
    f = lm.forces()
    e, (ncontact, _, _) = lm.energy()
    lm.close()
    fr, er, con = reference(sysm, A=1665.0, d_cut=dc, want_pairs=True)
    assert len(con) > 20 and ncontact == len(con)
    assert_forces(f, fr)
    assert e == pytest.approx(er, rel=1e-9)
    assert np.abs(f.sum(axis=0)).max() <= 1e-12 * np.abs(f).max() * len(f)


def test_forces_stay_right_through_rebuilds_and_sorting(tmp_path, plugin_so):
    """The style caches bonded partners and a trimmed pair list per neighbour-list build: move
    the atoms, rebuild and re-sort every step (and every 7 steps), then compare the forces of
    the last step with the reference at the final positions. (No fix deform here: its remap at
    the end of a step would move the atoms after the force call.)"""
    rng = np.random.default_rng(41)
    sysm = dense_system(rng, nfib=30)
    dc = 2.5 * D
    for every in (1, 7):
        dyn = [f"atom_modify sort {every} 0.05", f"neigh_modify every {every} delay 0 check no",
               "timestep 1e-5", f"fix bd all brownian 1.0 99 rng none gamma_t {_g(ZETA)}", "thermo 0"]
        lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(A=500.0, d_cut=dc, mu=0.3, extra="vreg 0.05"), d_cut=dc,
                 dynamics=dyn, name=f"sort{every}")
        lm.L.command("run 28 post no")
        f = lm.forces()
        X = lm.positions()
        b = current_box(lm.L)[0]
        nl = lm.L.extract_global("nlocal")
        tag = lm.L.numpy.extract_atom("id")[:nl]
        V = np.zeros((sysm.n, 3))
        V[tag - 1] = lm.L.numpy.extract_atom("v")[:nl]
        lm.close()
        moved = np.abs(b.min_image(X - sysm.X)).max()
        assert moved > 1e-3  # the atoms did move (pushed by the contact forces)
        end = System(b, X, sysm.mol, sysm.bonds, V=V)
        # fix brownian stores v = (its displacement)/dt before the force call: the velocities
        # left after the run are the ones the last friction evaluation used
        fr, _ = reference(end, A=500.0, d_cut=dc, mu=0.3, vreg=0.05)
        assert_forces(f, fr)


@pytest.mark.parametrize("ext", [0.0, 0.25, 1.0])
def test_end_extension_keyword(tmp_path, plugin_so, ext):
    """ext E: end extensions of E bonds instead of 1/2 (the dense cell has many fibre ends)."""
    rng = np.random.default_rng(17)
    sysm = dense_system(rng, nfib=40)
    dc = 2.5 * D
    lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(A=500.0, d_cut=dc, extra=f"ext {ext}"), d_cut=dc)
    lm.run0()
    f = lm.forces()
    lm.close()
    fr, er, con = reference(sysm, A=500.0, d_cut=dc, ext=ext, want_pairs=True)
    assert len(con) >= 8
    assert_forces(f, fr)


def folded_chain():
    """A chain folded back on itself: segment 0 and segment 3 (owners tags 1 and 4) touch;
    so do segments one bonded segment apart (0 and 2, 1 and 3), which the style excludes."""
    l = L_SEG
    b0 = np.array([0.0, 0.0, 0.0])
    b1 = np.array([l, 0.0, 0.0])
    h = 0.9 * D
    b3 = np.array([l, h, 0.002])
    b2 = 0.5 * (b1 + b3) + np.array([np.sqrt(l**2 - 0.25 * np.sum((b3 - b1) ** 2)), 0, 0])
    b4 = b3 + l * np.array([-np.cos(0.02), 0.0, np.sin(0.02)])
    return np.array([b0, b1, b2, b3, b4])


def piece_distance(pa, pb):
    s, t = closest_ref(pa["x0"] + pa["wlo"] * pa["e"], pa["span"] * pa["e"],
                       pb["x0"] + pb["wlo"] * pb["e"], pb["span"] * pb["e"])
    X1 = pa["x0"] + (pa["wlo"] + s[0] * pa["span"]) * pa["e"]
    X2 = pb["x0"] + (pb["wlo"] + t[0] * pb["span"]) * pb["e"]
    return np.linalg.norm(X1 - X2)


@pytest.mark.parametrize("special", ["0 0 1", "1 1 1"])
def test_exclusions(tmp_path, plugin_so, special):
    box, origin = BOXES["ortho"]
    sysm = chains([folded_chain() + origin], box)
    P = pieces(sysm)
    dc = 2.0 * D
    # the excluded pairs (one bonded segment between them) are within reach
    assert piece_distance(P[0], P[2]) < dc and piece_distance(P[1], P[3]) < dc
    assert piece_distance(P[0], P[3]) < D
    lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(d_cut=dc), d_cut=dc, special=special)
    lm.run0()
    f = lm.forces()
    e, (ncontact, _, _) = lm.energy()
    lm.close()
    fr, er, con = reference(sysm, d_cut=dc, want_pairs=True)
    # only the segment pair 0-3 (owners tags 1 and 4, two segments between them) interacts
    assert [(P[c["p"]]["own"], P[c["q"]]["own"]) for c in con] == [(0, 3)]
    assert ncontact == 1
    assert_forces(f, fr)


def test_self_contact_of_bent_fibre_and_broken_chain(tmp_path, plugin_so):
    """Whole molecules are not excluded: the arms of a U-bent fibre push each other, and so
    do the two fragments of a broken fibre (same molecule, consecutive tags)."""
    box, origin = BOXES["ortho"]
    l = L_SEG
    gap = 0.8 * D
    arm = [np.array([k * l, 0.0, 0.0]) for k in range(5)]
    c = np.sqrt(l**2 - (0.5 * gap) ** 2)
    b5 = arm[-1] + np.array([c, 0.5 * gap, 0.0])
    b6 = b5 + np.array([-c, 0.5 * gap, 0.0])
    top = [b6 - np.array([k * l, 0.0, 0.0]) for k in range(1, 6)]
    U = np.array(arm + [b5, b6] + top)
    frag = straight([0.0, 0.3, 0.0], [1, 0, 0], 6)  # cut between beads 3 and 4
    sysm = chains([U + origin, frag + origin], box, broken=(len(U) + 3,))
    sysm.mol[:] = 1  # one molecule
    lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(), d_cut=2 * D)
    lm.run0()
    f = lm.forces()
    lm.close()
    fr, er, con = reference(sysm, want_pairs=True)
    assert len(con) >= 5
    assert_forces(f, fr)
    assert f[:3, 1].sum() < 0 and f[len(U) - 3 : len(U), 1].sum() > 0  # arms pushed apart
    n = len(U)
    assert f[n : n + 3, 0].sum() < 0 and f[n + 3 :, 0].sum() > 0  # fragments pushed apart


def test_virial_global_and_per_atom(tmp_path, plugin_so):
    """The pressure tensor is the sum over contacts of x (x) f at the image positions used, and
    the per-atom stresses add up to it."""
    from lammps import LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR

    rng = np.random.default_rng(8)
    sysm = dense_system(rng, nfib=30)
    dc = 2.5 * D
    extra = ["compute pv all pressure NULL pair", "compute sa all stress/atom NULL pair",
             "compute ss all reduce sum c_sa[1] c_sa[2] c_sa[3] c_sa[4] c_sa[5] c_sa[6]",
             "thermo_style custom step pe c_pv[1] c_ss[1]"]
    lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(A=500.0, d_cut=dc), d_cut=dc, dynamics=extra)
    lm.run0()
    pv = np.array([lm.L.extract_compute("pv", LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR)[k] for k in range(6)])
    ss = np.array([lm.L.extract_compute("ss", LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR)[k] for k in range(6)])
    lm.close()
    fr, er, con = reference(sysm, A=500.0, d_cut=dc, want_pairs=True)
    P = pieces(sysm)
    W = np.zeros((3, 3))
    for c in con:
        for piece, X, F, sh in ((P[c["p"]], c["Xp"], c["F"], np.zeros(3)),
                                (P[c["q"]], c["Xq"], -c["F"], sysm.box.H @ c["n"])):
            if piece["par"] is None:
                W += np.outer(piece["x0"] + sh, F)
            else:
                w = piece["wlo"] + (c["s"] if piece is P[c["p"]] else c["t"]) * piece["span"]
                x0 = piece["x0"] + sh
                W += np.outer(x0, (1 - w) * F) + np.outer(x0 + piece["e"], w * F)
    vol = sysm.box.lx * sysm.box.ly * sysm.box.lz
    ref = np.array([W[0, 0], W[1, 1], W[2, 2], W[0, 1], W[0, 2], W[1, 2]]) / vol
    scale = np.abs(ref).max()
    np.testing.assert_allclose(pv, ref, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(-ss / vol, ref, rtol=0, atol=1e-9 * scale)


# ---------------------------------------------------------------------------------------------
# 2. energy is the integral of the force


def test_energy_finite_difference(tmp_path, plugin_so):
    """dE/dh along a random displacement of all beads equals -sum f.delta (central
    differences at two step sizes), and E is the exact integral, zero at d_cut."""
    rng = np.random.default_rng(21)
    sysm = dense_system(rng, nfib=25)
    dc = 2.5 * D
    lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(A=500.0, d_cut=dc), d_cut=dc)
    lm.run0()
    f0 = lm.forces()
    e0, _ = lm.energy()
    L = lm.L
    delta = rng.normal(size=(sysm.n, 3))

    def energy_at(h):
        nl = L.extract_global("nlocal")
        x = L.numpy.extract_atom("x")
        tg = L.numpy.extract_atom("id")[:nl]
        x[:nl] += h * delta[tg - 1]
        lm.run0()
        e = lm.energy()[0]
        nl = L.extract_global("nlocal")
        x = L.numpy.extract_atom("x")
        tg = L.numpy.extract_atom("id")[:nl]
        x[:nl] -= h * delta[tg - 1]
        return e

    slope = -(f0 * delta).sum()
    for h in (1e-7, 5e-8):
        fd = (energy_at(h) - energy_at(-h)) / (2 * h)
        assert abs(fd - slope) <= 1e-5 * abs(slope), (h, fd, slope)
    lm.close()
    _, er = reference(sysm, A=500.0, d_cut=dc)
    assert e0 == pytest.approx(er, rel=1e-9)


@pytest.mark.parametrize("shift", ["no", "yes"])
def test_shifted_force_is_continuous_at_the_cutoff(tmp_path, plugin_so, shift):
    """Two spheres (one-bead fragments) at distances across the cutoff: eq. 14, minus F(d_cut) with
    shift yes (then no step at d_cut), and the energy its exact integral (finite differences)."""
    A, B, dc = 5e5, 2.0, 2.5 * D
    box = Box(1.0, 1.0, 1.0)
    e_cut = math.exp(-B * (2 * dc / D - 2))
    fxs = []
    for d in (0.9 * D, 1.3 * D, 2.0 * D, dc * (1 - 1e-9), dc * (1 + 1e-9)):
        sysm = chains([np.array([[0.3, 0.5, 0.5]]), np.array([[0.3 + d, 0.5, 0.5]])], box)
        lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(A=A, d_cut=dc, extra=f"shift {shift}"), d_cut=dc,
                 name=f"s{shift}{d:.6g}")
        lm.run0()
        fx = lm.forces()[1, 0]
        fxs.append(fx)
        e, _ = lm.energy()
        ex = math.exp(-B * (2 * d / D - 2))
        expect = 0.0 if d >= dc else A * (ex - (e_cut if shift == "yes" else 0.0))
        assert fx == pytest.approx(expect, rel=1e-9, abs=1e-9 * A)
        if d < dc:
            # E(d) = integral of F from d to d_cut
            if shift == "yes":
                e_ref = A * D / (2 * B) * (ex - e_cut) - A * e_cut * (dc - d)
            else:
                e_ref = A * D / (2 * B) * (ex - e_cut)
            assert e == pytest.approx(e_ref, rel=1e-9)
        lm.close()
    # the step across the cutoff: F(d_cut) (1.2 mN here) without the shift, none with it
    step = fxs[3] - fxs[4]
    assert step == pytest.approx(A * e_cut, rel=1e-6) if shift == "no" else abs(step) < 1e-6 * A


# ---------------------------------------------------------------------------------------------
# 3. friction


def crossing_pair(y1, y2, origin):
    """Two two-bead fragments crossing at 90 deg: one along x at height y1, one along z at y2."""
    f1 = straight(origin + [0.0, y1, 0.0], [1, 0, 0], 2)
    f2 = straight(origin + [0.0, y2, 0.0], [0, 0, 1], 2)
    return [f1, f2]


def test_friction_direction_and_magnitude(tmp_path, plugin_so):
    box, origin = BOXES["ortho"]
    mu, vreg = 0.3, 1e-9
    V = np.array([[-0.05, 0.0, 0.1], [0.02, -0.1, 0.0], [0.3, 0.2, -0.1], [0.1, 0.25, 0.2]])
    sysm = chains(crossing_pair(0.4 * D, -0.4 * D, origin), box, V=V)
    extra = f"vreg {vreg}"
    lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(mu=mu, extra=extra), d_cut=2 * D)
    lm.run0()
    f = lm.forces()
    lm.close()
    fr, er, con = reference(sysm, mu=mu, vreg=vreg, want_pairs=True)
    assert len(con) == 1
    assert_forces(f, fr)
    # independent of the reference: contact at the middle of both segments (w = 1/2)
    fn = 250.0 * np.exp(-2.0 * (2 * 0.8 - 2))
    n = np.array([0.0, 1.0, 0.0])  # from fibre 2 to fibre 1
    du = 0.5 * (V[2] + V[3]) - 0.5 * (V[0] + V[1])  # fibre 2's contact point relative to fibre 1's
    ut = du - (du @ n) * n
    F1 = f[:2].sum(axis=0)
    assert F1 @ n == pytest.approx(fn, rel=1e-12)
    Ft = F1 - (F1 @ n) * n
    assert np.linalg.norm(Ft) == pytest.approx(mu * fn, rel=1e-9)
    np.testing.assert_allclose(Ft / np.linalg.norm(Ft), ut / np.linalg.norm(ut), atol=1e-9)
    np.testing.assert_allclose(f[2:].sum(axis=0), -F1, atol=1e-12 * fn)
    # the friction pair is a couple d n x F_T: the part of the rod-surface torque that the
    # centre-line model cannot carry (no spin); the normal force alone has zero net torque
    net = torque(sysm.X, f, np.zeros(3))
    np.testing.assert_allclose(net, np.cross(0.8 * D * n, Ft), atol=1e-9 * fn * L_SEG)


def test_friction_regularisation_and_off(tmp_path, plugin_so):
    box, origin = BOXES["ortho"]
    vreg = 0.01
    V = np.zeros((4, 3))
    V[2:, 0] = vreg  # fibre 2 slides along x at exactly vreg
    sysm = chains(crossing_pair(0.4 * D, -0.4 * D, origin), box, V=V)
    fn = 250.0 * np.exp(-2.0 * (2 * 0.8 - 2))
    lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(mu=0.5, extra=f"vreg {vreg}"), d_cut=2 * D)
    lm.run0()
    f = lm.forces()
    lm.close()
    assert f[:2, 0].sum() == pytest.approx(0.5 * fn / np.sqrt(2.0), rel=1e-12)
    # zeta stabilisation: vreg_eff = max(vreg, 2 mu |F_N| g / zeta), g = sum of ((1-w)^2 + w^2)
    # over both pieces (= 1 for two contacts at mid-segment)
    vs = 2 * 0.5 * fn * 1.0 / ZETA
    V2 = V.copy()
    V2[2:, 0] = vs  # slide at exactly the stabilised scale
    sys2 = chains(crossing_pair(0.4 * D, -0.4 * D, origin), box, V=V2)
    lm = Lmp(tmp_path, sys2, plugin_so, pair=pair_args(mu=0.5, extra=f"vreg {vreg} zeta {_g(ZETA)}"), d_cut=2 * D, name="stab")
    lm.run0()
    f = lm.forces()
    lm.close()
    assert vs > vreg
    assert f[:2, 0].sum() == pytest.approx(0.5 * fn / np.sqrt(2.0), rel=1e-12)
    # mu_f = 0: velocities ignored
    lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(mu=0.0), d_cut=2 * D, name="off")
    lm.run0()
    f = lm.forces()
    lm.close()
    assert np.abs(f[:, 0]).max() == 0.0 and np.abs(f[:, 2]).max() == 0.0


@pytest.mark.parametrize("across", [False, True])
def test_friction_affine_flow(tmp_path, plugin_so, across):
    """Zero bead velocities under fix deform: the relative velocity is the affine G*dy e_x,
    also when the two rods touch through the tilted, moving y boundary."""
    box = Box(1.2, 0.8, 1.0, xy=0.2)
    origin = np.array([0.6, 0.0 if across else 0.4, 0.5])
    mu, vreg = 0.4, 1e-9
    sysm = chains(crossing_pair(0.4 * D, -0.4 * D, origin), box)
    # fix deform sets h_rate only for a run of nonzero length (and from the tilt difference
    # over the run, so not too short either): one step of 1e-10 s
    dyn = [f"fix df all deform 1 xy erate {_g(G_RATE)} remap x flip yes", "timestep 1e-10"]
    lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(mu=mu, extra=f"vreg {vreg}"), d_cut=2 * D, dynamics=dyn)
    lm.L.command("run 1 post no")
    f = lm.forces()
    lm.close()
    fn = 250.0 * np.exp(-2.0 * (2 * 0.8 - 2))
    F1 = f[:2].sum(axis=0)  # upper fibre (y1 > y2): faster in +x, dragged back by the lower
    assert F1[1] == pytest.approx(fn, rel=1e-12)
    assert F1[0] == pytest.approx(-mu * fn, rel=1e-9)
    assert abs(F1[2]) <= 1e-9 * fn
    M = np.zeros((3, 3))
    M[0, 1] = G_RATE
    fr, _ = reference(sysm, mu=mu, vreg=vreg, M=M)
    assert_forces(f, fr)
    # the magnitude of the affine velocity matters once it is comparable to vreg
    vr = 0.5 * G_RATE * 0.8 * D
    lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(mu=mu, extra=f"vreg {_g(vr)}"), d_cut=2 * D, dynamics=dyn, name="v")
    lm.L.command("run 1 post no")
    f = lm.forces()
    lm.close()
    assert f[:2, 0].sum() == pytest.approx(-mu * fn / np.sqrt(1.25), rel=1e-7)  # h_rate rounding


def test_friction_random_velocities_dense(tmp_path, plugin_so):
    rng = np.random.default_rng(33)
    sysm = dense_system(rng, nfib=35)
    sysm.V = rng.normal(size=sysm.V.shape) * 0.2
    # affine velocity gradient of the deforming box: hdot h^-1 (the box has xz, yz tilts too,
    # which do not change: images across z carry no velocity jump, so M is not just G e_x e_y)
    Hdot = np.zeros((3, 3))
    Hdot[0, 1] = G_RATE * sysm.box.ly
    M = Hdot @ sysm.box.Hinv
    dc = 2.5 * D
    dyn = [f"fix df all deform 1 xy erate {_g(G_RATE)} remap x flip yes", "timestep 1e-10"]
    lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(A=500.0, mu=0.25, d_cut=dc, extra="vreg 0.003"), d_cut=dc, dynamics=dyn)
    lm.L.command("run 1 post no")
    f = lm.forces()
    lm.close()
    fr, er, con = reference(sysm, A=500.0, mu=0.25, d_cut=dc, M=M, vreg=0.003, want_pairs=True)
    assert len(con) > 10 and sum(c["n"][1] != 0 for c in con) > 0  # some through the y boundary
    assert_forces(f, fr)


# ---------------------------------------------------------------------------------------------
# 4. dynamics: two fibres sheared past each other never come closer than 0.8 D

N_DYN = 10
DT = 1e-5


def shear_pair(theta_deg, dy=0.2 * D, d_cut=2.5 * D):
    """Fibre 1 along the vorticity z at y = +dy/2; fibre 2 in the plane y = -dy/2 at theta
    from z (both orientations are fixed points of the lambda = 1 Jeffery orbit), placed
    downstream in x just out of contact range; the shear carries fibre 2 back past fibre 1.
    theta = 0 is the parallel case with the beads interleaved (axial offset l/2)."""
    box = Box(2.2, 0.6, 1.5, tri=True)
    c = np.array([1.1, 0.3, 0.75])
    th = np.radians(theta_deg)
    body = N_DYN * L_SEG
    xoff = 0.5 * body * np.sin(th) + d_cut + 0.1 * D
    f1 = straight(c + [0.0, 0.5 * dy, 0.0], [0, 0, 1], N_DYN)
    zoff = 0.5 * L_SEG if theta_deg == 0 else 0.0
    f2 = straight(c + [xoff, -0.5 * dy, zoff], [np.sin(th), 0.0, np.cos(th)], N_DYN)
    return chains([f1, f2], box), xoff


def chain_centroid(Xc, box):
    """Centroid of one chain of wrapped bead positions (made continuous by minimum images)."""
    e = box.min_image(np.diff(Xc, axis=0))
    return (Xc[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(e, axis=0)])).mean(axis=0)


def run_shear_pair(tmp_path, so, theta_deg, A, chunk=50, max_steps=600_000, mu=0.0, extra=""):
    d_cut = 2.5 * D
    sysm, xoff = shear_pair(theta_deg, d_cut=d_cut)
    dyn = [
        f"timestep {_g(DT)}",
        f"fix bd all brownian 1.0 4242 rng none gamma_t {_g(ZETA)}",
        f"fix df all deform 1 xy erate {_g(G_RATE)} remap x flip yes",
        "thermo 0",
    ]
    lm = Lmp(tmp_path, sysm, so, pair=pair_args(A=A, d_cut=d_cut, mu=mu, extra=extra), d_cut=d_cut, skin=0.02,
             bonds="harmonic", angles=True, dynamics=dyn, name=f"dyn{theta_deg}_{int(A)}")
    L = lm.L
    frames, boxes = [lm.positions()], [current_box(L)[0]]
    rel = 0.0  # accumulated x displacement of fibre 2's centroid relative to fibre 1's
    prev = None
    dmin, steps, passed = np.inf, 0, False
    while steps < max_steps:
        L.command(f"run {chunk} start 0 stop {max_steps} " + ("pre no post no" if steps else "post no"))
        steps += chunk
        X = lm.positions()
        b = current_box(L)[0]
        frames.append(X)
        boxes.append(b)
        dc = b.min_image(chain_centroid(X[N_DYN:], b) - chain_centroid(X[:N_DYN], b))
        if prev is not None:
            rel += b.min_image(dc - prev)[0]
        else:
            rel = dc[0]
        prev = dc
        if len(frames) >= 400 or rel < -(xoff + 0.01):
            dmin = min(dmin, min_distance_frames(np.array(frames), boxes, (0, N_DYN), (N_DYN, N_DYN)).min())
            frames, boxes = frames[-1:], boxes[-1:]
        if rel < -(xoff + 0.01):
            passed = True
            break
    # bond stretch and final state
    X = frames[-1]
    e = boxes[-1].min_image(np.diff(X.reshape(2, N_DYN, 3), axis=1).reshape(-1, 3))
    stretch = np.abs(np.linalg.norm(e, axis=1) / L_SEG - 1).max()
    lm.close()
    return dict(dmin=dmin, steps=steps, passed=passed, strain=steps * DT * G_RATE, stretch=stretch)


@pytest.mark.parametrize("A", [250.0, 1665.0])
@pytest.mark.parametrize("theta", [0, 3, 10, 57, 90])
def test_sheared_fibres_do_not_pass_through(tmp_path, plugin_so, theta, A):
    r = run_shear_pair(tmp_path, plugin_so, theta, A)
    print(f"theta {theta:2d} deg A {A:6.0f}: min d/D = {r['dmin'] / D:.3f} after {r['steps']} steps "
          f"(strain {r['strain']:.1f}), max bond stretch {r['stretch']:.2e}")
    assert r["passed"], r
    assert r["dmin"] < 2.5 * D  # they did meet (d_cut = 2.5 D)
    assert r["dmin"] >= 0.8 * D, r


# ---------------------------------------------------------------------------------------------
# 5. two MPI ranks give the serial forces


def mpi_cell(rng, npairs=16, nsingle=6):
    """Random bent fibres in contact pairs, some broken bonds, spheres and two-bead fragments,
    in a box tilted almost to the flip (fix deform flips it after ~30 steps)."""
    box = Box(1.6, 1.0, 1.0, xy=0.795, tri=True)
    fibres, broken = [], []
    tag = 1
    for _ in range(npairs):
        a, b = random_pair(rng)
        # make them longer: 6-9 beads
        a = random_chain(rng, int(rng.integers(6, 10)), a[0])
        k = int(rng.integers(0, len(a)))
        b = random_chain(rng, int(rng.integers(6, 10)), [0, 0, 0])
        m = int(rng.integers(0, len(b)))
        off = rng.normal(size=3)
        off *= rng.uniform(0.6, 1.6) * D / np.linalg.norm(off)
        b = b - b[m] + a[k] + off
        shift = rng.uniform(0, 1, 3) @ box.H.T
        for f in (a + shift, b + shift):
            fibres.append(f)
            if rng.uniform() < 0.3:
                broken.append(tag + int(rng.integers(0, len(f) - 1)))
            tag += len(f)
    for _ in range(nsingle):
        # a sphere and a two-bead fragment touching a random existing fibre
        host = fibres[int(rng.integers(0, len(fibres)))]
        k = int(rng.integers(0, len(host)))
        for nb in (1, 2):
            off = rng.normal(size=3)
            off *= rng.uniform(0.5, 1.5) * D / np.linalg.norm(off)
            fr = random_chain(rng, nb, [0, 0, 0])
            fibres.append(fr - fr[int(rng.integers(0, nb))] + host[k] + off)
            tag += nb
    return chains(fibres, box, broken=broken)


# the set-up shared by the MPI inputs
MPI_HEAD = """
units lj
atom_style molecular
atom_modify map array
boundary p p p
newton on
comm_modify cutoff {comm} vel yes
special_bonds lj 0 0 1
fix segflags all property/atom i_seg ghost yes
read_data {data} fix segflags NULL Seg
plugin load {so}
pair_style fibre/contact {pair}
pair_coeff * *
"""

MPI_INPUT = MPI_HEAD + """
bond_style zero
bond_coeff *
neighbor {skin} bin
neigh_modify every 1 delay 0 check yes
thermo_style custom step pe
# 1. the contact forces of the data file state (with bead velocities and the affine flow in
#    the friction: fix deform sets h_rate for a run of nonzero length, here one step of 1e-10 s)
fix df all deform 1 xy erate {G} remap x flip yes
timestep 1e-10
run 1 post no
write_dump all custom {out}/static.dump id x y z fx fy fz modify sort id format float %.17g
# 2. sheared overdamped dynamics through a box flip, then the contact forces of the end state
bond_style harmonic
bond_coeff 1 {kb} {l}
angle_style cosine
angle_coeff 1 {kbend}
timestep {dt}
fix bd all brownian 1.0 777 rng none gamma_t {zeta}
run {nsteps} post no
bond_style zero
bond_coeff *
angle_style zero
angle_coeff *
unfix bd
run 0 post no
write_dump all custom {out}/dyn.dump id x y z vx vy vz fx fy fz modify sort id format float %.17g
"""


def read_dump(path, box=False):
    lines = Path(path).read_text().splitlines()
    k = lines.index(next(l for l in lines if l.startswith("ITEM: ATOMS")))
    data = np.array([[float(v) for v in l.split()] for l in lines[k + 1 :]])
    if box:
        b = lines.index(next(l for l in lines if l.startswith("ITEM: BOX BOUNDS")))
        tilt = float(lines[b + 1].split()[2])  # xlo_bound xhi_bound xy
        return data, tilt
    return data


def test_two_ranks_match_serial(tmp_path, plugin_so):
    mpirun = Path(sys.executable).parent / "mpirun"
    lmp = Path(sys.executable).parent / "lmp"
    if not (mpirun.exists() and lmp.exists()):
        pytest.skip("no mpirun/lmp next to the Python executable")
    rng = np.random.default_rng(99)
    sysm = mpi_cell(rng)
    sysm.V = rng.normal(size=sysm.V.shape) * 0.05  # bead velocities for the friction
    data = tmp_path / "cell.data"
    write_data(data, sysm, angles=True)
    # friction stabilised with zeta: without it, the explicit Coulomb friction of sticking
    # contacts amplifies round-off (by ~mu F_N/(vreg zeta) per step) and the two rank layouts
    # drift apart at the 1e-9 level within 300 steps (bounded chatter, not an error)
    d_cut, skin, mu, vreg = 2.5 * D, 0.02, 0.3, 0.01
    M = np.zeros((3, 3))
    M[0, 1] = G_RATE  # xz = yz = 0: the affine gradient is simple shear
    fr, er, con = reference(sysm, A=1665.0, d_cut=d_cut, mu=mu, vreg=vreg, M=M, zeta=ZETA, want_pairs=True)
    assert len(con) >= 16
    # bonds across the periodic boundary
    Xw, img = sysm.box.wrap(sysm.X)
    assert any((img[a - 1] != img[b - 1]).any() for a, b in sysm.bonds)
    results = {}
    for np_ in (1, 2):
        out = tmp_path / f"np{np_}"
        out.mkdir()
        text = MPI_INPUT.format(comm=_g(comm_cutoff(d_cut, skin) * 1.0001), data=data, so=plugin_so,
                                pair=pair_args(A=1665.0, mu=mu, d_cut=d_cut, extra=f"vreg {vreg} zeta {_g(ZETA)}"),
                                skin=_g(skin), out=out,
                                kb=_g(K_BOND), l=_g(L_SEG), kbend=_g(K_BEND), dt=_g(DT), zeta=_g(ZETA),
                                G=_g(G_RATE), nsteps=300)
        (out / "in.lmp").write_text(text)
        proc = subprocess.run([str(mpirun), "-np", str(np_), str(lmp), "-in", "in.lmp", "-log", "log.lammps", "-nocite"],
                              cwd=out, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        log = (out / "log.lammps").read_text()
        assert f"{np_} by" in log or np_ == 1
        dyn, tilt = read_dump(out / "dyn.dump", box=True)
        assert tilt < 0.0  # the box flipped during the sheared run
        results[np_] = (read_dump(out / "static.dump"), dyn, log)
    s1, d1, _ = results[1]
    s2, d2, log2 = results[2]
    assert "2 by 1 by 1 MPI processor grid" in log2
    # contacts between segments whose beads live on different ranks (the split is at
    # lambda_x = 1/2 and at the periodic boundary)
    lam = Xw @ sysm.box.Hinv.T
    rank = (lam[:, 0] >= 0.5).astype(int)
    P = pieces(sysm)
    beads = [[P[c[k]]["own"]] + ([P[c[k]]["par"]] if P[c[k]]["par"] is not None else []) for c in con for k in ("p", "q")]
    mixed = sum(len({rank[b] for b in bb}) > 1 for bb in beads)
    split_bonds = sum(rank[a - 1] != rank[b - 1] for a, b in sysm.bonds)
    assert mixed >= 2 and split_bonds >= 4
    # 1. same state: serial LAMMPS against the reference, two ranks against serial (normal
    #    forces and friction with bead velocities and the affine flow)
    f1 = s1[:, 4:7]
    assert_forces(f1, fr)
    scale = np.abs(f1).max()
    err_static = np.abs(s2[:, 4:7] - f1).max() / scale
    assert err_static <= 1e-10
    # 2. after 300 sheared steps through the flip: the same trajectory and contact forces
    assert np.array_equal(d1[:, 0], d2[:, 0])
    assert np.abs(d2[:, 1:4] - d1[:, 1:4]).max() <= 1e-12
    scale = np.abs(d1[:, 7:10]).max()
    assert scale > 0
    err_dyn = np.abs(d2[:, 7:10] - d1[:, 7:10]).max() / scale
    assert err_dyn <= 1e-10
    print(f"2 ranks vs serial (relative to the largest force): same state {err_static:.1e}, "
          f"after 300 steps {err_dyn:.1e}")


# ---------------------------------------------------------------------------------------------
# clear errors


def _error_of(tmp_path, so, sysm, lines_edit, run=True, **kw):
    from fibrelammps._lammps import new_lammps

    data = Path(tmp_path) / "e.data"
    write_data(data, sysm)
    lines = lines_edit(input_lines(data, so, **kw))
    L = new_lammps()
    try:
        for line in lines:
            L.command(line)
        if run:
            L.command("run 0 post no")
    except Exception as exc:  # LAMMPS errors arrive as exceptions
        return str(exc)
    finally:
        L.close()
    return None


def _pair_system():
    box, origin = BOXES["ortho"]
    fibres, _ = geometry("crossing")
    return chains([f + origin for f in fibres], box)


@pytest.mark.parametrize(
    "what, edit, kw, needle",
    [
        ("no i_seg", lambda ls: [l.replace(" fix segflags NULL Seg", "") for l in ls if "property/atom" not in l], {}, "i_seg"),
        ("i_seg not on ghosts", lambda ls: [l.replace("ghost yes", "ghost no") for l in ls], {}, "ghosts"),
        ("comm cutoff", lambda ls: ls, {"comm": 0.3}, "comm_modify cutoff"),
        ("newton off", lambda ls: ls, {"newton": "off"}, "newton pair on"),
        ("no ghost velocities", lambda ls: [l.replace(" vel yes", "") for l in ls], {"pair": pair_args(mu=0.2)}, "comm_modify vel yes"),
        ("deform remap v", lambda ls: ls + ["fix df all deform 1 xy erate 1.0 remap v"], {"pair": pair_args(mu=0.2)}, "remap x"),
        ("bad args", lambda ls: ls, {"pair": "250 2 0.019"}, "expected A B D mu_f d_cut l_max"),
        ("bad keyword", lambda ls: ls, {"pair": pair_args(extra="foo 1")}, "keyword"),
    ],
)
def test_clear_errors(tmp_path, plugin_so, what, edit, kw, needle):
    sysm = _pair_system()
    if what == "deform remap v":
        sysm.box.tri = True
    kw = {"pair": pair_args(), "d_cut": 2 * D, **kw}
    msg = _error_of(tmp_path, plugin_so, sysm, edit, **kw)
    assert msg is not None and needle in msg, msg


@pytest.mark.parametrize("where", ["ortho", "tri"])
def test_error_bond_longer_than_l_max(tmp_path, plugin_so, where):
    """A bond longer than l_max stops the run with its length, also where the style meets it
    first as a ghost (the pair astride the periodic corner): not as a missing partner, whose
    remedy (a wider ghost shell) would not help."""
    box, origin = BOXES[where]
    fibres, _ = geometry("crossing")
    sysm = chains([f + origin for f in fibres], box)
    msg = _error_of(tmp_path, plugin_so, sysm, lambda ls: ls, pair=pair_args(l_max=0.09), d_cut=2 * D,
                    comm=comm_cutoff(2 * D, 0.02, l_max=0.09) * 1.001)
    assert msg is not None and "l_max" in msg and "not present" not in msg, msg
    assert re.search(r"has length 0\.1\d* > l_max|is 0\.1\d* long, beyond l_max", msg), msg


def test_error_inconsistent_flags(tmp_path, plugin_so):
    sysm = _pair_system()

    def edit(ls):  # bead 2 loses its backward flag although bead 1 says it is bonded to it
        return ls + ["set atom 2 i_seg 1"]

    msg = _error_of(tmp_path, plugin_so, sysm, edit, pair=pair_args(), d_cut=2 * D)
    assert msg is not None and "inconsistent" in msg, msg


@pytest.mark.parametrize("stab", ["", f"zeta {_g(ZETA)}"])
@pytest.mark.parametrize("theta", [0, 57])
def test_sheared_fibres_with_friction(tmp_path, plugin_so, theta, stab):
    """The same with Coulomb friction mu_f = 0.3 (default vreg, or stabilised with zeta):
    still no interpenetration, and they pass."""
    r = run_shear_pair(tmp_path, plugin_so, theta, 250.0, mu=0.3, extra=stab)
    print(f"theta {theta:2d} deg A 250 mu_f 0.3 {stab or 'vreg default'}: min d/D = {r['dmin'] / D:.3f} "
          f"after {r['steps']} steps")
    assert r["passed"], r
    assert 0.8 * D <= r["dmin"] < 2.5 * D, r


# ---------------------------------------------------------------------------------------------
# 6. the pruned inner list (prune M) visits every pair that interacts


def _pair_set(sysm, reach):
    """(piece p, piece q) pairs with some periodic image closer than ``reach``."""
    _, _, con = reference(sysm, A=1.0, d_cut=reach, want_pairs=True)
    return {(c["p"], c["q"]) for c in con}


@pytest.mark.parametrize("rate,margin", [(0.0, 0.2 * D), (150.0, 0.2 * D), (150.0, 2.0 * D), (600.0, 0.5 * D)])
def test_pruned_list_gives_the_same_trajectory(tmp_path, plugin_so, rate, margin):
    """Sheared overdamped dynamics of a dense tilted cell (bonds, bending, friction, box flips
    at the fast rate) with the pair list rebuilt exactly at every step (prune 0) and with the
    pruned list of margin M. Left-out pairs are provably beyond d_cut and each piece's partners
    are visited in index order, so every force sum, and hence the trajectory, must be
    bit-for-bit the same. The pruned run must have rebuilt its list, less often than every
    step, and pairs that started farther than d_cut + M must have come into contact
    (otherwise the test would not exercise the rebuild trigger)."""
    rng = np.random.default_rng(23)
    sysm = dense_system(rng, nfib=45, maxbeads=7)
    dc = 2.5 * D
    steps, dt = 400, 1e-5
    dyn = [f"fix df all deform 1 xy erate {_g(rate)} remap x flip yes", f"timestep {_g(dt)}",
           f"fix bd all brownian 1.0 99 rng none gamma_t {_g(ZETA)}", "thermo 0"]
    out = {}
    for m in (0.0, margin):
        lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(A=500.0, d_cut=dc, mu=0.3, extra=f"zeta {_g(ZETA)} prune {_g(m)}"),
                 d_cut=dc, bonds="harmonic", angles=True, dynamics=dyn, name=f"prune{m:g}")
        lm.L.command(f"run {steps} post no")
        _, vec = lm.energy()
        from lammps import LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR

        extra = [lm.L.extract_compute("cp", LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR)[k] for k in (3, 4)]
        out[m] = dict(X=lm.positions(), box=current_box(lm.L)[0], listed=extra[0], builds=extra[1], contacts=vec[0])
        lm.close()
    full, pruned = out[0.0], out[margin]
    assert np.array_equal(full["X"], pruned["X"]), np.abs(full["X"] - pruned["X"]).max()
    # (at the fast rate the box corners rebuild the bead list itself every few steps)
    assert 2 <= pruned["builds"] < steps <= full["builds"], (pruned["builds"], full["builds"])
    assert pruned["listed"] >= full["listed"]
    end = System(full["box"], full["X"], sysm.mol, sysm.bonds)
    new = _pair_set(end, dc) - _pair_set(sysm, dc + margin)
    print(f"rate {rate:g}/s, M = {margin / D:.1f} D: {pruned['builds']:.0f} list builds in {steps} steps, "
          f"{pruned['listed']:.0f} pairs listed ({full['listed']:.0f} within d_cut), {len(new)} pairs came into contact")
    assert new, "no pair entered the cutoff from beyond d_cut + M: the test does not exercise the trigger"


def test_the_box_strain_alone_brings_pairs_into_the_pruned_list(tmp_path, plugin_so):
    """Pairs that only the box's shear brings together: short fibres along the vorticity axis on a
    ring around a central one, just beyond d_cut + M in every direction of the shear plane, moved
    by fix deform's remap alone (no integrator, no LAMMPS re-neighbouring: nothing but the
    list's strain trigger can list them in time). The pruned list must give the forces of the
    list rebuilt at every step, at every step, while the ring is sheared by 0.6 into contact
    (the compressional directions close to 0.76 of their distance), and rebuild about once per
    strain 2 beta, beta = M / (4 (d_cut + M)): distances change by half the strain (the
    Frobenius norm of H - I, the bound before, took twice the rebuilds)."""
    dc, M = 2.5 * D, 0.5 * D
    R0 = dc + M
    # the partners one above the other along a long central fibre, so that they touch only it
    dirs = [sgn * th for th in np.radians(np.arange(0.0, 180.0, 15.0)) for sgn in (1, -1)]
    dz = 4 * L_SEG
    box = Box(1.0, 1.0, dz * (len(dirs) + 2), xy=-0.3)
    nc = int(round(dz * (len(dirs) + 0.5) / L_SEG))
    fibres = [straight((0.5, 0.5, 0.5 * box.lz), (0, 0, 1), nc)]
    for k, th in enumerate(dirs):
        sgn = 1.0 if k % 2 == 0 else -1.0
        off = sgn * 1.02 * R0 * np.array([np.cos(abs(th)), np.sin(abs(th)), 0.0])
        fibres.append(straight(np.array([0.5, 0.5, dz * (k + 1.5)]) + off, (0, 0, 1), 3))
    sysm = chains(fibres, box)
    gamma, steps, dt = 0.6, 300, 1e-3
    dyn = [f"fix df all deform 1 xy erate {_g(gamma / (steps * dt))} remap x flip no", f"timestep {_g(dt)}",
           "neigh_modify every 1000000000 delay 0 check no", "thermo 0"]
    forces, builds = {}, {}
    for m in (0.0, M):
        lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(A=500.0, d_cut=dc, extra=f"prune {_g(m)}"), d_cut=dc,
                 dynamics=dyn, name=f"strain{m:g}")
        from lammps import LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR

        frames = []
        lm.L.command(f"run 0 start 0 stop {steps} post no")    # (fix deform takes its rate's end here)
        for _ in range(steps // 10):
            # (a set-up would re-neighbour; start/stop keep fix deform's clock)
            lm.L.command(f"run 10 start 0 stop {steps} pre no post no")
            frames.append(lm.forces())
        forces[m] = np.array(frames)
        builds[m] = lm.L.extract_compute("cp", LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR)[4]
        lm.close()
    touching = np.abs(forces[0.0]).max(axis=(1, 2)) > 0
    assert touching[-1] and not touching[0], "the shear did not bring the ring into contact"
    assert np.array_equal(forces[0.0], forces[M]), np.abs(forces[0.0] - forces[M]).max()
    beta = M / (4 * R0)
    print(f"{builds[M]:.0f} list builds over a strain of {gamma} (beta = {beta:.3f})")
    assert gamma / (2.2 * beta) <= builds[M] <= gamma / (1.8 * beta) + 2, builds[M]


def test_prune_keyword_errors(tmp_path, plugin_so):
    sysm = dense_system(np.random.default_rng(3), nfib=5)
    with pytest.raises(Exception, match="prune must be >= 0"):
        Lmp(tmp_path, sysm, plugin_so, pair=pair_args(d_cut=2 * D, extra="prune -1"), d_cut=2 * D)


# ---------------------------------------------------------------------------------------------
# 7. the per-piece refresh of the pair list: only the pieces that moved are re-searched


def _list_counters(L):
    """[5] full list builds, [6] pieces re-searched, [7] pieces checked on the steps without a full build."""
    from lammps import LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR

    return [L.extract_compute("cp", LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR)[k] for k in (4, 5, 6)]


def _forces_by_step(directory):
    return [np.loadtxt(p, skiprows=9) for p in sorted(Path(directory).glob("f.*.dump"), key=lambda p: int(p.name.split(".")[1]))]


def test_refresh_covers_the_partners_earlier_motion(tmp_path, plugin_so):
    """The worst case of a partial refresh, prescribed with fix move (forces do not move the
    beads): fibre Q first moves 0.95 tau away from fibre P (too little to be re-searched,
    tau = 3 M / 8 the style's threshold on a piece's motion bound), then P jumps 1.2 tau towards
    Q and is re-searched with the pair just beyond R0 = d_cut + M; one step later Q swings back
    1.9 tau (its bound still 0.95 tau) and P moves 0.99 tau more (bound < tau): the pair is
    closer than d_cut although neither piece was re-searched since. The forces are right only
    if P's re-search listed Q out to R0 + (1 + beta)/(1 - beta) m_Q, the term for Q's motion
    before it. Forces at every step against the exact list (prune 0), bit for bit; the pruned
    run built its list once and refreshed it."""
    M, dc = 0.5 * D, 2.5 * D
    R0 = dc + M
    tau = 3.0 * M / 8.0
    box = Box(1.6, 1.6, 1.6)
    c = np.array([0.8, 0.8, 0.8])
    zP = R0 + 0.27 * tau  # so that the gap is R0 + 0.02 tau at P's re-search, d_cut - 0.2 tau after
    k = (np.arange(7) - 3 + 0.5) * L_SEG  # the crossing at the middle of an interior segment
    P = c + np.outer(k, [1, 0, 0]) + [0, 0, zP]
    Q = c + np.outer(k, [0, 1, 0])
    fillers = [c + [x, y, 0.0] + np.outer(k, [1, 1, 0]) / np.sqrt(2) for x, y in ((-0.3, 0.3), (0.3, -0.3), (0.3, 0.3))]
    sysm = chains([P, Q, *fillers], box)
    moves = [
        "group pfib molecule 1", "group qfib molecule 2",
        f"variable dzp equal (step>=4)*{_g(-1.2 * tau)}+(step>=6)*{_g(-0.99 * tau)}",
        f"variable dzq equal (step>=2)*{_g(-0.95 * tau)}+(step>=6)*{_g(1.9 * tau)}",
        "fix mp pfib move variable NULL NULL v_dzp NULL NULL NULL",
        "fix mq qfib move variable NULL NULL v_dzq NULL NULL NULL",
        "timestep 1e-5", "thermo 0",
    ]
    out = {}
    for m in (0.0, M):
        d = tmp_path / f"m{m:g}"
        d.mkdir()
        lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(d_cut=dc, extra=f"prune {_g(m)}"), d_cut=dc, name=f"m{m:g}",
                 dynamics=moves + [f"dump fd all custom 1 {d}/f.*.dump id fx fy fz", "dump_modify fd sort id format float %.17g"])
        lm.L.command("run 8 post no")
        out[m] = _forces_by_step(d), _list_counters(lm.L), lm.energy()[1][0]
        lm.close()
    (f_full, _, n_full), (f_pruned, (builds, refreshed, checked), n_pruned) = out[0.0], out[M]
    assert len(f_full) == len(f_pruned) == 9
    contact = [bool(np.abs(f[:, 1:]).max() > 0) for f in f_full]
    assert contact == [False] * 6 + [True] * 3  # the pair enters d_cut at step 6
    for step, (a, b) in enumerate(zip(f_full, f_pruned)):
        assert np.array_equal(a, b), (step, np.abs(a - b).max())
    assert n_full == n_pruned == 1
    # re-searched: Q's end pieces at step 2 (bound (1 + 2 ext) 0.95 tau), P's six at step 4,
    # the end pieces of both at step 6; the crossing pieces once (P's) and never (Q's)
    assert builds == 1 and refreshed == 12 and checked > 0 and checked % 8 == 0


def _pulled_cell(rng):
    """A dense tilted cell in which four fibres are pulled through the others (z), fast
    enough to be re-searched every few steps while the rest drift slowly."""
    sysm = dense_system(rng, nfib=45, maxbeads=7)
    starts = np.cumsum([0] + [int((sysm.mol == f).sum()) for f in range(1, sysm.mol.max() + 1)])
    long = [f for f in range(1, sysm.mol.max() + 1) if (sysm.mol == f).sum() >= 5][:4]
    ids = [t + 1 for f in long for t in range(starts[f - 1], starts[f])]
    return sysm, ids


def test_refresh_with_fast_fibres_through_a_sheared_cell(tmp_path, plugin_so):
    """The hard case for the refresh: four fibres pulled (30 mN per bead, ~1.6 um per step)
    through a dense sheared cell (bonds, bending, friction, a box flip), so that pieces
    re-searched at every few steps meet pieces that were not. The trajectory must be the one
    of the exact list (prune 0) bit for bit, with partial refreshes doing most of the work:
    fewer full builds than refreshes, and a small fraction re-searched."""
    rng = np.random.default_rng(31)
    sysm, fast = _pulled_cell(rng)
    dc, M = 2.5 * D, 0.5 * D
    steps = 300
    dyn = ["fix df all deform 1 xy erate 150 remap x flip yes", "timestep 1e-5",
           f"fix bd all brownian 1.0 99 rng none gamma_t {_g(ZETA)}", "thermo 0",
           f"group fast id {' '.join(map(str, fast))}", "fix pull fast addforce 0 0 3e4"]
    out = {}
    for m in (0.0, M):
        lm = Lmp(tmp_path, sysm, plugin_so, pair=pair_args(A=500.0, d_cut=dc, mu=0.3, extra=f"zeta {_g(ZETA)} prune {_g(m)}"),
                 d_cut=dc, bonds="harmonic", angles=True, dynamics=dyn, name=f"pull{m:g}", skin=0.04)
        z0 = lm.positions()[np.array(fast) - 1, 2]
        lm.L.command(f"run {steps} post no")
        X = lm.positions()
        out[m] = dict(X=X, counters=_list_counters(lm.L), tilt=current_box(lm.L)[0].xy,
                      pulled=np.abs(np.unwrap(X[np.array(fast) - 1, 2] - z0, period=0.75)).min())
        lm.close()
    full, pruned = out[0.0], out[M]
    assert full["tilt"] < 0.25  # the box flipped
    assert full["pulled"] > 10 * D, full["pulled"]  # each pulled fibre went through the others
    assert np.array_equal(full["X"], pruned["X"]), np.abs(full["X"] - pruned["X"]).max()
    builds, refreshed, checked = pruned["counters"]
    nsteps_kept = steps + 1 - builds
    assert refreshed > 0 and builds < nsteps_kept, pruned["counters"]
    assert refreshed / checked < 0.25, pruned["counters"]
    print(f"{builds:.0f} full builds in {steps} steps, {refreshed / checked:.1%} of the pieces re-searched per other step")


REFRESH_MPI_INPUT = MPI_HEAD + """
bond_style harmonic
bond_coeff 1 {kb} {l}
angle_style cosine
angle_coeff 1 {kbend}
neighbor {skin} bin
neigh_modify every 1 delay 0 check yes
compute cp all pair fibre/contact
thermo_style custom step c_cp[5] c_cp[6] c_cp[7]
thermo_modify norm no format float %.17g
thermo {nsteps}
fix df all deform 1 xy erate 150 remap x flip yes
timestep 1e-5
fix bd all brownian 1.0 777 rng none gamma_t {zeta}
group fast id {fast}
fix pull fast addforce 0 0 3e4
run {nsteps} post no
write_dump all custom {out}/dyn.dump id x y z fx fy fz modify sort id format float %.17g
"""


def test_refresh_on_two_ranks_matches_serial(tmp_path, plugin_so):
    """The refresh with the fast fibres of the sheared cell on one and two ranks (each rank
    refreshes its own pairs, ghost pieces with their own references, at its own times):
    serial with the refresh is the exact list (prune 0) bit for bit, and two ranks give the
    serial trajectory through the box flip."""
    mpirun = Path(sys.executable).parent / "mpirun"
    lmp = Path(sys.executable).parent / "lmp"
    if not (mpirun.exists() and lmp.exists()):
        pytest.skip("no mpirun/lmp next to the Python executable")
    sysm, fast = _pulled_cell(np.random.default_rng(31))
    data = tmp_path / "cell.data"
    write_data(data, sysm, angles=True)
    dc, skin, M, steps = 2.5 * D, 0.04, 0.5 * D, 300
    runs = {}
    for np_, m in ((1, 0.0), (1, M), (2, M)):
        out = tmp_path / f"np{np_}_m{m:g}"
        out.mkdir()
        text = REFRESH_MPI_INPUT.format(comm=_g(comm_cutoff(dc, skin) * 1.0001), data=data, so=plugin_so,
                                        pair=pair_args(A=500.0, mu=0.3, d_cut=dc, extra=f"zeta {_g(ZETA)} prune {_g(m)}"),
                                        kb=_g(K_BOND), l=_g(L_SEG), kbend=_g(K_BEND), skin=_g(skin), nsteps=steps,
                                        zeta=_g(ZETA), fast=" ".join(map(str, fast)), out=out)
        (out / "in.lmp").write_text(text)
        proc = subprocess.run([str(mpirun), "-np", str(np_), str(lmp), "-in", "in.lmp", "-log", "log.lammps", "-nocite"],
                              cwd=out, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        log = (out / "log.lammps").read_text().splitlines()
        head = next(k for k, l in enumerate(log) if l.split()[:2] == ["Step", "c_cp[5]"])
        counters = [float(v) for v in log[head + 2].split()[1:]]
        dyn, tilt = read_dump(out / "dyn.dump", box=True)
        assert tilt < 0.25  # the box flipped
        runs[np_, m] = dyn, counters
    (exact, _), (serial, c1), (two, c2) = runs[1, 0.0], runs[1, M], runs[2, M]
    assert np.array_equal(serial[:, :4], exact[:, :4]), np.abs(serial[:, 1:4] - exact[:, 1:4]).max()
    assert np.array_equal(two[:, 0], serial[:, 0])
    err = np.abs(two[:, 1:4] - serial[:, 1:4]).max()
    assert err <= 1e-12, err
    # both ranks refreshed partially (the counters are summed over the ranks)
    assert c1[1] > 0 and c2[1] > 0 and c2[0] < 2 * (steps + 1), (c1, c2)
    print(f"serial: {c1[0]:.0f} builds, {c1[1] / c1[2]:.1%} re-searched; two ranks: {c2[0]:.0f} builds (both ranks), "
          f"{c2[1] / c2[2]:.1%} re-searched; positions differ by {err:.1e}")
