// The whole-body controller tick of wip_wbc, compiled (see docs/compiled_tick.md).
//
// One call of Kernel::tick does what wip_wbc.controllers does in Python for one observation:
// the model terms of eqs. (1)-(5) and (7)-(8) (model.cpp, on Pinocchio), the task errors and
// Jacobians of eqs. (7)-(16), the stacking of eq. (17), the CLFs of eqs. (24)-(27), and the
// controller's solve ladder with the torque mapping of eq. (3) (controller.cpp, on proxsuite).
// Everything a tick touches is allocated by the constructors.  The Python reference stays the
// specification: every block below names the Python function it mirrors.
//
// This header includes neither Pinocchio nor proxsuite, so each of the three translation units
// (model.cpp, controller.cpp, binding.cpp) compiles on its own and in parallel.
#pragma once

#include <Eigen/Core>

#include <array>
#include <memory>
#include <string>
#include <vector>

namespace wip_kernel {

using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;  // column-major
using Vec3 = Eigen::Vector3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat3 = Eigen::Matrix3d;
using Mat4 = Eigen::Matrix4d;

/// The robot as wip_wbc.model.FullBodyModel has it, joint by joint from its Pinocchio model
/// (types, parents, placements and the current inertias, an attached payload included).  The
/// composite root joint [PX, PY, RZ, RY] (planar [PX, RY]) becomes a chain of those joints with
/// massless links between them: the same tree, q and v, and Pinocchio's algorithms allocate
/// no memory on it (they do on a composite joint, whose motion subspace is dynamic-size).
struct ModelSpec {
  bool planar = false;
  int nq = 0;                            // tree sizes (checked)
  int nv_full = 0;
  // the Python model's joints 2 ... njoints - 1 (0 is the universe, 1 the composite root)
  std::vector<std::string> joint_names;
  std::vector<std::string> joint_types;  // JointModel shortname: RX RY RZ RUBX RUBY RUBZ
                                         // RevoluteUnaligned
  std::vector<int> joint_parents;        // Python joint indices
  Mat joint_axes;                        // per joint, the axis of an unaligned joint
  Mat joint_placements;                  // per joint: R (row-major 9), p (3) in its parent
  Mat inertias;             // every Python joint: mass, lever (3), inertia about the COM (9)
  Vec3 gravity = Vec3(0.0, 0.0, -9.81);
  Vec q_neutral;            // pin.neutral: the root at 0 (the world is frame 0)
  int pitch_q = 0;          // q1 in the tree's q and v
  int pitch_v = 0;
  std::vector<int> body_q;  // q2 ... qn in the tree's q and v
  std::vector<int> body_v;
  int y0_index = -1;        // the y0 row of v (3-D only): S_dot nu = x_dot psi_dot there
  int n_base = 2;           // wheel-level coordinates of nu before q1 (1 planar)
  double wheel_radius = 0.0;
  Mat S;                    // v = S nu at psi = 0 (projection.Projection.S)
  std::vector<int> ee_joints;  // end-effector frames: Python parent joint and placement (12)
  Mat ee_placements;
  std::vector<int> q_cols;     // the q_dot columns of v: [q1, q2 ... qn]
};

/// ModelTerms of one state (wip_wbc.model.ModelTerms, what the controllers use of it).
struct Terms {
  Mat block;      // [M | H] of eq. (1), nv x (nv + 1)
  Mat Mq;         // eq. (4), n x n
  Vec kappa_h;    // eq. (4), n
  Mat J;          // (6 n_ee + 3) x n: [linear; angular] per end effector, then the COM's
  std::vector<Mat3> rotation;  // per end effector, in frame 0
  std::vector<Vec3> position;
  std::vector<Vec6> jdot_qdot;  // classical acceleration at q_ddot = 0 (eq. 8)
  Vec3 com = Vec3::Zero();      // whole-body COM in frame 0 [m]
  double theta = 0.0;           // eq. (5)
  double theta_jdot_qdot = 0.0;
  Vec theta_jacobian;           // d theta / d q, n
};

/// Pinocchio evaluation of Terms (model.cpp: FullBodyModel.compute with Projection).
class ModelEvaluator {
 public:
  explicit ModelEvaluator(const ModelSpec& spec);
  ~ModelEvaluator();
  ModelEvaluator(const ModelEvaluator&) = delete;
  ModelEvaluator& operator=(const ModelEvaluator&) = delete;
  /// Terms at (q, nu) with tau0 in kappa_h; q has n entries, nu n_base + n.
  void compute(const double* q, const double* nu, double tau0, Terms& terms);
  Terms make_terms() const;
  int n() const { return n_; }
  int n_ee() const { return n_ee_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  int n_ = 0;
  int n_ee_ = 0;
};

/// One task of the stack (wip_wbc.tasks): 0 ComAngleTask, 1 FramePositionTask,
/// 2 FrameOrientationTask.
struct TaskSpec {
  int kind = 0;
  int ee = -1;             // end-effector index (frame tasks)
  std::vector<int> axes;   // controlled axes / rotation-vector components
  int row = 0;             // first row in the stacked arrays
  int dim = 1;             // rows
};

enum ControllerKind { PSEUDO_INVERSE = 0, RES_CLF_QP = 1, WEIGHTED_QP = 2 };

/// Everything the controllers build once (controllers/, clf.py, limits.py, qp.py), handed over by
/// wip_wbc.compiled so that the numbers come from the Python reference.
struct ControllerSpec {
  int kind = RES_CLF_QP;
  std::vector<TaskSpec> tasks;
  int m = 0;                   // stacked task dimension
  Vec kp, kd;                  // per row (kd = 0 for relative degree 1), eq. (16)
  double posture_kp = 0.0, posture_kd = 0.0;
  Vec q_nominal;               // null-space posture (latched on the first tick unless given)
  bool posture_latched = false;
  double pinv_damping = 0.0;
  // CLFs (clf.StackClf): V, L_F V, L_G V of eqs. (25)-(26), round-off bounds
  Mat P, LF, PG2;
  std::vector<int> eta_index;  // eta = [e; e_dot][eta_index]
  std::vector<int> task_of_eta, task_of_mu;
  Vec rates, lgv_noise, ub_noise, gamma_k;
  // torque limits (limits.TorqueLimits): tau = T Gamma + t0 tau0, |tau| <= limits
  Mat T;
  Vec t0, limits;
  // RES-CLF-QP
  int balance_task = 0;
  std::vector<int> relaxed_tasks;  // task indices, highest priority first
  Vec relaxation_penalties;        // per relaxed task
  double posture_penalty = 0.0;
  // weighted QP of [8]
  Vec task_weights;                // per row
  double w_posture = 0.0, w_speed = 0.0, w_reg = 0.0;
  // proxsuite and the verification (qp.QpSettings)
  double eps_abs = 1e-9, eps_rel = 0.0;
  int max_iter = 50, max_iter_in = 50;
  bool check_duality_gap = true;
  double verify_primal_tol = 1e-6, verify_dual_tol = 1e-6;
};

/// Where a tick's results sit in Kernel::out (all doubles; the codes are small integers).
struct OutLayout {
  int tau = 0, gamma = 0, q_ddot = 0, com = 0;
  // scalars, contiguous: status, solver, iterations, strict QP status, relaxed/weighted QP
  // status, message kind, non-finite flag, qp time [s], theta, theta_dot
  int scalars = 0;
  static constexpr int n_scalars = 10;
  int V = 0, margin = 0, task_error = 0, mu = 0, slack = 0;
  int residuals = 0;  // primal, dual, complementarity, sign of the failed QP (message)
  int size = 0;
};

enum Status { OK = 0, RELAXED = 1, ERROR = 2 };
enum Solver { NO_SOLVER = 0, CLOSED_FORM = 1, PROXSUITE = 2 };
/// Message kinds of an output (the text is built in Python, as the reference words it).
enum Message {
  NO_MESSAGE = 0,
  STRICT_FAILED = 1,          // "strict QP: S" (RELAXED)
  BALANCE_INFEASIBLE = 2,     // "strict QP: S; balance CLF infeasible within torque limits"
  RELAXED_FAILED = 3,         // "strict QP: S; relaxed QP: R"
  QP_FAILED = 4,              // "NoSolutionFound: ..." (weighted QP)
  SINGULAR = 5,               // "LinAlgError: Singular matrix"
};
/// QP status codes beyond proxsuite's QPSolverOutput values (>= 0).
constexpr int MU_INDEPENDENT_ROW_VIOLATED = -1;
constexpr int NOT_RUN = -2;  // QP data not finite
/// Kernel::tick's return value for a non-finite observation (nothing computed).
constexpr int NON_FINITE_OBSERVATION = -1;

/// The compiled controller (controller.cpp).
class Kernel {
 public:
  Kernel(const ModelSpec& model, const ControllerSpec& controller);
  ~Kernel();
  Kernel(const Kernel&) = delete;
  Kernel& operator=(const Kernel&) = delete;
  /// One tick (WholeBodyController.step after its observation checks): returns the status, or
  /// NON_FINITE_OBSERVATION.  Results in out() (layout()).
  int tick(const double* q, const double* nu, double x, double psi, double theta_ref,
           double theta_dot_ref, double theta_ddot_ref, double tau0, double dt);
  /// Evaluate the model at (q, nu) and latch the targets and posture if not yet latched (what
  /// the reference's first tick does before it applies an observation's hand targets).
  void latch(const double* q, const double* nu);
  void set_target(int ee, const Vec3& position, const Mat3& rotation);
  Mat4 target(int ee) const;
  bool targets_latched() const;
  const Vec& q_nominal() const;
  Vec& out();
  const OutLayout& layout() const;
  int n() const;
  int n_q() const;   // len(q)
  int n_nu() const;  // len(nu)
  long relaxation_events() const;
  /// Called with 0 when a tick's computation starts and 1 when it ends (tests count the heap
  /// allocations in between); null (the default) calls nothing.
  void set_probe(void (*probe)(int));

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace wip_kernel
