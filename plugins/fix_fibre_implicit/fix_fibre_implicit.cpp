// fix fibre/implicit: the overdamped update of the bead chains as one linearised implicit
// Euler step (or, with scheme bdf2, a BDF2 step on the same linear system: bdf2_rhs() and the
// README), so that the stiff bonds, joints and contacts do not limit the time step.
//
//   fix ID group fibre/implicit zeta bend K [tol T] [error ETA EPS] [maxiter N] [contacts N E]
//       [precondition sgs|jacobi] [stretch retry|error] [reneighbor shear|lammps] [scheme euler|bdf2]
//       [rotfric yes|no]
//
// Model. Each bead moves with the flow plus its force over its drag, zeta (x' - x)/dt =
// zeta u(x') + F(x'). Linearising F(x') = F(x) - J (x' - x) and leaving the affine part to
// fix deform (remap x: it moves every bead by dt u(x)), the non-affine displacement delta
// solves
//       (zeta I + dt J) delta = dt F(x) - dt^2 J u(x),
// where the last term keeps the steady states exact (a bond that the flow stretches at
// rate du carries zeta du/2, whatever dt). J is a positive semi-definite stand-in for the
// stiffness -dF/dx, summed from
//   - bonds (bond_style harmonic, E = K (r - r0)^2): 2K [e e^T + max(0, 1 - r0/r) (I - e e^T)];
//   - joints (angles i-j-k): K' G^T G with G the derivative of t_b - t_a, the change of the
//     unit bond directions (energy K'/2 |t_b - t_a|^2 = K' alpha^2/2 + O(alpha^4): exact
//     stiffness for a straight joint, both bending planes);
//   - contacts (pair_style fibre/contact hands over its links): k n n^T on the closest-point
//     separation, k = -dF_N/dd.
// Forces themselves are the styles' own (exact); only the step's linear response is
// approximated, so a converged step has first-order accuracy in dt and no stiffness limit.
// Friction and other forces enter the right-hand side explicitly; so does the rotational
// friction, unless `rotfric yes` (see rotfric_rhs()) takes it into the linear system.
// Atoms outside the fix group do not move (delta = 0: a clamp), but still load the others.
//
// Solver. Conjugate gradients over the owned atoms. The blocks of the preconditioner are the
// chains' parts of the matrix, D: the 3x3 diagonal blocks (with the contacts' self terms) and the
// couplings of the chain's own bonds, joints and contacts, one and two beads apart, factorised
// by a banded Cholesky (lower bandwidth 8 in the chain's 3n unknowns, O(n) per chain). A chain
// runs on through periodic images (a ghost image stands for its owned atom) and is cut only
// where a bond crosses to another rank. `precondition jacobi` (default) solves the chains alone
// (P = D); `precondition sgs` adds a symmetric block Gauss-Seidel sweep over the chains of a
// rank, P = (D + L) D^-1 (D + L^T) with L the contacts between them (about half the iterations
// in the paper cell); contacts to other ranks' atoms stay with the iteration, so that P is
// symmetric positive definite and MPI runs the same code. A free fibre's step is solved in one
// iteration either way. J p is applied interaction by interaction on owned and ghost atoms, with
// a forward communication of p and a reverse one of J p (so MPI runs the same code): per
// iteration with jacobi; with sgs the sweep yields A z itself (the forward sweep's right-hand
// sides are (D + L^T) z), completed by the couplings that neither D nor L hold (a chain's own
// contacts beyond its band, in chain order; contacts across ranks and bonds or joints not within
// one chain, through the ghosts: none in a serial cell of free fibres), and A p follows p's
// recurrence.
// The solve starts from the last step's displacement (matched by atom ID; cold at the first
// step of every run, so that runs continued from checkpoints are exact). Convergence:
// |r| <= tol |b| (default 1e-6) or, with `error ETA EPS`, once the displacement's error is
// bounded by ETA times the step's displacement and by EPS: |delta - delta*| <= |r| / zeta
// (zeta I + dt J >= zeta I), so |r| <= zeta min(ETA |delta|, EPS) (2-norms over all beads);
// at most maxiter iterations (default 500; not converging there is an error, which names the
// cause). The solve and the move run in
// final_integrate (forces complete, ghost positions consistent with them), just before fix
// deform's affine remap at the end of the step, so that every output sees a state of the
// scheme, x_n + delta + dt u(x_n). (Moving in initial_integrate, as fix brownian does, would
// leave outputs one affine step ahead of the correction that balances it: a bond stretched by
// dt du, which at large steps is larger than its tension's stretch.) Velocities are set to
// delta/dt (what the contact friction reads). At the end of the step (after fix deform, which
// must be defined before this fix) the ghost positions are brought up to date, so that
// end-of-step computes (bond lengths across boundaries) see the same state.
//
// Re-neighbouring (reneighbor shear). Under fix deform, LAMMPS' own check rebuilds the lists
// when the box corners have moved by about half the skin, i.e. every few steps of a large
// time step, although the pairs hardly moved relative to each other. With `reneighbor shear`
// (for use with neigh_modify every 1000000000 check no) this fix asks for the rebuild
// instead, when the distance of a pair that ends within reach R could have fallen by a skin at
// the next force call (which sees the positions of this step's end):
// 2d + eps (R + 2d)/(1 - eps) >= skin, d = max_i |x_i - H x_i,build|, H = h h_build^-1 the affine
// map of the box since the build, eps its distortion (fibre_affine_distortion) and R =
// the list cutoff plus two l_max (piece centres lie up to l_max from their owner), or the comm
// cutoff less a skin if larger (the ghost shell holds for those pairs: an owned bead and a bead
// beyond the shell at the build, which a tilted rank boundary brings closer). A uniform
// shear therefore costs no rebuilds; fix deform's flips still force theirs.
//
// Output: a global vector [1] CG iterations of the last step, [2] mean iterations per step,
// [3] largest iterations, [4] relative residual of the last step, [5] re-neighbourings
// this fix asked for, [6] steps solved, [7] iterations summed over them, [8] contact (Newton)
// iterations summed, [9] steps that took any (since the fix was defined), ..., [13] steps taken
// by BDF2, [14]-[18] wall seconds of this fix since it was defined, the mean over the ranks:
// [14] assembly (links, diagonal blocks, the chains' factors), [15] the right-hand side, [16]
// the first CG solve, [17] the contact (Newton) iterations, each with its CG solves, [18] of
// [14]-[17], the communication of vectors (forward and reverse; on one rank: periodic images).
//
// Contact iterations (contacts N E): Newton on the exponential contact law within the step,
// see newton_contacts() and the README.

#include "angle.h"
#include "atom.h"
#include "bond.h"
#include "comm.h"
#include "domain.h"
#include "error.h"
#include "fix.h"
#include "force.h"
#include "memory.h"
#include "modify.h"
#include "neighbor.h"
#include "pair.h"
#include "update.h"
#include "utils.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <mpi.h>
#include <utility>
#include <vector>

#include "../common/fibre_affine.h"
#include "../common/fibre_bend_force.h"
#include "../common/fibre_geometry.h"
#include "../common/fibre_jacobian.h"
#include "../common/fibre_plugin.h"

using namespace LAMMPS_NS;

namespace {

inline double dot3(const double *a, const double *b)
{
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

// a bond's linear response: y = s [ (e.d) e + c (d - (e.d) e) ] on d = p_i - p_j, and with
// rotfric yes its rotational friction's, rw rkm (d - (em.d) em) (rw its weight): rk = c_b / |r|^2
// of the state, and em, rkm the same of the bond where the step linearises it (BDF2: extrapolated)
struct BondLink {
  int i, j;
  double e[3];
  double s, c;
  double rk, rkm, em[3];
};

// a joint's: G p = Pb (p_k - p_j) - Pa (p_j - p_i), Pa = (I - ta ta^T)/|a| (stored as ta, 1/|a|)
struct JointLink {
  int i, j, k;
  double ta[3], tb[3];
  double ia, ib;
};

// y = P v for P = (I - t t^T) s
inline void proj(const double *t, double s, const double *v, double *y)
{
  double tv = dot3(t, v);
  for (int k = 0; k < 3; k++) y[k] = s * (v[k] - tv * t[k]);
}

enum { COMM_VEC = 0, COMM_DIAG = 1 };

class FixFibreImplicit : public Fix {
 public:
  FixFibreImplicit(LAMMPS *lmp, int narg, char **arg) : Fix(lmp, narg, arg)
  {
    if (narg < 6 || strcmp(arg[4], "bend") != 0)
      error->all(FLERR, "Illegal fix fibre/implicit command: fix ID all fibre/implicit zeta bend K "
                        "[tol T] [error ETA EPS] [maxiter N] [contacts N E] [precondition sgs|jacobi] "
                        "[stretch retry|error] [reneighbor shear|lammps] [scheme euler|bdf2] [rotfric yes|no]");
    zeta = utils::numeric(FLERR, arg[3], false, lmp);
    kbend = utils::numeric(FLERR, arg[5], false, lmp);
    if (zeta <= 0.0) error->all(FLERR, "fix fibre/implicit: zeta must be > 0");
    if (kbend < 0.0) error->all(FLERR, "fix fibre/implicit: bend K must be >= 0");
    for (int iarg = 6; iarg < narg; iarg += 2) {
      if (iarg + 1 >= narg) error->all(FLERR, "fix fibre/implicit: keyword {} needs a value", arg[iarg]);
      // a keyword of two values: 0 for a, 1 for b
      auto pick = [&](const char *a, const char *b) {
        if (strcmp(arg[iarg + 1], a) == 0) return 0;
        if (strcmp(arg[iarg + 1], b) != 0) error->all(FLERR, "fix fibre/implicit: {} must be {} or {}", arg[iarg], a, b);
        return 1;
      };
      if (strcmp(arg[iarg], "tol") == 0) {
        tol = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
        if (tol <= 0.0 || tol >= 1.0) error->all(FLERR, "fix fibre/implicit: tol must be in (0, 1)");
      } else if (strcmp(arg[iarg], "error") == 0) {
        // error ETA EPS: the solve also stops once its displacement error is bounded by ETA
        // times the step's displacement and by EPS (mm): |delta - delta*| <= |r| / zeta, as
        // zeta I + dt J >= zeta I (J positive semi-definite)
        if (iarg + 2 >= narg) error->all(FLERR, "fix fibre/implicit: error needs ETA and EPS");
        err_rel = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
        err_abs = utils::numeric(FLERR, arg[iarg + 2], false, lmp);
        if (err_rel <= 0.0 || err_rel >= 1.0) error->all(FLERR, "fix fibre/implicit: error ETA must be in (0, 1)");
        if (err_abs <= 0.0) error->all(FLERR, "fix fibre/implicit: error EPS must be > 0");
        iarg++;
      } else if (strcmp(arg[iarg], "maxiter") == 0) {
        maxiter = utils::inumeric(FLERR, arg[iarg + 1], false, lmp);
        if (maxiter < 1) error->all(FLERR, "fix fibre/implicit: maxiter must be >= 1");
      } else if (strcmp(arg[iarg], "contacts") == 0) {
        // contacts N E: at most N Newton iterations on the contact forces, until each
        // contact's force at the end of the step is within E of its linearisation (relative
        // to F, at least A); N = 0: the plain linearised step
        if (iarg + 2 >= narg) error->all(FLERR, "fix fibre/implicit: contacts needs N and E");
        newton_max = utils::inumeric(FLERR, arg[iarg + 1], false, lmp);
        newton_tol = utils::numeric(FLERR, arg[iarg + 2], false, lmp);
        if (newton_max < 0) error->all(FLERR, "fix fibre/implicit: contacts N must be >= 0");
        if (newton_tol <= 0.0) error->all(FLERR, "fix fibre/implicit: contacts E must be > 0");
        iarg++;
      } else if (strcmp(arg[iarg], "precondition") == 0) {
        sweep = pick("sgs", "jacobi") == 0;
      } else if (strcmp(arg[iarg], "stretch") == 0) {
        // stretch retry: a bond past l_max (met by the contact style, or seen by this fix at a
        // step's end, after which it stands still) is recorded (vector [11]) for the driver,
        // which runs the step again in sub-steps; error: the style stops
        stretch_retry = pick("retry", "error") == 0;
      } else if (strcmp(arg[iarg], "reneighbor") == 0) {
        shear_check = pick("shear", "lammps") == 0;
      } else if (strcmp(arg[iarg], "scheme") == 0) {
        // scheme bdf2: the two-step backward differentiation formula, second order (README)
        bdf2 = pick("euler", "bdf2") == 1;
      } else if (strcmp(arg[iarg], "rotfric") == 0) {
        // rotfric yes: the rotational bead friction (paper eq. 8; fix fibre/rotfric's physics)
        // as a drag on each bond's rotation in the step's linear system (rotfric_rhs())
        rotfric = pick("yes", "no") == 0;
      } else
        error->all(FLERR, "Illegal fix fibre/implicit keyword {}: tol, error, maxiter, contacts, precondition, "
                   "stretch, reneighbor, scheme or rotfric", arg[iarg]);
    }
    time_integrate = 1;
    vector_flag = 1;
    size_vector = 18;
    if (shear_check) {
      force_reneighbor = 1;
      next_reneighbor = -1;
    }
    global_freq = 1;
    extvector = 0;
    comm_forward = 3;
    comm_reverse = 9;
    dynamic_group_allow = 0;
    // the last step's displacement per atom travels with its atom (BDF2's history), and is
    // written to restart files with the step it belongs to: a run continued from a checkpoint
    // takes the same BDF2 step as the uninterrupted one
    maxexchange = HW;
    restart_global = 1;
    restart_peratom = 1;
    grow_arrays(atom->nmax);
    atom->add_callback(Atom::GROW);
    atom->add_callback(Atom::RESTART);
  }

  ~FixFibreImplicit() override
  {
    if (atom) {
      atom->delete_callback(id, Atom::GROW);
      atom->delete_callback(id, Atom::RESTART);
    }
  }

  void write_restart(FILE *fp) override
  {
    if (comm->me != 0) return;
    const double list[4] = {(double) hist_step, hist_dt, (double) hist_nbonds, (double) hist_nangles};
    const int size = (int) sizeof(list);
    fwrite(&size, sizeof(int), 1, fp);
    fwrite(list, sizeof(double), 4, fp);
  }

  void restart(char *buf) override
  {
    const double *list = (const double *) buf;
    hist_step = (bigint) list[0];
    hist_dt = list[1];
    hist_nbonds = (bigint) list[2];
    hist_nangles = (bigint) list[3];
  }

  int pack_restart(int i, double *buf) override
  {
    buf[0] = HW + 1;
    for (int k = 0; k < HW; k++) buf[1 + k] = hist[HW * (size_t) i + k];
    return HW + 1;
  }

  void unpack_restart(int nlocal, int nth) override
  {
    double **extra = atom->extra;
    int m = 0;
    for (int i = 0; i < nth; i++) m += (int) extra[nlocal][m];
    m++;
    for (int k = 0; k < HW; k++) hist[HW * (size_t) nlocal + k] = extra[nlocal][m++];
  }

  int maxsize_restart() override { return HW + 1; }

  int size_restart(int) override { return HW + 1; }

  void grow_arrays(int nmax) override
  {
    hist.resize(HW * (size_t) nmax, 0.0);
  }

  void copy_arrays(int i, int j, int) override
  {
    for (int k = 0; k < HW; k++) hist[HW * (size_t) j + k] = hist[HW * (size_t) i + k];
  }

  int pack_exchange(int i, double *buf) override
  {
    for (int k = 0; k < HW; k++) buf[k] = hist[HW * (size_t) i + k];
    return HW;
  }

  int unpack_exchange(int nlocal, double *buf) override
  {
    for (int k = 0; k < HW; k++) hist[HW * (size_t) nlocal + k] = buf[k];
    return HW;
  }

  int setmask() override
  {
    int mask = FixConst::FINAL_INTEGRATE | FixConst::END_OF_STEP;
    if (shear_check) mask |= FixConst::POST_NEIGHBOR;
    return mask;
  }

  void init() override
  {
    if (!force->newton_bond) error->all(FLERR, "fix fibre/implicit requires newton_bond on");
    if (force->pair && !force->newton_pair) error->all(FLERR, "fix fibre/implicit requires newton_pair on");
    bond_k = bond_r0 = nullptr;
    if (force->bond) {
      if (!utils::strmatch(force->bond_style, "^harmonic"))
        error->all(FLERR, "fix fibre/implicit: bond_style must be harmonic (have {})", force->bond_style);
      int dim = 0;
      bond_k = (double *) force->bond->extract("k", dim);
      bond_r0 = (double *) force->bond->extract("r0", dim);
      if (!bond_k || !bond_r0) error->all(FLERR, "fix fibre/implicit: cannot read the harmonic bond coefficients");
    }
    pred_joints = force->angle && kbend > 0.0 && utils::strmatch(force->angle_style, "^fibre/bend");
    if (rotfric) {
      int flag = -1, cols = -1;
      irotc = atom->find_custom("rotc", flag, cols);
      if (irotc < 0 || flag != 1 || cols != 0)
        error->all(FLERR, "fix fibre/implicit rotfric yes needs the per-atom double 'rotc' (fix property/atom "
                          "d_rotc ghost yes)");
      for (int i = 0; i < modify->nfix; i++)
        if (utils::strmatch(modify->fix[i]->style, "^fibre/rotfric"))
          error->all(FLERR, "fix fibre/implicit rotfric yes holds the rotational friction: fix {} would count it "
                            "twice", modify->fix[i]->id);
    }
    jac = nullptr;
    if (force->pair) {
      Pair *p = force->pair_match("fibre/contact", 1, 0);
      if (p) {
        int dim = 0;
        jac = (FibreContactJacobian *) p->extract("jacobian", dim);
        if (!jac) error->all(FLERR, "fix fibre/implicit: this pair fibre/contact hands over no links");
        jac->enabled = 1;
        jac->tolerate_stretch = stretch_retry ? 1 : 0;
      } else if (comm->me == 0)
        error->warning(FLERR, "fix fibre/implicit: pair style {} is integrated explicitly (no links)",
                       force->pair_style);
    }
    // another integrator may move atoms outside this fix's group (they are clamps here, e.g.
    // the loop test's pulled ends under fix move), but not the same atoms
    for (int i = 0; i < modify->nfix; i++) {
      Fix *other = modify->fix[i];
      if (other == this || !other->time_integrate) continue;
      int shared = 0;
      for (int k = 0; k < atom->nlocal && !shared; k++)
        shared = (atom->mask[k] & groupbit) && (atom->mask[k] & other->groupbit);
      int any = 0;
      MPI_Allreduce(&shared, &any, 1, MPI_INT, MPI_MAX, world);
      if (any) error->all(FLERR, "fix fibre/implicit: another fix also moves the atoms (fix {})", other->id);
    }
    if (shear_check && (neighbor->dist_check || neighbor->every < 1000))
      error->all(FLERR, "fix fibre/implicit reneighbor shear decides the rebuilds: use neigh_modify "
                        "delay 0 every 1000000000 check no");
  }

  // a run's set-up rebuilt the lists: the reference moves here, and a rebuild asked for before
  // it is moot (so that a run continued from a checkpoint re-neighbours when the uninterrupted
  // one does)
  void setup_post_neighbor() override
  {
    post_neighbor();
    next_reneighbor = -1;
  }

  void post_neighbor() override
  {
    // the reference of the shear-aware rebuild check: positions and box at this build
    const int nlocal = atom->nlocal;
    double **x = atom->x;
    xhold.resize(3 * (size_t) nlocal);
    for (int i = 0; i < nlocal; i++)
      for (int k = 0; k < 3; k++) xhold[3 * i + k] = x[i][k];
    for (int k = 0; k < 6; k++) hhold[k] = domain->h[k];
    for (int k = 0; k < 3; k++) lohold[k] = domain->boxlo[k];
  }

  void end_of_step() override
  {
    // ghosts to the positions of this step's end (the move above and fix deform's remap,
    // defined before this fix, moved the owned atoms only): what end-of-step computes read,
    // e.g. bond lengths across rank or periodic boundaries, is then a state of the scheme
    comm->forward_comm();
    if (stretch_retry && jac && bond_limit > 0.0 && !halted) guard_bonds();
    if (stretch_retry && jac && !halted) guard_contacts();
    if (!shear_check) return;
    const int nlocal = atom->nlocal;
    double **x = atom->x;
    double H[3][3];
    fibre_affine_map(domain->h, hhold, H);
    // the affine map changes a distance r by at most eps r (singular values within 1 -+ eps)
    const double eps = fibre_affine_distortion(H);
    const double *lo = domain->boxlo;
    double dmax = 0.0;
    if ((int) xhold.size() != 3 * nlocal) dmax = 1.0e300;
    else
      for (int i = 0; i < nlocal; i++) {
        const double p0 = xhold[3 * i] - lohold[0], p1 = xhold[3 * i + 1] - lohold[1], p2 = xhold[3 * i + 2] - lohold[2];
        double d[3] = {x[i][0] - lo[0] - (H[0][0] * p0 + H[0][1] * p1 + H[0][2] * p2),
                       x[i][1] - lo[1] - (H[1][1] * p1 + H[1][2] * p2), x[i][2] - lo[2] - H[2][2] * p2};
        const double dd = sqrt(dot3(d, d));
        if (dd > dmax) dmax = dd;
      }
    double all = 0.0;
    MPI_Allreduce(&dmax, &all, 1, MPI_DOUBLE, MPI_MAX, world);
    // a pair at distance r at the build is at least (1 - eps) r - 2 max|d| apart now; one that
    // ends within a cutoff c <= reach started within (c + 2 max|d|)/(1 - eps), so its distance fell
    // by at most eps (reach + 2 max|d|)/(1 - eps) + 2 max|d|: below the skin, no pair beyond the
    // lists' cutoffs (or the ghost shell) at the build has come within them
    if (eps >= 1.0 || 2.0 * all + eps * (reach + 2.0 * all) / (1.0 - eps) >= neighbor->skin) {
      next_reneighbor = update->ntimestep + 1;
      n_asked++;
    }
  }

  // Each run starts its solves cold: a run continued from a checkpoint (which cannot hold the
  // warm start) then follows the uninterrupted one bit for bit, as both start a run there.
  void setup(int) override
  {
    prev_tag.clear();
    prev_sol.clear();
    // the reach of the rebuild check; here, not in init(): LAMMPS initialises the neighbour
    // settings (cutneighmax) after the fixes
    reach = neighbor->cutneighmax;
    Pair *p = force->pair ? force->pair_match("fibre/contact", 1, 0) : nullptr;
    if (p) {
      int dim = 0;
      const double *cb = (const double *) p->extract("cut_bead", dim);
      const double *dc = (const double *) p->extract("d_cut", dim);
      if (cb && dc) reach += *cb - *dc;    // 2 l_max
      const double *lm = (const double *) p->extract("l_max", dim);
      bond_limit = lm ? *lm : 0.0;
    }
    // and the ghost shell's: LAMMPS promises every atom within its comm cutoff less a skin of
    // an owned one (the contact style's bonded partners of ghosts, beyond its list), and a
    // rank boundary that the shear tilts brings the atoms beyond the shell closer like any pair
    if (comm->mode == Comm::SINGLE)
      reach = std::max(reach, std::max(comm->cutghostuser, neighbor->cutneighmax) - neighbor->skin);
    halted = false;    // a new run: the driver has put the chunk back
  }

  void final_integrate() override
  {
    if (halted) {
      // a bond went past l_max earlier in this run (stretch retry): the driver runs the chunk
      // again, so the rest of it stands still rather than stretch the bond beyond the ghost
      // shell (where LAMMPS' own bond check stops the run on one rank)
      double **v = atom->v;
      for (int i = 0; i < atom->nlocal; i++) v[i][0] = v[i][1] = v[i][2] = 0.0;
      return;
    }
    solve();
    double **x = atom->x, **v = atom->v;
    const int nlocal = atom->nlocal;
    const double inv_dt = 1.0 / update->dt;
    double d2 = 0.0;
    for (int i = 0; i < nlocal; i++) {
      for (int k = 0; k < 3; k++) {
        x[i][k] += sol[3 * i + k];
        v[i][k] = sol[3 * i + k] * inv_dt;
      }
      d2 = std::max(d2, dot3(&sol[3 * i], &sol[3 * i]));
    }
    disp_max = std::max(disp_max, sqrt(d2));
  }

  // stretch retry: the longest bond at this step's end, over the ranks; past l_max it is
  // recorded for the driver (as the contact style records the ones it meets) and the fix halts
  void guard_bonds()
  {
    double **x = atom->x;
    double longest = 0.0;
    if (force->bond) {
      int **bl = neighbor->bondlist;
      for (int n = 0; n < neighbor->nbondlist; n++) {
        if (bl[n][2] <= 0) continue;
        const double *a = x[bl[n][0]], *b = x[bl[n][1]];
        const double d[3] = {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
        longest = std::max(longest, dot3(d, d));
      }
    }
    double all = 0.0;
    MPI_Allreduce(&longest, &all, 1, MPI_DOUBLE, MPI_MAX, world);
    all = sqrt(all);
    if (all > bond_limit) {
      halted = true;
      jac->stretched = std::max(jac->stretched, all);
    }
  }

  // stretch retry: a step that carried a contact pair deeper than half a diameter into its
  // partner (d < D/2 at the step's end, and closer than at its start) is recorded for the
  // driver and the fix halts, as for a bond past l_max. The step's linearisation holds each
  // pair's closest points and normal; where they jump (a short fragment turning on a pair, a
  // seesaw of nearly parallel pieces) the pair can pass through within one step, with the
  // exponential law's force at d ~ 0 (A e^(2B)) to follow. The pieces are those the step
  // linearised (the links), at the positions of the step's end (ghosts forwarded above).
  void guard_contacts()
  {
    double **x = atom->x;
    const double D = jac->D, small = 1.0e-24 * bond_limit * bond_limit;
    double worst = 0.0;
    for (const FibreContactLink &lk : jac->links) {
      double p[2][3], u[2][3];
      for (int side = 0; side < 2; side++) {
        const int lo = lk.a[2 * side], hi = lk.a[2 * side + 1];
        const double w0 = lk.wr[2 * side], span = lk.wr[2 * side + 1];
        for (int k = 0; k < 3; k++) {
          const double e = hi >= 0 ? x[hi][k] - x[lo][k] : 0.0;
          p[side][k] = x[lo][k] + w0 * e;
          u[side][k] = span * e;
        }
      }
      const double d = fibre_piece_distance(p[0], u[0], p[1], u[1], small);
      if (d < 0.5 * D && d * d < dot3(lk.del, lk.del)) worst = std::max(worst, 1.0 - d / D);
    }
    double all = 0.0;
    MPI_Allreduce(&worst, &all, 1, MPI_DOUBLE, MPI_MAX, world);
    if (all > 0.0) {
      halted = true;
      jac->overlap = std::max(jac->overlap, all);
    }
  }

  double compute_vector(int n) override
  {
    if (n == 0) return last_iter;
    if (n == 1) return nsolve ? (double) iter_sum / (double) nsolve : 0.0;
    if (n == 2) return max_iter_seen;
    if (n == 3) return last_res;
    if (n == 4) return (double) n_asked;
    if (n == 5) return (double) nsolve;
    if (n == 6) return (double) iter_sum;
    if (n == 7) return (double) newton_sum;
    if (n == 8) return (double) newton_steps;
    if (n == 12) return (double) bdf2_steps;
    double all = 0.0;
    if (n >= 13 && n <= 17) {
      // [14]-[18]: wall seconds by part, the mean over the ranks (collective)
      const double mine = n == 13 ? t_prep : n == 14 ? t_rhs : n == 15 ? t_cg : n == 16 ? t_newton : t_comm;
      MPI_Allreduce(&mine, &all, 1, MPI_DOUBLE, MPI_SUM, world);
      return all / comm->nprocs;
    }
    if (n == 10) {
      // [10]: the longest bond past l_max that the contact style met or guard_bonds() saw
      // since the last read of [10] (0: none; collective, the read resets it)
      double mine = jac ? jac->stretched : 0.0;
      if (jac) jac->stretched = 0.0;
      MPI_Allreduce(&mine, &all, 1, MPI_DOUBLE, MPI_MAX, world);
      return all;
    }
    if (n == 11) {
      // [11]: the deepest overlap 1 - d/D past D/2 that guard_contacts() saw since the last
      // read of [11] (0: none; collective, the read resets it)
      double mine = jac ? jac->overlap : 0.0;
      if (jac) jac->overlap = 0.0;
      MPI_Allreduce(&mine, &all, 1, MPI_DOUBLE, MPI_MAX, world);
      return all;
    }
    // [9]: the largest displacement of a bead relative to the flow in one step since the last
    // read of [9] (collective; the read starts the next interval): how far one step went
    MPI_Allreduce(&disp_max, &all, 1, MPI_DOUBLE, MPI_MAX, world);
    disp_max = 0.0;
    return all;
  }

  int pack_forward_comm(int n, int *list, double *buf, int, int *) override
  {
    int m = 0;
    for (int k = 0; k < n; k++) {
      const double *p = &cvec[3 * list[k]];
      buf[m++] = p[0];
      buf[m++] = p[1];
      buf[m++] = p[2];
    }
    return m;
  }

  void unpack_forward_comm(int n, int first, double *buf) override
  {
    int m = 0;
    for (int i = first; i < first + n; i++) {
      double *p = &cvec[3 * i];
      p[0] = buf[m++];
      p[1] = buf[m++];
      p[2] = buf[m++];
    }
  }

  int pack_reverse_comm(int n, int first, double *buf) override
  {
    const int w = comm_mode == COMM_DIAG ? 9 : 3;
    const double *src = comm_mode == COMM_DIAG ? diag.data() : cvec;
    int m = 0;
    for (int i = first; i < first + n; i++)
      for (int k = 0; k < w; k++) buf[m++] = src[w * i + k];
    return m;
  }

  void unpack_reverse_comm(int n, int *list, double *buf) override
  {
    const int w = comm_mode == COMM_DIAG ? 9 : 3;
    double *dst = comm_mode == COMM_DIAG ? diag.data() : cvec;
    int m = 0;
    for (int k = 0; k < n; k++)
      for (int c = 0; c < w; c++) dst[w * list[k] + c] += buf[m++];
  }

  double memory_usage() override
  {
    return (double) (sol.capacity() + r.capacity() + z.capacity() + p.capacity() + q.capacity() +
                     diag.capacity() + band.capacity() + ywork.capacity() + wwork.capacity() + az.capacity() +
                     wf.capacity() + lz.capacity() + tv.capacity() + rv.capacity()) * sizeof(double) +
        (double) (couplings.capacity() + sorted.capacity()) * sizeof(Coupling) +
        (double) bonds.capacity() * sizeof(BondLink) + (double) joints.capacity() * sizeof(JointLink);
  }

 private:
  double zeta = 1.0, kbend = 0.0, tol = 1.0e-6;
  double err_rel = 0.0, err_abs = 0.0;    // error ETA EPS (ETA = 0: off)
  int maxiter = 500;
  int newton_max = 8;          // contact Newton iterations per step (0: off)
  double newton_tol = 0.2;     // their stop: force error / max(F, A) per contact
  bigint newton_sum = 0, newton_steps = 0;
  std::vector<double> s_lin, d_flow;    // per contact link: linearisation point, d + dt n.(M del)
  double *bond_k = nullptr, *bond_r0 = nullptr;
  FibreContactJacobian *jac = nullptr;
  std::vector<double> sol, r, z, p, q, diag, band, ywork, wwork;
  static constexpr int BAND = 8, BW1 = BAND + 1;    // lower bandwidth of a chain's 3n rows
  std::vector<int> chain_atoms, chain_start;    // owned atoms by chain (CSR)
  std::vector<int> chain_pos, chain_of;         // position of each owned atom in chain_atoms (-1: none); chain of each position
  std::vector<int> loose;                       // owned atoms in no chain (outside the group)
  // the symmetric block Gauss-Seidel sweep over the chains (precondition sgs): the couplings
  // A_QP = h_up h_lo^T between chains P < Q of this rank by contacts, h = sqrt(dt k) c_m n on up to
  // two slots of each side (a contact with more slots on a side, where a chain is cut, takes
  // several records); sorted by P (CSR cpl_start), as both sweeps read them
  struct Coupling {
    int lo[2], up[2];      // 3 x chain-order position of the slots of P and of Q (3 natoms: the zero spare)
    double hl[6], hu[6];
  };
  // the couplings of J outside the chains' bands and the sweep's records (sgs: A z from the
  // sweep is completed by them): bonds and joints not within one chain of this rank (their
  // off-diagonal blocks), contact pairs of slots likewise (y_a += kk n (n . v_b) both ways)
  struct ContactPair {
    int a, b;
    double kk, n[3];
  };
  std::vector<int> rest_bonds, rest_joints;
  std::vector<ContactPair> rest_contacts;
  std::vector<ContactPair> chain_contacts;    // within one chain beyond its band: chain-order offsets 3 pos, kk with dt
  bool any_rest = false;    // on any rank
  std::vector<double> az, tv, rv, wf, lz;
  bool sweep = false;
  std::vector<Coupling> couplings, sorted;    // (sorted: the sort's buffer, kept between steps)
  std::vector<int> cpl_start, cpl_chain;
  std::vector<tagint> prev_tag;    // the last step's displacement by atom ID (warm start)
  std::vector<double> prev_sol;
  double prev_dt = 0.0;
  // scheme bdf2: hist holds, per atom, the last step's displacement and 1 where it has one (it
  // migrates with the atom); hist_step is that step (-1: none, e.g. after a run's set-up)
  bool bdf2 = false;
  static constexpr int HW = 7;    // per atom: delta_prev (3), its step's bonded force (3), 1 if set
  std::vector<double> hist;
  std::vector<double> fbond;    // this step's bonded forces (BDF2)
  bool pred_joints = false;     // BDF2 extrapolates the joints' forces (angle style fibre/bend)
  bigint hist_nbonds = -1, hist_nangles = -1;    // the topology it belongs to (a break: Euler)
  bigint hist_step = -1;
  double hist_dt = 0.0;
  double zdiag = 1.0;    // the drag's coefficient in this step's matrix: zeta (Euler), a0 zeta (BDF2)
  bigint bdf2_steps = 0;
  double *cvec = nullptr;    // the vector being communicated
  int comm_mode = COMM_VEC;
  std::vector<BondLink> bonds;
  std::vector<JointLink> joints;
  std::vector<int> ca;               // contact links, packed: 4 atoms each (3 x index)
  std::vector<double> cg;            // 12 weights sqrt(k) c_m n each
  double last_iter = 0.0, max_iter_seen = 0.0, last_res = 0.0;
  bigint iter_sum = 0, nsolve = 0;
  // shear-aware re-neighbouring
  bool shear_check = false;
  double reach = 0.0;
  std::vector<double> xhold;
  double hhold[6] = {1.0, 1.0, 1.0, 0.0, 0.0, 0.0}, lohold[3] = {0.0, 0.0, 0.0};
  bigint n_asked = 0;
  double disp_max = 0.0;  // largest |displacement relative to the flow| of an owned bead in one step, mm
  bool stretch_retry = false;    // stretch retry: bonds past l_max recorded, not an error
  // rotfric yes: the rotational friction in the matrix, weight rot_w on each bond's rk (A holds
  // dt J: rot_w = (zdiag / zeta) / dt, so that A gains a0 rk P on the bond's relative motion)
  bool rotfric = false;
  int irotc = -1;
  double rot_w = 0.0;
  double t_prep = 0.0, t_rhs = 0.0, t_cg = 0.0, t_newton = 0.0, t_comm = 0.0;    // wall s, this rank
  bool rot_extrap = false;    // BDF2: the friction's geometry extrapolated by w_extrap, from hx (delta_n)
  double w_extrap = 0.0, Mx[3][3];
  std::vector<double> hx;
  bool halted = false;           // a bond went past l_max in this run: no more motion until the next
  double bond_limit = 0.0;       // the contact style's l_max (0: no guard)


  // --- the linear response J p, accumulated on owned and ghost atoms -----------------------

  void links()
  {
    double **x = atom->x;
    bonds.clear();
    joints.clear();
    if (force->bond) {
      int **bl = neighbor->bondlist;
      for (int n = 0; n < neighbor->nbondlist; n++) {
        const int type = bl[n][2];
        if (type <= 0) continue;
        BondLink b;
        b.i = bl[n][0];
        b.j = bl[n][1];
        double d[3] = {x[b.i][0] - x[b.j][0], x[b.i][1] - x[b.j][1], x[b.i][2] - x[b.j][2]};
        double len = sqrt(dot3(d, d));
        for (int k = 0; k < 3; k++) b.e[k] = d[k] / len;
        b.s = 2.0 * bond_k[type];
        b.c = len > bond_r0[type] ? 1.0 - bond_r0[type] / len : 0.0;
        // the lower-tag atom carries the bond's coefficient (as for fix fibre/rotfric)
        b.rk = b.rkm = 0.0;
        for (int k = 0; k < 3; k++) b.em[k] = b.e[k];
        if (rotfric) {
          const double cb = atom->dvector[irotc][atom->tag[b.i] < atom->tag[b.j] ? b.i : b.j];
          b.rk = b.rkm = cb / (len * len);
          if (rot_extrap) {
            // BDF2 takes the friction's geometry at the extrapolated state, d + w (d_n - d_n-1),
            // d_n - d_n-1 = dt M d + (delta_n,i - delta_n,j) + O(dt^2) (at x_n: first order)
            double md[3], dm[3];
            fibre_affine_apply(Mx, d, md);
            for (int k = 0; k < 3; k++)
              dm[k] = d[k] + w_extrap * (update->dt * md[k] + hx[3 * b.i + k] - hx[3 * b.j + k]);
            const double lm = sqrt(dot3(dm, dm));
            for (int k = 0; k < 3; k++) b.em[k] = dm[k] / lm;
            b.rkm = cb / (lm * lm);
          }
        }
        bonds.push_back(b);
      }
    }
    if (force->angle && kbend > 0.0) {
      int **al = neighbor->anglelist;
      for (int n = 0; n < neighbor->nanglelist; n++) {
        if (al[n][3] <= 0) continue;
        JointLink jl;
        jl.i = al[n][0];
        jl.j = al[n][1];
        jl.k = al[n][2];
        double a[3], b[3];
        for (int k = 0; k < 3; k++) {
          a[k] = x[jl.j][k] - x[jl.i][k];
          b[k] = x[jl.k][k] - x[jl.j][k];
        }
        double la = sqrt(dot3(a, a)), lb = sqrt(dot3(b, b));
        for (int k = 0; k < 3; k++) {
          jl.ta[k] = a[k] / la;
          jl.tb[k] = b[k] / lb;
        }
        jl.ia = 1.0 / la;
        jl.ib = 1.0 / lb;
        joints.push_back(jl);
      }
    }
  }

  // the responses of one link to the relative displacements it sees (y += J v, scattered)
  // a bond's block applied to d, out = M d (bond_matrix()'s M; rw: the rotational friction's
  // weight, 0 for the stiffness alone)
  static void bond_block(const BondLink &b, const double *d, double rw, double *out)
  {
    const double ed = dot3(b.e, d), tr = b.s * b.c;
    for (int k = 0; k < 3; k++) out[k] = b.s * ed * b.e[k] + tr * (d[k] - ed * b.e[k]);
    const double rr = rw * b.rkm;
    if (rr == 0.0) return;
    const double emd = dot3(b.em, d);
    for (int k = 0; k < 3; k++) out[k] += rr * (d[k] - emd * b.em[k]);
  }

  static void bond_response(const BondLink &b, const double *d, double *y, double rw)
  {
    double f[3];
    bond_block(b, d, rw, f);
    for (int k = 0; k < 3; k++) {
      y[3 * b.i + k] += f[k];
      y[3 * b.j + k] -= f[k];
    }
  }

  // da, db: relative displacements along the joint's bonds a = x_j - x_i, b = x_k - x_j
  void joint_response(const JointLink &jl, const double *da, const double *db, double *y) const
  {
    double ga[3], gb[3], g[3];
    proj(jl.ta, jl.ia, da, ga);
    proj(jl.tb, jl.ib, db, gb);
    for (int k = 0; k < 3; k++) g[k] = kbend * (gb[k] - ga[k]);
    proj(jl.ta, jl.ia, g, ga);
    proj(jl.tb, jl.ib, g, gb);
    for (int k = 0; k < 3; k++) {
      y[3 * jl.k + k] += gb[k];
      y[3 * jl.j + k] -= gb[k] + ga[k];
      y[3 * jl.i + k] += ga[k];
    }
  }

  // cd: displacement of one closest point relative to the other
  static void contact_response(const FibreContactLink &lk, const double *cd, double *y)
  {
    const double s = lk.k * dot3(lk.n, cd);
    for (int m = 0; m < 4; m++)
      if (lk.a[m] >= 0)
        for (int k = 0; k < 3; k++) y[3 * lk.a[m] + k] += lk.c[m] * s * lk.n[k];
  }

  // y += J v (y, v over owned + ghost atoms, 3 per atom)
  void apply_J(const double *v, double *y) const
  {
    apply_bonded(v, y, true, rot_w);
    apply_contacts(v, y);
  }

  // the bonds' and (with_joints) the joints' share of y += J v, the bonds' rotational friction
  // with weight rw
  void apply_bonded(const double *v, double *y, bool with_joints, double rw) const
  {
    for (const BondLink &b : bonds) {
      const double *vi = &v[3 * b.i], *vj = &v[3 * b.j];
      double d[3] = {vi[0] - vj[0], vi[1] - vj[1], vi[2] - vj[2]};
      bond_response(b, d, y, rw);
    }
    if (!with_joints) return;
    for (const JointLink &jl : joints) {
      const double *vi = &v[3 * jl.i], *vj = &v[3 * jl.j], *vk = &v[3 * jl.k];
      double da[3] = {vj[0] - vi[0], vj[1] - vi[1], vj[2] - vi[2]};
      double db[3] = {vk[0] - vj[0], vk[1] - vj[1], vk[2] - vj[2]};
      joint_response(jl, da, db, y);
    }
  }

  void apply_contacts(const double *v, double *y) const
  {
    // contacts, from the packed copy (see pack_contacts): y_a += (sum_b g_b . v_b) g_a
    const size_t nc = ca.size() / 4;
    for (size_t l = 0; l < nc; l++) {
      const int *a = &ca[4 * l];
      const double *g = &cg[12 * l];
      double s = 0.0;
      for (int m = 0; m < 4; m++) {
        const double *va = &v[a[m]];
        s += g[3 * m] * va[0] + g[3 * m + 1] * va[1] + g[3 * m + 2] * va[2];
      }
      for (int m = 0; m < 4; m++) {
        double *ya = &y[a[m]];
        ya[0] += s * g[3 * m];
        ya[1] += s * g[3 * m + 1];
        ya[2] += s * g[3 * m + 2];
      }
    }
  }

  // The contact links in a flat, branch-free form for the iteration: per link four atom
  // offsets 3i (an unused slot points at the spare zero entry `nall` of every vector, with weight
  // 0) and g_m = sqrt(k) c_m n (k >= 0), so that the link's J is sum g_a g_b^T.
  void pack_contacts(int nall)
  {
    ca.clear();
    cg.clear();
    if (!jac) return;
    // links with k = 0 (listed beyond the cutoff, geometry only) take no part
    for (const FibreContactLink &lk : jac->links) {
      if (!(lk.k > 0.0)) continue;
      const double root = sqrt(lk.k);
      for (int m = 0; m < 4; m++) {
        const bool used = lk.a[m] >= 0;
        ca.push_back(3 * (used ? lk.a[m] : nall));
        for (int k = 0; k < 3; k++) cg.push_back(used ? root * lk.c[m] * lk.n[k] : 0.0);
      }
    }
  }

  // a bond's stiffness s [(1 - c) e e^T + c I] and its rotational friction rot_w rkm (I - em em^T):
  // its (i, i) and (j, j) blocks; (i, j) is minus it
  void bond_matrix(const BondLink &b, double *m) const
  {
    const double tr = b.s * b.c, rr = rot_w * b.rkm;
    for (int r = 0; r < 3; r++)
      for (int c = 0; c < 3; c++)
        m[3 * r + c] = (b.s - tr) * b.e[r] * b.e[c] + (r == c ? tr + rr : 0.0) - rr * b.em[r] * b.em[c];
  }

  // a joint's J = K G^T G, G = [Pa, -(Pa + Pb), Pb], from its projectors Pa = ia (I - ta ta^T),
  // Pb = ib (I - tb tb^T) (symmetric)
  static void joint_projectors(const JointLink &jl, double *Pa, double *Pb)
  {
    for (int r = 0; r < 3; r++)
      for (int c = 0; c < 3; c++) {
        Pa[3 * r + c] = jl.ia * ((r == c ? 1.0 : 0.0) - jl.ta[r] * jl.ta[c]);
        Pb[3 * r + c] = jl.ib * ((r == c ? 1.0 : 0.0) - jl.tb[r] * jl.tb[c]);
      }
  }

  // the diagonal 3x3 blocks of J (row-major, 9 per atom), on owned and ghost atoms
  void diag_J(double *dg) const
  {
    auto add_outer = [](double *blk, double s, const double *u, const double *w) {
      for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) blk[3 * r + c] += s * u[r] * w[c];
    };
    for (const BondLink &b : bonds) {
      double m[9];
      bond_matrix(b, m);
      for (int a : {b.i, b.j})
        for (int k = 0; k < 9; k++) dg[9 * a + k] += m[k];
    }
    for (const JointLink &jl : joints) {
      // blocks of atom i: K Pa Pa; k: K Pb Pb; j: K (Pa + Pb)^2
      double Pa[9], Pb[9], S[9], B[9];
      joint_projectors(jl, Pa, Pb);
      for (int k = 0; k < 9; k++) S[k] = Pa[k] + Pb[k];
      const std::pair<int, const double *> terms[3] = {{jl.i, Pa}, {jl.k, Pb}, {jl.j, S}};
      for (const auto &t : terms) {
        mat3mul(t.second, t.second, B);
        for (int k = 0; k < 9; k++) dg[9 * t.first + k] += kbend * B[k];
      }
    }
    if (jac)
      for (const FibreContactLink &lk : jac->links)
        for (int m = 0; m < 4; m++)
          if (lk.a[m] >= 0 && lk.k > 0.0) add_outer(&dg[9 * lk.a[m]], lk.k * lk.c[m] * lk.c[m], lk.n, lk.n);
  }

  // y = J u for the affine flow u = M x: each link sees the flow across itself, M times its
  // own separation vector, so periodic images need no care
  // (with_bonds, with_joints false: the contacts' share, and the joints' with with_joints)
  void flow_term(double *y, bool with_bonds = true, bool with_joints = true) const
  {
    double M[3][3];
    fibre_affine_rate(domain->h_rate, domain->h_inv, M);
    auto mul = [&](const double *d, double *out) { fibre_affine_apply(M, d, out); };
    double **x = atom->x;
    if (with_bonds)
    for (const BondLink &b : bonds) {
      double d[3] = {x[b.i][0] - x[b.j][0], x[b.i][1] - x[b.j][1], x[b.i][2] - x[b.j][2]}, du[3];
      mul(d, du);
      bond_response(b, du, y, 0.0);
    }
    if (with_joints)
    for (const JointLink &jl : joints) {
      double a[3], bb[3], da[3], db[3];
      for (int k = 0; k < 3; k++) {
        a[k] = x[jl.j][k] - x[jl.i][k];
        bb[k] = x[jl.k][k] - x[jl.j][k];
      }
      mul(a, da);
      mul(bb, db);
      joint_response(jl, da, db, y);
    }
    if (jac)
      for (const FibreContactLink &lk : jac->links) {
        if (!(lk.k > 0.0)) continue;    // geometry only
        double du[3];
        mul(lk.del, du);
        contact_response(lk, du, y);
      }
    if (rotfric) rotfric_rhs(y, -1.0 / update->dt);    // (y is taken times -dt^2: + dt F_rot)
  }

  // rotfric yes: the rotational friction (paper eq. 8) on a bond d = x_i - x_j that turns at
  // omega = d x (v_i - v_j) / |d|^2 in fluid turning at Omega (the antisymmetric part W of the
  // flow's gradient M) is the couple F_i = -F_j = -rk P (v_i - v_j - W d), rk = c_b / |d|^2,
  // P = I - e e^T (fix fibre/rotfric's T x d / |d|^2 with T = c_b (Omega - omega)). With v the
  // flow M d plus the non-affine motion, F_i = -rk P (E d) - rk P (v_i - v_j)_non-affine, E = M - W
  // the strain rate: the second, linear in the step's displacement, is in the matrix (bond_matrix(),
  // apply_bonded(), weight rot_w: the drag's own a0 / dt); the first is a force of the state, added
  // here (times scale: y += scale F_strain, owned and ghost entries)
  void rotfric_rhs(double *y, double scale) const
  {
    double M[3][3];
    fibre_affine_rate(domain->h_rate, domain->h_inv, M);
    double **x = atom->x;
    for (const BondLink &b : bonds) {
      if (!(b.rk > 0.0)) continue;
      double d[3] = {x[b.i][0] - x[b.j][0], x[b.i][1] - x[b.j][1], x[b.i][2] - x[b.j][2]}, ed[3];
      for (int r = 0; r < 3; r++) ed[r] = 0.5 * ((M[r][0] + M[0][r]) * d[0] + (M[r][1] + M[1][r]) * d[1] + (M[r][2] + M[2][r]) * d[2]);
      const double t = dot3(b.e, ed);
      for (int k = 0; k < 3; k++) {
        const double f = -scale * b.rk * (ed[k] - t * b.e[k]);
        y[3 * b.i + k] += f;
        y[3 * b.j + k] -= f;
      }
    }
  }

  // --- communication helpers -------------------------------------------------------------

  void zero_ghosts(double *v, int w) const
  {
    const int nlocal = atom->nlocal, nall = nlocal + atom->nghost;
    std::memset(v + (size_t) w * nlocal, 0, sizeof(double) * (size_t) w * (nall - nlocal));
  }

  void reverse(double *v)
  {
    const double t0 = MPI_Wtime();
    cvec = v;
    comm_mode = COMM_VEC;
    comm->reverse_comm(this, 3);
    t_comm += MPI_Wtime() - t0;
  }

  void forward(double *v)
  {
    const double t0 = MPI_Wtime();
    cvec = v;
    comm->forward_comm(this, 3);
    t_comm += MPI_Wtime() - t0;
  }

  double sum_all(double s) const
  {
    double all = 0.0;
    MPI_Allreduce(&s, &all, 1, MPI_DOUBLE, MPI_SUM, world);
    return all;
  }

  double dot_local(const double *a, const double *b) const
  {
    double s = 0.0;
    const int n3 = 3 * atom->nlocal;
    for (int i = 0; i < n3; i++) s += a[i] * b[i];
    return sum_all(s);
  }

  // y = L^-T L^-1 y on rows r0..r1 (one chain, or all chains at once: the factor is zero across
  // chain starts). Reads and writes up to BAND rows before r0 (with zero weights): ywork holds
  // BAND zeros ahead of the chain-ordered unknowns.
  void chain_solve(double *y, int r0, int r1) const
  {
    // forward: L y = in (row r holds L_{r,r-o} at o = 1..BAND and 1/L_rr at o = 0)
    for (int r = r0; r < r1; r++) {
      const double *Lr = &band[(size_t) BW1 * r];
      // the nearest (newest) unknown last: the rest of the sum does not wait for it
      double s = y[r];
      for (int o = BAND; o >= 1; o--) s -= Lr[o] * y[r - o];
      y[r] = s * Lr[0];
    }
    // backward: L^T x = y, by columns of L^T (= the rows of L, contiguous)
    for (int r = r1 - 1; r >= r0; r--) {
      const double *Lr = &band[(size_t) BW1 * r];
      const double xr = y[r] * Lr[0];
      y[r] = xr;
      for (int o = 1; o <= BAND; o++) y[r - o] -= Lr[o] * xr;
    }
  }

  // one coupling record's product: dst[to] += SIGN ht (hf . src[from]) (two slots a side,
  // offsets 3 x position)
  template <int SIGN>
  static void couple(const int *from, const double *hf, const int *to, const double *ht, const double *src,
                     double *dst)
  {
    const double *s0 = &src[from[0]], *s1 = &src[from[1]];
    const double s = SIGN * (hf[0] * s0[0] + hf[1] * s0[1] + hf[2] * s0[2] + hf[3] * s1[0] + hf[4] * s1[1] + hf[5] * s1[2]);
    double *d0 = &dst[to[0]], *d1 = &dst[to[1]];
    for (int k = 0; k < 3; k++) {
      d0[k] += s * ht[k];
      d1[k] += s * ht[3 + k];
    }
  }

  // out = P^-1 in, in chain order; atoms outside the group (no chain) stay put.
  // jacobi: the chains' own solves, P = D (the chains' banded blocks).
  // sgs: the symmetric block Gauss-Seidel sweep with the chains as blocks, P = (D + L) D^-1 (D + L^T),
  // L the contacts between chains of this rank below the diagonal: a forward sweep
  // y_c = D_c^-1 (in_c - sum_{c' < c} A_cc' y_c'), then a backward one
  // x_c = D_c^-1 (in_c - sum_{c' < c} A_cc' y_c' - sum_{c' > c} A_cc' x_c'). P is symmetric positive
  // definite for any SPD D, as CG requires; what it leaves out (contacts to other ranks' atoms,
  // a chain's contacts with itself beyond its band) is left to the iteration, as in jacobi.
  void precondition(const double *in, double *out, double *aout = nullptr)
  {
    double *y = ywork.data() + BAND;
    const size_t natoms = chain_atoms.size();
    const int nrow = 3 * (int) natoms;
    double *w = sweep ? wwork.data() : y;
    for (size_t m = 0; m < natoms; m++) {
      const double *src = &in[3 * chain_atoms[m]];
      w[3 * m] = src[0];
      w[3 * m + 1] = src[1];
      w[3 * m + 2] = src[2];
    }
    if (!sweep) chain_solve(y, 0, nrow);
    else {
      // w: the right-hand side of each chain less the couplings to the chains solved so far
      const int nchain = (int) chain_start.size() - 1;
      auto solve_chain = [&](int c) {
        const int r0 = 3 * chain_start[c], r1 = 3 * chain_start[c + 1];
        std::copy(w + r0, w + r1, y + r0);
        chain_solve(y, r0, r1);
      };
      // w_Q -= A_QP y_P after chain P's forward solve; w_P -= A_PQ x_Q before its backward one
      // (the chains above it are final then)
      for (int c = 0; c < nchain; c++) {
        solve_chain(c);
        for (int l = cpl_start[c]; l < cpl_start[c + 1]; l++) {
          const Coupling &cp = couplings[l];
          couple<-1>(cp.lo, cp.hl, cp.up, cp.hu, y, w);
        }
      }
      // A x = (D + L^T) x + L x + R x, and (D + L^T) x is the forward sweep's w: keep it, and
      // gather L x (lz) in the backward sweep once each chain is final, then a chain's own
      // contacts beyond its band
      if (aout) {
        std::copy(w, w + nrow, wf.begin());
        std::fill(lz.begin(), lz.end(), 0.0);
      }
      for (int c = nchain - 1; c >= 0; c--) {
        for (int l = cpl_start[c]; l < cpl_start[c + 1]; l++) {
          const Coupling &cp = couplings[l];
          couple<-1>(cp.up, cp.hu, cp.lo, cp.hl, y, w);
        }
        solve_chain(c);
        if (aout)
          for (int l = cpl_start[c]; l < cpl_start[c + 1]; l++) {
            const Coupling &cp = couplings[l];
            couple<1>(cp.lo, cp.hl, cp.up, cp.hu, y, lz.data());
          }
      }
      if (aout)
        for (const ContactPair &cp : chain_contacts) {
          const double sa = cp.kk * dot3(cp.n, &y[cp.b]), sb = cp.kk * dot3(cp.n, &y[cp.a]);
          for (int k = 0; k < 3; k++) {
            lz[cp.a + k] += sa * cp.n[k];
            lz[cp.b + k] += sb * cp.n[k];
          }
        }
    }
    for (size_t m = 0; m < natoms; m++) {
      double *dst = &out[3 * chain_atoms[m]];
      dst[0] = y[3 * m];
      dst[1] = y[3 * m + 1];
      dst[2] = y[3 * m + 2];
    }
    for (int i : loose) out[3 * i] = out[3 * i + 1] = out[3 * i + 2] = 0.0;
    if (!aout) return;
    for (size_t m = 0; m < natoms; m++) {
      double *dst = &aout[3 * chain_atoms[m]];
      for (int k = 0; k < 3; k++) dst[k] = wf[3 * m + k] + lz[3 * m + k];
    }
    for (int i : loose) aout[3 * i] = aout[3 * i + 1] = aout[3 * i + 2] = 0.0;
    if (!any_rest) return;
    // + dt J_rest out, through the ghosts (every rank takes part: any_rest is global)
    const int nlocal = atom->nlocal;
    std::copy(out, out + 3 * (size_t) nlocal, tv.begin());
    forward(tv.data());
    std::fill(rv.begin(), rv.end(), 0.0);
    apply_rest(tv.data(), rv.data());
    reverse(rv.data());
    const double dt = update->dt;
    int *mask = atom->mask;
    for (int i = 0; i < nlocal; i++)
      if (mask[i] & groupbit)
        for (int k = 0; k < 3; k++) aout[3 * i + k] += dt * rv[3 * i + k];
  }

  static void mat3mul(const double *a, const double *b, double *out)
  {
    for (int r = 0; r < 3; r++)
      for (int c = 0; c < 3; c++) out[3 * r + c] = a[3 * r] * b[c] + a[3 * r + 1] * b[3 + c] + a[3 * r + 2] * b[6 + c];
  }

  // Chains of owned group atoms joined by bonds between owned atoms (in tag order), and the
  // Cholesky factor of each chain's part of zeta I + dt J: its diagonal blocks (every link's
  // self terms, from `blocks`), and the couplings of the bonds and joints within the chain
  // (one and two beads apart), so that a chain's stretching and bending are solved exactly;
  // contacts couple chains only through the iteration. In chain order of the 3 components
  // per atom the matrix is banded with lower bandwidth BAND = 8; row r of `band` holds
  // L_{r, r-o} at o = 1..8 and 1 / L_rr at o = 0.
  void factor_chains(const double *blocks)
  {
    const int nlocal = atom->nlocal;
    const double dt = update->dt;
    tagint *tag = atom->tag;
    int *mask = atom->mask;
    // a ghost that is a periodic image of an owned atom stands for it: a chain crossing the
    // box runs on through its owned atoms (cut only where the partner lives on another rank)
    auto owned = [&](int a) {
      if (a < nlocal) return a;
      const int m = atom->map(tag[a]);
      return (m >= 0 && m < nlocal) ? m : -1;
    };
    std::vector<int> next(nlocal, -1), prev(nlocal, -1);
    for (const BondLink &b : bonds) {
      int i = owned(b.i), j = owned(b.j);
      if (i < 0 || j < 0 || i == j || !(mask[i] & groupbit) || !(mask[j] & groupbit)) continue;
      if (tag[j] < tag[i]) std::swap(i, j);
      if (next[i] >= 0 || prev[j] >= 0) continue;    // keep chains linear
      next[i] = j;
      prev[j] = i;
    }
    chain_atoms.clear();
    chain_start.clear();
    chain_pos.assign(nlocal, -1);
    for (int i = 0; i < nlocal; i++) {
      if (!(mask[i] & groupbit) || prev[i] >= 0) continue;
      chain_start.push_back((int) chain_atoms.size());
      for (int a = i; a >= 0; a = next[a]) {
        chain_pos[a] = (int) chain_atoms.size();
        chain_atoms.push_back(a);
      }
    }
    chain_start.push_back((int) chain_atoms.size());
    loose.clear();
    for (int i = 0; i < nlocal; i++)
      if (chain_pos[i] < 0) loose.push_back(i);
    chain_of.assign(chain_atoms.size(), 0);
    for (size_t c = 0; c + 1 < chain_start.size(); c++)
      for (int m = chain_start[c]; m < chain_start[c + 1]; m++) chain_of[m] = (int) c;

    // assemble the lower band of zeta I + dt (blocks + in-chain couplings)
    const size_t nrow = 3 * chain_atoms.size();
    band.assign((size_t) BW1 * nrow, 0.0);
    for (size_t m = 0; m < chain_atoms.size(); m++) {
      const double *blk = &blocks[9 * chain_atoms[m]];
      for (int a = 0; a < 3; a++)
        for (int b = 0; b <= a; b++) band[(size_t) BW1 * (3 * m + a) + (a - b)] = dt * blk[3 * a + b];
      for (int a = 0; a < 3; a++) band[(size_t) BW1 * (3 * m + a)] += zdiag;
    }
    // the block coupling rows of position mr to columns of position mc (|mr - mc| in 1..2): adds
    // scale * (the 3x3 matrix given row by row) to the lower triangle
    auto add_block = [&](int mr, int mc, const double *B) {
      if (mr < mc) {
        // store the transpose, in the lower triangle
        for (int a = 0; a < 3; a++)
          for (int b = 0; b < 3; b++) band[(size_t) BW1 * (3 * mc + a) + (3 * (mc - mr) + a - b)] += dt * B[3 * b + a];
      } else {
        for (int a = 0; a < 3; a++)
          for (int b = 0; b < 3; b++) band[(size_t) BW1 * (3 * mr + a) + (3 * (mr - mc) + a - b)] += dt * B[3 * a + b];
      }
    };
    auto in_chain = [&](int a, int b) {
      return a >= 0 && b >= 0 && chain_pos[a] >= 0 && chain_pos[b] >= 0 &&
          chain_of[chain_pos[a]] == chain_of[chain_pos[b]] && std::abs(chain_pos[a] - chain_pos[b]) <= 2 &&
          chain_pos[a] != chain_pos[b];
    };
    rest_bonds.clear();
    rest_joints.clear();
    rest_contacts.clear();
    chain_contacts.clear();
    for (size_t n = 0; n < bonds.size(); n++) {
      const BondLink &b = bonds[n];
      const int i = owned(b.i), j = owned(b.j);
      if (!in_chain(i, j)) {
        if (sweep) rest_bonds.push_back((int) n);    // (the sweep's only: jacobi applies J whole)
        continue;
      }
      double B[9];
      bond_matrix(b, B);
      for (int k = 0; k < 9; k++) B[k] = -B[k];    // the (i, j) block
      add_block(chain_pos[i], chain_pos[j], B);
    }
    for (size_t n = 0; n < joints.size(); n++) {
      const JointLink &jl = joints[n];
      const int i = owned(jl.i), j = owned(jl.j), k = owned(jl.k);
      if (!in_chain(i, j) || !in_chain(j, k) || !in_chain(i, k)) {
        if (sweep) rest_joints.push_back((int) n);
        continue;
      }
      // (i,j) = -K Pa (Pa + Pb), (j,k) = -K (Pa + Pb) Pb, (i,k) = K Pa Pb (joint_projectors)
      double Pa[9], Pb[9], S[9], B[9];
      joint_projectors(jl, Pa, Pb);
      for (int k = 0; k < 9; k++) S[k] = Pa[k] + Pb[k];
      mat3mul(Pa, S, B);
      for (int k = 0; k < 9; k++) B[k] *= -kbend;
      add_block(chain_pos[i], chain_pos[j], B);
      mat3mul(S, Pb, B);
      for (int k = 0; k < 9; k++) B[k] *= -kbend;
      add_block(chain_pos[j], chain_pos[k], B);
      mat3mul(Pa, Pb, B);
      for (int k = 0; k < 9; k++) B[k] *= kbend;
      add_block(chain_pos[i], chain_pos[k], B);
    }
    contact_couplings(owned, add_block);
    // banded Cholesky in place, chain by chain (SPD: zeta > 0 and every term is PSD)
    for (size_t c = 0; c + 1 < chain_start.size(); c++) {
      const int r0 = 3 * chain_start[c], r1 = 3 * chain_start[c + 1];
      for (int r = r0; r < r1; r++) {
        double *Lr = &band[(size_t) BW1 * r];
        const int lo = r - BAND < r0 ? r0 : r - BAND;
        for (int col = lo; col < r; col++) {
          const double *Lc = &band[(size_t) BW1 * col];
          double s = Lr[r - col];
          for (int k = lo; k < col; k++) s -= Lr[r - k] * Lc[col - k];
          Lr[r - col] = s * Lc[0];
        }
        double s = Lr[0];
        for (int k = lo; k < r; k++) s -= Lr[r - k] * Lr[r - k];
        // every pivot of zeta I + dt J (J PSD) is at least its smallest eigenvalue, zeta: one
        // below is round-off or a band that holds part of a term, and a tiny pivot would
        // amplify the preconditioned residual by 1/sqrt(s) (a stalled CG); zeta keeps P SPD
        if (!(s >= zdiag)) s = zdiag;
        Lr[0] = 1.0 / sqrt(s);
      }
    }
  }

  // The contacts' share of the preconditioner: a contact's couplings between beads of one chain
  // up to two apart go into the chain's band (with sgs and jacobi alike; a contact between
  // pieces of one fibre, or the two beads of one piece, couple there); those between chains of
  // this rank become the sweep's records (sgs). `owned` maps a slot to its owned atom (-1: none
  // here), add_block(mr, mc, B) adds dt B to the band.
  template <class Owned, class AddBlock> void contact_couplings(Owned owned, AddBlock add_block)
  {
    couplings.clear();
    cpl_chain.clear();
    const int nchain = (int) chain_start.size() - 1;
    const int spare = (int) chain_atoms.size();
    if (jac)
      for (const FibreContactLink &lk : jac->links) {
        if (!(lk.k > 0.0)) continue;    // geometry only: no coupling
        int pos[4], ch[4], own[4];
        for (int m = 0; m < 4; m++) {
          const int o = own[m] = lk.a[m] >= 0 ? owned(lk.a[m]) : -1;
          pos[m] = o >= 0 ? chain_pos[o] : -1;
          ch[m] = pos[m] >= 0 ? chain_of[pos[m]] : -1;
        }
        // The contact is the rank-1 term k (g g^T) x (n n^T) on its four slots; the band keeps
        // a principal block of it, or none: its slots in one chain go into clusters of
        // positions at most two apart (sorted, greedily), and only couplings within a cluster
        // enter. Keeping some of a term's couplings and not others (a fibre touching itself
        // three beads apart, or its own periodic image: positions p, p+1, p+3, p+4) makes the
        // band indefinite, and its Cholesky factor then amplifies by up to 1e20 (found: a CG
        // that stalled at a relative residual of 0.2 in a breaking cell of 0.5 mm fibres).
        int cluster[4];
        for (int m = 0; m < 4; m++) cluster[m] = -1 - m;    // alone
        for (int m = 0; m < 4; m++) {
          if (ch[m] < 0 || lk.a[m] < 0 || cluster[m] >= 0) continue;
          // the slots of this chain by position, then runs whose span is at most 2
          int idx[4], ni = 0;
          for (int n = m; n < 4; n++)
            if (lk.a[n] >= 0 && ch[n] == ch[m]) idx[ni++] = n;
          std::sort(idx, idx + ni, [&](int x, int y) { return pos[x] < pos[y]; });
          int start = 0;
          for (int q = 0; q < ni; q++) {
            if (pos[idx[q]] - pos[idx[start]] > 2) start = q;
            cluster[idx[q]] = 4 * m + start;
          }
        }
        for (int m = 0; m < 4; m++)
          for (int n = m + 1; n < 4; n++) {
            if (lk.a[m] < 0 || lk.a[n] < 0) continue;
            const bool band_pair = ch[m] >= 0 && cluster[m] == cluster[n] && pos[m] != pos[n];
            // between two chains of this rank: the sweep's records (sgs) or the iteration's
            // (jacobi); else, within a chain beyond its band: applied in chain order; with an atom
            // outside the group: nothing (its displacement is zero, its row unused); with another
            // rank's atom: through the ghosts
            if (sweep && !band_pair && !(ch[m] >= 0 && ch[n] >= 0 && ch[m] != ch[n])) {
              const double kk = lk.k * lk.c[m] * lk.c[n];
              if (ch[m] >= 0 && ch[n] >= 0) {
                ContactPair cp = {3 * pos[m], 3 * pos[n], update->dt * kk, {lk.n[0], lk.n[1], lk.n[2]}};
                chain_contacts.push_back(cp);
              } else if (!((own[m] >= 0 && ch[m] < 0) || (own[n] >= 0 && ch[n] < 0))) {
                ContactPair cp = {lk.a[m], lk.a[n], kk, {lk.n[0], lk.n[1], lk.n[2]}};
                rest_contacts.push_back(cp);
              }
            }
            if (!band_pair) continue;
            double B[9];
            for (int a = 0; a < 3; a++)
              for (int b = 0; b < 3; b++) B[3 * a + b] = lk.k * lk.c[m] * lk.c[n] * lk.n[a] * lk.n[b];
            add_block(pos[m], pos[n], B);
          }
        if (!sweep) continue;
        const double root = sqrt(update->dt * lk.k);
        // the records A_QP of slots ls (chain P) and us (chain Q > P), two slots a side each
        auto emit = [&](const int *ls, int nl, const int *us, int nu) {
          for (int l0 = 0; l0 < nl; l0 += 2)
            for (int u0 = 0; u0 < nu; u0 += 2) {
              Coupling cp;
              for (int t = 0; t < 2; t++) {
                const bool hl = l0 + t < nl, hu = u0 + t < nu;
                const int el = hl ? ls[l0 + t] : 0, eu = hu ? us[u0 + t] : 0;
                cp.lo[t] = 3 * (hl ? pos[el] : spare);
                cp.up[t] = 3 * (hu ? pos[eu] : spare);
                for (int k = 0; k < 3; k++) {
                  cp.hl[3 * t + k] = hl ? root * lk.c[el] * lk.n[k] : 0.0;
                  cp.hu[3 * t + k] = hu ? root * lk.c[eu] * lk.n[k] : 0.0;
                }
              }
              couplings.push_back(cp);
              cpl_chain.push_back(ch[ls[0]]);
            }
        };
        if (ch[0] >= 0 && ch[2] >= 0 && ch[0] != ch[2] && (ch[1] == ch[0] || ch[1] < 0) &&
            (ch[3] == ch[2] || ch[3] < 0)) {
          // two pieces on two chains (the rule)
          int a[2] = {0, 1}, b[2] = {2, 3};
          const int na = ch[1] < 0 ? 1 : 2, nb = ch[3] < 0 ? 1 : 2;
          if (ch[0] < ch[2]) emit(a, na, b, nb);
          else emit(b, nb, a, na);
          continue;
        }
        // else every pair of distinct chains P < Q among the slots (cut chains), once
        for (int m = 0; m < 4; m++)
          for (int n = 0; n < 4; n++) {
            if (ch[m] < 0 || ch[n] <= ch[m]) continue;
            bool first = true;    // at its first slot of P and first slot of Q
            for (int e = 0; e < m && first; e++) first = ch[e] != ch[m];
            for (int e = 0; e < n && first; e++) first = ch[e] != ch[n];
            if (!first) continue;
            int ls[4], us[4], nl = 0, nu = 0;
            for (int e = 0; e < 4; e++) {
              if (ch[e] == ch[m]) ls[nl++] = e;
              if (ch[e] == ch[n]) us[nu++] = e;
            }
            emit(ls, nl, us, nu);
          }
      }
    // by their lower chain P (a counting sort)
    cpl_start.assign(nchain + 1, 0);
    for (int c : cpl_chain) cpl_start[c + 1]++;
    for (int c = 0; c < nchain; c++) cpl_start[c + 1] += cpl_start[c];
    sorted.resize(couplings.size());
    std::vector<int> fill(cpl_start.begin(), cpl_start.end() - 1);
    for (size_t l = 0; l < couplings.size(); l++) sorted[fill[cpl_chain[l]]++] = couplings[l];
    couplings.swap(sorted);
    // (a global sum per set-up, which only the sweep needs)
    int any = !(rest_bonds.empty() && rest_joints.empty() && rest_contacts.empty()), all = 0;
    if (sweep) MPI_Allreduce(&any, &all, 1, MPI_INT, MPI_MAX, world);
    any_rest = all;
  }

  // y += J_rest v: the couplings of J that neither the chains' bands nor the sweep's records
  // hold (v current on ghosts; y on owned and ghost atoms)
  void apply_rest(const double *v, double *y) const
  {
    for (int n : rest_bonds) {
      const BondLink &b = bonds[n];
      // the off-diagonal blocks -M: y_i -= M v_j, y_j -= M v_i
      double vi[3], vj[3];
      for (int k = 0; k < 3; k++) {
        vi[k] = -v[3 * b.j + k];
        vj[k] = v[3 * b.i + k];
      }
      double fi[3], fj[3];
      bond_block(b, vi, rot_w, fi);
      bond_block(b, vj, rot_w, fj);
      for (int k = 0; k < 3; k++) {
        y[3 * b.i + k] += fi[k];
        y[3 * b.j + k] -= fj[k];
      }
    }
    for (int n : rest_joints) {
      // the whole joint less its diagonal blocks K Pa Pa, K (Pa + Pb)^2, K Pb Pb
      const JointLink &jl = joints[n];
      const double *vi = &v[3 * jl.i], *vj = &v[3 * jl.j], *vk = &v[3 * jl.k];
      double da[3] = {vj[0] - vi[0], vj[1] - vi[1], vj[2] - vi[2]};
      double db[3] = {vk[0] - vj[0], vk[1] - vj[1], vk[2] - vj[2]};
      joint_response(jl, da, db, y);
      double t[3], u[3], w[3], a[3], b[3];
      proj(jl.ta, jl.ia, vi, t);
      proj(jl.ta, jl.ia, t, u);
      proj(jl.tb, jl.ib, vk, t);
      proj(jl.tb, jl.ib, t, w);
      proj(jl.ta, jl.ia, vj, a);
      proj(jl.tb, jl.ib, vj, b);
      for (int k = 0; k < 3; k++) t[k] = a[k] + b[k];
      proj(jl.ta, jl.ia, t, a);
      proj(jl.tb, jl.ib, t, b);
      for (int k = 0; k < 3; k++) {
        y[3 * jl.i + k] -= kbend * u[k];
        y[3 * jl.k + k] -= kbend * w[k];
        y[3 * jl.j + k] -= kbend * (a[k] + b[k]);
      }
    }
    for (const ContactPair &cp : rest_contacts) {
      const double sa = cp.kk * dot3(cp.n, &v[3 * cp.b]), sb = cp.kk * dot3(cp.n, &v[3 * cp.a]);
      for (int k = 0; k < 3; k++) {
        y[3 * cp.a + k] += sa * cp.n[k];
        y[3 * cp.b + k] += sb * cp.n[k];
      }
    }
  }

  // q = (zeta I + dt J) v for owned atoms (v must be current on ghosts); returns v . q over this
  // rank's atoms
  double apply_A(double *v, double *out)
  {
    const int nlocal = atom->nlocal, nall = nlocal + atom->nghost;
    const double dt = update->dt;
    std::fill(out, out + 3 * (size_t) nall, 0.0);
    apply_J(v, out);
    reverse(out);
    int *mask = atom->mask;
    double vq = 0.0;
    for (int i = 0; i < nlocal; i++) {
      const bool in = mask[i] & groupbit;
      for (int k = 0; k < 3; k++) {
        const double a = in ? zdiag * v[3 * i + k] + dt * out[3 * i + k] : 0.0;
        out[3 * i + k] = a;
        vq += v[3 * i + k] * a;
      }
    }
    return vq;
  }

  // --- the step ----------------------------------------------------------------------------

  // the contact links in their packed form, and the preconditioner: each chain's banded part
  // of zeta I + dt J (after the contacts' stiffnesses changed, too)
  void prepare_matrix(int nall)
  {
    pack_contacts(nall);
    diag.assign(9 * (size_t) nall, 0.0);
    diag_J(diag.data());
    cvec = nullptr;
    comm_mode = COMM_DIAG;
    comm->reverse_comm(this, 9);
    comm_mode = COMM_VEC;
    factor_chains(diag.data());
    if (sweep && any_rest) {
      const size_t n3 = 3 * (size_t) nall;
      tv.assign(n3 + 3, 0.0);
      rv.assign(n3 + 3, 0.0);
    }
  }

  // The forces of the bonds (harmonic) and, with pred_joints, of the joints (fibre/bend, the
  // angle style's own formula), on owned atoms (fb: owned + ghost entries, reverse-summed):
  // the part of the force that BDF2 extrapolates (bdf2_rhs()).
  void bonded_forces(double *fb)
  {
    const int nall = atom->nlocal + atom->nghost;
    std::fill(fb, fb + 3 * (size_t) nall, 0.0);
    double **x = atom->x;
    if (force->bond) {
      int **bl = neighbor->bondlist;
      for (int n = 0; n < neighbor->nbondlist; n++) {
        const int type = bl[n][2];
        if (type <= 0) continue;
        const int i = bl[n][0], j = bl[n][1];
        double d[3] = {x[i][0] - x[j][0], x[i][1] - x[j][1], x[i][2] - x[j][2]};
        const double len = sqrt(dot3(d, d));
        const double fl = -2.0 * bond_k[type] * (len - bond_r0[type]) / len;
        for (int k = 0; k < 3; k++) {
          fb[3 * i + k] += fl * d[k];
          fb[3 * j + k] -= fl * d[k];
        }
      }
    }
    if (pred_joints) {
      int **al = neighbor->anglelist;
      for (int n = 0; n < neighbor->nanglelist; n++) {
        if (al[n][3] <= 0) continue;
        const int i1 = al[n][0], i2 = al[n][1], i3 = al[n][2];
        double d1[3], d2[3], f1[3], f3[3];
        for (int k = 0; k < 3; k++) {
          d1[k] = x[i1][k] - x[i2][k];
          d2[k] = x[i3][k] - x[i2][k];
        }
        fibre_bend_force(kbend, d1, d2, f1, f3);
        for (int k = 0; k < 3; k++) {
          fb[3 * i1 + k] += f1[k];
          fb[3 * i2 + k] -= f1[k] + f3[k];
          fb[3 * i3 + k] += f3[k];
        }
      }
    }
    // the rotational friction's strain part, a force of the state, is extrapolated with them
    if (rotfric) rotfric_rhs(fb, 1.0);
    reverse(fb);
  }

  // BDF2's right-hand side beyond Euler's (in r, owned atoms), with fb the bonded forces of this
  // step (bonded_forces()). The bonded part of the force is linearised about the extrapolated
  // state x_p = x_n + w (x_n - x_n-1), not about x_n: F_b(x') = F_b,p - J_b (x' - x_p), F_b,p =
  // (1 + w) F_b,n - w F_b,n-1, so that the part of their stiffness that J leaves out (a
  // compressed bond's negative transverse stiffness, a bent joint's beyond its straight-state
  // Hessian) errs by O(dt^2) per step, not O(dt): linearised about x_n the scheme stays first
  // order (measured: a buckling fibre's peak angle, benchmarks/results/speed_error_bdf2.md).
  // With x' - x_p = (I + dt M)(delta - w delta_n) + O(dt^3) (fix deform maps the corrected
  // positions: a step's displacement is dt u_n + (I + dt M) delta) their flow terms cancel.
  // Contacts (and joints without pred_joints) stay linearised about x_n, as in the Euler step:
  // extrapolated, the exponential law's fast changes and the pairs entering and leaving make
  // the step unstable in a dense cell (measured: sub-steps everywhere at 1e-4 s), and their
  // Newton iterations assume that line. So
  //   (a0 zeta + dt J) delta = (a2 zeta + w dt J_b) (I - dt M) delta_n + dt F_n
  //                            + w dt (F_b,n - F_b,n-1) - dt^2 J_c u,
  // (I - dt M) delta_n being the last step's non-affine displacement carried back by the flow's
  // map (a0, a2: see solve(); the J_c u term is added by solve()).
  void bdf2_rhs(double w, double a2, const double *fb)
  {
    const int nlocal = atom->nlocal, nall = nlocal + atom->nghost;
    const double dt = update->dt;
    int *mask = atom->mask;
    double M[3][3];
    fibre_affine_rate(domain->h_rate, domain->h_inv, M);
    // d = (I - dt M) delta_n (in p), and J_b d over owned and ghost atoms (in q)
    if (p.size() < 3 * (size_t) nall) p.resize(3 * (size_t) nall + 3, 0.0);
    std::fill(p.begin(), p.end(), 0.0);
    for (int i = 0; i < nlocal; i++) {
      const double *h = &hist[HW * (size_t) i];
      if (!(h[6] > 0.0)) continue;
      double md[3];
      fibre_affine_apply(M, h, md);
      for (int k = 0; k < 3; k++) p[3 * i + k] = h[k] - dt * md[k];
    }
    forward(p.data());
    std::fill(q.begin(), q.end(), 0.0);
    // (and the rotational friction's share of the BDF2 velocity, a2 rk P on d: weight a2 / (w dt))
    apply_bonded(p.data(), q.data(), pred_joints, rotfric ? a2 / (w * dt) : 0.0);
    reverse(q.data());
    for (int i = 0; i < nlocal; i++) {
      const double *h = &hist[HW * (size_t) i];
      if (!(mask[i] & groupbit) || !(h[6] > 0.0)) continue;
      for (int k = 0; k < 3; k++)
        r[3 * i + k] += a2 * zeta * p[3 * i + k] + w * dt * (fb[3 * i + k] - h[3 + k]) + w * dt * q[3 * i + k];
    }
    std::fill(p.begin(), p.end(), 0.0);
    std::fill(q.begin(), q.end(), 0.0);
    bdf2_steps++;
  }

  void solve()
  {
    const int nlocal = atom->nlocal, nall = nlocal + atom->nghost;
    const size_t n3 = 3 * (size_t) nall;
    const double dt = update->dt;
    // one spare entry past the ghosts: the target of unused contact slots (kept zero in v); z
    // lives on owned atoms only, and so does p with the sweep (no product with A in the iteration)
    for (auto *vec : {&sol, &r, &q}) vec->assign(n3 + 3, 0.0);
    z.assign(3 * (size_t) nlocal, 0.0);
    p.assign(sweep ? 3 * (size_t) nlocal : n3 + 3, 0.0);
    ywork.assign(3 * (size_t) nlocal + BAND + 3, 0.0);    // + the sweep's zero spare
    wwork.assign(3 * (size_t) nlocal + 3, 0.0);
    if (sweep) {
      az.assign(3 * (size_t) nlocal, 0.0);
      wf.assign(3 * (size_t) nlocal + 3, 0.0);
      lz.assign(3 * (size_t) nlocal + 3, 0.0);
    }
    // BDF2 (scheme bdf2) where the last step's displacement is this run's previous step:
    // a0 zeta delta = a2 zeta delta_prev + dt F(x'), a0 = (1 + 2w)/(1 + w), a2 = w^2/(1 + w),
    // w = dt/dt_prev (the step ratio; variable-step BDF2 is zero-stable for w < 1 + sqrt 2);
    // else the Euler step, a0 = 1, a2 = 0
    double a2 = 0.0;
    zdiag = zeta;
    double w = 0.0;
    if (bdf2 && hist_step >= 0 && hist_step == update->ntimestep - 1 && hist_dt > 0.0 &&
        hist_nbonds == atom->nbonds && hist_nangles == atom->nangles) {
      w = dt / hist_dt;
      if (w > 0.0 && w <= 2.0) {
        zdiag = zeta * (1.0 + 2.0 * w) / (1.0 + w);
        a2 = w * w / (1.0 + w);
      } else
        w = 0.0;
    }
    const double t_start = MPI_Wtime();
    rot_w = rotfric ? zdiag / (zeta * dt) : 0.0;
    rot_extrap = rotfric && a2 > 0.0;
    if (rot_extrap) {
      // the last step's displacement on owned and ghost atoms (links())
      w_extrap = w;
      fibre_affine_rate(domain->h_rate, domain->h_inv, Mx);
      hx.assign(n3 + 3, 0.0);
      for (int i = 0; i < nlocal; i++) {
        const double *h = &hist[HW * (size_t) i];
        if (h[6] > 0.0)
          for (int k = 0; k < 3; k++) hx[3 * i + k] = h[k];
      }
      forward(hx.data());
    }
    links();
    prepare_matrix(nall);
    const double t_prepared = MPI_Wtime();
    t_prep += t_prepared - t_start;

    // right-hand side b = dt F - dt^2 J u (in r; r is zero here)
    // (BDF2 linearises the bonded forces about the extrapolated state, which moved with the
    // flow already: their flow terms go, bdf2_rhs())
    if (!(a2 > 0.0))
      flow_term(r.data());
    else
      flow_term(r.data(), false, !pred_joints);
    reverse(r.data());
    double **f = atom->f;
    int *mask = atom->mask;
    for (int i = 0; i < nlocal; i++)
      for (int k = 0; k < 3; k++) r[3 * i + k] = (mask[i] & groupbit) ? dt * f[i][k] - dt * dt * r[3 * i + k] : 0.0;
    zero_ghosts(r.data(), 3);
    if (bdf2) {
      fbond.resize(n3 + 3);
      bonded_forces(fbond.data());
      if (a2 > 0.0) bdf2_rhs(w, a2, fbond.data());
    }

    const double bnorm = sqrt(dot_local(r.data(), r.data()));
    double t_mark = MPI_Wtime();
    t_rhs += t_mark - t_prepared;
    int it = 0, newton = 0;
    double res = 0.0;
    if (bnorm > 0.0) {
      // start from the last step's displacement (the non-affine motion changes little from
      // step to step): r = b - A delta_prev
      if (warm_start(nlocal)) {
        forward(sol.data());
        apply_A(sol.data(), q.data());
        for (int i = 0; i < 3 * nlocal; i++) r[i] -= q[i];
        for (int i = nlocal; i < nall; i++) sol[3 * i] = sol[3 * i + 1] = sol[3 * i + 2] = 0.0;
      }
      it = pcg(bnorm, res, tol);
      t_cg += MPI_Wtime() - t_mark;
      t_mark = MPI_Wtime();
      if (jac && newton_max > 0) it += newton_contacts(bnorm, res, newton);
      t_newton += MPI_Wtime() - t_mark;
    }
    // remember the displacement by atom ID for the next step's start
    prev_tag.resize(nlocal);
    prev_sol.resize(3 * (size_t) nlocal);
    for (int i = 0; i < nlocal; i++) {
      prev_tag[i] = atom->tag[i];
      for (int k = 0; k < 3; k++) prev_sol[3 * i + k] = sol[3 * i + k];
    }
    prev_dt = dt;
    for (int i = 0; i < nlocal; i++) {
      double *h = &hist[HW * (size_t) i];
      for (int k = 0; k < 3; k++) {
        h[k] = sol[3 * i + k];
        h[3 + k] = bdf2 ? fbond[3 * i + k] : 0.0;
      }
      h[6] = 1.0;
    }
    hist_step = update->ntimestep;
    hist_dt = dt;
    hist_nbonds = atom->nbonds;
    hist_nangles = atom->nangles;
    last_iter = it;
    last_res = res;
    if (it > max_iter_seen) max_iter_seen = it;
    iter_sum += it;
    nsolve++;
  }

  // Preconditioned CG on (zeta I + dt J) sol = b from the current sol and its residual r
  // (owned atoms), until |r| <= stop |b| (stop >= tol); returns the iterations, res = |r| / |b|
  // at the end.
  int pcg(double bnorm, double &res, double stop)
  {
    const int nlocal = atom->nlocal;
    int it;
    res = sqrt(dot_local(r.data(), r.data())) / bnorm;
    // with the sweep, A z comes out of the preconditioner (az) and q = A p follows p's
    // recurrence, q = A z + beta q: no product with A in the iteration
    double *azp = sweep ? az.data() : nullptr;
    precondition(r.data(), z.data(), azp);
    std::copy(z.begin(), z.begin() + 3 * nlocal, p.begin());
    if (sweep) std::copy(az.begin(), az.begin() + 3 * nlocal, q.begin());
    double rz = dot_local(r.data(), z.data());
    double pq_swept = sweep ? dot_local(p.data(), q.data()) : 0.0;
    // (the warm start may already solve it: at rest, or when nothing changed)
    for (it = res <= stop ? 0 : 1; it >= 1 && it <= maxiter; it++) {
      double pq = pq_swept;
      if (!sweep) {
        forward(p.data());
        pq = sum_all(apply_A(p.data(), q.data()));
      }
      if (!(pq > 0.0)) break;    // exhausted (A is positive definite on the group)
      const double alpha = rz / pq;
      double sums[2] = {0.0, 0.0}, all[2];
      for (int i = 0; i < 3 * nlocal; i++) {
        sol[i] += alpha * p[i];
        r[i] -= alpha * q[i];
        sums[0] += r[i] * r[i];
        sums[1] += sol[i] * sol[i];
      }
      MPI_Allreduce(sums, all, 2, MPI_DOUBLE, MPI_SUM, world);
      res = sqrt(all[0]) / bnorm;
      // the displacement's error bound |r| / zeta against ETA |delta| and EPS
      if (err_rel > 0.0 && sqrt(all[0]) <= zdiag * std::min(err_rel * sqrt(all[1]), err_abs)) {
        break;
      }
      if (res <= stop) break;
      precondition(r.data(), z.data(), azp);
      const double rz_new = dot_local(r.data(), z.data());
      const double beta = rz_new / rz;
      rz = rz_new;
      if (sweep) {
        double pq_local = 0.0;
        for (int i = 0; i < 3 * nlocal; i++) {
          p[i] = z[i] + beta * p[i];
          q[i] = az[i] + beta * q[i];
          pq_local += p[i] * q[i];
        }
        pq_swept = sum_all(pq_local);
      } else
        for (int i = 0; i < 3 * nlocal; i++) p[i] = z[i] + beta * p[i];
    }
    if (it > maxiter) {
      if (!std::isfinite(res))
        error->all(FLERR, "fix fibre/implicit: the step solve produced NaN at step {} (positions or forces "
                          "are not finite: the run went unstable before this step)", update->ntimestep);
      error->all(FLERR, "fix fibre/implicit: the step solve did not converge in {} iterations at step {} "
                        "(relative residual {:.3g} > tol {:.3g}); raise maxiter or lower the time step",
                 maxiter, update->ntimestep, res, tol);
    }
    return it;
  }

  // Newton iterations on the contact forces. The linear step takes each contact's normal force
  // as f(s0) - k (s - s0) of its distance s at the end of the step; the law is exponential
  // (convex), so a pair that the step closes by more than its decay length D/(2B) meets a much
  // larger force than the line says, and a large step drives it past its balance or through its
  // partner (tested: a crossing pressed shut at 1e-3 s). Each iteration evaluates the
  // law at every contact's new distance s = n.(del + C sol) + dt n.(M del) (normal and lever
  // weights kept), re-linearises there (the links' k becomes the tangent there) and solves the
  // correction with the same CG: the rest of the system is linear already. It stops when every
  // contact's force is within newton_tol of its line (relative to f, at least A: fainter
  // contacts bend nothing); pairs listed beyond the cutoff (k = 0) join when the step brings
  // them into range. Returns the CG iterations spent; newton = Newton iterations.
  int newton_contacts(double bnorm, double &res, int &newton)
  {
    const int nlocal = atom->nlocal, nall = nlocal + atom->nghost;
    const double dt = update->dt;
    const size_t nl = jac->links.size();
    double M[3][3];
    fibre_affine_rate(domain->h_rate, domain->h_inv, M);
    s_lin.resize(nl);
    d_flow.resize(nl);
    for (size_t l = 0; l < nl; l++) {
      const FibreContactLink &lk = jac->links[l];
      double mdel[3];
      fibre_affine_apply(M, lk.del, mdel);
      s_lin[l] = dot3(lk.n, lk.del);
      d_flow[l] = s_lin[l] + dt * dot3(lk.n, mdel);
    }
    const double A = jac->A;
    int spent = 0;
    int *mask = atom->mask;
    for (newton = 0;; newton++) {
      // each contact's distance at the end of the step, and its force's departure from the line
      forward(sol.data());
      std::fill(q.begin(), q.end(), 0.0);
      double worst = 0.0;
      for (size_t l = 0; l < nl; l++) {
        FibreContactLink &lk = jac->links[l];
        double cd[3] = {0.0, 0.0, 0.0};
        for (int m = 0; m < 4; m++)
          if (lk.a[m] >= 0)
            for (int k = 0; k < 3; k++) cd[k] += lk.c[m] * sol[3 * lk.a[m] + k];
        const double s_new = d_flow[l] + dot3(lk.n, cd);
        const double f_new = jac->trial_force(s_new);
        // (lk.k is the stiffness of the linearisation at s_lin: the pair style's, then ours)
        const double err = f_new - (jac->trial_force(s_lin[l]) - lk.k * (s_new - s_lin[l]));
        const double scale = std::fabs(f_new) > A ? std::fabs(f_new) : A;
        if (std::fabs(err) > worst * scale) worst = std::fabs(err) / scale;
        // the next linearisation, and its right-hand side dt err g on the link's atoms
        s_lin[l] = s_new;
        lk.k = jac->trial_stiffness(s_new);
        for (int m = 0; m < 4; m++)
          if (lk.a[m] >= 0)
            for (int k = 0; k < 3; k++) q[3 * lk.a[m] + k] += dt * err * lk.c[m] * lk.n[k];
      }
      double all = 0.0;
      MPI_Allreduce(&worst, &all, 1, MPI_DOUBLE, MPI_MAX, world);
      if (all <= newton_tol || newton >= newton_max) break;
      // R(sol) = (b - A_old sol) + dt sum err g; the correction solves A_new d = R
      reverse(q.data());
      for (int i = 0; i < nlocal; i++)
        if (mask[i] & groupbit)
          for (int k = 0; k < 3; k++) r[3 * i + k] += q[3 * i + k];
      prepare_matrix(nall);
      // each correction is solved to the step's own tolerance: an inexact one (say to a tenth
      // of its residual) saves iterations but makes the point the next linearisation sits at
      // follow the CG's path, which round-off (the ranks' summation order) changes: two ranks
      // then drift from the serial run at the level of the corrections, not of round-off
      const int done = pcg(bnorm, res, tol);
      spent += done;
      if (done == 0) {    // the correction is below the solve's own tolerance
        newton++;
        break;
      }
    }
    if (newton > 0) newton_steps++;
    newton_sum += newton;
    return spent;
  }

  // sol = the previous step's displacement, matched by atom ID (scaled to this step); false
  // if there is none
  bool warm_start(int nlocal)
  {
    if (prev_tag.empty() || prev_dt <= 0.0) return false;
    const double scale = update->dt / prev_dt;
    tagint *tag = atom->tag;
    int *mask = atom->mask;
    bool any = false;
    const int n = (int) prev_tag.size();
    for (int m = 0; m < n; m++) {
      // same order unless LAMMPS re-sorted or migrated the atoms
      int i = (m < nlocal && tag[m] == prev_tag[m]) ? m : atom->map(prev_tag[m]);
      if (i < 0 || i >= nlocal || !(mask[i] & groupbit)) continue;
      for (int k = 0; k < 3; k++) sol[3 * i + k] = scale * prev_sol[3 * m + k];
      any = true;
    }
    return any;
  }
};

Fix *creator(LAMMPS *lmp, int argc, char **argv) { return new FixFibreImplicit(lmp, argc, argv); }

}    // namespace

extern "C" void lammpsplugin_init(void *lmp, void *handle, void *regfunc)
{
  fibre_plugin_register(lmp, handle, regfunc, ((LAMMPS *) lmp)->version, "fix", "fibre/implicit",
                        "fibrelammps linearised implicit overdamped step of bead chains", nullptr,
                        (fibre_plugin_factory2 *) &creator);
}
