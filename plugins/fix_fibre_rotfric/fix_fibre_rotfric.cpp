// fix fibre/rotfric: rotational bead friction (paper eq. 8) as force couples on bonds.
//
//   fix ID group fibre/rotfric zeta [iterations N]
//
// For a bond r = x_j - x_i rotating at omega_b = r x (u_j - u_i)/|r|^2, where u is the
// overdamped bead velocity u = u_inf + F/zeta, and the fluid turning at Omega = -(G/2) e_z
// (G = h_rate[xy]/yprd from fix deform, so a shear-rate ramp is followed), the torque
// T = c_b (Omega - omega_b), perpendicular to r, is applied as the couple
// F_j = T x r/|r|^2 = -F_i. Since u contains the couples themselves, the couples are found
// by N Jacobi sweeps (default 3; contraction ~(2/3)(D/l)^2 per sweep).
//
// c_b comes from the per-atom double property "rotc" (fix property/atom d_rotc ghost yes)
// of the bond's lower-tag atom: the driver sets it to c_r*N/(N-1) for a fibre of N beads.
// The same physics as fibrelammps.physics.hydro.RotationalFrictionForce (the Python fix),
// which the tests compare it with; this one runs under MPI and costs little.

#include "atom.h"
#include "comm.h"
#include "domain.h"
#include "error.h"
#include "fix.h"
#include "force.h"
#include "memory.h"
#include "neighbor.h"
#include "update.h"
#include "utils.h"

#include <cmath>
#include <cstring>

#include "../common/fibre_plugin.h"

using namespace LAMMPS_NS;

namespace {

class FixFibreRotfric : public Fix {
 public:
  FixFibreRotfric(LAMMPS *lmp, int narg, char **arg) : Fix(lmp, narg, arg), u(nullptr), fr(nullptr), nmax(0)
  {
    if (narg < 4) error->all(FLERR, "Illegal fix fibre/rotfric command: fix ID group fibre/rotfric zeta [iterations N]");
    zeta = utils::numeric(FLERR, arg[3], false, lmp);
    if (zeta <= 0.0) error->all(FLERR, "fix fibre/rotfric: zeta must be > 0");
    sweeps = 3;
    int iarg = 4;
    while (iarg < narg) {
      if (strcmp(arg[iarg], "iterations") == 0 && iarg + 1 < narg) {
        sweeps = utils::inumeric(FLERR, arg[iarg + 1], false, lmp);
        if (sweeps < 1) error->all(FLERR, "fix fibre/rotfric: iterations must be >= 1");
        iarg += 2;
      } else
        error->all(FLERR, "Illegal fix fibre/rotfric keyword {}", arg[iarg]);
    }
    comm_forward = 3;
    comm_reverse = 3;
    dynamic_group_allow = 0;
  }

  ~FixFibreRotfric() override
  {
    memory->destroy(u);
    memory->destroy(fr);
  }

  int setmask() override { return FixConst::POST_FORCE; }

  void init() override
  {
    int flag, cols;
    irotc = atom->find_custom("rotc", flag, cols);
    if (irotc < 0 || flag != 1 || cols != 0)
      error->all(FLERR, "fix fibre/rotfric needs the per-atom double 'rotc' (fix property/atom d_rotc ghost yes)");
    if (!atom->molecular) error->all(FLERR, "fix fibre/rotfric needs a molecular atom style with bonds");
  }

  void setup(int vflag) override { post_force(vflag); }

  void post_force(int) override
  {
    int nall = atom->nlocal + atom->nghost;
    if (nall > nmax) {
      memory->destroy(u);
      memory->destroy(fr);
      nmax = atom->nmax;
      memory->create(u, nmax, 3, "fibre/rotfric:u");
      memory->create(fr, nmax, 3, "fibre/rotfric:fr");
    }
    double **x = atom->x;
    double **f = atom->f;
    int nlocal = atom->nlocal;
    tagint *tag = atom->tag;
    double *rotc = atom->dvector[irotc];
    int **bondlist = neighbor->bondlist;
    int nbondlist = neighbor->nbondlist;
    int newton_bond = force->newton_bond;
    double rate = (domain->triclinic ? domain->h_rate[5] : 0.0) / domain->yprd;
    double oz = -0.5 * rate;

    for (int i = 0; i < nall; i++) fr[i][0] = fr[i][1] = fr[i][2] = 0.0;
    for (int sweep = 0; sweep < sweeps; sweep++) {
      for (int i = 0; i < nlocal; i++)
        for (int k = 0; k < 3; k++) u[i][k] = (f[i][k] + fr[i][k]) / zeta;
      comm->forward_comm(this);
      for (int i = 0; i < nall; i++) fr[i][0] = fr[i][1] = fr[i][2] = 0.0;
      for (int n = 0; n < nbondlist; n++) {
        int i = bondlist[n][0], j = bondlist[n][1];
        if (bondlist[n][2] <= 0) continue;    // a turned-off bond
        double c = rotc[tag[i] < tag[j] ? i : j];
        if (c == 0.0) continue;
        double rx = x[j][0] - x[i][0], ry = x[j][1] - x[i][1], rz = x[j][2] - x[i][2];
        double inv = 1.0 / (rx * rx + ry * ry + rz * rz);
        double dx = u[j][0] - u[i][0] + rate * ry, dy = u[j][1] - u[i][1], dz = u[j][2] - u[i][2];
        double proj = oz * rz * inv;    // Omega perpendicular to the bond
        double tx = c * (-proj * rx - (ry * dz - rz * dy) * inv);
        double ty = c * (-proj * ry - (rz * dx - rx * dz) * inv);
        double tz = c * (oz - proj * rz - (rx * dy - ry * dx) * inv);
        double fx = (ty * rz - tz * ry) * inv, fy = (tz * rx - tx * rz) * inv, fz = (tx * ry - ty * rx) * inv;
        if (newton_bond || j < nlocal) { fr[j][0] += fx; fr[j][1] += fy; fr[j][2] += fz; }
        if (newton_bond || i < nlocal) { fr[i][0] -= fx; fr[i][1] -= fy; fr[i][2] -= fz; }
      }
      if (newton_bond) comm->reverse_comm(this);
    }
    for (int i = 0; i < nlocal; i++)
      for (int k = 0; k < 3; k++) f[i][k] += fr[i][k];
  }

  int pack_forward_comm(int n, int *list, double *buf, int, int *) override
  {
    int m = 0;
    for (int k = 0; k < n; k++) {
      int j = list[k];
      buf[m++] = u[j][0];
      buf[m++] = u[j][1];
      buf[m++] = u[j][2];
    }
    return m;
  }

  void unpack_forward_comm(int n, int first, double *buf) override
  {
    int m = 0;
    for (int i = first; i < first + n; i++) {
      u[i][0] = buf[m++];
      u[i][1] = buf[m++];
      u[i][2] = buf[m++];
    }
  }

  int pack_reverse_comm(int n, int first, double *buf) override
  {
    int m = 0;
    for (int i = first; i < first + n; i++) {
      buf[m++] = fr[i][0];
      buf[m++] = fr[i][1];
      buf[m++] = fr[i][2];
    }
    return m;
  }

  void unpack_reverse_comm(int n, int *list, double *buf) override
  {
    int m = 0;
    for (int k = 0; k < n; k++) {
      int j = list[k];
      fr[j][0] += buf[m++];
      fr[j][1] += buf[m++];
      fr[j][2] += buf[m++];
    }
  }

  double memory_usage() override { return 6.0 * nmax * sizeof(double); }

 private:
  double zeta;
  int sweeps, irotc;
  double **u, **fr;
  int nmax;
};

Fix *creator(LAMMPS *lmp, int argc, char **argv) { return new FixFibreRotfric(lmp, argc, argv); }

}    // namespace

extern "C" void lammpsplugin_init(void *lmp, void *handle, void *regfunc)
{
  fibre_plugin_register(lmp, handle, regfunc, ((LAMMPS *) lmp)->version, "fix", "fibre/rotfric",
                        "fibrelammps rotational bead friction as bond couples", nullptr,
                        (fibre_plugin_factory2 *) &creator);
}
