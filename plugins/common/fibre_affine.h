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

// |H - I|_F: bounds how much the affine map changes any distance r (by at most this times r)
inline double fibre_affine_strain(const double H[3][3])
{
  double s = 0.0;
  for (int r = 0; r < 3; r++)
    for (int c = 0; c < 3; c++) {
      double e = H[r][c] - (r == c ? 1.0 : 0.0);
      s += e * e;
    }
  return __builtin_sqrt(s);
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
