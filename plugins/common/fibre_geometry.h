// Closest points of two rod pieces, shared by the fibrelammps styles (the contact style's
// forces and the implicit fix's end-of-step contact check use the same geometry).
#ifndef FIBRE_GEOMETRY_H
#define FIBRE_GEOMETRY_H

#include <cmath>

inline double fibre_dot3(const double *a, const double *b)
{
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

inline double fibre_clamp01(double s)
{
  return s < 0.0 ? 0.0 : (s > 1.0 ? 1.0 : s);
}

// Closest points of P(s) = p0 + s u and Q(t) = q0 + t v with s, t in [0, 1].
// A degenerate piece (|u|^2 <= small) is a point. Parallel pieces (sin^2 of the angle below
// par_eps) have a line of closest pairs: take the middle of the overlap of their projections
// (or the nearest ends when they do not overlap), so that the force acts at the centre of
// the touching stretch rather than at an arbitrary end.
inline void fibre_closest_params(const double *p0, const double *u, const double *q0, const double *v,
                                 double small, double &s, double &t)
{
  const double par_eps = 1.0e-10;
  double r[3] = {p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2]};
  double a = fibre_dot3(u, u), b = fibre_dot3(u, v), c = fibre_dot3(v, v);
  double dd = fibre_dot3(u, r), e = fibre_dot3(v, r);

  if (a <= small) {
    s = 0.0;
    t = (c <= small) ? 0.0 : fibre_clamp01(e / c);
    return;
  }
  if (c <= small) {
    t = 0.0;
    s = fibre_clamp01(-dd / a);
    return;
  }
  double det = a * c - b * b;
  if (det > par_eps * a * c) {
    s = fibre_clamp01((b * e - c * dd) / det);
  } else {
    double s0 = -dd / a, s1 = (b - dd) / a;    // where q0 and q0+v project onto P
    double smin = s0 < s1 ? s0 : s1, smax = s0 < s1 ? s1 : s0;
    double lo = smin > 0.0 ? smin : 0.0, hi = smax < 1.0 ? smax : 1.0;
    if (lo <= hi)
      s = 0.5 * (lo + hi);
    else
      s = (smin > 1.0) ? 1.0 : 0.0;
  }
  t = (b * s + e) / c;
  if (t < 0.0) {
    t = 0.0;
    s = fibre_clamp01(-dd / a);
  } else if (t > 1.0) {
    t = 1.0;
    s = fibre_clamp01((b - dd) / a);
  }
}

// The shortest distance between the pieces P and Q (as above).
inline double fibre_piece_distance(const double *p0, const double *u, const double *q0, const double *v,
                                   double small)
{
  double s, t;
  fibre_closest_params(p0, u, q0, v, small, s, t);
  double d[3];
  for (int k = 0; k < 3; k++) d[k] = p0[k] + s * u[k] - q0[k] - t * v[k];
  return std::sqrt(fibre_dot3(d, d));
}

#endif
