// The linearised contact forces that pair_style fibre/contact hands to fix fibre/implicit.
// One link per interacting piece pair: the force on the pair is f = -k (n . C dx) n for a
// displacement dx of its (up to four) atoms, C dx = sum_m c[m] dx[a[m]] the displacement of
// one closest point relative to the other (lever-rule weights, signed), k = -dF_N/dd >= 0.
// The pair style fills it at every force call while `enabled` is set.
#ifndef FIBRE_JACOBIAN_H
#define FIBRE_JACOBIAN_H

#include <cmath>
#include <vector>

struct FibreContactLink {
  int a[4];       // atom indices (local or ghost); -1 for an unused slot
  double c[4];    // signed lever-rule weights: +(1-w_i), +w_i, -(1-w_j), -w_j
  double n[3];    // unit normal
  double k;       // normal stiffness -dF_N/dd
  double del[3];  // closest-point separation X_i - X_j (for the affine flow term)
  double wr[4];   // the pieces along their segments a[0] -> a[1] and a[2] -> a[3]: w from
                  // wr[0] to wr[0] + wr[1], and from wr[2] to wr[2] + wr[3] (span 0: a sphere)
};

// The normal force law of the links, F(d) = A [exp(-B (2d/D - 2)) - ex_cut] for d < d_cut and
// 0 beyond (ex_cut: the shift that makes it vanish at d_cut, or 0), so that the fix can
// evaluate it where the step takes a pair. Links with k = 0 are pairs listed beyond d_cut (up
// to `reach`): geometry only, for pairs that the step may bring into range.
struct FibreContactJacobian {
  int enabled = 0;
  // A bond longer than l_max voids the style's cutoffs. With tolerate_stretch (set by the fix
  // when its driver runs such a step again, `stretch retry`) the style records the longest one
  // it met in `stretched` (mm; the fix reads, reduces and resets it) and goes on, instead of
  // stopping on the one rank that met it.
  int tolerate_stretch = 0;
  double stretched = 0.0;
  // The deepest overlap 1 - d/D past D/2 that a step carried a contact pair into (the fix's
  // end-of-step check, with tolerate_stretch; 0: none; the fix reads, reduces and resets it).
  double overlap = 0.0;
  std::vector<FibreContactLink> links;
  double A = 0.0, B = 1.0, D = 1.0, d_cut = 0.0, ex_cut = 0.0, reach = 0.0;

  double force(double d) const
  {
    return d < d_cut ? A * (std::exp(-B * (2.0 * d / D - 2.0)) - ex_cut) : 0.0;
  }
  double stiffness(double d) const
  {
    return d < d_cut ? 2.0 * A * B / D * std::exp(-B * (2.0 * d / D - 2.0)) : 0.0;
  }
  // The law as the fix's contact iterations see it: below d = D/2 (F = A e^B) continued along
  // its tangent, so that a trial distance far past contact (a large step's first guess can put
  // a pair several D through its partner, where the exponential is astronomically large)
  // gives a finite, useful correction; the balance of any load below A e^B is unchanged.
  double trial_force(double d) const
  {
    const double lo = 0.5 * D;
    return d < lo ? force(lo) - stiffness(lo) * (d - lo) : force(d);
  }
  double trial_stiffness(double d) const { return stiffness(d < 0.5 * D ? 0.5 * D : d); }
};

#endif
