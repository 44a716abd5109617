// pair_style fibre/contact: excluded-volume and Coulomb-friction contacts between the rod
// segments of bead chains (paper eq. 13-15). See README.md in this folder for the syntax,
// the physics, the cutoff rules and the assumptions.
//
//   pair_style fibre/contact A B D mu_f d_cut l_max [vreg V]
//   pair_coeff * *
//
// Geometry. Beads are segment centres; the centre line of a fibre is the polyline through
// its beads, extended by half a bond beyond each end bead along the end bond. A per-atom
// integer i_seg (fix property/atom i_seg ghost yes) says which bonds exist: bit 0 = bonded to
// tag+1, bit 1 = bonded to tag-1. The piece between bead k and its forward partner k+1 is
// "segment k" (owned by the lower-tag bead k); it runs over w in [wlo, whi] with
// x(w) = x_k + w (x_{k+1} - x_k), wlo = -1/2 if k has no backward bond (fibre start) else 0,
// whi = 3/2 if k+1 has no forward bond (fibre end) else 1. A bead without any bond is a
// sphere (a point on the centre line) of diameter D.
//
// Force. For two segments at shortest centre-line distance d < d_cut:
//   F_N = A exp(-B (2 d / D - 2)) n       (n from the partner's closest point to ours)
//   F_T = mu_f |F_N| du_t / sqrt(|du_t|^2 + vreg^2)
// du_t = tangential part of the velocity of the partner's closest point relative to ours
// (bead velocities interpolated along each segment plus the affine box-deformation flow).
// A force F at parameter w of segment k goes (1-w) F to bead k and w F to bead k+1 (lever rule,
// exact total force and torque x(w) x F for any w, also outside [0,1]).
// Energy (normal part only): E = A D/(2B) [exp(-B(2d/D-2)) - exp(-B(2 d_cut/D-2))].

#include "atom.h"
#include "comm.h"
#include "domain.h"
#include "error.h"
#include "force.h"
#include "memory.h"
#include "neigh_list.h"
#include "neighbor.h"
#include "pair.h"
#include "update.h"
#include "utils.h"

#include <cmath>
#include <cstring>

#include "../common/fibre_plugin.h"

using namespace LAMMPS_NS;

namespace {

inline double dot3(const double *a, const double *b)
{
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

inline double clamp01(double s)
{
  return s < 0.0 ? 0.0 : (s > 1.0 ? 1.0 : s);
}

// Closest points of P(s) = p0 + s u and Q(t) = q0 + t v with s, t in [0, 1].
// A degenerate piece (|u|^2 <= small) is a point. Parallel pieces (sin^2 of the angle below
// par_eps) have a line of closest pairs: take the middle of the overlap of their projections
// (or the nearest ends when they do not overlap), so that the force acts at the centre of
// the touching stretch rather than at an arbitrary end.
inline void closest_params(const double *p0, const double *u, const double *q0, const double *v,
                           double small, double &s, double &t)
{
  const double par_eps = 1.0e-10;
  double r[3] = {p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2]};
  double a = dot3(u, u), b = dot3(u, v), c = dot3(v, v);
  double dd = dot3(u, r), e = dot3(v, r);

  if (a <= small) {
    s = 0.0;
    t = (c <= small) ? 0.0 : clamp01(e / c);
    return;
  }
  if (c <= small) {
    t = 0.0;
    s = clamp01(-dd / a);
    return;
  }
  double det = a * c - b * b;
  if (det > par_eps * a * c) {
    s = clamp01((b * e - c * dd) / det);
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
    s = clamp01(-dd / a);
  } else if (t > 1.0) {
    t = 1.0;
    s = clamp01((b - dd) / a);
  }
}

enum { OWN_NONE = 0, OWN_SPHERE = 1, OWN_SEGMENT = 2, OWN_MISSING = 3 };

class PairFibreContact : public Pair {
 public:
  PairFibreContact(LAMMPS *lmp) : Pair(lmp)
  {
    single_enable = 0;
    restartinfo = 0;
    one_coeff = 1;
    writedata = 0;
    manybody_flag = 0;
    centroidstressflag = CENTROID_NOTAVAIL;
    nextra = 3;
    pvector = new double[nextra];
    for (int k = 0; k < nextra; k++) pvector[k] = 0.0;
    partner = nullptr;
    kind = nullptr;
    sgeom = nullptr;
    nmax = 0;
    partner_stamp = -1;
    partner_nall = -1;
    vreg_user = -1.0;
    vreg = 0.0;
    seg_index = -1;
  }

  ~PairFibreContact() override
  {
    if (copymode) return;
    delete[] pvector;
    memory->destroy(partner);
    memory->destroy(kind);
    memory->destroy(sgeom);
    if (allocated) {
      memory->destroy(setflag);
      memory->destroy(cutsq);
    }
  }

  void settings(int narg, char **arg) override
  {
    if (narg < 6)
      error->all(FLERR,
                 "Illegal pair_style fibre/contact command: expected A B D mu_f d_cut l_max "
                 "[vreg V] [ext E]");
    A = utils::numeric(FLERR, arg[0], false, lmp);
    B = utils::numeric(FLERR, arg[1], false, lmp);
    D = utils::numeric(FLERR, arg[2], false, lmp);
    mu_f = utils::numeric(FLERR, arg[3], false, lmp);
    d_cut = utils::numeric(FLERR, arg[4], false, lmp);
    l_max = utils::numeric(FLERR, arg[5], false, lmp);
    vreg_user = -1.0;
    ext = 0.5;
    for (int iarg = 6; iarg < narg; iarg += 2) {
      if (iarg + 1 >= narg)
        error->all(FLERR, "Illegal pair_style fibre/contact: keyword {} needs a value", arg[iarg]);
      if (strcmp(arg[iarg], "vreg") == 0) {
        vreg_user = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
        if (vreg_user <= 0.0) error->all(FLERR, "pair fibre/contact: vreg must be > 0");
      } else if (strcmp(arg[iarg], "ext") == 0) {
        ext = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
        if (ext < 0.0 || ext > 1.0)
          error->all(FLERR, "pair fibre/contact: ext must be in [0, 1]");
      } else {
        error->all(FLERR, "Illegal pair_style fibre/contact keyword {}: vreg or ext", arg[iarg]);
      }
    }
    if (A < 0.0) error->all(FLERR, "pair fibre/contact: A must be >= 0");
    if (B <= 0.0) error->all(FLERR, "pair fibre/contact: B must be > 0");
    if (D <= 0.0) error->all(FLERR, "pair fibre/contact: D must be > 0");
    if (mu_f < 0.0) error->all(FLERR, "pair fibre/contact: mu_f must be >= 0");
    if (d_cut <= 0.0) error->all(FLERR, "pair fibre/contact: d_cut must be > 0");
    if (l_max <= 0.0) error->all(FLERR, "pair fibre/contact: l_max must be > 0");
    cut_bead = 2.0 * (1.0 + ext) * l_max + d_cut;
    e_shift = A * D / (2.0 * B) * exp(-B * (2.0 * d_cut / D - 2.0));
  }

  void coeff(int narg, char **arg) override
  {
    if (narg != 2) error->all(FLERR, "Incorrect args for pair coefficients: pair_coeff * *");
    if (!allocated) allocate();
    int ilo, ihi, jlo, jhi;
    utils::bounds(FLERR, arg[0], 1, atom->ntypes, ilo, ihi, error);
    utils::bounds(FLERR, arg[1], 1, atom->ntypes, jlo, jhi, error);
    int count = 0;
    for (int i = ilo; i <= ihi; i++)
      for (int j = (jlo > i ? jlo : i); j <= jhi; j++) {
        setflag[i][j] = 1;
        count++;
      }
    if (count == 0) error->all(FLERR, "Incorrect args for pair coefficients");
  }

  void init_style() override
  {
    if (force->newton_pair == 0)
      error->all(FLERR, "pair fibre/contact requires newton pair on (forces land on ghosts)");
    if (atom->map_style == Atom::MAP_NONE)
      error->all(FLERR, "pair fibre/contact requires an atom map (atom_modify map array/hash)");
    if (atom->tag_enable == 0) error->all(FLERR, "pair fibre/contact requires atom IDs");

    int flag = -1, cols = -1, ghost = 0;
    seg_index = atom->find_custom_ghost("seg", flag, cols, ghost);
    if (seg_index < 0)
      error->all(FLERR,
                 "pair fibre/contact requires the per-atom integer i_seg: "
                 "fix ID all property/atom i_seg ghost yes (bit 0: bonded to tag+1, bit 1: "
                 "bonded to tag-1)");
    if (flag != 0 || cols != 0)
      error->all(FLERR, "pair fibre/contact: i_seg must be a per-atom integer vector (i_seg)");
    if (!ghost)
      error->all(FLERR, "pair fibre/contact: i_seg must be communicated to ghosts "
                        "(fix property/atom i_seg ghost yes)");

    if (mu_f > 0.0) {
      if (!comm->ghost_velocity)
        error->all(FLERR, "pair fibre/contact with mu_f > 0 requires comm_modify vel yes");
      if (domain->deform_vremap)
        error->all(FLERR, "pair fibre/contact adds the affine flow itself: use fix deform "
                          "remap x (not remap v)");
    }

    double need = cut_bead + neighbor->skin + l_max;
    if (comm->mode == Comm::SINGLE) {
      if (comm->cutghostuser < need * (1.0 - 1.0e-12))
        error->all(FLERR,
                   "pair fibre/contact needs comm_modify cutoff >= (3+2*ext)*l_max + d_cut + "
                   "skin = "
                   "{:.8g} (have {:.8g}), so that the partner bead of every ghost segment "
                   "owner is present",
                   need, comm->cutghostuser);
    } else if (comm->me == 0) {
      error->warning(FLERR, "pair fibre/contact: cannot check the multi-mode comm cutoff; it "
                            "must be >= (3+2*ext)*l_max + d_cut + skin");
    }

    if (force->special_lj[3] == 0.0 && comm->me == 0)
      error->warning(FLERR, "pair fibre/contact: special_bonds lj 1-4 factor is 0, so segments "
                            "two segments apart along a chain never interact; use "
                            "special_bonds lj 0 0 1");

    if (vreg_user > 0.0)
      vreg = vreg_user;
    else
      vreg = 1.0e-6 * D / update->dt;

    small_len2 = 1.0e-24 * l_max * l_max;
    partner_stamp = -1;    // rebuild the partner cache on the next compute
    neighbor->add_request(this, NeighConst::REQ_DEFAULT);
  }

  double init_one(int i, int j) override
  {
    if (setflag[i][j] == 0) error->all(FLERR, "All pair coeffs are not set (pair_coeff * *)");
    return cut_bead;
  }

  void compute(int eflag, int vflag) override
  {
    ev_init(eflag, vflag);

    double **x = atom->x;
    double **v = atom->v;
    double **f = atom->f;
    tagint *tag = atom->tag;
    int nlocal = atom->nlocal;
    int nall = nlocal + atom->nghost;
    int *seg = atom->ivector[seg_index];

    update_partners(nall);
    build_geometry(nall, x, seg);

    const bool friction = mu_f > 0.0;
    // affine velocity difference du = M (X_a - X_b), M = hdot h^-1 (both upper triangular)
    double M[3][3] = {{0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}};
    if (friction) affine_matrix(M);

    const double cut_bead_sq = cut_bead * cut_bead;
    const double d_cut_sq = d_cut * d_cut;
    const double two_over_D = 2.0 / D;
    const double e_pref = A * D / (2.0 * B);
    double ncontact = 0.0, noverlap = 0.0, overlap_sum = 0.0;

    int inum = list->inum;
    int *ilist = list->ilist;
    int *numneigh = list->numneigh;
    int **firstneigh = list->firstneigh;

    for (int ii = 0; ii < inum; ii++) {
      int i = ilist[ii];
      int ki = kind[i];
      if (ki == OWN_NONE) continue;
      if (ki == OWN_MISSING)
        error->one(FLERR, "pair fibre/contact: partner of atom {} (tag {}) not found",
                   tag[i], tag[i] + 1);
      const double *gi = sgeom[i];
      check_length(i, tag);
      tagint ti = tag[i];
      int pi = (ki == OWN_SEGMENT) ? partner[i] : -1;
      int *jlist = firstneigh[i];
      int jnum = numneigh[i];

      for (int jj = 0; jj < jnum; jj++) {
        int j = jlist[jj] & NEIGHMASK;
        int kj = kind[j];
        if (kj == OWN_NONE) continue;
        double dx = x[i][0] - x[j][0], dy = x[i][1] - x[j][1], dz = x[i][2] - x[j][2];
        if (dx * dx + dy * dy + dz * dz >= cut_bead_sq) continue;
        if (kj == OWN_MISSING)
          error->one(FLERR,
                     "pair fibre/contact: partner (tag {}) of ghost segment owner {} not "
                     "present; set comm_modify cutoff >= (3+2*ext)*l_max + d_cut + skin = "
                     "{:.8g}",
                     tag[j] + 1, tag[j], cut_bead + neighbor->skin + l_max);
        tagint tj = tag[j];
        int pj = (kj == OWN_SEGMENT) ? partner[j] : -1;

        // exclusions: pieces sharing a bead, and pieces one bonded segment apart
        if (ki == OWN_SEGMENT && kj == OWN_SEGMENT) {
          if (tj == ti + 1 && pi == j) continue;
          if (ti == tj + 1 && pj == i) continue;
          if (tj == ti + 2 && (seg[pi] & 1) && partner[pi] == j) continue;
          if (ti == tj + 2 && (seg[pj] & 1) && partner[pj] == i) continue;
        }

        const double *gj = sgeom[j];
        if (kj == OWN_SEGMENT) check_length(j, tag);
        // bounding spheres
        double cx = gi[6] - gj[6], cy = gi[7] - gj[7], cz = gi[8] - gj[8];
        double rr = gi[9] + gj[9] + d_cut;
        if (cx * cx + cy * cy + cz * cz >= rr * rr) continue;

        double s, t;
        closest_params(gi, gi + 3, gj, gj + 3, small_len2, s, t);
        double Xi[3] = {gi[0] + s * gi[3], gi[1] + s * gi[4], gi[2] + s * gi[5]};
        double Xj[3] = {gj[0] + t * gj[3], gj[1] + t * gj[4], gj[2] + t * gj[5]};
        double del[3] = {Xi[0] - Xj[0], Xi[1] - Xj[1], Xi[2] - Xj[2]};
        double dsq = dot3(del, del);
        if (dsq >= d_cut_sq) continue;
        double d = sqrt(dsq);

        double n[3];
        unit_normal(del, d, gi, gj, n);

        double ex = exp(-B * (two_over_D * d - 2.0));
        double fn = A * ex;
        double F[3] = {fn * n[0], fn * n[1], fn * n[2]};    // force on i's piece

        double wi = (ki == OWN_SEGMENT) ? gi[10] + s * gi[11] : 0.0;
        double wj = (kj == OWN_SEGMENT) ? gj[10] + t * gj[11] : 0.0;

        if (friction && fn > 0.0) {
          double du[3];
          for (int k = 0; k < 3; k++) {
            double ui = (ki == OWN_SEGMENT) ? (1.0 - wi) * v[i][k] + wi * v[pi][k] : v[i][k];
            double uj = (kj == OWN_SEGMENT) ? (1.0 - wj) * v[j][k] + wj * v[pj][k] : v[j][k];
            du[k] = uj - ui - (M[k][0] * del[0] + M[k][1] * del[1] + M[k][2] * del[2]);
          }
          double un = dot3(du, n);
          double ut[3] = {du[0] - un * n[0], du[1] - un * n[1], du[2] - un * n[2]};
          double ft = mu_f * fn / sqrt(dot3(ut, ut) + vreg * vreg);
          F[0] += ft * ut[0];
          F[1] += ft * ut[1];
          F[2] += ft * ut[2];
        }

        // distribute (lever rule)
        double fi_k[3], fi_p[3], fj_k[3], fj_p[3];
        for (int k = 0; k < 3; k++) {
          fi_k[k] = (1.0 - wi) * F[k];
          fi_p[k] = wi * F[k];
          fj_k[k] = -(1.0 - wj) * F[k];
          fj_p[k] = -wj * F[k];
        }
        f[i][0] += fi_k[0]; f[i][1] += fi_k[1]; f[i][2] += fi_k[2];
        f[j][0] += fj_k[0]; f[j][1] += fj_k[1]; f[j][2] += fj_k[2];
        if (pi >= 0) { f[pi][0] += fi_p[0]; f[pi][1] += fi_p[1]; f[pi][2] += fi_p[2]; }
        if (pj >= 0) { f[pj][0] += fj_p[0]; f[pj][1] += fj_p[1]; f[pj][2] += fj_p[2]; }

        ncontact += 1.0;
        if (d < D) {
          noverlap += 1.0;
          overlap_sum += D - d;
        }

        if (evflag) {
          double evdwl = eflag ? e_pref * ex - e_shift : 0.0;
          tally(i, pi, j, pj, evdwl, fi_k, fi_p, fj_k, fj_p, x);
        }
      }
    }

    pvector[0] = ncontact;
    pvector[1] = noverlap;
    pvector[2] = overlap_sum;

    if (vflag_fdotr) virial_fdotr_compute();
  }

  double memory_usage() override
  {
    double bytes = Pair::memory_usage();
    bytes += (double) nmax * (2 * sizeof(int) + NGEOM * sizeof(double));
    return bytes;
  }

  void *extract(const char *str, int &dim) override
  {
    dim = 0;
    if (strcmp(str, "cut_bead") == 0) return (void *) &cut_bead;
    if (strcmp(str, "d_cut") == 0) return (void *) &d_cut;
    if (strcmp(str, "vreg") == 0) return (void *) &vreg;
    if (strcmp(str, "ext") == 0) return (void *) &ext;
    return nullptr;
  }

 protected:
  // per-atom geometry: p0[3], u[3], centre[3], radius, wlo, wspan
  static constexpr int NGEOM = 12;

  double A = 0.0, B = 1.0, D = 1.0, mu_f = 0.0, d_cut = 1.0, l_max = 1.0;
  double vreg_user, vreg, ext = 0.5;
  double cut_bead = 1.0, e_shift = 0.0, small_len2 = 0.0;
  int seg_index;

  int nmax;
  int *partner;    // closest image of tag+1 (-1 if absent), cached per neighbour build
  int *kind;       // OWN_* per atom
  double **sgeom;
  bigint partner_stamp;
  int partner_nall;

  void allocate()
  {
    allocated = 1;
    int n = atom->ntypes;
    memory->create(setflag, n + 1, n + 1, "pair:setflag");
    for (int i = 1; i <= n; i++)
      for (int j = i; j <= n; j++) setflag[i][j] = 0;
    memory->create(cutsq, n + 1, n + 1, "pair:cutsq");
  }

  void grow(int nall)
  {
    if (nall <= nmax) return;
    nmax = nall + nall / 4 + 16;
    memory->destroy(partner);
    memory->destroy(kind);
    memory->destroy(sgeom);
    memory->create(partner, nmax, "pair:fibre_partner");
    memory->create(kind, nmax, "pair:fibre_kind");
    memory->create(sgeom, nmax, NGEOM, "pair:fibre_geom");
    partner_stamp = -1;
  }

  // The closest image of tag+1 for every owned and ghost atom. Indices only change when the
  // neighbour lists are rebuilt (exchange, borders, sorting), so cache them per build.
  void update_partners(int nall)
  {
    grow(nall);
    if (partner_stamp == neighbor->ncalls && partner_nall == nall) return;
    tagint *tag = atom->tag;
    tagint maxtag = atom->map_tag_max;
    for (int a = 0; a < nall; a++) {
      tagint t1 = tag[a] + 1;
      int p = -1;
      if (t1 <= maxtag) {
        int m = atom->map(t1);
        if (m >= 0) p = domain->closest_image(a, m);
      }
      partner[a] = p;
    }
    partner_stamp = neighbor->ncalls;
    partner_nall = nall;
  }

  void build_geometry(int nall, double **x, int *seg)
  {
    int nlocal = atom->nlocal;
    for (int a = 0; a < nall; a++) {
      int sa = seg[a];
      double *g = sgeom[a];
      if (sa & 1) {
        int p = partner[a];
        if (p < 0) {
          kind[a] = OWN_MISSING;
          continue;
        }
        if (a < nlocal && !(seg[p] & 2))
          error->one(FLERR,
                     "pair fibre/contact: i_seg inconsistent: atom {} is bonded forward "
                     "(bit 0) but atom {} has no backward bond (bit 1)",
                     atom->tag[a], atom->tag[a] + 1);
        double e[3] = {x[p][0] - x[a][0], x[p][1] - x[a][1], x[p][2] - x[a][2]};
        double wlo = (sa & 2) ? 0.0 : -ext;
        double whi = (seg[p] & 1) ? 1.0 : 1.0 + ext;
        double span = whi - wlo;
        double wc = 0.5 * (wlo + whi);
        for (int k = 0; k < 3; k++) {
          g[k] = x[a][k] + wlo * e[k];
          g[3 + k] = span * e[k];
          g[6 + k] = x[a][k] + wc * e[k];
        }
        g[9] = 0.5 * span * sqrt(dot3(e, e));
        g[10] = wlo;
        g[11] = span;
        kind[a] = OWN_SEGMENT;
      } else if (sa == 0) {
        for (int k = 0; k < 3; k++) {
          g[k] = x[a][k];
          g[3 + k] = 0.0;
          g[6 + k] = x[a][k];
        }
        g[9] = 0.0;
        g[10] = 0.0;
        g[11] = 0.0;
        kind[a] = OWN_SPHERE;
      } else {
        kind[a] = OWN_NONE;
      }
    }
  }

  void check_length(int a, tagint *tag)
  {
    if (kind[a] != OWN_SEGMENT) return;
    double len = sgeom[a][9] * 2.0 / sgeom[a][11];
    if (len > l_max)
      error->one(FLERR,
                 "pair fibre/contact: bond {}-{} has length {:.6g} > l_max = {:.6g} (raise "
                 "l_max, or the comm cutoff if this is a wrong periodic image)",
                 tag[a], tag[a] + 1, len, l_max);
  }

  void affine_matrix(double M[3][3])
  {
    const double *hr = domain->h_rate;
    const double *hi = domain->h_inv;
    // hdot = [[hr0, hr5, hr4], [0, hr1, hr3], [0, 0, hr2]]
    // hinv = [[hi0, hi5, hi4], [0, hi1, hi3], [0, 0, hi2]]
    double Hd[3][3] = {{hr[0], hr[5], hr[4]}, {0.0, hr[1], hr[3]}, {0.0, 0.0, hr[2]}};
    double Hi[3][3] = {{hi[0], hi[5], hi[4]}, {0.0, hi[1], hi[3]}, {0.0, 0.0, hi[2]}};
    for (int r = 0; r < 3; r++)
      for (int c = 0; c < 3; c++) {
        double sum = 0.0;
        for (int k = 0; k < 3; k++) sum += Hd[r][k] * Hi[k][c];
        M[r][c] = sum;
      }
  }

  // unit vector along del (from the partner's closest point to ours); when the centre lines
  // touch (d ~ 0) fall back to the centre-to-centre direction, then to the common normal.
  void unit_normal(const double *del, double d, const double *gi, const double *gj, double *n)
  {
    if (d > 1.0e-12 * D) {
      n[0] = del[0] / d;
      n[1] = del[1] / d;
      n[2] = del[2] / d;
      return;
    }
    double c[3] = {gi[6] - gj[6], gi[7] - gj[7], gi[8] - gj[8]};
    double cl = sqrt(dot3(c, c));
    if (cl > 1.0e-12 * D) {
      n[0] = c[0] / cl;
      n[1] = c[1] / cl;
      n[2] = c[2] / cl;
      return;
    }
    const double *u = gi + 3, *w = gj + 3;
    double x[3] = {u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2],
                   u[0] * w[1] - u[1] * w[0]};
    double xl = sqrt(dot3(x, x));
    if (xl > 0.0) {
      n[0] = x[0] / xl;
      n[1] = x[1] / xl;
      n[2] = x[2] / xl;
      return;
    }
    n[0] = 0.0;
    n[1] = 0.0;
    n[2] = 1.0;
  }

  // energy and virial of one contact acting on up to four atoms (pi, pj may be -1).
  void tally(int i, int pi, int j, int pj, double evdwl, const double *fik, const double *fip,
             const double *fjk, const double *fjp, double **x)
  {
    int atoms[4] = {i, j, pi, pj};
    const double *fs[4] = {fik, fjk, fip, fjp};
    int na = 0;
    int list_a[4];
    const double *list_f[4];
    for (int k = 0; k < 4; k++)
      if (atoms[k] >= 0) {
        list_a[na] = atoms[k];
        list_f[na] = fs[k];
        na++;
      }

    if (eflag_global) eng_vdwl += evdwl;
    if (eflag_atom) {
      double share = evdwl / na;
      for (int k = 0; k < na; k++) eatom[list_a[k]] += share;
    }
    if (vflag_either) {
      // origin-independent since the forces sum to zero; use atom i as origin
      double w[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
      for (int k = 0; k < na; k++) {
        const double *xa = x[list_a[k]];
        double r0 = xa[0] - x[i][0], r1 = xa[1] - x[i][1], r2 = xa[2] - x[i][2];
        const double *fa = list_f[k];
        w[0] += r0 * fa[0];
        w[1] += r1 * fa[1];
        w[2] += r2 * fa[2];
        w[3] += r0 * fa[1];
        w[4] += r0 * fa[2];
        w[5] += r1 * fa[2];
      }
      if (vflag_global && !vflag_fdotr)
        for (int k = 0; k < 6; k++) virial[k] += w[k];
      if (vflag_atom) {
        for (int k = 0; k < na; k++)
          for (int m = 0; m < 6; m++) vatom[list_a[k]][m] += w[m] / na;
      }
    }
  }
};

Pair *creator(LAMMPS *lmp)
{
  return new PairFibreContact(lmp);
}

}    // namespace

extern "C" void lammpsplugin_init(void *lmp, void *handle, void *regfunc)
{
  fibre_plugin_t plugin;
  fibre_plugin_regfunc register_plugin = (fibre_plugin_regfunc) regfunc;
  plugin.version = ((LAMMPS *) lmp)->version;    // built against this very library
  plugin.style = "pair";
  plugin.name = "fibre/contact";
  plugin.info = "fibrelammps segment-segment excluded volume + Coulomb friction contacts";
  plugin.author = "fibrelammps developers";
  plugin.creator.v1 = (fibre_plugin_factory1 *) &creator;
  plugin.handle = handle;
  (*register_plugin)(&plugin, lmp);
}
