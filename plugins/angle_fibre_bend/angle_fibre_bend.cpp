// angle_style fibre/bend: exact linear joint moment M = K*alpha for a bead chain.
//
// alpha = pi - theta is the bend angle at the middle atom; E = K alpha^2 / 2, so the
// joint moment is dE/dalpha = K alpha for every alpha (paper eq. 11 with K = E*I/l).
// The force uses alpha/sin(alpha), evaluated with a series near straight, so it is
// exact and smooth at alpha -> 0 (angle_style harmonic clamps sin(theta) there and
// becomes far too soft near 180 degrees).
//
// Coefficients: angle_coeff N K     (K in energy units: force*length per radian^2)

#include "angle.h"
#include "atom.h"
#include "comm.h"
#include "domain.h"
#include "error.h"
#include "force.h"
#include "memory.h"
#include "neighbor.h"
#include "utils.h"

#include <cmath>
#include <cstdio>

#include "../common/fibre_bend_force.h"
#include "../common/fibre_plugin.h"

using namespace LAMMPS_NS;

namespace {

class AngleFibreBend : public Angle {
 public:
  AngleFibreBend(LAMMPS *lmp) : Angle(lmp), k(nullptr) {}

  ~AngleFibreBend() override
  {
    if (allocated && !copymode) {
      memory->destroy(setflag);
      memory->destroy(k);
    }
  }

  void compute(int eflag, int vflag) override
  {
    ev_init(eflag, vflag);

    double **x = atom->x;
    double **f = atom->f;
    int **anglelist = neighbor->anglelist;
    int nanglelist = neighbor->nanglelist;
    int nlocal = atom->nlocal;
    int newton_bond = force->newton_bond;

    for (int n = 0; n < nanglelist; n++) {
      int i1 = anglelist[n][0];
      int i2 = anglelist[n][1];
      int i3 = anglelist[n][2];
      int type = anglelist[n][3];

      double d1[3] = {x[i1][0] - x[i2][0], x[i1][1] - x[i2][1], x[i1][2] - x[i2][2]};
      double d2[3] = {x[i3][0] - x[i2][0], x[i3][1] - x[i2][1], x[i3][2] - x[i2][2]};
      double f1[3], f3[3];
      const double alpha = fibre_bend_force(k[type], d1, d2, f1, f3);

      double eangle = 0.0;
      if (eflag) eangle = 0.5 * k[type] * alpha * alpha;

      if (newton_bond || i1 < nlocal) {
        f[i1][0] += f1[0]; f[i1][1] += f1[1]; f[i1][2] += f1[2];
      }
      if (newton_bond || i2 < nlocal) {
        f[i2][0] -= f1[0] + f3[0]; f[i2][1] -= f1[1] + f3[1]; f[i2][2] -= f1[2] + f3[2];
      }
      if (newton_bond || i3 < nlocal) {
        f[i3][0] += f3[0]; f[i3][1] += f3[1]; f[i3][2] += f3[2];
      }
      if (evflag)
        ev_tally(i1, i2, i3, nlocal, newton_bond, eangle, f1, f3, d1[0], d1[1], d1[2], d2[0], d2[1], d2[2]);
    }
  }

  void coeff(int narg, char **arg) override
  {
    if (narg != 2) error->all(FLERR, "Incorrect args for angle coefficients: angle_coeff N K");
    if (!allocated) allocate();
    int ilo, ihi;
    utils::bounds(FLERR, arg[0], 1, atom->nangletypes, ilo, ihi, error);
    double k_one = utils::numeric(FLERR, arg[1], false, lmp);
    if (k_one < 0.0) error->all(FLERR, "angle fibre/bend: K must be >= 0");
    int count = 0;
    for (int i = ilo; i <= ihi; i++) {
      k[i] = k_one;
      setflag[i] = 1;
      count++;
    }
    if (count == 0) error->all(FLERR, "Incorrect args for angle coefficients");
  }

  double equilibrium_angle(int) override { return M_PI; }

  void write_restart(FILE *fp) override { fwrite(&k[1], sizeof(double), atom->nangletypes, fp); }

  void read_restart(FILE *fp) override
  {
    allocate();
    if (comm->me == 0)
      utils::sfread(FLERR, &k[1], sizeof(double), atom->nangletypes, fp, nullptr, error);
    MPI_Bcast(&k[1], atom->nangletypes, MPI_DOUBLE, 0, world);
    for (int i = 1; i <= atom->nangletypes; i++) setflag[i] = 1;
  }

  void write_data(FILE *fp) override
  {
    for (int i = 1; i <= atom->nangletypes; i++) fprintf(fp, "%d %.15g\n", i, k[i]);
  }

  double single(int type, int i1, int i2, int i3) override
  {
    double **x = atom->x;
    double d1[3] = {x[i1][0] - x[i2][0], x[i1][1] - x[i2][1], x[i1][2] - x[i2][2]};
    double d2[3] = {x[i3][0] - x[i2][0], x[i3][1] - x[i2][1], x[i3][2] - x[i2][2]};
    domain->minimum_image(FLERR, d1);
    domain->minimum_image(FLERR, d2);
    double cr[3] = {d1[1] * d2[2] - d1[2] * d2[1], d1[2] * d2[0] - d1[0] * d2[2],
                    d1[0] * d2[1] - d1[1] * d2[0]};
    double alpha = atan2(sqrt(cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]),
                         -(d1[0] * d2[0] + d1[1] * d2[1] + d1[2] * d2[2]));
    return 0.5 * k[type] * alpha * alpha;
  }

 protected:
  double *k;

  void allocate()
  {
    allocated = 1;
    int n = atom->nangletypes;
    memory->create(k, n + 1, "angle:k");
    memory->create(setflag, n + 1, "angle:setflag");
    for (int i = 1; i <= n; i++) setflag[i] = 0;
  }
};

Angle *creator(LAMMPS *lmp) { return new AngleFibreBend(lmp); }

}    // namespace

extern "C" void lammpsplugin_init(void *lmp, void *handle, void *regfunc)
{
  fibre_plugin_register(lmp, handle, regfunc, ((LAMMPS *) lmp)->version, "angle", "fibre/bend",
                        "fibrelammps exact bending angle style M = K*alpha",
                        (fibre_plugin_factory1 *) &creator, nullptr);
}
