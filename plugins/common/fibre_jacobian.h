// The linearised contact forces that pair_style fibre/contact hands to fix fibre/implicit.
// One link per interacting piece pair: the force on the pair is f = -k (n . C dx) n for a
// displacement dx of its (up to four) atoms, C dx = sum_m c[m] dx[a[m]] the displacement of
// one closest point relative to the other (lever-rule weights, signed), k = -dF_N/dd >= 0.
// The pair style fills it at every force call while `enabled` is set.
#ifndef FIBRE_JACOBIAN_H
#define FIBRE_JACOBIAN_H

#include <vector>

struct FibreContactLink {
  int a[4];       // atom indices (local or ghost); -1 for an unused slot
  double c[4];    // signed lever-rule weights: +(1-w_i), +w_i, -(1-w_j), -w_j
  double n[3];    // unit normal
  double k;       // normal stiffness -dF_N/dd
  double del[3];  // closest-point separation X_i - X_j (for the affine flow term)
};

struct FibreContactJacobian {
  int enabled = 0;
  std::vector<FibreContactLink> links;
};

#endif
