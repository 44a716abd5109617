// pair_style fibre/contact: excluded-volume and Coulomb-friction contacts between the rod
// segments of bead chains (paper eq. 13-15). See README.md in this folder for the syntax,
// the physics, the cutoff rules and the assumptions.
//
//   pair_style fibre/contact A B D mu_f d_cut l_max [vreg V] [zeta Z] [ext E] [shift yes|no]
//                            [prune M]
//   pair_coeff * *
//
// Geometry. Beads are segment centres; the centre line of a fibre is the polyline through
// its beads, extended by ext (default 1/2) bond lengths beyond each end bead along the end
// bond. A per-atom integer i_seg (fix property/atom i_seg ghost yes) says which bonds exist:
// bit 0 = bonded to tag+1, bit 1 = bonded to tag-1. Segment k -> k+1 has the points
// x(w) = x_k + w (x_{k+1} - x_k), w in [wlo, whi], wlo = -ext if k has no backward bond (fibre
// start) else 0, whi = 1 + ext if k+1 has no forward bond (fibre end) else 1. A bead without
// any bond is a sphere (a point on the centre line) of diameter D.
//
// Ownership (who visits a segment in the bead neighbour list): the lower bead k, except for
// the last segment of a chain of three or more beads, which the end bead k+1 owns, so that no
// point of an owned piece is farther than one bond from its owner. The single segment of a
// two-bead fragment is owned by both beads: bead k handles the contacts whose closest point
// has w <= ~1/2, bead k+1 the others. Bead-pair cutoff: 2 l_max + d_cut (ext <= 1).
//
// Force. For two pieces at shortest centre-line distance d < d_cut:
//   F_N = A exp(-B (2 d / D - 2)) n       (n from the partner's closest point to ours)
//         (shift yes: A [exp(-B (2 d / D - 2)) - exp(-B (2 d_cut / D - 2))], no step at d_cut)
//   F_T = mu_f |F_N| du_t / sqrt(|du_t|^2 + vreg^2)
//         (with zeta Z: vreg raised per contact to 2 mu_f |F_N| (g_i + g_j), g = ((1-w)^2+w^2)/Z,
//          so that the explicit friction update does not chatter)
// du_t = tangential part of the velocity of the partner's closest point relative to ours
// (bead velocities interpolated along each segment plus the affine box-deformation flow).
// A force F at parameter w of segment k goes (1-w) F to bead k and w F to bead k+1 (lever rule,
// exact total force and torque x(w) x F for any w, also outside [0,1]).
// Energy (normal part only): E = A D/(2B) [exp(-B(2d/D-2)) - exp(-B(2 d_cut/D-2))]
// (shift yes: minus A exp(-B(2 d_cut/D-2)) (d_cut - d)), the exact integral of F_N to d_cut.
//
// Pair list. The style keeps its own list of piece pairs, keyed on the piece centres (a cell
// list over owned and ghost pieces, cells half as wide as the largest reach 2 r_max + d_cut + M,
// r_max the largest bounding-sphere radius, searched over the sphere of each piece's reach):
// each owned piece with the later owned pieces, and with the ghost pieces of a higher owner
// tag (exactly one of a pair and its periodic twin, whichever rank holds the twin and whenever
// it builds; the image of a piece's own owner: the one whose centre is above, z then y then
// x), keeping the pairs whose exact piece distance is below R0 = d_cut + M (prune M; M = 0
// rebuilds the list at every step). It needs no LAMMPS neighbour list, whose bead-pair cutoff
// 2 l_max + d_cut + skin holds ~40x more piece pairs than interact. The list is built whole
// when LAMMPS re-neighbours (atom indices change), at set-up, when the box's distortion
// eps(h h_T^-1) (singular values within 1 -+ eps) since any time T at which pairs were decided
// reaches beta = M/(4 R0), and
// when more than half of the pieces need a re-search. Otherwise each piece (owned or ghost)
// keeps its own reference, the pre-images y = H^-1 (x - boxlo) of its two beads under the box
// map H = h h_0^-1 of the last full build, and is re-searched alone when the bound m_p on the
// non-affine motion of its points since then, max over w in {wlo, whi} of
// |1-w| |delta_lo| + |w| |delta_hi| with delta = x - boxlo - H y, reaches tau = 3M/8: its pairs
// are dropped and found anew with the current positions, a partner q listed within
// R0 + (1+beta)/(1-beta) m_q (m_q: q's own bound at that moment). Invariant: a non-excluded
// pair that is not listed stays at distance >= d_cut until it is next decided. Proof (README,
// Pair list): with G = h_t h_T^-1 (eps(G) < beta) and p re-searched at T, the separation of
// any two points moves as r(t) = G r(T) + G Delta_q(T) + Delta_p(t) - Delta_q(t), so
// |r(t)| > (1-beta) |r(T)| - (1+beta) m_q(T) - 2 tau >= (1-beta) R0 - 2 tau = d_cut. Each rank
// decides for its own pairs; no communication is needed. The partners of each piece stay
// sorted by index (merged, not appended), so that the force sums do not depend on when the
// list was built.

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
#include <algorithm>
#include <cstdint>
#include <cstring>
#include <vector>

#include "../common/fibre_affine.h"
#include "../common/fibre_geometry.h"
#include "../common/fibre_jacobian.h"
#include "../common/fibre_plugin.h"

using namespace LAMMPS_NS;

namespace {

inline double dot3(const double *a, const double *b)
{
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

inline void closest_params(const double *p0, const double *u, const double *q0, const double *v,
                           double small, double &s, double &t)
{
  fibre_closest_params(p0, u, q0, v, small, s, t);
}

// what an atom owns: nothing, a sphere (no bonds), a whole segment, the lower or upper half
// of a two-bead fragment's segment, or a segment whose other bead is not present
enum { OWN_NONE = 0, OWN_SPHERE, OWN_WHOLE, OWN_HALF_LO, OWN_HALF_HI, OWN_MISSING };

// Where the two owners of a two-bead fragment split its segment. The two owners may see the
// closest point through different periodic copies, i.e. with different rounding; a split at
// a value that symmetric constructions never produce (unlike w = 1/2, the middle) keeps them
// from both dropping, or both taking, a contact that sits exactly on the split.
constexpr double W_SPLIT = 0.5 + 1.234567e-7;

// what one atom owns, packed for the neighbour loop (one cache line)
struct alignas(64) Piece {
  double c[3];    // centre of the whole piece (bounding sphere)
  double rad;     // radius of the bounding sphere
  int kind;       // OWN_*
  int lo, hi;     // the segment's beads (lo = hi = the atom for a sphere)
  int hifwd;      // closest image of hi's forward-bonded neighbour, -1 if none
  double wlo;     // parameter range of the piece along lo -> hi
  double span;
};

// the piece as a line: p0 + s u, s in [0, 1]
struct Line {
  double p0[3];
  double u[3];
};

// The distance between the two infinite lines bounds the piece distance from below: false
// when it is at least sqrt(r2) (never for (nearly) parallel pieces, where the bound is lost,
// or for points).
inline bool lines_within(const Line &a, const Line &b, double r2)
{
  const double *u = a.u, *v = b.u;
  const double w0 = u[1] * v[2] - u[2] * v[1];
  const double w1 = u[2] * v[0] - u[0] * v[2];
  const double w2 = u[0] * v[1] - u[1] * v[0];
  const double ww = w0 * w0 + w1 * w1 + w2 * w2;
  const double rw = (a.p0[0] - b.p0[0]) * w0 + (a.p0[1] - b.p0[1]) * w1 + (a.p0[2] - b.p0[2]) * w2;
  return !(rw * rw > r2 * ww && ww > 1.0e-8 * dot3(u, u) * dot3(v, v));
}

inline bool is_segment(int k)
{
  return k == OWN_WHOLE || k == OWN_HALF_LO || k == OWN_HALF_HI;
}

// the bond length of a segment piece (its bounding sphere spans `span` bonds)
inline double bond_length(const Piece &pc) { return 2.0 * pc.rad / pc.span; }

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
    nextra = 7;
    pvector = new double[nextra];
    for (int k = 0; k < nextra; k++) pvector[k] = 0.0;
    fwd = nullptr;
    bwd = nullptr;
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
    memory->destroy(fwd);
    memory->destroy(bwd);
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
                 "[vreg V] [zeta Z] [ext E] [shift yes|no]");
    A = utils::numeric(FLERR, arg[0], false, lmp);
    B = utils::numeric(FLERR, arg[1], false, lmp);
    D = utils::numeric(FLERR, arg[2], false, lmp);
    mu_f = utils::numeric(FLERR, arg[3], false, lmp);
    d_cut = utils::numeric(FLERR, arg[4], false, lmp);
    l_max = utils::numeric(FLERR, arg[5], false, lmp);
    vreg_user = -1.0;
    zeta_stab = -1.0;
    ext = 0.5;
    shift_force = false;
    prune = 0.0;
    for (int iarg = 6; iarg < narg; iarg += 2) {
      if (iarg + 1 >= narg)
        error->all(FLERR, "Illegal pair_style fibre/contact: keyword {} needs a value", arg[iarg]);
      if (strcmp(arg[iarg], "vreg") == 0) {
        vreg_user = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
        if (vreg_user <= 0.0) error->all(FLERR, "pair fibre/contact: vreg must be > 0");
      } else if (strcmp(arg[iarg], "zeta") == 0) {
        zeta_stab = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
        if (zeta_stab <= 0.0) error->all(FLERR, "pair fibre/contact: zeta must be > 0");
      } else if (strcmp(arg[iarg], "ext") == 0) {
        ext = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
        if (ext < 0.0 || ext > 1.0)
          error->all(FLERR, "pair fibre/contact: ext must be in [0, 1]");
      } else if (strcmp(arg[iarg], "shift") == 0) {
        shift_force = utils::logical(FLERR, arg[iarg + 1], false, lmp) == 1;
      } else if (strcmp(arg[iarg], "prune") == 0) {
        prune = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
        if (prune < 0.0) error->all(FLERR, "pair fibre/contact: prune must be >= 0 (0 = off)");
      } else {
        error->all(FLERR,
                   "Illegal pair_style fibre/contact keyword {}: vreg, zeta, ext, shift or prune",
                   arg[iarg]);
      }
    }
    if (A < 0.0) error->all(FLERR, "pair fibre/contact: A must be >= 0");
    if (B <= 0.0) error->all(FLERR, "pair fibre/contact: B must be > 0");
    if (D <= 0.0) error->all(FLERR, "pair fibre/contact: D must be > 0");
    if (mu_f < 0.0) error->all(FLERR, "pair fibre/contact: mu_f must be >= 0");
    if (d_cut <= 0.0) error->all(FLERR, "pair fibre/contact: d_cut must be > 0");
    if (l_max <= 0.0) error->all(FLERR, "pair fibre/contact: l_max must be > 0");
    // no point of an owned piece is farther than one bond from its owner (ext <= 1)
    cut_bead = 2.0 * l_max + d_cut;
    // shift yes: F = A (exp(...) - exp_cut), continuous at d_cut (no force step there)
    ex_cut = shift_force ? exp(-B * (2.0 * d_cut / D - 2.0)) : 0.0;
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

    if (mu_f > 0.0 && !comm->ghost_velocity)
      error->all(FLERR, "pair fibre/contact with mu_f > 0 requires comm_modify vel yes");

    // a ghost owner within cut_bead + skin of an owned bead needs its partner (one bond on),
    // and that pair may have closed by a skin since the ghosts were sent
    double need = cut_bead + 2.0 * neighbor->skin + l_max;
    if (comm->mode == Comm::SINGLE) {
      if (comm->cutghostuser < need * (1.0 - 1.0e-12))
        error->all(FLERR,
                   "pair fibre/contact needs comm_modify cutoff >= 3*l_max + d_cut + 2*skin = "
                   "{:.8g} (have {:.8g}), so that the partner bead of every ghost segment "
                   "owner is present",
                   need, comm->cutghostuser);
    } else if (comm->me == 0) {
      error->warning(FLERR, "pair fibre/contact: cannot check the multi-mode comm cutoff; it "
                            "must be >= 3*l_max + d_cut + 2*skin");
    }


    if (vreg_user > 0.0)
      vreg = vreg_user;
    else
      vreg = 1.0e-6 * D / update->dt;

    small_len2 = 1.0e-24 * l_max * l_max;
    // listing radii of the pair list (see Pair list): a quarter of the margin for the affine
    // strain, the rest for the motion of the two pieces
    list_R0 = d_cut + prune;
    list_beta = prune / (4.0 * list_R0);
    list_tau = 0.5 * ((1.0 - list_beta) * list_R0 - d_cut);
    list_cq = (1.0 + list_beta) / (1.0 - list_beta);
    partner_stamp = -1;    // rebuild the partner cache and the pair list on the next compute
    inner_valid = false;
    // no LAMMPS neighbour list: the style keeps its own (see Pair list)
  }

  // domain->deform_vremap is set in Domain::init(), after the pair style's init
  void setup() override
  {
    // a run's set-up may re-sort the atoms without a count that tells (LAMMPS resets
    // neighbor->ncalls to 0 there): the pair list is rebuilt at the next force call
    inner_valid = false;
    if (mu_f > 0.0 && domain->deform_vremap)
      error->all(FLERR, "pair fibre/contact adds the affine flow itself: use fix deform "
                        "remap x (not remap v)");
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

    bigint stamp_before = partner_stamp;
    update_partners(nall);
    if (!build_geometry(nall, x, seg)) {
      // a cached partner of an owned atom is farther than l_max: the closest image may have
      // changed since the cache was built; rebuild once (check_length errors if it persists)
      update_partners(nall, true);
      build_geometry(nall, x, seg);
      stamp_before = -2;
    }
    if (list_stamp != neighbor->ncalls || stamp_before != partner_stamp || list_nall != nall ||
        (int) inner_start.size() != nlocal + 1)
      inner_valid = false;
    if (!inner_valid || prune <= 0.0)
      build_pairs(nall, x, tag);
    else
      update_pairs(nall, x, tag);
    const int *pstart = inner_start.data(), *pj_all = inner_j.data();

    const bool friction = mu_f > 0.0;
    // affine velocity difference du = M (X_a - X_b), M = hdot h^-1 (both upper triangular)
    double M[3][3] = {{0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}};
    if (friction) affine_matrix(M);

    const double d_cut_sq = d_cut * d_cut;
    const double two_over_D = 2.0 / D;
    const double e_pref = A * D / (2.0 * B);
    double ncontact = 0.0, noverlap = 0.0, overlap_sum = 0.0;

    const Piece *P = pieces.data();
    const Line *Ln = lines.data();
    // linearised normal forces for fix fibre/implicit (kept from this call to the next)
    const bool want_jac = jac.enabled != 0;
    // with the implicit fix, listed pairs up to d_cut + prune are handed over too (geometry
    // only): its contact iterations see pairs that the step brings into range
    const double look = want_jac ? d_cut + prune : d_cut, look_sq = look * look;
    if (want_jac) {
      jac.links.clear();
      jac.A = A;
      jac.B = B;
      jac.D = D;
      jac.d_cut = d_cut;
      jac.ex_cut = ex_cut;
      jac.reach = look;
    }
    const double k_pref = A * 2.0 * B / D;

    for (int i = 0; i < nlocal; i++) {
      const Piece &pi = P[i];
      const int ki = pi.kind;
      if (ki == OWN_NONE) continue;
      if (ki == OWN_MISSING)
        error->one(FLERR, "pair fibre/contact: bonded partner of atom {} not found", tag[i]);
      check_length(i, tag);
      const bool segi = is_segment(ki);
      const int loi = pi.lo, hii = pi.hi;
      const double cix = pi.c[0], ciy = pi.c[1], ciz = pi.c[2];
      const double radi = pi.rad + look;
      const int *jlist = pj_all + pstart[i];
      const int jnum = pstart[i + 1] - pstart[i];

      for (int jj = 0; jj < jnum; jj++) {
        int j = jlist[jj];
        const Piece &pj = P[j];
        const int kj = pj.kind;
        // bounding spheres of the whole pieces
        double cx = cix - pj.c[0], cy = ciy - pj.c[1], cz = ciz - pj.c[2];
        double rr = radi + pj.rad;
        if (cx * cx + cy * cy + cz * cz >= rr * rr) continue;

        const bool segj = is_segment(kj);
        const int loj = pj.lo, hij = pj.hi;
        const Line &li = Ln[i], &lj = Ln[j];

        if (segi && segj && !lines_within(li, lj, look_sq)) continue;

        // closest points, always computed in the same order (by tag of the lower bead, then
        // by position) so that the two owners of a two-bead fragment decide its half alike
        bool swap = tag[loi] > tag[loj] ||
            (tag[loi] == tag[loj] &&
             (x[loi][0] > x[loj][0] ||
              (x[loi][0] == x[loj][0] &&
               (x[loi][1] > x[loj][1] || (x[loi][1] == x[loj][1] && x[loi][2] > x[loj][2])))));
        double s, t;
        if (swap)
          closest_params(lj.p0, lj.u, li.p0, li.u, small_len2, t, s);
        else
          closest_params(li.p0, li.u, lj.p0, lj.u, small_len2, s, t);

        double wi = segi ? pi.wlo + s * pi.span : 0.0;
        double wj = segj ? pj.wlo + t * pj.span : 0.0;
        if ((ki == OWN_HALF_LO && wi > W_SPLIT) || (ki == OWN_HALF_HI && wi <= W_SPLIT)) continue;
        if ((kj == OWN_HALF_LO && wj > W_SPLIT) || (kj == OWN_HALF_HI && wj <= W_SPLIT)) continue;

        double Xi[3] = {li.p0[0] + s * li.u[0], li.p0[1] + s * li.u[1], li.p0[2] + s * li.u[2]};
        double Xj[3] = {lj.p0[0] + t * lj.u[0], lj.p0[1] + t * lj.u[1], lj.p0[2] + t * lj.u[2]};
        double del[3] = {Xi[0] - Xj[0], Xi[1] - Xj[1], Xi[2] - Xj[2]};
        double dsq = dot3(del, del);
        if (dsq >= look_sq) continue;
        const bool beyond = dsq >= d_cut_sq;    // a geometry-only link (no force)
        double d = sqrt(dsq);
        if (segj) check_length(j, tag);

        double n[3];
        unit_normal(del, d, pi, pj, li, lj, n);

        double ex = beyond ? 0.0 : exp(-B * (two_over_D * d - 2.0));
        double fn = A * (ex - ex_cut);
        double F[3] = {fn * n[0], fn * n[1], fn * n[2]};    // force on i's piece
        if (want_jac) {
          FibreContactLink lk;
          lk.a[0] = loi;
          lk.c[0] = segi ? 1.0 - wi : 1.0;
          lk.a[1] = segi ? hii : -1;
          lk.c[1] = segi ? wi : 0.0;
          lk.a[2] = loj;
          lk.c[2] = segj ? -(1.0 - wj) : -1.0;
          lk.a[3] = segj ? hij : -1;
          lk.c[3] = segj ? -wj : 0.0;
          for (int k = 0; k < 3; k++) {
            lk.n[k] = n[k];
            lk.del[k] = del[k];
          }
          lk.wr[0] = segi ? pi.wlo : 0.0;
          lk.wr[1] = segi ? pi.span : 0.0;
          lk.wr[2] = segj ? pj.wlo : 0.0;
          lk.wr[3] = segj ? pj.span : 0.0;
          lk.k = k_pref * ex;
          jac.links.push_back(lk);
        }
        if (beyond) continue;

        if (friction && fn > 0.0) {
          double du[3];
          for (int k = 0; k < 3; k++) {
            double ui = segi ? (1.0 - wi) * v[loi][k] + wi * v[hii][k] : v[i][k];
            double uj = segj ? (1.0 - wj) * v[loj][k] + wj * v[hij][k] : v[j][k];
            du[k] = uj - ui - (M[k][0] * del[0] + M[k][1] * del[1] + M[k][2] * del[2]);
          }
          double un = dot3(du, n);
          double ut[3] = {du[0] - un * n[0], du[1] - un * n[1], du[2] - un * n[2]};
          double vr = vreg;
          if (zeta_stab > 0.0) {
            // one explicit step changes du_t by -(g_i + g_j) F_T, g = ((1-w)^2 + w^2)/zeta
            // (a free segment's point mobility); keep the slope of F_T(du_t) below
            // 1/(2 (g_i + g_j)) so that the update does not oscillate with growing amplitude
            double g = (segi ? (1.0 - wi) * (1.0 - wi) + wi * wi : 1.0) +
                (segj ? (1.0 - wj) * (1.0 - wj) + wj * wj : 1.0);
            double vs = 2.0 * mu_f * fn * g / zeta_stab;
            if (vs > vr) vr = vs;
          }
          double ft = mu_f * fn / sqrt(dot3(ut, ut) + vr * vr);
          F[0] += ft * ut[0];
          F[1] += ft * ut[1];
          F[2] += ft * ut[2];
        }

        // distribute (lever rule); a sphere is its own lo bead with w = 0
        double fi_lo[3], fi_hi[3], fj_lo[3], fj_hi[3];
        for (int k = 0; k < 3; k++) {
          fi_lo[k] = (1.0 - wi) * F[k];
          fi_hi[k] = wi * F[k];
          fj_lo[k] = -(1.0 - wj) * F[k];
          fj_hi[k] = -wj * F[k];
        }
        f[loi][0] += fi_lo[0]; f[loi][1] += fi_lo[1]; f[loi][2] += fi_lo[2];
        f[loj][0] += fj_lo[0]; f[loj][1] += fj_lo[1]; f[loj][2] += fj_lo[2];
        if (segi) { f[hii][0] += fi_hi[0]; f[hii][1] += fi_hi[1]; f[hii][2] += fi_hi[2]; }
        if (segj) { f[hij][0] += fj_hi[0]; f[hij][1] += fj_hi[1]; f[hij][2] += fj_hi[2]; }

        ncontact += 1.0;
        if (d < D) {
          noverlap += 1.0;
          overlap_sum += D - d;
        }

        if (evflag) {
          // the exact integral of the force from d to d_cut
          double evdwl = eflag ? e_pref * ex - e_shift - A * ex_cut * (d_cut - d) : 0.0;
          tally(loi, segi ? hii : -1, loj, segj ? hij : -1, evdwl, fi_lo, fi_hi, fj_lo, fj_hi, x);
        }
      }
    }

    pvector[0] = ncontact;
    pvector[1] = noverlap;
    pvector[2] = overlap_sum;
    pvector[3] = (double) inner_j.size();
    pvector[4] = (double) inner_builds;
    pvector[5] = (double) pieces_refreshed;
    pvector[6] = (double) pieces_checked;

    if (vflag_fdotr) virial_fdotr_compute();
  }

  double memory_usage() override
  {
    double bytes = Pair::memory_usage();
    bytes += (double) nmax * (2 * sizeof(int) + sizeof(Piece) + sizeof(Line));
    bytes += (double) (cell_head.capacity() + cell_next.capacity()) * sizeof(int);
    bytes += (double) (inner_start.capacity() + inner_j.capacity()) * sizeof(int);
    bytes += (double) (yref.capacity() + motion.capacity()) * sizeof(double);
    bytes += (double) (new_start.capacity() + new_j.capacity()) * sizeof(int);
    return bytes;
  }

  void *extract(const char *str, int &dim) override
  {
    dim = 0;
    if (strcmp(str, "cut_bead") == 0) return (void *) &cut_bead;
    if (strcmp(str, "d_cut") == 0) return (void *) &d_cut;
    if (strcmp(str, "l_max") == 0) return (void *) &l_max;
    if (strcmp(str, "vreg") == 0) return (void *) &vreg;
    if (strcmp(str, "ext") == 0) return (void *) &ext;
    if (strcmp(str, "prune") == 0) return (void *) &prune;
    if (strcmp(str, "jacobian") == 0) return (void *) &jac;
    return nullptr;
  }

 protected:
  double A = 0.0, B = 1.0, D = 1.0, mu_f = 0.0, d_cut = 1.0, l_max = 1.0;
  double vreg_user, vreg, ext = 0.5;
  double zeta_stab = -1.0;    // bead drag for the friction stabilisation (off if <= 0)
  double cut_bead = 1.0, e_shift = 0.0, small_len2 = 0.0, ex_cut = 0.0;
  bool shift_force = false;
  double prune = 0.0;    // pair-list margin M (0: rebuild the list at every step)
  mutable FibreContactJacobian jac;    // filled when fix fibre/implicit asks for it (and its stretch record)
  int seg_index;

  int nmax;
  int *fwd, *bwd;    // closest image of tag+1 / tag-1 (-1 if absent), cached per build
  std::vector<Piece> pieces;
  std::vector<Line> lines;
  // the pair list (CSR over the owned atoms) and the reference state it was built at:
  // positions of all atoms, box h and origin; the cell list it was built with
  std::vector<int> inner_start, inner_j;
  std::vector<double> yref;    // per piece: its beads' pre-images in the box href (6 doubles)
  double href[6] = {1.0, 1.0, 1.0, 0.0, 0.0, 0.0};
  std::vector<double> h_events;    // the box h at the full build and at each refresh since
  double list_R0 = 0.0, list_beta = 0.0, list_tau = 0.0, list_cq = 1.0;    // see Pair list
  std::vector<double> motion;    // per piece: motion bound since its reference
  std::vector<char> fresh_flag;    // per piece: re-searched at this compute
  std::vector<uint64_t> fresh_pairs;    // (row << 32 | partner) found by the re-search
  std::vector<int> new_start, new_j;    // the merged list, swapped in
  bool inner_valid = false;
  bigint inner_builds = 0;
  bigint pieces_refreshed = 0, pieces_checked = 0;
  bigint list_stamp = -1;
  int list_nall = -1;
  std::vector<int> cell_head, cell_next, sorted;    // cell list: CSR starts, cell per atom
  std::vector<tagint> stag;    // tags in cell order (the ghost rule before any geometry)
  std::vector<double> soa;    // per binned atom, sorted by cell: centre and radius
  std::vector<char> missing;
  double bin_rmax = 0.0, cell_lo[3] = {0.0, 0.0, 0.0}, cell_inv[3] = {1.0, 1.0, 1.0},
         cell_w[3] = {1.0, 1.0, 1.0};    // geometry of the cell list
  int cell_nb[3] = {1, 1, 1};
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
    memory->destroy(fwd);
    memory->destroy(bwd);
    memory->create(fwd, nmax, "pair:fibre_fwd");
    memory->create(bwd, nmax, "pair:fibre_bwd");
    pieces.resize(nmax);
    lines.resize(nmax);
    partner_stamp = -1;
  }

  int image_of(int a, tagint t)
  {
    if (t < 1 || t > atom->map_tag_max) return -1;
    int m = atom->map(t);
    return (m >= 0) ? domain->closest_image(a, m) : -1;
  }

  // The closest images of tag+1 and tag-1 for every owned and ghost atom. Indices only change
  // when the neighbour lists are rebuilt (exchange, borders, sorting): cache them per build.
  void update_partners(int nall, bool force_rebuild = false)
  {
    grow(nall);
    tagint *tag = atom->tag;
    if (!force_rebuild && partner_stamp == neighbor->ncalls && partner_nall == nall) {
      // cheap consistency check of the cache
      bool ok = true;
      for (int a = 0; a < nall && ok; a++) {
        int p = fwd[a], q = bwd[a];
        if (p >= 0 && (p >= nall || tag[p] != tag[a] + 1)) ok = false;
        if (q >= 0 && (q >= nall || tag[q] != tag[a] - 1)) ok = false;
      }
      if (ok) return;
    }
    for (int a = 0; a < nall; a++) {
      fwd[a] = image_of(a, tag[a] + 1);
      bwd[a] = image_of(a, tag[a] - 1);
    }
    partner_stamp = neighbor->ncalls;
    partner_nall = nall;
  }

  void set_segment(int a, int l, int h, int kd, double **x, int *seg)
  {
    Piece &pc = pieces[a];
    Line &ln = lines[a];
    double e[3] = {x[h][0] - x[l][0], x[h][1] - x[l][1], x[h][2] - x[l][2]};
    double wlo = (seg[l] & 2) ? 0.0 : -ext;
    double whi = (seg[h] & 1) ? 1.0 : 1.0 + ext;
    double span = whi - wlo;
    double wc = 0.5 * (wlo + whi);
    for (int k = 0; k < 3; k++) {
      ln.p0[k] = x[l][k] + wlo * e[k];
      ln.u[k] = span * e[k];
      pc.c[k] = x[l][k] + wc * e[k];
    }
    pc.rad = 0.5 * span * sqrt(dot3(e, e));
    pc.wlo = wlo;
    pc.span = span;
    pc.lo = l;
    pc.hi = h;
    pc.hifwd = (seg[h] & 1) ? fwd[h] : -1;
    pc.kind = kd;
  }

  // per-step geometry of what every atom owns; returns false if the cached partner of an
  // owned atom is farther than l_max (cache possibly stale; ghosts far out in the shell may
  // legitimately see only a wrong image of their partner and are checked when used)
  bool build_geometry(int nall, double **x, int *seg)
  {
    int nlocal = atom->nlocal;
    tagint *tag = atom->tag;
    bool ok = true;
    const double lmax_sq = l_max * l_max;
    for (int a = 0; a < nall; a++) {
      int sa = seg[a];
      Piece &pc = pieces[a];
      pc.lo = pc.hi = a;
      pc.hifwd = -1;
      if (sa == 0) {
        Line &ln = lines[a];
        for (int k = 0; k < 3; k++) {
          ln.p0[k] = x[a][k];
          ln.u[k] = 0.0;
          pc.c[k] = x[a][k];
        }
        pc.rad = pc.wlo = pc.span = 0.0;
        pc.kind = OWN_SPHERE;
        continue;
      }
      int l, h, kd;
      if (sa & 1) {
        int p = fwd[a];
        if (p < 0) {
          pc.kind = OWN_MISSING;
          continue;
        }
        if (a < nlocal && !(seg[p] & 2))
          error->one(FLERR,
                     "pair fibre/contact: i_seg inconsistent: atom {} is bonded forward "
                     "(bit 0) but atom {} has no backward bond (bit 1)",
                     tag[a], tag[a] + 1);
        if (seg[p] & 1)
          kd = OWN_WHOLE;    // not the last segment
        else if (sa & 2)
          kd = OWN_NONE;    // last segment of a longer chain: the end bead owns it
        else
          kd = OWN_HALF_LO;    // two-bead fragment
        l = a;
        h = p;
      } else {    // backward bond only: the end bead of a chain
        int q = bwd[a];
        if (q < 0) {
          pc.kind = OWN_MISSING;
          continue;
        }
        if (a < nlocal && !(seg[q] & 1))
          error->one(FLERR,
                     "pair fibre/contact: i_seg inconsistent: atom {} is bonded backward "
                     "(bit 1) but atom {} has no forward bond (bit 0)",
                     tag[a], tag[a] - 1);
        kd = (seg[q] & 2) ? OWN_WHOLE : OWN_HALF_HI;
        l = q;
        h = a;
      }
      if (a < nlocal) {
        double ex = x[h][0] - x[l][0], ey = x[h][1] - x[l][1], ez = x[h][2] - x[l][2];
        if (ex * ex + ey * ey + ez * ez > lmax_sq) ok = false;
      }
      if (kd == OWN_NONE) {
        pc.kind = OWN_NONE;
        continue;
      }
      set_segment(a, l, h, kd, x, seg);
    }
    return ok;
  }

  // Whether piece j's centre lies above piece i's (z, then y, then x): for an owned-ghost pair
  // exactly one of the pair and its periodic twin (centres shifted by a lattice vector) passes.
  static bool above(const double *cj, const double *ci)
  {
    if (cj[2] != ci[2]) return cj[2] > ci[2];
    if (cj[1] != ci[1]) return cj[1] > ci[1];
    return cj[0] > ci[0];
  }

  // Whether owned piece i takes the pair with ghost piece j rather than its twin (j's owner
  // with the image of i). By the owners' tags, which motion does not change: the twin may sit
  // on another rank, which builds its list at other times, and a geometric order that flips in
  // between would count the pair twice or not at all. A piece with an image of itself (same
  // tag: both twins on this rank, in one build) goes by the order of the centres.
  static bool takes_ghost(tagint ti, tagint tj, const double *ci, const double *cj)
  {
    if (ti != tj) return ti < tj;
    return above(cj, ci);
  }

  // Marks the ghost pieces that cannot be used (partner absent, or only a wrong image of it:
  // a piece longer than l_max) and finds the largest bounding-sphere radius. Such a ghost is
  // binned at its bead and is an error only within the bead distance 2 l_max + d_cut + skin
  // of an owned bead, where comm_modify cutoff >= 3 l_max + d_cut + 2 skin promises the partner.
  void mark_missing(int nall, tagint *tag)
  {
    const int nlocal = atom->nlocal;
    const Piece *P = pieces.data();
    const double lmax_sq = l_max * l_max;
    missing.assign(nall, 0);
    bin_rmax = 0.0;
    for (int a = 0; a < nall; a++) {
      const int k = P[a].kind;
      if (k == OWN_NONE) continue;
      if (k == OWN_MISSING && a < nlocal)
        error->one(FLERR, "pair fibre/contact: bonded partner of atom {} not found", tag[a]);
      if (k == OWN_MISSING) missing[a] = 1;
      if (a >= nlocal && is_segment(k)) {
        const double len = bond_length(P[a]);
        if (len * len > lmax_sq) missing[a] = 1;
      }
      if (!missing[a] && P[a].rad > bin_rmax) bin_rmax = P[a].rad;
    }
  }

  // A cell list over the centres of all owned and ghost pieces (a bead for a marked ghost),
  // cells of half the widest reach 2 r_max + reach; the centres sorted by cell, contiguous
  // (the candidate test streams through them). Needs mark_missing first.
  void bin_pieces(int nall, double **x, tagint *tag, double reach)
  {
    const Piece *P = pieces.data();
    const char *miss = missing.data();
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
    for (int a = 0; a < nall; a++) {
      if (P[a].kind == OWN_NONE) continue;
      const double *c = miss[a] ? x[a] : P[a].c;
      for (int d = 0; d < 3; d++) {
        if (c[d] < lo[d]) lo[d] = c[d];
        if (c[d] > hi[d]) hi[d] = c[d];
      }
    }
    const double width = 0.5 * (2.0 * bin_rmax + reach);
    for (int d = 0; d < 3; d++) {
      double ext_d = hi[d] > lo[d] ? hi[d] - lo[d] : 0.0;
      cell_nb[d] = (int) (ext_d / width);
      if (cell_nb[d] < 1) cell_nb[d] = 1;
      if (cell_nb[d] > 1024) cell_nb[d] = 1024;
      cell_inv[d] = cell_nb[d] / (ext_d > 0.0 ? ext_d * (1.0 + 1.0e-12) : 1.0);
      cell_lo[d] = lo[d];
      cell_w[d] = 1.0 / cell_inv[d];
    }
    auto cell_of = [&](const double *c) {
      int b3[3];
      for (int d = 0; d < 3; d++) {
        int bb = (int) ((c[d] - cell_lo[d]) * cell_inv[d]);
        b3[d] = bb < 0 ? 0 : (bb >= cell_nb[d] ? cell_nb[d] - 1 : bb);
      }
      return ((size_t) b3[2] * cell_nb[1] + b3[1]) * cell_nb[0] + b3[0];
    };
    const size_t ncell = (size_t) cell_nb[0] * cell_nb[1] * cell_nb[2];
    cell_head.assign(ncell + 1, 0);    // CSR start of each cell
    cell_next.assign(nall, -1);        // each atom's cell (-1: not binned)
    for (int a = 0; a < nall; a++) {
      if (P[a].kind == OWN_NONE) continue;
      const size_t c = cell_of(miss[a] ? x[a] : P[a].c);
      cell_next[a] = (int) c;
      cell_head[c + 1]++;
    }
    for (size_t c = 0; c < ncell; c++) cell_head[c + 1] += cell_head[c];
    const int nbin = cell_head[ncell];
    sorted.resize(nbin);
    stag.resize(nbin);
    soa.resize(4 * (size_t) nbin);
    std::vector<int> fill(cell_head.begin(), cell_head.end() - 1);
    for (int a = 0; a < nall; a++) {
      if (cell_next[a] < 0) continue;
      const int m = fill[cell_next[a]]++;
      sorted[m] = a;
      stag[m] = tag[a];
      const double *c = miss[a] ? x[a] : P[a].c;
      soa[4 * m] = c[0];
      soa[4 * m + 1] = c[1];
      soa[4 * m + 2] = c[2];
      soa[4 * m + 3] = miss[a] ? -1.0 : P[a].rad;    // -1: a bead without its piece
    }
  }

  // Calls visit(m) for every binned slot m whose cell meets the sphere of radius rs around c
  // (26 % fewer instructions than the cube of 5^3 cells around c's cell; finer cells gain
  // nothing more).
  template <class Visit> void visit_cells(const double *c, double rs, Visit &&visit) const
  {
    const double rs2 = rs * rs;
    // the squared distance from coordinate v to cell k's slab along d (0 inside)
    auto gap2 = [&](int d, int k, double v) {
      const double a = cell_lo[d] + k * cell_w[d], b = a + cell_w[d];
      const double g = v < a ? a - v : (v > b ? v - b : 0.0);
      return g * g;
    };
    // the cells along d that meet [v - r, v + r], clamped before the conversion to int: a
    // cell list whose extent along d is round-off (pieces side by side in a plane) has a
    // cell_inv so large that r * cell_inv overflows an int (and then no cell was visited)
    auto range = [&](int d, double v, double r, int &k0, int &k1) {
      const double top = cell_nb[d] - 1;
      const double f0 = std::floor((v - r - cell_lo[d]) * cell_inv[d]);
      const double f1 = std::floor((v + r - cell_lo[d]) * cell_inv[d]);
      k0 = f0 < 0.0 ? 0 : (f0 > top ? (int) top + 1 : (int) f0);
      k1 = f1 > top ? (int) top : (f1 < 0.0 ? -1 : (int) f1);
    };
    int z0, z1;
    range(2, c[2], rs, z0, z1);
    for (int z = z0; z <= z1; z++) {
      const double gz = gap2(2, z, c[2]);
      if (gz >= rs2) continue;
      int y0, y1;
      range(1, c[1], sqrt(rs2 - gz), y0, y1);
      for (int y = y0; y <= y1; y++) {
        const double gy = gz + gap2(1, y, c[1]);
        if (gy >= rs2) continue;
        const size_t row = ((size_t) z * cell_nb[1] + y) * cell_nb[0];
        int x0, x1;
        range(0, c[0], sqrt(rs2 - gy), x0, x1);
        if (x1 < x0) continue;
        for (int m = cell_head[row + x0]; m < cell_head[row + x1 + 1]; m++) visit(m);
      }
    }
  }

  // the bounding spheres of piece a (reach R) and the piece binned in slot q: false when they
  // prove the piece distance >= R (a marked ghost, q[3] < 0, always passes: it is checked next)
  bool spheres_meet(const Piece &pa, const double *q, double R) const
  {
    if (q[3] < 0.0) return true;
    const double cx = pa.c[0] - q[0], cy = pa.c[1] - q[1], cz = pa.c[2] - q[2];
    const double rr = pa.rad + R + q[3];
    return cx * cx + cy * cy + cz * cz < rr * rr;
  }

  // a marked ghost j near owned piece i: an error within the bead distance for which the comm
  // cutoff promises the partner, otherwise it is skipped
  void check_missing(int i, int j, double **x, tagint *tag) const
  {
    const double pr = cut_bead + neighbor->skin;
    const double bx = x[i][0] - x[j][0], by = x[i][1] - x[j][1], bz = x[i][2] - x[j][2];
    if (!(bx * bx + by * by + bz * bz < pr * pr)) return;
    const Piece &pj = pieces[j];
    // the partner is there, but the piece is longer than l_max: a stretched bond, not a
    // thin ghost shell (the remedy differs)
    if (is_segment(pj.kind)) {
      if (jac.tolerate_stretch) {
        jac.stretched = std::max(jac.stretched, bond_length(pj));
        return;
      }
      error->one(FLERR,
                 "pair fibre/contact: the bond of ghost atom {} is {:.6g} long, beyond l_max = {:.6g}: "
                 "a bond stretched past l_max (the step or the load is too large for the bonds: "
                 "lower the time step)",
                 tag[j], bond_length(pj), l_max);
    } else
      error->one(FLERR,
                 "pair fibre/contact: bonded partner of ghost atom {} not present; set "
                 "comm_modify cutoff >= 3*l_max + d_cut + 2*skin = {:.8g}",
                 tag[j], pr + l_max + neighbor->skin);
  }

  // whether the pair (i, j) of usable pieces is not excluded and its exact piece distance
  // is below R. The exclusions (the copies must be chain neighbours, i.e. the very same atom
  // indices): the two halves of one segment, segments sharing a bead, segments one bonded
  // segment apart.
  bool listed_within(int i, int j, double R) const
  {
    const Piece &pi = pieces[i], &pj = pieces[j];
    if (is_segment(pi.kind) && is_segment(pj.kind)) {
      if (pi.lo == pj.lo && pi.hi == pj.hi) return false;
      if (pi.hi == pj.lo || pj.hi == pi.lo) return false;
      if (pi.hifwd == pj.lo || pj.hifwd == pi.lo) return false;
    }
    const Line &li = lines[i], &lj = lines[j];
    const double R2 = R * R;
    if (!lines_within(li, lj, R2)) return false;
    double s, t;
    closest_params(li.p0, li.u, lj.p0, lj.u, small_len2, s, t);
    double del[3];
    for (int k = 0; k < 3; k++) del[k] = li.p0[k] + s * li.u[k] - lj.p0[k] - t * lj.u[k];
    return dot3(del, del) < R2;
  }

  // The full build: for every owned piece, the partners within R0 = d_cut + prune (exact
  // piece distance): the later owned pieces, and the ghost pieces that takes_ghost gives it.
  // All pieces' references and the box's are set here (see Pair list).
  void build_pairs(int nall, double **x, tagint *tag)
  {
    const int nlocal = atom->nlocal;
    const double reach = list_R0;
    const Piece *P = pieces.data();
    mark_missing(nall, tag);
    bin_pieces(nall, x, tag, reach);
    const char *miss = missing.data();
    inner_start.assign(nlocal + 1, 0);
    inner_j.clear();
    for (int i = 0; i < nlocal; i++) {
      inner_start[i] = (int) inner_j.size();
      const Piece &pi = P[i];
      if (pi.kind == OWN_NONE) continue;
      const tagint ti = tag[i];
      // partners' centres lie within rs of ours (their radius is at most rmax)
      visit_cells(pi.c, pi.rad + reach + bin_rmax, [&](int m) {
        const int j = sorted[m];
        if (j < nlocal && j <= i) return;    // owned pairs once, from the lower index
        const double *q = &soa[4 * m];
        // takes_ghost's tag rule, early (a ghost without its piece goes on to its check)
        if (j >= nlocal && stag[m] < ti && q[3] >= 0.0) return;
        if (!spheres_meet(pi, q, reach)) return;
        if (miss[j]) {
          check_missing(i, j, x, tag);
          return;
        }
        if (j >= nlocal && !takes_ghost(ti, tag[j], pi.c, P[j].c)) return;
        if (listed_within(i, j, reach)) inner_j.push_back(j);
      });
      std::sort(inner_j.begin() + inner_start[i], inner_j.end());
    }
    inner_start[nlocal] = (int) inner_j.size();
    for (int k = 0; k < 6; k++) href[k] = domain->h[k];
    const double I[3][3] = {{1.0, 0.0, 0.0}, {0.0, 1.0, 0.0}, {0.0, 0.0, 1.0}};
    // a marked ghost has no reference: far away, so that it is re-searched as soon as it
    // becomes usable
    yref.assign(6 * (size_t) nall, 1.0e150);
    for (int a = 0; a < nall; a++)
      if (P[a].kind != OWN_NONE && !miss[a]) set_reference(a, x, I);
    h_events.assign(href, href + 6);
    list_stamp = neighbor->ncalls;
    list_nall = nall;
    inner_valid = true;
    inner_builds++;
  }

  // y = Hinv (x - boxlo) of both beads of piece a: their pre-images in the box of the last
  // full build
  void set_reference(int a, double **x, const double Hinv[3][3])
  {
    const Piece &pc = pieces[a];
    const double *lo = domain->boxlo;
    const int b[2] = {pc.lo, pc.hi};
    for (int e = 0; e < 2; e++) {
      const double r[3] = {x[b[e]][0] - lo[0], x[b[e]][1] - lo[1], x[b[e]][2] - lo[2]};
      for (int k = 0; k < 3; k++)
        yref[6 * (size_t) a + 3 * e + k] = Hinv[k][0] * r[0] + Hinv[k][1] * r[1] + Hinv[k][2] * r[2];
    }
  }

  // The bound on the non-affine motion of every point of piece a since its reference:
  // x(w) - boxlo - H y(w) = (1-w) delta_lo + w delta_hi, so at most
  // |1-w| |delta_lo| + |w| |delta_hi|, largest at an end of [wlo, whi] (the larger bead
  // displacement for an interior piece, up to (1 + 2 ext) times it with end extensions).
  double piece_motion(int a, double **x, const double H[3][3]) const
  {
    const Piece &pc = pieces[a];
    const double *lo = domain->boxlo;
    const int b[2] = {pc.lo, pc.hi};
    double dl[2];
    for (int e = 0; e < 2; e++) {
      const double *y = &yref[6 * (size_t) a + 3 * e];
      double s = 0.0;
      for (int k = 0; k < 3; k++) {
        const double d = x[b[e]][k] - lo[k] - (H[k][0] * y[0] + H[k][1] * y[1] + H[k][2] * y[2]);
        s += d * d;
      }
      dl[e] = sqrt(s);
    }
    if (!is_segment(pc.kind)) return dl[0];
    const double w0 = pc.wlo, w1 = pc.wlo + pc.span;
    const double m0 = fabs(1.0 - w0) * dl[0] + fabs(w0) * dl[1];
    const double m1 = fabs(1.0 - w1) * dl[0] + fabs(w1) * dl[1];
    return m0 > m1 ? m0 : m1;
  }

  // At every compute with a valid list (prune > 0): nothing, a refresh of the pieces that
  // moved tau since their reference, or a full build (see Pair list for the invariant).
  void update_pairs(int nall, double **x, tagint *tag)
  {
    const int nlocal = atom->nlocal;
    // the affine strain since every time at which pairs were decided must stay below beta
    double G[3][3];
    const size_t nev = h_events.size() / 6;
    for (size_t e = 0; e < nev; e++) {
      fibre_affine_map(domain->h, &h_events[6 * e], G);
      if (fibre_affine_distortion(G) >= list_beta) {
        build_pairs(nall, x, tag);
        return;
      }
    }
    if (nev > 512) {    // a long run between re-neighbourings under a changing box
      build_pairs(nall, x, tag);
      return;
    }
    mark_missing(nall, tag);
    const Piece *P = pieces.data();
    const char *miss = missing.data();
    double H[3][3];
    fibre_affine_map(domain->h, href, H);
    motion.assign(nall, 0.0);
    fresh_flag.assign(nall, 0);
    int nfresh = 0, npiece = 0;
    for (int a = 0; a < nall; a++) {
      if (P[a].kind == OWN_NONE || miss[a]) continue;
      npiece++;
      motion[a] = piece_motion(a, x, H);
      if (motion[a] >= list_tau) {
        fresh_flag[a] = 1;
        nfresh++;
      }
    }
    // a refresh costs about the fraction it re-searches of a full build, plus the binning
    if (2 * nfresh > npiece) {
      build_pairs(nall, x, tag);
      return;
    }
    pieces_checked += npiece;
    if (nfresh == 0) return;
    pieces_refreshed += nfresh;

    double Hinv[3][3];
    fibre_affine_map(href, domain->h, Hinv);
    for (int a = 0; a < nall; a++)
      if (fresh_flag[a]) {
        set_reference(a, x, Hinv);
        motion[a] = 0.0;
      }
    const double *h = domain->h, *hl = &h_events[6 * (nev - 1)];
    if (h[0] != hl[0] || h[1] != hl[1] || h[2] != hl[2] || h[3] != hl[3] || h[4] != hl[4] ||
        h[5] != hl[5])
      h_events.insert(h_events.end(), h, h + 6);

    const double R0 = list_R0, cq = list_cq, Rmax = list_R0 + list_cq * list_tau;
    bin_pieces(nall, x, tag, Rmax);
    const char *fl = fresh_flag.data();
    const double *mot = motion.data();
    fresh_pairs.clear();
    for (int p = 0; p < nall; p++) {
      if (!fl[p]) continue;
      const Piece &pp = P[p];
      const tagint tp = tag[p];
      if (p < nlocal) {
        // owned: every owned partner (the pair sits in the row of the lower index; with both
        // refreshed, only the lower one takes it) and the ghosts that takes_ghost gives it
        visit_cells(pp.c, pp.rad + Rmax + bin_rmax, [&](int m) {
          const int j = sorted[m];
          if (j == p || (j < nlocal && fl[j] && j < p)) return;
          const double *q = &soa[4 * m];
          if (j >= nlocal && stag[m] < tp && q[3] >= 0.0) return;
          const double R = R0 + cq * mot[j];
          if (!spheres_meet(pp, q, R)) return;
          if (miss[j]) {
            check_missing(p, j, x, tag);
            return;
          }
          if (j >= nlocal && !takes_ghost(tp, tag[j], pp.c, P[j].c)) return;
          if (!listed_within(p, j, R)) return;
          if (j < p)
            fresh_pairs.push_back(((uint64_t) j << 32) | (uint32_t) p);
          else
            fresh_pairs.push_back(((uint64_t) p << 32) | (uint32_t) j);
        });
      } else {
        // ghost: the owned pieces that are not refreshed themselves and that takes_ghost
        // gives the pair
        visit_cells(pp.c, pp.rad + Rmax + bin_rmax, [&](int m) {
          const int i = sorted[m];
          if (i >= nlocal || fl[i] || stag[m] > tp) return;
          const double R = R0 + cq * mot[i];
          if (!spheres_meet(pp, &soa[4 * m], R)) return;
          if (!takes_ghost(tag[i], tp, P[i].c, pp.c)) return;
          if (!listed_within(i, p, R)) return;
          fresh_pairs.push_back(((uint64_t) i << 32) | (uint32_t) p);
        });
      }
    }
    merge_fresh(nlocal);
  }

  // The new list: every kept pair (neither piece refreshed) and the fresh ones, each row
  // merged in index order, so that the force sums do not depend on when a pair was listed.
  void merge_fresh(int nlocal)
  {
    std::sort(fresh_pairs.begin(), fresh_pairs.end());
    const char *fl = fresh_flag.data();
    new_start.assign(nlocal + 1, 0);
    new_j.clear();
    new_j.reserve(inner_j.size() + fresh_pairs.size());
    size_t f = 0;
    const size_t nf = fresh_pairs.size();
    for (int i = 0; i < nlocal; i++) {
      new_start[i] = (int) new_j.size();
      int k = fl[i] ? inner_start[i + 1] : inner_start[i];
      const int kend = inner_start[i + 1];
      while (true) {
        while (k < kend && fl[inner_j[k]]) k++;
        const bool more_f = f < nf && (int) (fresh_pairs[f] >> 32) == i;
        if (k >= kend && !more_f) break;
        const int jf = more_f ? (int) (uint32_t) fresh_pairs[f] : -1;
        if (k < kend && (!more_f || inner_j[k] < jf)) {
          new_j.push_back(inner_j[k++]);
        } else {
          new_j.push_back(jf);
          f++;
        }
      }
    }
    new_start[nlocal] = (int) new_j.size();
    inner_start.swap(new_start);
    inner_j.swap(new_j);
  }

  void check_length(int a, tagint *tag)
  {
    const Piece &pc = pieces[a];
    if (!is_segment(pc.kind)) return;
    const double len = bond_length(pc);
    if (len > l_max && jac.tolerate_stretch) {
      jac.stretched = std::max(jac.stretched, len);
      return;
    }
    if (len > l_max)
      error->one(FLERR,
                 "pair fibre/contact: bond {}-{} has length {:.6g} > l_max = {:.6g} (raise "
                 "l_max, or the comm cutoff if this is a wrong periodic image)",
                 tag[pc.lo], tag[pc.hi], len, l_max);
  }

  void affine_matrix(double M[3][3]) { fibre_affine_rate(domain->h_rate, domain->h_inv, M); }

  // unit vector along del (from the partner's closest point to ours); when the centre lines
  // touch (d ~ 0) fall back to the centre-to-centre direction, then to the common normal.
  void unit_normal(const double *del, double d, const Piece &pi, const Piece &pj,
                   const Line &li, const Line &lj, double *n)
  {
    if (d > 1.0e-12 * D) {
      n[0] = del[0] / d;
      n[1] = del[1] / d;
      n[2] = del[2] / d;
      return;
    }
    double c[3] = {pi.c[0] - pj.c[0], pi.c[1] - pj.c[1], pi.c[2] - pj.c[2]};
    double cl = sqrt(dot3(c, c));
    if (cl > 1.0e-12 * D) {
      n[0] = c[0] / cl;
      n[1] = c[1] / cl;
      n[2] = c[2] / cl;
      return;
    }
    const double *u = li.u, *w = lj.u;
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
  fibre_plugin_register(lmp, handle, regfunc, ((LAMMPS *) lmp)->version, "pair", "fibre/contact",
                        "fibrelammps segment-segment excluded volume + Coulomb friction contacts",
                        (fibre_plugin_factory1 *) &creator, nullptr);
}
