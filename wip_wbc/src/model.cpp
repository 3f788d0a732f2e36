// Model terms on Pinocchio: wip_wbc.model.FullBodyModel.compute and wip_wbc.projection, in C++.
// Eqs. (1)-(5) and (7)-(8); the same Pinocchio calls in the same order as the Python reference.
#include "kernel.hpp"

#include <pinocchio/algorithm/center-of-mass.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/multibody/joint.hpp>

#include <cmath>
#include <stdexcept>

namespace wip_kernel {

namespace {

pinocchio::SE3 placement(const Mat& rows, int k) {
  Mat3 R;
  R << rows(k, 0), rows(k, 1), rows(k, 2), rows(k, 3), rows(k, 4), rows(k, 5), rows(k, 6),
      rows(k, 7), rows(k, 8);
  return pinocchio::SE3(R, Vec3(rows(k, 9), rows(k, 10), rows(k, 11)));
}

pinocchio::Inertia inertia(const Mat& rows, int k) {
  Mat3 I;
  I << rows(k, 4), rows(k, 5), rows(k, 6), rows(k, 7), rows(k, 8), rows(k, 9), rows(k, 10),
      rows(k, 11), rows(k, 12);
  return pinocchio::Inertia(rows(k, 0), Vec3(rows(k, 1), rows(k, 2), rows(k, 3)),
                            pinocchio::Symmetric3(I));
}

pinocchio::JointModel joint_model(const std::string& type, const Vec3& axis) {
  if (type == "JointModelRX") return pinocchio::JointModelRX();
  if (type == "JointModelRY") return pinocchio::JointModelRY();
  if (type == "JointModelRZ") return pinocchio::JointModelRZ();
  if (type == "JointModelRUBX") return pinocchio::JointModelRUBX();
  if (type == "JointModelRUBY") return pinocchio::JointModelRUBY();
  if (type == "JointModelRUBZ") return pinocchio::JointModelRUBZ();
  if (type == "JointModelRevoluteUnaligned") return pinocchio::JointModelRevoluteUnaligned(axis);
  throw std::invalid_argument("kernel model: joint type " + type + " is not supported");
}

}  // namespace

struct ModelEvaluator::Impl {
  ModelSpec spec;
  pinocchio::Model model;
  std::unique_ptr<pinocchio::Data> data;
  std::vector<pinocchio::JointIndex> ee_joint;
  std::vector<pinocchio::SE3> ee_placement;
  Vec q_full, v_full, v_rel, a_zero;
  Mat S_ext;  // [S | S_dot nu], nv_full x (nv + 1)
  Mat St;     // S^T
  Mat X;      // M_full [S | S_dot nu] + [0 | h_full]
  Mat J_all;  // frame Jacobians and the COM's, all v columns
  Eigen::Matrix<double, 6, Eigen::Dynamic> J_frame;
  Mat reduced;  // [Mq | kappa_h]
  Mat solved;   // [wheel_acc_map | wheel_acc_offset]
  Mat rhs;      // block[:3, 2:] (3-D elimination)
};

ModelEvaluator::ModelEvaluator(const ModelSpec& spec) : impl_(new Impl) {
  Impl& I = *impl_;
  I.spec = spec;
  pinocchio::Model& m = I.model;
  const int n_joints = static_cast<int>(spec.joint_types.size());
  if (static_cast<int>(spec.joint_names.size()) != n_joints ||
      static_cast<int>(spec.joint_parents.size()) != n_joints ||
      spec.joint_axes.rows() != n_joints || spec.joint_placements.rows() != n_joints ||
      spec.joint_placements.cols() != 12 || spec.inertias.rows() != n_joints + 2 ||
      spec.inertias.cols() != 13 || spec.ee_placements.rows() != static_cast<int>(spec.ee_joints.size())) {
    throw std::invalid_argument("kernel model: inconsistent joint description");
  }
  // FullBodyModel.__init__'s root [PX, PY, RZ, RY] (planar [PX, RY]), as a chain
  pinocchio::JointIndex root = m.addJoint(0, pinocchio::JointModelPX(), pinocchio::SE3::Identity(), "root_x");
  if (!spec.planar) {
    root = m.addJoint(root, pinocchio::JointModelPY(), pinocchio::SE3::Identity(), "root_y");
    root = m.addJoint(root, pinocchio::JointModelRZ(), pinocchio::SE3::Identity(), "root_yaw");
  }
  root = m.addJoint(root, pinocchio::JointModelRY(), pinocchio::SE3::Identity(), "root_pitch");
  m.inertias[root] = inertia(spec.inertias, 1);  // the base link's
  const int shift = static_cast<int>(root) - 1;  // Python joint k >= 2 is joint k + shift here
  auto index = [shift, root](int python_joint) {
    return python_joint == 1 ? root : static_cast<pinocchio::JointIndex>(python_joint + shift);
  };
  for (int k = 0; k < n_joints; ++k) {
    const int parent = spec.joint_parents[k];
    if (parent < 1 || parent >= k + 2) throw std::invalid_argument("kernel model: bad parent");
    const pinocchio::JointIndex j =
        m.addJoint(index(parent), joint_model(spec.joint_types[k], spec.joint_axes.row(k).transpose()),
                   placement(spec.joint_placements, k), spec.joint_names[k]);
    m.inertias[j] = inertia(spec.inertias, k + 2);
  }
  if (m.nq != spec.nq || m.nv != spec.nv_full) {
    throw std::invalid_argument("kernel model: the tree's sizes differ from the Python model's");
  }
  m.gravity.linear(spec.gravity);
  m.gravity.angular(Vec3::Zero());
  for (std::size_t k = 0; k < spec.ee_joints.size(); ++k) {
    I.ee_joint.push_back(index(spec.ee_joints[k]));
    I.ee_placement.push_back(placement(spec.ee_placements, static_cast<int>(k)));
  }
  I.data.reset(new pinocchio::Data(m));
  const int nv_full = m.nv;
  const int nv = static_cast<int>(spec.S.cols());
  n_ = static_cast<int>(spec.q_cols.size());
  n_ee_ = static_cast<int>(spec.ee_joints.size());
  if (spec.q_neutral.size() != m.nq || spec.S.rows() != nv_full || nv != spec.n_base + n_) {
    throw std::invalid_argument("kernel model: inconsistent projection sizes");
  }
  I.q_full = spec.q_neutral;
  I.v_full = Vec::Zero(nv_full);
  I.v_rel = Vec::Zero(nv_full);
  I.a_zero = Vec::Zero(nv_full);
  I.S_ext = Mat::Zero(nv_full, nv + 1);
  I.S_ext.leftCols(nv) = spec.S;
  I.St = spec.S.transpose();
  I.X = Mat::Zero(nv_full, nv + 1);
  I.J_all = Mat::Zero(6 * n_ee_ + 3, nv_full);
  I.J_frame = Eigen::Matrix<double, 6, Eigen::Dynamic>::Zero(6, nv_full);
  I.reduced = Mat::Zero(n_, n_ + 1);
  I.solved = Mat::Zero(spec.n_base, n_ + 1);
  I.rhs = Mat::Zero(3, n_ + 1);
}

ModelEvaluator::~ModelEvaluator() = default;

Terms ModelEvaluator::make_terms() const {
  const int nv = impl_->spec.n_base + n_;
  Terms t;
  t.block = Mat::Zero(nv, nv + 1);
  t.Mq = Mat::Zero(n_, n_);
  t.kappa_h = Vec::Zero(n_);
  t.J = Mat::Zero(6 * n_ee_ + 3, n_);
  t.rotation.assign(n_ee_, Mat3::Identity());
  t.position.assign(n_ee_, Vec3::Zero());
  t.jdot_qdot.assign(n_ee_, Vec6::Zero());
  t.theta_jacobian = Vec::Zero(n_);
  return t;
}

void ModelEvaluator::compute(const double* q, const double* nu_data, double tau0, Terms& t) {
  Impl& I = *impl_;
  const ModelSpec& s = I.spec;
  const pinocchio::Model& m = I.model;
  pinocchio::Data& d = *I.data;
  const int n = n_, nb = s.n_base, nv = nb + n;
  Eigen::Map<const Vec> nu(nu_data, nv);
  // FullBodyModel._fill: root zeroed except q1; v_full = S nu; v_rel = the body rates only
  I.q_full[s.pitch_q] = q[0];
  for (int k = 0; k + 1 < n; ++k) I.q_full[s.body_q[k]] = q[k + 1];
  I.v_full.noalias() = s.S * nu;
  I.v_rel[s.pitch_v] = nu[nb];
  for (int k = 0; k + 1 < n; ++k) I.v_rel[s.body_v[k]] = nu[nb + 1 + k];

  // eq. (1): M_full (upper triangle from crba, mirrored), h_full at v = S nu
  pinocchio::crba(m, d, I.q_full);
  d.M.triangularView<Eigen::StrictlyLower>() = d.M.transpose();
  pinocchio::nonLinearEffects(m, d, I.q_full, I.v_full);
  // Projection.project: [M | H] = S^T (M_full [S | S_dot nu] + [0 | h_full])
  if (s.y0_index >= 0) I.S_ext(s.y0_index, nv) = nu[0] * nu[1];
  I.X.noalias() = d.M * I.S_ext;
  I.X.col(nv) += d.nle;
  t.block.noalias() = I.St * I.X;

  // Projection.eliminate_wheels: eq. (3) -> eq. (4)
  const double R = s.wheel_radius;
  const Mat& B = t.block;
  if (nb == 1) {
    const double pivot = -(R * B(0, 0) + B(1, 0));
    for (int c = 0; c <= n; ++c) I.solved(0, c) = (R * B(0, c + 1) + B(1, c + 1)) / pivot;
  } else {
    const double a = R * B(0, 0) + B(2, 0), b = R * B(0, 1) + B(2, 1);
    const double c = B(1, 0), dd = B(1, 1);
    const double inv = 1.0 / (a * dd - b * c);
    Eigen::Matrix<double, 2, 3> W;
    W << -dd * inv * R, b * inv, -dd * inv, c * inv * R, -a * inv, c * inv;
    I.rhs = B.block(0, 2, 3, n + 1);
    I.solved.noalias() = W * I.rhs;
    if (tau0 != 0.0) {  // the psi row minus tau0
      I.solved(0, n) -= b * inv * tau0;
      I.solved(1, n) += a * inv * tau0;
    }
  }
  I.reduced = B.block(nb, nb, n, n + 1);
  I.reduced.noalias() += B.block(nb, 0, n, nb) * I.solved;
  t.Mq = I.reduced.leftCols(n);
  t.kappa_h = I.reduced.col(n);

  // kinematics relative to frame 0: root fixed, q_ddot = 0
  pinocchio::forwardKinematics(m, d, I.q_full, I.v_rel, I.a_zero);
  pinocchio::computeJointJacobians(m, d);
  pinocchio::centerOfMass(m, d, pinocchio::ACCELERATION, true);
  for (int k = 0; k < n_ee_; ++k) {
    // a frame is its parent joint and placement (what updateFramePlacements and the frame
    // overloads of getFrameJacobian / getFrameClassicalAcceleration use)
    const pinocchio::JointIndex j = I.ee_joint[k];
    const pinocchio::SE3& placement = I.ee_placement[k];
    I.J_frame.setZero();
    pinocchio::getFrameJacobian(m, d, j, placement, pinocchio::LOCAL_WORLD_ALIGNED, I.J_frame);
    I.J_all.middleRows(6 * k, 6) = I.J_frame;
    t.jdot_qdot[k] =
        pinocchio::getFrameClassicalAcceleration(m, d, j, placement, pinocchio::LOCAL_WORLD_ALIGNED)
            .toVector();
    const pinocchio::SE3 oMf = d.oMi[j] * placement;
    t.rotation[k] = oMf.rotation();
    t.position[k] = oMf.translation();
  }
  I.J_all.bottomRows(3) = pinocchio::jacobianCenterOfMass(m, d, false);
  for (int j = 0; j < n; ++j) t.J.col(j) = I.J_all.col(s.q_cols[j]);
  // eq. (5): theta = atan2(c_x, c_z) of the COM (as updated by jacobianCenterOfMass)
  t.com = d.com[0];
  const double cx = t.com[0], cz = t.com[2];
  const double vx = d.vcom[0][0], vz = d.vcom[0][2];
  const double ax = d.acom[0][0], az = d.acom[0][2];
  const double rho2 = cx * cx + cz * cz;
  const int jc = 6 * n_ee_;
  t.theta_jacobian = (cz / rho2) * t.J.row(jc).transpose() - (cx / rho2) * t.J.row(jc + 2).transpose();
  const double theta_dot = (cz * vx - cx * vz) / rho2;
  t.theta_jdot_qdot = (cz * ax - cx * az - 2.0 * theta_dot * (cx * vx + cz * vz)) / rho2;
  t.theta = std::atan2(cx, cz);
}

}  // namespace wip_kernel
