// The affine motion of LAMMPS' deforming box, shared by the fibrelammps styles. h is LAMMPS'
// upper-triangular box matrix stored as h = (h0, h1, h2, h3 = yz, h4 = xz, h5 = xy).
#ifndef FIBRE_AFFINE_H
#define FIBRE_AFFINE_H

// H = h href^-1: the map that takes positions relative to the box origin at href to now
inline void fibre_affine_map(const double *h, const double *href, double H[3][3])
{
  const double a = 1.0 / href[0], b = 1.0 / href[1], c = 1.0 / href[2];
  const double r5 = -href[5] * a * b, r3 = -href[3] * b * c;
  const double r4 = (href[5] * href[3] - href[1] * href[4]) * a * b * c;
  H[0][0] = h[0] * a;
  H[0][1] = h[0] * r5 + h[5] * b;
  H[0][2] = h[0] * r4 + h[5] * r3 + h[4] * c;
  H[1][0] = 0.0;
  H[1][1] = h[1] * b;
  H[1][2] = h[1] * r3 + h[3] * c;
  H[2][0] = 0.0;
  H[2][1] = 0.0;
  H[2][2] = h[2] * c;
}

// eps = max(1 - s_min, s_max - 1) over the singular values s of H: the affine map changes every
// distance r by at most eps r, (1 - eps) r <= |H r| <= (1 + eps) r. A simple shear by gamma
// gives eps = gamma/2 + O(gamma^2), half of |H - I|_F (a pair's separation turns more than it
// shrinks or grows). The eigenvalues of H^T H by the trigonometric formula for a symmetric 3x3;
// the margin covers its round-off (~1e-8 of the spread near repeated eigenvalues).
inline double fibre_affine_distortion(const double H[3][3])
{
  double S[3][3];
  for (int r = 0; r < 3; r++)
    for (int c = 0; c < 3; c++) S[r][c] = H[0][r] * H[0][c] + H[1][r] * H[1][c] + H[2][r] * H[2][c];
  const double q = (S[0][0] + S[1][1] + S[2][2]) / 3.0;
  const double off = S[0][1] * S[0][1] + S[0][2] * S[0][2] + S[1][2] * S[1][2];
  const double d0 = S[0][0] - q, d1 = S[1][1] - q, d2 = S[2][2] - q;
  const double p = __builtin_sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * off) / 6.0);
  double lmin = q, lmax = q;
  if (p > 0.0) {
    // B = (S - q I) / p; its eigenvalues are 2 cos(phi + 2 pi k / 3), det B = 2 cos(3 phi)
    const double b00 = d0 / p, b11 = d1 / p, b22 = d2 / p;
    const double b01 = S[0][1] / p, b02 = S[0][2] / p, b12 = S[1][2] / p;
    double hr = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) +
                       b02 * (b01 * b12 - b11 * b02));
    hr = hr < -1.0 ? -1.0 : (hr > 1.0 ? 1.0 : hr);
    const double phi = __builtin_acos(hr) / 3.0;
    lmax = q + 2.0 * p * __builtin_cos(phi);
    lmin = q + 2.0 * p * __builtin_cos(phi + 2.0943951023931954923);
  }
  const double smin = __builtin_sqrt(lmin > 0.0 ? lmin : 0.0), smax = __builtin_sqrt(lmax);
  const double eps = 1.0 - smin > smax - 1.0 ? 1.0 - smin : smax - 1.0;
  return eps + 1.0e-6 * p + 1.0e-12;
}

// out = M d for a 3x3 matrix M (the flow across a separation d: du = M d)
inline void fibre_affine_apply(const double M[3][3], const double *d, double *out)
{
  for (int r = 0; r < 3; r++) out[r] = M[r][0] * d[0] + M[r][1] * d[1] + M[r][2] * d[2];
}

// M = hdot h^-1, the velocity gradient of the affine flow (du = M dx); hdot = h_rate, hinv =
// h_inv in LAMMPS' storage
inline void fibre_affine_rate(const double *hr, const double *hi, double M[3][3])
{
  const double Hd[3][3] = {{hr[0], hr[5], hr[4]}, {0.0, hr[1], hr[3]}, {0.0, 0.0, hr[2]}};
  const double Hi[3][3] = {{hi[0], hi[5], hi[4]}, {0.0, hi[1], hi[3]}, {0.0, 0.0, hi[2]}};
  for (int r = 0; r < 3; r++)
    for (int c = 0; c < 3; c++) {
      double s = 0.0;
      for (int k = 0; k < 3; k++) s += Hd[r][k] * Hi[k][c];
      M[r][c] = s;
    }
}

#endif
