// The controllers' tick: wip_wbc.tasks, .clf, .limits, .qp and .controllers in C++.
// Each function names the Python it mirrors; the Python is the readable reference and the
// oracle (tests/test_compiled.py compares the two on random states and the golden ticks).
#include "kernel.hpp"

#include <proxsuite/proxqp/dense/dense.hpp>

#include <Eigen/Cholesky>
#include <Eigen/SVD>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace wip_kernel {
namespace {

namespace pq = proxsuite::proxqp;
// proxsuite's dense API takes row-major matrices (dense::MatRef): a column-major one would be
// copied into a temporary on every call
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
constexpr double INF = 1e20;  // qp.INF: proxsuite treats |bound| >= 1e20 as infinite
constexpr double SMALL_ANGLE = 1e-4;

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

// --- SO(3) helpers of wip_wbc.tasks ---------------------------------------------------------

/// tasks._log3: rotation vector of R (|phi| <= pi).
Vec3 log3(const Mat3& R) {
  const double cos_t = std::min(1.0, std::max(-1.0, 0.5 * (R(0, 0) + R(1, 1) + R(2, 2) - 1.0)));
  const double theta = std::acos(cos_t);
  const Vec3 w(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  if (theta < SMALL_ANGLE) return (0.5 * (1.0 + theta * theta / 6.0)) * w;
  if (M_PI - theta < 1e-6) {  // near pi: axis from the symmetric part
    const Mat3 B = 0.5 * (R + R.transpose()) - cos_t * Mat3::Identity();
    int j = 0;
    for (int i = 1; i < 3; ++i)
      if (B(i, i) > B(j, j)) j = i;
    Vec3 axis = B.col(j) / std::sqrt(std::max(B(j, j), 1e-300));
    if (axis.dot(w) < 0.0) axis = -axis;
    return theta * axis / axis.norm();
  }
  return (theta / (2.0 * std::sin(theta))) * w;
}

/// tasks._beta: beta(theta) of J_l^-1 and beta'(theta) / theta.
void beta_of(double theta, double& beta, double& dbeta_over_theta) {
  if (theta < 1e-2) {
    const double t2 = theta * theta;
    beta = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0;
    dbeta_over_theta = 1.0 / 360.0 + t2 / 7560.0;
    return;
  }
  const double s = std::sin(theta), c = std::cos(theta);
  beta = 1.0 / (theta * theta) - (1.0 + c) / (2.0 * theta * s);
  const double dbeta = -2.0 / (theta * theta * theta) + (1.0 + c) * (theta + s) / (2.0 * theta * theta * s * s);
  dbeta_over_theta = dbeta / theta;
}

/// tasks._jl_inv_rows: J_l^-1(phi) = I - 1/2 [phi]x + beta [phi]x^2.
Mat3 jl_inv(const Vec3& p, double beta) {
  const double x = p[0], y = p[1], z = p[2];
  const double d = 1.0 - beta * (x * x + y * y + z * z);
  const double bxy = beta * x * y, bxz = beta * x * z, byz = beta * y * z;
  Mat3 J;
  J << d + beta * x * x, bxy + 0.5 * z, bxz - 0.5 * y,  //
      bxy - 0.5 * z, d + beta * y * y, byz + 0.5 * x,   //
      bxz + 0.5 * y, byz - 0.5 * x, d + beta * z * z;
  return J;
}

/// tasks._jl_inv_dot_apply: d/dt(J_l^-1(phi)) w along phi_dot.
Vec3 jl_inv_dot_apply(const Vec3& p, const Vec3& pd, const Vec3& w, double beta,
                      double dbeta_over_theta) {
  const double pw = p.dot(w), pp = p.dot(p);
  const double g = dbeta_over_theta * p.dot(pd);
  const Vec3 a = pd.cross(w);  // Kd w
  const Vec3 c = p.cross(w);   // K w
  const Vec3 s = p.cross(a) + pd.cross(c);
  return -0.5 * a + g * (p * pw - pp * w) + beta * s;
}

// --- LU with partial pivoting on preallocated storage (numpy.linalg.solve's LAPACK gesv) ---------

struct Lu {
  Mat a;
  std::vector<int> piv;
  explicit Lu(int n) : a(Mat::Zero(n, n)), piv(n, 0) {}
  /// P A = L U in place; false on an exactly zero pivot (numpy: LinAlgError "Singular matrix")
  bool factor(const Mat& A) {
    a = A;
    const int n = static_cast<int>(a.rows());
    for (int k = 0; k < n; ++k) {
      int p = k;
      for (int i = k + 1; i < n; ++i)
        if (std::abs(a(i, k)) > std::abs(a(p, k))) p = i;
      piv[k] = p;
      if (a(p, k) == 0.0) return false;
      if (p != k) a.row(k).swap(a.row(p));
      for (int i = k + 1; i < n; ++i) {
        a(i, k) /= a(k, k);
        for (int j = k + 1; j < n; ++j) a(i, j) -= a(i, k) * a(k, j);
      }
    }
    return true;
  }
  /// A x = b, in place
  void solve(Vec& b) const {
    const int n = static_cast<int>(a.rows());
    for (int k = 0; k < n; ++k) std::swap(b[k], b[piv[k]]);
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < i; ++j) b[i] -= a(i, j) * b[j];
    for (int i = n - 1; i >= 0; --i) {
      for (int j = i + 1; j < n; ++j) b[i] -= a(i, j) * b[j];
      b[i] /= a(i, i);
    }
  }
  /// A^T x = b, in place: U^T L^T (P x) = b
  void solve_transposed(Vec& b) const {
    const int n = static_cast<int>(a.rows());
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < i; ++j) b[i] -= a(j, i) * b[j];
      b[i] /= a(i, i);
    }
    for (int i = n - 1; i >= 0; --i)
      for (int j = i + 1; j < n; ++j) b[i] -= a(j, i) * b[j];
    for (int k = n - 1; k >= 0; --k) std::swap(b[k], b[piv[k]]);
  }
};

// --- qp.QpWorkspace -------------------------------------------------------------------------

/// One proxsuite dense QP of fixed size, warm-started every tick, with the solution check of
/// qp.QpWorkspace.check (the solver's status alone is not trusted).
struct QpWorkspace {
  pq::dense::QP<double> qp;
  int n, k;
  bool constant_g;  // g never changes (the RES-CLF-QPs): given at init only
  double primal_tol, dual_tol;
  bool initialised = false;
  bool warm_guess = false;
  RowMat last_H;
  int status = 0, iterations = 0;
  std::array<double, 4> res{};  // primal, dual, complementarity, sign
  Vec Hx, Ctz, r, Cx, d, w;

  QpWorkspace(int n_, int k_, const ControllerSpec& s, bool constant_g_)
      : qp(n_, 0, k_), n(n_), k(k_), constant_g(constant_g_),
        primal_tol(s.verify_primal_tol), dual_tol(s.verify_dual_tol),
        last_H(RowMat::Zero(n_, n_)), Hx(n_), Ctz(n_), r(n_), Cx(k_), d(2 * k_), w(2 * k_) {
    auto& st = qp.settings;
    st.eps_abs = s.eps_abs;
    st.eps_rel = s.eps_rel;
    st.max_iter = s.max_iter;
    st.max_iter_in = s.max_iter_in;
    st.check_duality_gap = s.check_duality_gap;
    st.eps_duality_gap_abs = s.eps_abs;
    st.eps_duality_gap_rel = s.eps_rel;
    st.verbose = false;
    st.compute_timings = false;
    st.initial_guess = pq::InitialGuessStatus::NO_INITIAL_GUESS;
  }

  /// QpWorkspace._run
  void run(const RowMat& H, const Vec& g, const RowMat& C, const Vec& l, const Vec& u, bool warm) {
    if (!initialised || !warm) {
      qp.settings.initial_guess = pq::InitialGuessStatus::NO_INITIAL_GUESS;
      warm_guess = false;
      qp.init(H, g, proxsuite::nullopt, proxsuite::nullopt, C, l, u);
      initialised = true;
    } else {
      if (!warm_guess) {
        qp.settings.initial_guess = pq::InitialGuessStatus::WARM_START_WITH_PREVIOUS_RESULT;
        warm_guess = true;
      }
      const bool same_H = H == last_H;
      using OptMat = proxsuite::optional<pq::dense::MatRef<double>>;  // no copy: row-major
      // the vectors go into the model here: QP::update would copy each through a temporary
      // (`model.u = u.value().eval()`, a heap allocation); the matrices it copies in place
      if (!constant_g) qp.model.g = g;
      qp.model.l = l;
      qp.model.u = u;
      qp.update(same_H ? OptMat(proxsuite::nullopt) : OptMat(H), proxsuite::nullopt,
                proxsuite::nullopt, proxsuite::nullopt, C, proxsuite::nullopt, proxsuite::nullopt);
    }
    last_H = H;
    qp.solve();
    status = static_cast<int>(qp.results.info.status);
    iterations += static_cast<int>(qp.results.info.iter);
  }

  /// QpWorkspace.check with qp._kkt: finite, primal feasible, KKT stationary within tolerance.
  bool check(const RowMat& H, const Vec& g, const RowMat& C, const Vec& l, const Vec& u) {
    const Vec& x = qp.results.x;
    const Vec& z = qp.results.z;
    constexpr double inf = std::numeric_limits<double>::infinity();
    if (!std::isfinite(x.sum() + z.sum())) {
      res = {inf, inf, inf, inf};
      return false;
    }
    Hx.noalias() = H * x;
    Ctz.noalias() = C.transpose() * z;
    r = Hx + g;
    r += Ctz;
    const double dual = r.cwiseAbs().maxCoeff();
    const double scale_d =
        1.0 + std::max({Hx.cwiseAbs().maxCoeff(), Ctz.cwiseAbs().maxCoeff(),
                        g.size() ? g.cwiseAbs().maxCoeff() : 0.0});
    double primal = 0.0, comp = 0.0, sign = 0.0;
    if (k) {
      Cx.noalias() = C * x;
      d.head(k) = u - Cx;
      d.tail(k) = Cx - l;
      primal = std::max(0.0, -d.minCoeff());
      w = d.cwiseAbs().cwiseMin(INF);
      w.head(k).array() *= z.array();
      w.tail(k).array() *= z.array();
      comp = std::max({0.0, w.head(k).maxCoeff(), -w.tail(k).minCoeff()});
      if (comp > 1e-3) {
        for (int i = 0; i < k; ++i) {
          const bool on_inf = z[i] > 0.0 ? u[i] >= INF : l[i] <= -INF;
          if (on_inf) sign = std::max(sign, std::abs(z[i]));
        }
      }
    }
    res = {primal, dual, comp, sign};
    double max_bound = 0.0;  // QpProblem.max_finite_bound
    for (int i = 0; i < k; ++i) {
      if (std::abs(l[i]) < INF) max_bound = std::max(max_bound, std::abs(l[i]));
      if (std::abs(u[i]) < INF) max_bound = std::max(max_bound, std::abs(u[i]));
    }
    const double tol_p = primal_tol * (1.0 + max_bound);
    const double tol_d = dual_tol * scale_d;
    bool ok = primal <= tol_p && dual <= tol_d && sign <= tol_d;
    if (ok && comp > tol_d) {  // row by row, against each row's own bound
      double worst = -inf;
      for (int i = 0; i < k; ++i) {
        const double bu = std::abs(u[i]) >= INF ? 1.0 : std::abs(u[i]) + 1.0;
        const double bl = std::abs(l[i]) >= INF ? 1.0 : std::abs(l[i]) + 1.0;
        worst = std::max({worst, w[i] / bu, -(w[k + i] / bl)});
      }
      ok = worst <= tol_d;
    }
    return ok;
  }

  /// QpWorkspace.solve: warm-started, verified, retried cold once; false: no verified solution
  /// (status: proxsuite's, or NOT_RUN for non-finite data).
  bool solve(const RowMat& H, const Vec& g, const RowMat& C, const Vec& l, const Vec& u) {
    iterations = 0;
    res = {0.0, 0.0, 0.0, 0.0};
    if (!std::isfinite(H.sum() + C.sum() + g.sum() + l.sum() + u.sum())) {
      status = NOT_RUN;
      return false;
    }
    const bool warm = initialised;
    run(H, g, C, l, u, true);
    bool ok = check(H, g, C, l, u);
    if (!ok && warm) {
      run(H, g, C, l, u, false);
      ok = check(H, g, C, l, u);
    }
    const bool solved = status == static_cast<int>(pq::QPSolverOutput::PROXQP_SOLVED) ||
                        status == static_cast<int>(pq::QPSolverOutput::PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE);
    if (!ok || !solved) {
      initialised = false;  // never warm-start from a rejected iterate
      return false;
    }
    return true;
  }
};

}  // namespace

// --- the controller ---------------------------------------------------------------------------

struct Kernel::Impl {
  ControllerSpec c;
  ModelEvaluator model;
  Terms t;
  int n, nb, m, N, na, ns;
  OutLayout L;
  Vec out;
  void (*probe)(int) = nullptr;
  // references (WholeBodyController._update_references)
  std::vector<Vec3> target_position;
  std::vector<Mat3> target_rotation;
  bool targets_latched = false;
  Vec q_nom;
  double theta_ref = 0.0, theta_dot_ref = 0.0, theta_ddot_ref = 0.0, tau0 = 0.0;
  long relaxation_events = 0;
  // the tick's stacked tasks (TaskStack.evaluate)
  Vec q, q_dot, e, e_dot, jdq, ref_acc, desired, a;
  Mat Jaug;
  Mat J_ori;  // J_l^-1 J_omega of an orientation task
  // eq. (17) with the null-space posture (WholeBodyController.prepare)
  Mat JJt, Xp, Jpinv;
  Eigen::LLT<Mat, Eigen::Upper> llt_m;
  Eigen::JacobiSVD<Mat> svd;
  Vec sv_inv, post, tmp_m, q_ddot0;
  bool have_pinv = false;
  // CLFs (StackClf.evaluate, ResClfQpController._clf_rows)
  Vec eta, Peta, LFeta, V, LfV, LgV, norms2, norms, ub, lga, lga_abs, row_scale;
  std::vector<char> free_row, holds;
  bool any_free = false, violated = false;
  // the solve ladder
  Vec mu, q_ddot, gamma, tau, gamma0, offset, slack, nu_r;
  Mat A_mu, Nproj, MqN;
  RowMat Hs, Cs, Hr, Cr;
  Vec gs, ls, us, gr, lr, ur;
  QpWorkspace strict, relaxed;
  Lu lu;
  Vec Wb, q_free, rowJ, lo_box, hi_box;
  // weighted QP of [8]
  Mat WJ;
  RowMat Hw, Cw;
  Vec gw, lw, uw, qd_w;
  Eigen::LLT<Mat, Eigen::Upper> llt_n;
  QpWorkspace weighted;
  // diagnostics (TickDiagnostics)
  Vec mu_diag, margin, task_error;

  Impl(const ModelSpec& ms, const ControllerSpec& cs);
  void prepare(const double* qv, const double* nu);
  void latch_references();
  void pseudo_inverse();
  void clf_rows();
  void output(int status, int solver, bool gamma_given, bool clip, int iterations, double qp_time,
              int message, int strict_status, int qp_status, const std::array<double, 4>* res);
  void safe_output(int message, int strict_status, int qp_status,
                   const std::array<double, 4>* res);
  bool within(const Vec& torques) const;
  void actuator_torques();
  int balance_feasible();  // 1 feasible, 0 not, -1 singular Mq
  void build_rows(RowMat& C, Vec& l, Vec& u, bool relaxed);
  void control_res_clf_qp();
  void control_weighted(double dt);
};

Kernel::Impl::Impl(const ModelSpec& ms, const ControllerSpec& cs)
    : c(cs), model(ms), t(model.make_terms()), n(model.n()), nb(ms.n_base), m(cs.m),
      N(static_cast<int>(cs.tasks.size())), na(static_cast<int>(cs.limits.size())),
      ns(static_cast<int>(cs.relaxed_tasks.size())),
      svd(cs.m, model.n(), Eigen::ComputeThinU | Eigen::ComputeThinV),
      strict(cs.m, static_cast<int>(cs.tasks.size() + cs.limits.size()), cs, true),
      relaxed(cs.m + static_cast<int>(cs.relaxed_tasks.size()) + model.n(),
              static_cast<int>(cs.tasks.size() + cs.limits.size()), cs, true),
      lu(model.n()),
      weighted(model.n(), static_cast<int>(cs.limits.size()), cs, false) {
  const int k = static_cast<int>(c.P.rows());
  if (c.kp.size() != m || c.kd.size() != m || c.q_nominal.size() != n || c.T.rows() != na ||
      c.T.cols() != n || c.t0.size() != na || c.P.cols() != k || c.LF.rows() != k ||
      c.PG2.rows() != k || c.PG2.cols() != m || static_cast<int>(c.eta_index.size()) != k ||
      static_cast<int>(c.task_of_mu.size()) != m || c.rates.size() != N ||
      (c.kind == WEIGHTED_QP && c.task_weights.size() != m) ||
      (c.kind == RES_CLF_QP && c.relaxation_penalties.size() != ns)) {
    throw std::invalid_argument("kernel controller: inconsistent sizes");
  }
  for (const TaskSpec& ts : c.tasks) {
    if (ts.kind != 0 && (ts.ee < 0 || ts.ee >= model.n_ee()))
      throw std::invalid_argument("kernel controller: task on an unknown end effector");
  }
  target_position.assign(model.n_ee(), Vec3::Zero());
  target_rotation.assign(model.n_ee(), Mat3::Identity());
  q_nom = c.q_nominal;
  q = Vec::Zero(n);
  q_dot = Vec::Zero(n);
  for (Vec* v : {&e, &e_dot, &jdq, &ref_acc, &desired, &a, &tmp_m, &LgV, &mu, &mu_diag, &sv_inv})
    *v = Vec::Zero(m);
  Jaug = Mat::Zero(m, n);
  J_ori = Mat::Zero(3, n);
  JJt = Mat::Zero(m, m);
  llt_m = Eigen::LLT<Mat, Eigen::Upper>(m);
  Xp = Mat::Zero(m, n);
  Jpinv = Mat::Zero(n, m);
  for (Vec* v : {&post, &q_ddot0, &q_ddot, &gamma, &gamma0, &Wb, &q_free, &rowJ, &lo_box,
                 &hi_box, &gw, &qd_w, &nu_r})
    *v = Vec::Zero(n);
  eta = Vec::Zero(k);
  Peta = Vec::Zero(k);
  LFeta = Vec::Zero(k);
  for (Vec* v : {&V, &LfV, &norms2, &norms, &ub, &lga, &lga_abs, &row_scale, &margin, &task_error})
    *v = Vec::Zero(N);
  free_row.assign(N, 0);
  holds.assign(N, 0);
  tau = Vec::Zero(na);
  offset = Vec::Zero(na);
  slack = Vec::Zero(ns);
  A_mu = Mat::Zero(n, m);
  Nproj = Mat::Zero(n, n);
  MqN = Mat::Zero(n, n);
  const int rows = N + na;
  // the strict QP: min mu^T mu (H = I, g = 0); the relaxed one adds slacks and nu (section V)
  Hs = RowMat::Identity(m, m);
  gs = Vec::Zero(m);
  Cs = RowMat::Zero(rows, m);
  ls = Vec::Zero(rows);
  us = Vec::Zero(rows);
  const int nr = m + ns + n;
  Hr = RowMat::Zero(nr, nr);
  for (int i = 0; i < m; ++i) Hr(i, i) = 1.0;
  for (int i = 0; i < ns; ++i) Hr(m + i, m + i) = c.relaxation_penalties[i];
  for (int i = 0; i < n; ++i) Hr(m + ns + i, m + ns + i) = c.posture_penalty;
  gr = Vec::Zero(nr);
  Cr = RowMat::Zero(rows, nr);
  lr = Vec::Zero(rows);
  ur = Vec::Zero(rows);
  WJ = Mat::Zero(m, n);
  Hw = RowMat::Zero(n, n);
  llt_n = Eigen::LLT<Mat, Eigen::Upper>(n);
  Cw = RowMat::Zero(na, n);
  lw = Vec::Zero(na);
  uw = Vec::Zero(na);
  // the output layout
  int at = 0;
  auto take = [&at](int size) {
    const int start = at;
    at += size;
    return start;
  };
  L.tau = take(na);
  L.gamma = take(n);
  L.q_ddot = take(n);
  L.com = take(3);
  L.scalars = take(OutLayout::n_scalars);
  L.V = take(N);
  L.margin = take(N);
  L.task_error = take(N);
  L.mu = take(m);
  L.slack = take(ns);
  L.residuals = take(4);
  L.size = at;
  out = Vec::Zero(L.size);
}

/// WholeBodyController._update_references: the first tick latches the current poses and q.
void Kernel::Impl::latch_references() {
  if (!targets_latched) {
    for (int k = 0; k < model.n_ee(); ++k) {
      target_position[k] = t.position[k];
      target_rotation[k] = t.rotation[k];
    }
    targets_latched = true;
  }
  if (!c.posture_latched) {
    q_nom = q;
    c.posture_latched = true;
  }
}

/// WholeBodyController._pseudo_inverse: J^+ = J^T (J J^T + d I)^-1 by one Cholesky solve, the
/// SVD pseudo-inverse (rcond 1e-10) when J J^T + d I is not numerically positive definite.
void Kernel::Impl::pseudo_inverse() {
  JJt.noalias() = Jaug * Jaug.transpose();
  if (c.pinv_damping > 0.0) JJt.diagonal().array() += c.pinv_damping;
  llt_m.compute(JJt);
  if (llt_m.info() == Eigen::Success) {
    Xp = Jaug;
    llt_m.solveInPlace(Xp);
    Jpinv = Xp.transpose();
  } else {  // numpy.linalg.pinv(J, rcond=1e-10)
    svd.compute(Jaug);
    const Vec& s = svd.singularValues();
    const double cutoff = 1e-10 * (s.size() ? s.maxCoeff() : 0.0);
    for (int i = 0; i < s.size(); ++i) sv_inv[i] = s[i] > cutoff ? 1.0 / s[i] : 0.0;
    Jpinv.noalias() = svd.matrixV() * sv_inv.head(s.size()).asDiagonal() * svd.matrixU().transpose();
  }
  have_pinv = true;
}

/// WholeBodyController.prepare (and TaskStack.evaluate, StackClf.evaluate).
void Kernel::Impl::prepare(const double* qv, const double* nu) {
  for (int i = 0; i < n; ++i) {
    q[i] = qv[i];
    q_dot[i] = nu[nb + i];
  }
  model.compute(qv, nu, tau0, t);
  latch_references();
  // the stacked tasks, eqs. (7)-(8) and (16)
  for (const TaskSpec& ts : c.tasks) {
    const int r = ts.row;
    if (ts.kind == 0) {  // ComAngleTask.fill
      Jaug.row(r) = t.theta_jacobian.transpose();
      e[r] = t.theta - theta_ref;
      e_dot[r] = t.theta_jacobian.dot(q_dot) - theta_dot_ref;
      jdq[r] = t.theta_jdot_qdot;
      ref_acc[r] = theta_ddot_ref;
    } else if (ts.kind == 1) {  // FramePositionTask.fill
      const int ee = ts.ee;
      for (std::size_t i = 0; i < ts.axes.size(); ++i) {
        const int ax = ts.axes[i];
        e[r + i] = t.position[ee][ax] - target_position[ee][ax];
        Jaug.row(r + i) = t.J.row(6 * ee + ax);
        e_dot[r + i] = Jaug.row(r + i).dot(q_dot);
        jdq[r + i] = t.jdot_qdot[ee][ax];
        ref_acc[r + i] = 0.0;
      }
    } else {  // FrameOrientationTask.fill (its _closed_form)
      const int ee = ts.ee;
      const Mat3 Rerr = t.rotation[ee] * target_rotation[ee].transpose();
      const Vec3 phi = log3(Rerr);
      double beta, dbeta;
      beta_of(phi.norm(), beta, dbeta);
      const Mat3 Jl = jl_inv(phi, beta);
      const Vec3 omega = t.J.middleRows<3>(6 * ee + 3) * q_dot;
      const Vec3 phi_dot = Jl * omega;
      const Vec3 dw = jl_inv_dot_apply(phi, phi_dot, omega, beta, dbeta);
      const Vec3 jd = Jl * t.jdot_qdot[ee].tail<3>() + dw;
      J_ori.noalias() = Jl * t.J.middleRows<3>(6 * ee + 3);
      for (std::size_t i = 0; i < ts.axes.size(); ++i) {
        const int ax = ts.axes[i];
        Jaug.row(r + i) = J_ori.row(ax);
        e[r + i] = phi[ax];
        e_dot[r + i] = phi_dot[ax];
        jdq[r + i] = jd[ax];
        ref_acc[r + i] = 0.0;
      }
    }
  }
  desired = ref_acc - c.kp.cwiseProduct(e) - c.kd.cwiseProduct(e_dot);
  // null-space posture: q_ddot^post = -Kp (q - q_nom) - Kd q_dot
  post = -c.posture_kp * (q - q_nom) - c.posture_kd * q_dot;
  have_pinv = false;
  if (c.kind != WEIGHTED_QP) {
    pseudo_inverse();
    // q_ddot0 = J^+ (z_ddot^des - J_dot q_dot - J post) + post
    tmp_m = desired - jdq;
    tmp_m.noalias() -= Jaug * post;
    q_ddot0 = post;
    q_ddot0.noalias() += Jpinv * tmp_m;
  }
  // CLFs, eqs. (25)-(26): eta = [e; e_dot][eta_index]
  for (int i = 0; i < eta.size(); ++i) {
    const int idx = c.eta_index[i];
    eta[i] = idx < m ? e[idx] : e_dot[idx - m];
  }
  Peta.noalias() = c.P * eta;
  LFeta.noalias() = c.LF * eta;
  V.setZero();
  LfV.setZero();
  for (int i = 0; i < eta.size(); ++i) {
    V[c.task_of_eta[i]] += eta[i] * Peta[i];
    LfV[c.task_of_eta[i]] += eta[i] * LFeta[i];
  }
  LgV.noalias() = c.PG2.transpose() * eta;
  a = desired - ref_acc;
}

/// ResClfQpController._clf_rows (with StackClf.mu_independent and scalar_holds).
void Kernel::Impl::clf_rows() {
  norms2.setZero();
  lga.setZero();
  lga_abs.setZero();
  for (int j = 0; j < m; ++j) {
    const int i = c.task_of_mu[j];
    norms2[i] += LgV[j] * LgV[j];
    lga[i] += LgV[j] * a[j];
    lga_abs[i] += std::abs(LgV[j] * a[j]);
  }
  any_free = violated = false;
  for (int i = 0; i < N; ++i) {
    norms[i] = std::sqrt(norms2[i]);
    ub[i] = -c.rates[i] * V[i] - LfV[i] - lga[i];
    free_row[i] = norms[i] <= c.lgv_noise[i] * std::sqrt(std::max(V[i], 0.0));
    any_free = any_free || free_row[i];
  }
  for (int i = 0; i < N; ++i) {
    holds[i] = any_free && ub[i] >= -(c.ub_noise[i] * V[i] + c.gamma_k[i] * lga_abs[i]);
    if (free_row[i] && !holds[i]) violated = true;
  }
}

bool Kernel::Impl::within(const Vec& torques) const {
  for (int i = 0; i < na; ++i)
    if (std::abs(torques[i]) > c.limits[i]) return false;
  return true;
}

/// TorqueLimits.actuator_torques: tau = T Gamma + t0 tau0 (eq. 3).
void Kernel::Impl::actuator_torques() {
  tau.noalias() = c.T * gamma;
  if (tau0 != 0.0) tau += c.t0 * tau0;
}

/// WholeBodyController._output, and what TickDiagnostics computes from it.
void Kernel::Impl::output(int status, int solver, bool gamma_given, bool clip, int iterations,
                          double qp_time, int message, int strict_status, int qp_status,
                          const std::array<double, 4>* res) {
  if (!gamma_given) {
    gamma = t.kappa_h;
    gamma.noalias() += t.Mq * q_ddot;
  }
  actuator_torques();
  if (clip) tau = tau.cwiseMax(-c.limits).cwiseMin(c.limits);
  bool non_finite = false;
  if (!std::isfinite(tau.sum() + q_ddot.sum())) {
    tau.setZero();
    gamma.setZero();
    q_ddot.setZero();
    status = ERROR;
    non_finite = true;
  }
  // TickDiagnostics: mu (eq. 19), per task V_eps, V_dot + c V at mu, |e|
  mu_diag = jdq - desired;
  mu_diag.noalias() += Jaug * q_ddot;
  margin.setZero();  // L_G V (a + mu) per task, then L_F V + that + c V (StackClfEvaluation.margins)
  task_error.setZero();
  for (int j = 0; j < m; ++j) {
    const int i = c.task_of_mu[j];
    margin[i] += LgV[j] * (a[j] + mu_diag[j]);
    task_error[i] += e[j] * e[j];
  }
  margin = LfV + margin + c.rates.cwiseProduct(V);
  task_error = task_error.cwiseSqrt();
  out.segment(L.tau, na) = tau;
  out.segment(L.gamma, n) = gamma;
  out.segment(L.q_ddot, n) = q_ddot;
  out.segment(L.com, 3) = t.com;
  double* s = out.data() + L.scalars;
  s[0] = status;
  s[1] = solver;
  s[2] = iterations;
  s[3] = strict_status;
  s[4] = qp_status;
  s[5] = message;
  s[6] = non_finite;
  s[7] = qp_time;
  s[8] = t.theta;
  s[9] = t.theta_jacobian.dot(q_dot);
  out.segment(L.V, N) = V;
  out.segment(L.margin, N) = margin;
  out.segment(L.task_error, N) = task_error;
  out.segment(L.mu, m) = mu_diag;
  if (status == RELAXED)
    out.segment(L.slack, ns) = slack;
  else
    out.segment(L.slack, ns).setZero();
  for (int i = 0; i < 4; ++i) out[L.residuals + i] = res ? (*res)[i] : 0.0;
}

/// WholeBodyController.safe_output: eq. (17) (mu = 0) saturated to the limits.
void Kernel::Impl::safe_output(int message, int strict_status, int qp_status,
                               const std::array<double, 4>* res) {
  if (!have_pinv) {  // the weighted QP needs eq. (17) only here
    pseudo_inverse();
    tmp_m = desired - jdq;
    tmp_m.noalias() -= Jaug * post;
    q_ddot0 = post;
    q_ddot0.noalias() += Jpinv * tmp_m;
  }
  q_ddot = q_ddot0;
  output(ERROR, NO_SOLVER, false, true, 0, 0.0, message, strict_status, qp_status, res);
}

/// ResClfQpController.balance_feasible: is there a Gamma within the torque limits that
/// satisfies the balance CLF row?  (exact LP on the limits' box in Gamma)
int Kernel::Impl::balance_feasible() {
  const int i = c.balance_task;
  if (free_row[i]) return holds[i] ? 1 : 0;
  const TaskSpec& ts = c.tasks[i];
  const int r = ts.row, dim = ts.dim;
  // row = L_G V of the task, ub = -c V - L_F V - L_G V a (ClfEvaluation.constraint)
  double lg_a = 0.0;
  for (int j = 0; j < dim; ++j) lg_a += LgV[r + j] * a[r + j];
  const double ubi = -c.rates[i] * V[i] - LfV[i] - lg_a;
  rowJ.noalias() = Jaug.middleRows(r, dim).transpose() * LgV.segment(r, dim);
  if (!lu.factor(t.Mq)) return -1;  // numpy.linalg.solve: LinAlgError
  Wb = rowJ;
  lu.solve_transposed(Wb);  // c = row J Mq^-1
  q_free = -t.kappa_h;
  lu.solve(q_free);
  double off = 0.0;
  for (int j = 0; j < dim; ++j)
    off += LgV[r + j] * (Jaug.row(r + j).dot(q_free) + jdq[r + j] - desired[r + j]);
  // TorqueLimits.gamma_box and min_over_limits
  lo_box.setConstant(-std::numeric_limits<double>::infinity());
  hi_box.setConstant(std::numeric_limits<double>::infinity());
  for (int row = 0; row < na; ++row) {
    const double off_r = c.t0[row] * tau0;
    int nz = 0, col = -1;
    for (int j = 0; j < n; ++j)
      if (c.T(row, j) != 0.0) {
        ++nz;
        col = j;
      }
    if (nz != 1) {
      if (nz == 0 && std::abs(off_r) <= c.limits[row]) continue;
      return 1;  // not a box: let the QP decide
    }
    const double tt = c.T(row, col);
    const double lo = (-c.limits[row] - off_r) / tt, hi = (c.limits[row] - off_r) / tt;
    lo_box[col] = std::max(lo_box[col], std::min(lo, hi));
    hi_box[col] = std::min(hi_box[col], std::max(lo, hi));
  }
  double best = 0.0;
  for (int j = 0; j < n; ++j) {
    if (lo_box[j] > hi_box[j]) return 0;  // the limits themselves are infeasible
    best += std::min(Wb[j] * lo_box[j], Wb[j] * hi_box[j]);
  }
  return best + off <= ubi + 1e-9 * std::max(1.0, std::abs(ubi)) ? 1 : 0;
}

/// ResClfQpController.build_problem: CLF rows of eq. (28) scaled to unit norm, torque rows.
void Kernel::Impl::build_rows(RowMat& C, Vec& l, Vec& u, bool with_slack) {
  C.topRows(N).setZero();
  // torque rows: Gamma = gamma0 + Mq J^+ mu (+ Mq N nu, relaxed)
  C.block(N, 0, na, m).noalias() = c.T * A_mu;
  if (with_slack) C.block(N, m + ns, na, n).noalias() = c.T * MqN;
  offset.noalias() = c.T * gamma0;
  if (tau0 != 0.0) offset += c.t0 * tau0;
  l.tail(na) = -c.limits - offset;
  u.tail(na) = c.limits - offset;
  for (int i = 0; i < N; ++i) row_scale[i] = any_free && free_row[i] ? 1.0 : 1.0 / norms[i];
  for (int j = 0; j < m; ++j) {
    const int i = c.task_of_mu[j];
    C(i, j) = any_free && free_row[i] ? 0.0 : LgV[j] * row_scale[i];
  }
  for (int i = 0; i < N; ++i) {
    l[i] = -INF;
    u[i] = any_free && free_row[i] && holds[i] ? INF : ub[i] * row_scale[i];
  }
  if (with_slack)
    for (int k = 0; k < ns; ++k) C(c.relaxed_tasks[k], m + k) = -1.0;
}

/// ResClfQpController._control: closed form, strict QP, relaxation, safe output.
void Kernel::Impl::control_res_clf_qp() {
  const double t_solve = now_s();
  clf_rows();
  if (!violated) {  // ResClfQpController.min_norm_solution
    for (int j = 0; j < m; ++j) {
      const int i = c.task_of_mu[j];
      double scale;
      if (any_free)
        scale = ub[i] < 0.0 && !free_row[i] ? ub[i] / norms2[i] : 0.0;
      else
        scale = std::min(ub[i], 0.0) / norms2[i];
      mu[j] = LgV[j] * scale;
    }
    q_ddot = q_ddot0;
    q_ddot.noalias() += Jpinv * mu;
    gamma = t.kappa_h;
    gamma.noalias() += t.Mq * q_ddot;
    actuator_torques();
    if (within(tau)) {
      output(OK, CLOSED_FORM, true, false, 0, now_s() - t_solve, NO_MESSAGE, 0, 0, nullptr);
      return;
    }
  }
  A_mu.noalias() = t.Mq * Jpinv;
  gamma0 = t.kappa_h;
  gamma0.noalias() += t.Mq * q_ddot0;
  build_rows(Cs, ls, us, false);
  int strict_status = MU_INDEPENDENT_ROW_VIOLATED;
  bool ok = false;
  if (!violated) {
    ok = strict.solve(Hs, gs, Cs, ls, us);
    strict_status = strict.status;
  }
  if (ok) {
    mu = strict.qp.results.x;
    q_ddot = q_ddot0;
    q_ddot.noalias() += Jpinv * mu;
    gamma = t.kappa_h;
    gamma.noalias() += t.Mq * q_ddot;
    output(OK, PROXSUITE, true, false, strict.iterations, now_s() - t_solve, NO_MESSAGE, 0, 0,
           nullptr);
    return;
  }
  ++relaxation_events;
  const int feasible = balance_feasible();
  if (feasible < 0) {
    safe_output(SINGULAR, strict_status, 0, nullptr);
    return;
  }
  if (!feasible) {
    safe_output(BALANCE_INFEASIBLE, strict_status, 0, nullptr);
    return;
  }
  Nproj.noalias() = -Jpinv * Jaug;
  Nproj.diagonal().array() += 1.0;
  MqN.noalias() = t.Mq * Nproj;
  build_rows(Cr, lr, ur, true);
  if (!relaxed.solve(Hr, gr, Cr, lr, ur)) {
    safe_output(RELAXED_FAILED, strict_status, relaxed.status, &relaxed.res);
    return;
  }
  const Vec& x = relaxed.qp.results.x;
  for (int k = 0; k < ns; ++k) slack[k] = x[m + k] / row_scale[c.relaxed_tasks[k]];
  mu = x.head(m);
  nu_r = x.tail(n);
  q_ddot = q_ddot0;
  q_ddot.noalias() += Jpinv * mu;
  q_ddot.noalias() += Nproj * nu_r;
  gamma = t.kappa_h;
  gamma.noalias() += t.Mq * q_ddot;
  output(RELAXED, PROXSUITE, true, false, relaxed.iterations, now_s() - t_solve, STRICT_FAILED,
         strict_status, 0, nullptr);
}

/// WeightedQpController._control: the unconstrained optimum when within the limits, else the QP.
void Kernel::Impl::control_weighted(double dt) {
  const double t_solve = now_s();
  // WeightedQpController.cost
  WJ.noalias() = c.task_weights.asDiagonal() * Jaug;
  Hw.noalias() = Jaug.transpose() * WJ;
  Hw.diagonal().array() += c.w_posture + c.w_speed * dt * dt + c.w_reg;
  tmp_m = jdq - desired;
  gw.noalias() = WJ.transpose() * tmp_m;
  gw -= c.w_posture * post;
  gw += (c.w_speed * dt) * q_dot;
  llt_n.compute(Hw);
  if (llt_n.info() == Eigen::Success) {
    qd_w = -gw;
    llt_n.solveInPlace(qd_w);
    q_ddot = qd_w;
    gamma = t.kappa_h;
    gamma.noalias() += t.Mq * q_ddot;
    actuator_torques();
    if (within(tau)) {
      output(OK, CLOSED_FORM, true, false, 0, now_s() - t_solve, NO_MESSAGE, 0, 0, nullptr);
      return;
    }
  }
  // TorqueLimits.inequalities: |T (Mq q_ddot + kappa_h) + t0 tau0| <= u_m
  Cw.noalias() = c.T * t.Mq;
  offset.noalias() = c.T * t.kappa_h;
  offset += c.t0 * tau0;
  lw = -c.limits - offset;
  uw = c.limits - offset;
  if (!weighted.solve(Hw, gw, Cw, lw, uw)) {
    safe_output(QP_FAILED, 0, weighted.status, &weighted.res);
    return;
  }
  q_ddot = weighted.qp.results.x;
  output(OK, PROXSUITE, false, false, weighted.iterations, now_s() - t_solve, NO_MESSAGE, 0, 0,
         nullptr);
}

// --- Kernel ---------------------------------------------------------------------------------

Kernel::Kernel(const ModelSpec& model, const ControllerSpec& controller)
    : impl_(new Impl(model, controller)) {}

Kernel::~Kernel() = default;

int Kernel::tick(const double* q, const double* nu, double x, double psi, double theta_ref,
                 double theta_dot_ref, double theta_ddot_ref, double tau0, double dt) {
  Impl& I = *impl_;
  // WholeBodyController.step: a non-finite observation is answered without the model
  double total = 0.0;
  for (int i = 0; i < I.n; ++i) total += q[i];
  for (int i = 0; i < I.nb + I.n; ++i) total += nu[i];
  total += x + psi + theta_ref + theta_dot_ref + theta_ddot_ref + tau0;
  if (!std::isfinite(total)) return NON_FINITE_OBSERVATION;
  if (I.probe) I.probe(0);
  I.theta_ref = theta_ref;
  I.theta_dot_ref = theta_dot_ref;
  I.theta_ddot_ref = theta_ddot_ref;
  I.tau0 = tau0;
  I.prepare(q, nu);
  switch (I.c.kind) {
    case PSEUDO_INVERSE:  // PseudoInverseController._control: eq. (17)
      I.q_ddot = I.q_ddot0;
      I.output(OK, NO_SOLVER, false, false, 0, 0.0, NO_MESSAGE, 0, 0, nullptr);
      break;
    case RES_CLF_QP:
      I.control_res_clf_qp();
      break;
    default:
      I.control_weighted(dt);
  }
  if (I.probe) I.probe(1);
  return static_cast<int>(I.out[I.L.scalars]);
}

void Kernel::latch(const double* q, const double* nu) {
  Impl& I = *impl_;
  if (I.targets_latched && I.c.posture_latched) return;
  for (int i = 0; i < I.n; ++i) I.q[i] = q[i];
  I.model.compute(q, nu, 0.0, I.t);
  I.latch_references();
}

void Kernel::set_target(int ee, const Vec3& position, const Mat3& rotation) {
  if (ee < 0 || ee >= static_cast<int>(impl_->target_position.size()))
    throw std::invalid_argument("unknown end effector index");
  impl_->target_position[ee] = position;
  impl_->target_rotation[ee] = rotation;
}

Mat4 Kernel::target(int ee) const {
  if (ee < 0 || ee >= static_cast<int>(impl_->target_position.size()))
    throw std::invalid_argument("unknown end effector index");
  Mat4 T = Mat4::Identity();
  T.topLeftCorner<3, 3>() = impl_->target_rotation[ee];
  T.topRightCorner<3, 1>() = impl_->target_position[ee];
  return T;
}

bool Kernel::targets_latched() const { return impl_->targets_latched; }
const Vec& Kernel::q_nominal() const { return impl_->q_nom; }
Vec& Kernel::out() { return impl_->out; }
const OutLayout& Kernel::layout() const { return impl_->L; }
int Kernel::n() const { return impl_->n; }
int Kernel::n_q() const { return impl_->n; }
int Kernel::n_nu() const { return impl_->nb + impl_->n; }
long Kernel::relaxation_events() const { return impl_->relaxation_events; }
void Kernel::set_probe(void (*probe)(int)) { impl_->probe = probe; }

}  // namespace wip_kernel
