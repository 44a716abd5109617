"""Geometric facts about fibre centre lines, each in one function (model units: mm)."""

from __future__ import annotations

import numpy as np


def segment_distance(p0, p1, q0, q1):
    """Closest distance between the segments ``p0-p1`` and ``q0-q1``.

    Vectorised over leading axes (they broadcast).  Handles parallel segments and
    degenerate (zero-length) segments.

    Parameters
    ----------
    p0, p1 : array_like
        ``(..., 3)`` end points of the first segment(s), any length unit (mm here).
    q0, q1 : array_like
        ``(..., 3)`` end points of the second segment(s), same unit.

    Returns
    -------
    d : numpy.ndarray
        ``(...)`` closest distance, same unit as the inputs.
    s : numpy.ndarray
        ``(...)`` parameter in ``[0, 1]`` of the closest point ``p0 + s (p1 - p0)``.
    t : numpy.ndarray
        ``(...)`` parameter in ``[0, 1]`` of the closest point ``q0 + t (q1 - q0)``.
        Where the closest points are not unique (parallel overlapping segments, or a
        point segment) one valid pair is returned.

    Notes
    -----
    Five candidate pairs ``(s, t)`` are evaluated and the closest is kept: the
    interior solution with clamping after Ericson, *Real-Time Collision Detection*
    (2005), section 5.1.9 (with the denominator ``|d1 x d2|^2`` taken from the cross
    product, free of cancellation), and the four end-point-to-segment projections.
    Every candidate is a true pair of points on the segments, and for parallel,
    nearly parallel and degenerate segments an end-point projection is exact, so the
    result is accurate to rounding in all cases.
    """
    p0, p1, q0, q1 = np.broadcast_arrays(
        *(np.asarray(x, dtype=np.float64) for x in (p0, p1, q0, q1))
    )
    if p0.shape[-1:] != (3,):
        raise ValueError("segment_distance: points must have a last axis of length 3")
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    b = np.einsum("...i,...i->...", d1, d2)
    c = np.einsum("...i,...i->...", d1, r)
    f = np.einsum("...i,...i->...", d2, r)
    n = np.cross(d1, d2)
    den = np.einsum("...i,...i->...", n, n)
    a_safe = np.where(a > 0.0, a, 1.0)
    e_safe = np.where(e > 0.0, e, 1.0)
    skew = den > 0.0

    # Interior solution, clamped (Ericson).
    with np.errstate(divide="ignore", invalid="ignore"):
        s_i = np.where(skew, (b * f - c * e) / np.where(skew, den, 1.0), 0.0)
    s_i = np.clip(s_i, 0.0, 1.0)
    t_raw = (b * s_i + f) / e_safe
    t_i = np.clip(t_raw, 0.0, 1.0)
    s_i = np.where(t_raw < 0.0, np.clip(-c / a_safe, 0.0, 1.0), s_i)
    s_i = np.where(t_raw > 1.0, np.clip((b - c) / a_safe, 0.0, 1.0), s_i)

    zero = np.zeros_like(a)
    one = np.ones_like(a)
    s_all = np.stack([
        s_i,
        zero,  # p0 against segment q
        one,  # p1 against segment q
        np.clip(-c / a_safe, 0.0, 1.0),  # q0 against segment p
        np.clip((b - c) / a_safe, 0.0, 1.0),  # q1 against segment p
    ])
    t_all = np.stack([
        t_i,
        np.clip(f / e_safe, 0.0, 1.0),
        np.clip((b + f) / e_safe, 0.0, 1.0),
        zero,
        one,
    ])
    diff = r[None] + s_all[..., None] * d1[None] - t_all[..., None] * d2[None]
    dist2 = np.einsum("...i,...i->...", diff, diff)
    k = np.argmin(dist2, axis=0)[None]
    d = np.sqrt(np.take_along_axis(dist2, k, axis=0)[0])
    s = np.take_along_axis(s_all, k, axis=0)[0]
    t = np.take_along_axis(t_all, k, axis=0)[0]
    return d, s, t


def bond_orientation_tensor(x, bonds, box):
    """Second-order orientation tensor a_ij = <p_i p_j> over the bonds of a frame.

    p is the unit vector of each bond (minimum image in the triclinic box), every bond counted
    once: all bonds are one segment long, so this is the length-weighted average over the
    fibre material (trace 1).

    Parameters
    ----------
    x : (n, 3) array
        Bead positions, mm (wrapped or unwrapped).
    bonds : (nb, 2) int array
        0-based bead pairs.
    box : tuple
        (xprd, yprd, zprd, xy, xz, yz), mm (LAMMPS' convention).

    Returns
    -------
    a : (3, 3) array
        The tensor (zeros when there is no bond).
    vec : (nb, 3) array
        The minimum-image bond vectors, mm.
    """
    from .hydro import minimum_image

    bonds = np.asarray(bonds, int).reshape(-1, 2)
    x = np.asarray(x, float)
    if not len(bonds):
        return np.zeros((3, 3)), np.zeros((0, 3))
    vec = minimum_image(x[bonds[:, 1]] - x[bonds[:, 0]], box)
    p = vec / np.linalg.norm(vec, axis=1, keepdims=True)
    return p.T @ p / len(p), vec
