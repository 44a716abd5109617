// The joint force of angle_style fibre/bend (E = K alpha^2 / 2, alpha = pi - theta the bend
// angle at the middle atom): one function, used by the angle style and by fix fibre/implicit
// (whose BDF2 step extrapolates the bonded forces from one step to the next).
#ifndef FIBRE_BEND_FORCE_H
#define FIBRE_BEND_FORCE_H

#include <cmath>

// alpha / sin(alpha) with a series for small alpha; large near a full fold (alpha -> pi),
// which only a broken simulation reaches: cap it so the force stays finite.
inline double fibre_alpha_over_sin(double alpha, double s)
{
  if (alpha < 1.0e-4) return 1.0 + alpha * alpha / 6.0;
  if (s < 1.0e-8) s = 1.0e-8;
  return alpha / s;
}

// d1 = x1 - x2, d2 = x3 - x2 (x2 the joint): the forces f1 on atom 1 and f3 on atom 3 (atom 2
// takes -(f1 + f3)); returns alpha. dE/dc = K alpha/sin(alpha), so F1 = -dE/dc dc/dx1 (the
// cosine style with K -> K alpha/sin alpha): exact and smooth as alpha -> 0.
inline double fibre_bend_force(double K, const double *d1, const double *d2, double *f1, double *f3)
{
  const double d1x = d1[0], d1y = d1[1], d1z = d1[2], d2x = d2[0], d2y = d2[1], d2z = d2[2];
  double rsq1 = d1x * d1x + d1y * d1y + d1z * d1z;
  double rsq2 = d2x * d2x + d2y * d2y + d2z * d2z;
  double r1 = sqrt(rsq1), r2 = sqrt(rsq2);

  double c = (d1x * d2x + d1y * d2y + d1z * d2z) / (r1 * r2);
  double cx = d1y * d2z - d1z * d2y, cy = d1z * d2x - d1x * d2z, cz = d1x * d2y - d1y * d2x;
  double s = sqrt(cx * cx + cy * cy + cz * cz) / (r1 * r2);
  double alpha = atan2(s, -c);    // bend angle in [0, pi], accurate near 0

  double a = K * fibre_alpha_over_sin(alpha, s);
  double a11 = a * c / rsq1;
  double a12 = -a / (r1 * r2);
  double a22 = a * c / rsq2;

  f1[0] = a11 * d1x + a12 * d2x;
  f1[1] = a11 * d1y + a12 * d2y;
  f1[2] = a11 * d1z + a12 * d2z;
  f3[0] = a22 * d2x + a12 * d1x;
  f3[1] = a22 * d2y + a12 * d1y;
  f3[2] = a22 * d2z + a12 * d1z;
  return alpha;
}

#endif
