// The one translation unit that includes Pinocchio's algorithms. Every call passes
// Eigen::Ref<const VectorXd> arguments, so it binds to the instantiations compiled into
// libpinocchio_default (PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION): the same machine code that
// Python's pin.aba / pin.rnea run, and a short compile.
#include "adaptarm/core.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <stdexcept>

#include <Eigen/Eigenvalues>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/cholesky.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/regressor.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/serialization/model.hpp>

namespace adaptarm {

using CRef = Eigen::Ref<const Eigen::VectorXd>;

Model model_from_string(const std::string& text) {
  Model m;
  m.loadFromString(text);
  return m;
}

std::string model_to_string(const Model& model) { return model.saveToString(); }

void Friction::torque(const Vec& qd, Vec& out) const {
  const Eigen::Index n = qd.size();
  switch (kind) {
    case ViscousCoulomb:  // out = qd / s; tanh; *= Fc; += B qd
      for (Eigen::Index i = 0; i < n; ++i) {
        double x = std::tanh(qd[i] / smoothing[i]) * coulomb[i];
        out[i] = x + viscous[i] * qd[i];
      }
      break;
    case Sigmoid:  // Gaz et al. (2019) eq. 5: a / (1 + exp(-b (qd + c))) - a / (1 + exp(-b c))
      for (Eigen::Index i = 0; i < n; ++i) {
        out[i] = a[i] / (1.0 + std::exp(-b[i] * (qd[i] + c[i]))) - a[i] / (1.0 + std::exp(-b[i] * c[i]));
      }
      break;
    default:
      out.setZero();
  }
}

Plant::Plant(Model model, Friction friction) : model_(std::move(model)), friction_(std::move(friction)) {
  if (model_.nq != model_.nv) throw std::invalid_argument("native plant: nq != nv (continuous joints)");
  const int n = static_cast<int>(model_.nv);
  for (int i = 0; i < 4; ++i) datas_.emplace_back(model_);
  for (Vec* v : {&tau_f_, &qt_, &v2_, &v3_, &v4_, &a1_, &a2_, &a3_, &a4_}) v->setZero(n);
  if (friction_.kind != Friction::None) {
    for (const Vec* p : {&friction_.viscous, &friction_.coulomb, &friction_.smoothing, &friction_.a, &friction_.b,
                         &friction_.c})
      if (p->size() != 0 && p->size() != n) throw std::invalid_argument("native plant: friction size != n");
  }
}

const Vec& Plant::acceleration(const Vec& q, const Vec& v, const Vec& tau, int stage) {
  Data& d = datas_[static_cast<std::size_t>(stage)];
  if (friction_.kind != Friction::None) {
    friction_.torque(v, tau_f_);
    tau_f_ = tau - tau_f_;  // np.subtract(tau, t, out=t)
    pinocchio::aba(model_, d, CRef(q), CRef(v), CRef(tau_f_));
  } else {
    pinocchio::aba(model_, d, CRef(q), CRef(v), CRef(tau));
  }
  return d.ddq;
}

void Plant::rk4(Vec& q, Vec& v, const Vec& tau, double h) {
  const double hh = 0.5 * h;
  a1_ = acceleration(q, v, tau, 0);
  qt_ = v * hh;
  qt_ += q;
  v2_ = a1_ * hh;
  v2_ += v;
  a2_ = acceleration(qt_, v2_, tau, 1);
  qt_ = v2_ * hh;
  qt_ += q;
  v3_ = a2_ * hh;
  v3_ += v;
  a3_ = acceleration(qt_, v3_, tau, 2);
  qt_ = v3_ * h;
  qt_ += q;
  v4_ = a3_ * h;
  v4_ += v;
  a4_ = acceleration(qt_, v4_, tau, 3);
  // q += h/6 (v + 2 v2 + 2 v3 + v4);  v += h/6 (a1 + 2 a2 + 2 a3 + a4)
  const double h6 = h / 6.0;
  v2_ += v3_;
  v2_ *= 2.0;
  v2_ += v4_;
  v2_ += v;
  v2_ *= h6;
  q += v2_;
  a2_ += a3_;
  a2_ *= 2.0;
  a2_ += a1_;
  a2_ += a4_;
  a2_ *= h6;
  v += a2_;
}

void VelocityFromPosition::reset(const Vec& q, double sample_period_s) {
  T_ = sample_period_s;
  alpha_ = std::exp(-2.0 * M_PI * cutoff_hz_ * sample_period_s);
  q_prev_ = q;
  v_.setZero(q.size());
  diff_.setZero(q.size());
}

const Vec& VelocityFromPosition::update(const Vec& q) {
  const double a = alpha_;
  v_ *= a;
  const double c = (1.0 - a) / T_;
  diff_ = q - q_prev_;
  v_ += c * diff_;
  q_prev_ = q;
  return v_;
}

namespace {
void check_gains(const char* field, const Vec& g, Eigen::Index n) {
  if (g.size() != n) throw std::invalid_argument(std::string(field) + ": expected one gain per joint");
}
}  // namespace

ComputedTorque::ComputedTorque(Model model, Vec kp, Vec kd, double cutoff_hz, std::string name)
    : model_(std::move(model)), data_(model_), kp_(std::move(kp)), kd_(std::move(kd)), vel_(cutoff_hz),
      name_(std::move(name)) {
  check_gains("controller.kp_per_s2", kp_, model_.nv);
  check_gains("controller.kd_per_s", kd_, model_.nv);
}

void ComputedTorque::reset(double, const Vec& q, const Vec*, double T) {
  data_ = Data(model_);
  u_.setZero(model_.nv);
  tmp_.setZero(model_.nv);
  vel_.reset(q, T);
  signals_ = {{"u", u_.data(), u_.size()}};
}

const Vec& ComputedTorque::step(double, const Vec& q, const Vec* qd_meas, const Vec& q_ref, const Vec& qd_ref,
                                const Vec& qdd_ref, const Vec&) {
  const Vec& qd = qd_meas ? *qd_meas : vel_.update(q);
  // Egeland (1987) eq. 2: u = qdd_r + Kp e + Kd e'
  u_ = q_ref - q;
  u_.array() *= kp_.array();
  u_ += qdd_ref;
  tmp_ = qd_ref - qd;
  tmp_.array() *= kd_.array();
  u_ += tmp_;
  // tau = M(q) u + C(q, qd) qd + g(q)
  return pinocchio::rnea(model_, data_, CRef(q), CRef(qd), CRef(u_));
}

PDGravity::PDGravity(Model model, Vec kp, Vec kd, double cutoff_hz, std::string name)
    : model_(std::move(model)), data_(model_), kp_(std::move(kp)), kd_(std::move(kd)), vel_(cutoff_hz),
      name_(std::move(name)) {
  check_gains("controller.kp_Nm_per_rad", kp_, model_.nv);
  check_gains("controller.kd_Nms_per_rad", kd_, model_.nv);
}

void PDGravity::reset(double, const Vec& q, const Vec*, double T) {
  data_ = Data(model_);
  tau_.setZero(model_.nv);
  tmp_.setZero(model_.nv);
  vel_.reset(q, T);
  signals_.clear();
}

const Vec& PDGravity::step(double, const Vec& q, const Vec* qd_meas, const Vec& q_ref, const Vec& qd_ref,
                           const Vec&, const Vec&) {
  const Vec& qd = qd_meas ? *qd_meas : vel_.update(q);
  // tau = Kp e + Kd e' + g(q)
  tau_ = q_ref - q;
  tau_.array() *= kp_.array();
  tmp_ = qd_ref - qd;
  tmp_.array() *= kd_.array();
  tau_ += tmp_;
  tau_ += pinocchio::computeGeneralizedGravity(model_, data_, CRef(q));
  return tau_;
}

// ---------------------------------------------------------------------------------- RPEM
void RPEMEstimator::reset() {
  const Eigen::Index p = cfg_.theta0.size(), m = cfg_.W.rows();
  theta = cfg_.theta0;
  P = cfg_.P0;
  K.setZero(p, m);
  innovation.setZero(m);
  information.setZero(p, p);
  ppsi_.setZero(p, m);
  s_.setZero(m, m);
  kt_.setZero(m, p);
  pt_.setZero(p, p);
  kppsi_.setZero(p, p);
  a_.setZero(m);
  llt_ = Eigen::LLT<Mat>(m);
  lu_ = Eigen::PartialPivLU<Mat>(m);
}

void RPEMEstimator::update(const Vec& eps, const Eigen::Ref<const Mat>& psi) {
  innovation = eps;
  const Eigen::Index m = eps.size();
  if (cfg_.track_information) {  // sum of Psi W^-1 Psi^T
    ppsi_.noalias() = psi * cfg_.Winv;
    pt_.noalias() = ppsi_ * psi.transpose();
    information += pt_;
  }
  if (cfg_.dead_zone > 0) {
    a_.noalias() = cfg_.Winv.transpose() * eps;  // eps @ Winv
    if (std::sqrt(a_.dot(eps) / static_cast<double>(m)) < cfg_.dead_zone) {
      K.setZero();
      P += cfg_.V;
      bound();
      return;
    }
  }
  if (p() == 1) {
    a_.noalias() = cfg_.Winv.transpose() * psi.row(0).transpose();  // psi[0] @ Winv
    const double p_post = 1.0 / (1.0 / P(0, 0) + a_.dot(psi.row(0).transpose()));
    K.row(0) = a_.transpose() * p_post;  // (9) in information form
    theta[0] += K.row(0).dot(eps);        // (8)
    P(0, 0) = p_post + cfg_.V(0, 0);      // (10)
  } else {
    ppsi_.noalias() = P * psi;                // (p, m)
    s_.noalias() = psi.transpose() * ppsi_;  // Psi^T P Psi
    s_ += cfg_.W;                             // + W
    llt_.compute(s_);                         // S K^T = (P Psi)^T, eq. (9)
    if (llt_.info() == Eigen::Success) {
      kt_ = llt_.solve(ppsi_.transpose());
    } else {  // S not numerically SPD: a general solve
      lu_.compute(s_);
      kt_ = lu_.solve(ppsi_.transpose());
    }
    K = kt_.transpose();
    a_.setZero();
    theta.noalias() += K * eps;                // (8)
    kppsi_.noalias() = K * ppsi_.transpose();  // (10): (I - K Psi^T) P
    P -= kppsi_;
    P += cfg_.V;
  }
  bound();
}

void RPEMEstimator::bound() {
  if (p() > 1) {
    pt_ = P.transpose();
    P += pt_;
    P *= 0.5;
  }
  const double tr = P.trace();
  if (tr > cfg_.trace_limit) P *= cfg_.trace_limit / tr;
  if (cfg_.theta_min.size()) theta = theta.cwiseMax(cfg_.theta_min);
  if (cfg_.theta_max.size()) theta = theta.cwiseMin(cfg_.theta_max);
}

// ----------------------------------------------------------------------------------- RLS
void RLSEstimator::reset() {
  const Eigen::Index p = cfg_.theta0.size(), m = cfg_.W.rows();
  theta = cfg_.theta0;
  P = cfg_.P0;
  K.setZero(p, m);
  innovation.setZero(m);
  information.resize(0, 0);
  pphi_.setZero(p, m);
  s_.setZero(m, m);
  kt_.setZero(m, p);
  kp_.setZero(p, p);
  pt_.setZero(p, p);
  lu_ = Eigen::PartialPivLU<Mat>(m);
}

void RLSEstimator::update(const Vec& eps, const Eigen::Ref<const Mat>& psi) {
  const double lam = cfg_.forgetting;
  innovation = eps;                         // eps(k)
  pphi_.noalias() = P * psi;                // P(k-1) Phi^T, (p, m)
  s_.noalias() = psi.transpose() * pphi_;   // Phi P Phi^T
  s_ += lam * cfg_.W;                       // + lambda W
  lu_.compute(s_);                          // K = P Phi^T S^-1 (a general solve, as numpy's)
  kt_ = lu_.solve(pphi_.transpose());
  K = kt_.transpose();
  theta.noalias() += K * innovation;        // theta(k) = theta(k-1) + K eps
  kp_.noalias() = K * pphi_.transpose();    // P(k) = [P - K Phi P] / lambda
  P -= kp_;
  if (lam != 1.0) P /= lam;
  pt_ = P.transpose();                      // symmetrised
  P += pt_;
  P *= 0.5;
}

// --------------------------------------------------------------------------- projection
void physical_projection(Vec& theta, bool full) {
  if (theta[0] < 0.0) theta[0] = 0.0;
  if (!full) return;
  // pi = [m, mc, Ixx, Ixy, Iyy, Ixz, Iyz, Izz] about the tool origin (Pinocchio's order).
  using M3 = Eigen::Matrix3d;
  const double m = theta[0];
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  if (m > 1e-12) c = theta.segment<3>(1) / m;
  M3 i_o;
  i_o << theta[4], theta[5], theta[7], theta[5], theta[6], theta[8], theta[7], theta[8], theta[9];
  M3 skew;
  skew << 0.0, -c[2], c[1], c[2], 0.0, -c[0], -c[1], c[0], 0.0;
  const M3 mskew = m * skew;
  const M3 ss = mskew * skew;  // m [c]x [c]x, as numpy's (m * skew) @ skew
  const M3 i_c = i_o + ss;     // parallel axis: I_o = I_c - m [c]x [c]x
  // payload.py inertia_problem: symmetric (exactly, by construction), PSD, triangle inequality
  constexpr double tol = 1e-9;  // payload._TRIANGLE_TOL
  const double scale = std::max(1.0, i_c.cwiseAbs().maxCoeff());
  // One decomposition serves the check and the projection: i_c is exactly symmetric, so it
  // equals Python's 0.5 (i_c + i_c^T), and Eigen's eigenvalues do not depend on whether the
  // eigenvectors are accumulated.
  Eigen::SelfAdjointEigenSolver<M3> ev(i_c);
  const Eigen::Vector3d& eig = ev.eigenvalues();
  if (!(eig[0] < -tol * scale) && !(eig[0] + eig[1] < eig[2] - tol * scale)) return;
  Eigen::Vector3d w = eig.cwiseMax(0.0);
  w[2] = std::min(w[2], w[0] + w[1]);
  const M3& v = ev.eigenvectors();
  const M3 vw = v * w.asDiagonal();
  const M3 rec = vw * v.transpose();
  const M3 io = rec - ss;
  theta[4] = io(0, 0);
  theta[5] = io(0, 1);
  theta[6] = io(1, 1);
  theta[7] = io(0, 2);
  theta[8] = io(1, 2);
  theta[9] = io(2, 2);
}

// ---------------------------------------------------------------------------- regressor
PayloadRegressor::PayloadRegressor(const RegressorConfig& cfg)
    : model_(model_from_string(cfg.bare_model)), data_(model_), j_(cfg.tool_joint),
      col0_(10 * (cfg.tool_joint - 1)), TS_(cfg.TS), pi_link_fixed_(cfg.pi_link_fixed), pi_all_(cfg.pi_all),
      armature_(model_.armature), minv_upper_only_(cfg.minv_upper_only) {
  gravity_ = model_.gravity;
  const Eigen::Index n = model_.nv, p = TS_.cols();
  if (TS_.rows() != 10 || pi_link_fixed_.size() != 10 || pi_all_.size() != 10 * (model_.njoints - 1) || j_ < 1 ||
      j_ >= model_.njoints)
    throw std::invalid_argument("PayloadRegressor: inconsistent sizes");
  tau.setZero(n);
  y_theta.setZero(n, p);
  minv_.setZero(n, n);
  theta_.setZero(p);
  pi_tool_.setZero(10);
  col_.setZero(n);
  set_theta(theta_);
}

void PayloadRegressor::set_theta(const Vec& theta) {
  theta_ = theta;
  pi_tool_.noalias() = TS_ * theta_;
  pi_tool_ = pi_link_fixed_ + pi_tool_;  // pi_link + T (pi0 + S theta)
  pi_all_.segment(col0_, 10) = pi_tool_;
  model_.inertias[static_cast<std::size_t>(j_)] = pinocchio::Inertia::FromDynamicParameters(pi_tool_);
}

void PayloadRegressor::torque_and_regressor(const Vec& q, const Vec& qd, const Vec& qdd, const Vec& theta) {
  set_theta(theta);
  const Mat& Y = pinocchio::computeJointTorqueRegressor(model_, data_, q, qd, qdd);
  tau.noalias() = Y * pi_all_;
  tau.array() += armature_.array() * qdd.array();
  y_theta.noalias() = Y.middleCols(col0_, 10) * TS_;  // Y_theta = Y[:, tool] T S
}

void PayloadRegressor::solve_mass(const Vec& q, const Mat& B, Mat& out) {
  if (B.cols() <= 3) {  // one CRBA and one sparse Cholesky, reused for every column
    pinocchio::crba(model_, data_, CRef(q));
    pinocchio::cholesky::decompose(model_, data_);
    for (Eigen::Index c = 0; c < B.cols(); ++c) {
      col_ = B.col(c);
      pinocchio::cholesky::solve(model_, data_, col_);
      out.col(c) = col_;
    }
    return;
  }
  pinocchio::computeMinverse(model_, data_, CRef(q));
  // Pinocchio's C++ computeMinverse fills the upper triangle; Python's binding (and the Python
  // twin's fix for versions that do not) mirror it: mirror it here in every case.
  minv_ = data_.Minv;
  minv_.triangularView<Eigen::StrictlyLower>() = minv_.transpose();
  out.noalias() = minv_ * B;
}

const Mat& PayloadRegressor::joint_torque_regressor(const Vec& q, const Vec& v, const Vec& a) {
  return pinocchio::computeJointTorqueRegressor(model_, data_, q, v, a);
}

const Mat& PayloadRegressor::joint_torque_regressor(const Vec& q, const Vec& v, const Vec& a, double gravity_scale) {
  model_.gravity = gravity_ * gravity_scale;
  const Mat& Y = pinocchio::computeJointTorqueRegressor(model_, data_, q, v, a);
  model_.gravity = gravity_;
  return Y;
}

// --------------------------------------------------------------------------- Slotine-Li
SlotineLi::SlotineLi(const RegressorConfig& reg, Vec theta0, Mat gamma, Vec lam, Vec kd, bool project,
                     bool project_inertia, double cutoff_hz, std::string name)
    : reg_(reg), theta0_(std::move(theta0)), lam_(std::move(lam)), kd_(std::move(kd)), gamma_(std::move(gamma)),
      project_(project), project_inertia_(project_inertia), vel_(cutoff_hz), name_(std::move(name)) {
  const Eigen::Index n = reg_.tau.size(), p = reg_.TS().cols();
  if (lam_.size() != n || kd_.size() != n) throw std::invalid_argument("SlotineLi: expected one gain per joint");
  if (theta0_.size() != p || gamma_.rows() != p || gamma_.cols() != p)
    throw std::invalid_argument("SlotineLi: theta0 and gamma must match p");
}

void SlotineLi::reset(double, const Vec& q, const Vec*, double T) {
  const Eigen::Index n = q.size(), p = theta0_.size();
  T_ = T;
  theta_ = theta0_;
  if (project_) physical_projection(theta_, project_inertia_);  // GradientEstimator.reset
  reg_.set_theta(theta_);
  vel_.reset(q, T);
  for (Vec* v : {&s_, &qd_r_, &qdd_r_, &a2_, &va_, &vb_, &tau_, &tmp_}) v->setZero(n);
  g1_.setZero(p);
  g2_.setZero(p);
  y_.setZero(n, reg_.pi_all().size());
  y_theta_.setZero(n, p);
  signals_ = {{"theta_hat", theta_.data(), p}, {"s", s_.data(), n}};
}

const Vec& SlotineLi::step(double, const Vec& q, const Vec* qd_meas, const Vec& q_ref, const Vec& qd_ref,
                           const Vec& qdd_ref, const Vec&) {
  const Vec& qd = qd_meas ? *qd_meas : vel_.update(q);
  qd_r_ = q_ref - q;  // -e
  qd_r_.array() *= lam_.array();
  qd_r_ += qd_ref;  // qd_r = qd_d - Lambda e
  qdd_r_ = qd_ref - qd;
  qdd_r_.array() *= lam_.array();
  qdd_r_ += qdd_ref;  // qdd_r = qdd_d - Lambda e'
  s_ = qd - qd_r_;    // s = qd - qd_r
  // Y = Y_rnea(q, 0, qdd_r) + [Y_rnea(q, qd + qd_r, 0) - Y_rnea(q, qd - qd_r, 0)] / 4 (Python's three
  // calls). Y_rnea(q, v, a; gravity g) = Y_M(q) a + Y_h(q, v) + Y_g(q) g is linear in (a, g) jointly, so two
  // calls give the same Y: [Y(q, qd + qd_r, 2 qdd_r; 2 g) - Y(q, qd - qd_r, -2 qdd_r; -2 g)] / 4.
  va_ = qd + qd_r_;
  vb_ = qd - qd_r_;
  a2_ = 2.0 * qdd_r_;
  y_ = reg_.joint_torque_regressor(q, va_, a2_, 2.0);
  a2_ = -a2_;
  y_ -= reg_.joint_torque_regressor(q, vb_, a2_, -2.0);
  y_ *= 0.25;
  // tau = Y pi_hat - K_D s
  tau_.noalias() = y_ * reg_.pi_all();
  tau_.array() += reg_.armature().array() * qdd_r_.array();
  tmp_ = kd_.cwiseProduct(s_);
  tau_ -= tmp_;
  // Adaptation, after the torque: theta' = -Gamma Y_theta^T s
  y_theta_.noalias() = y_.middleCols(reg_.tool_column(), 10) * reg_.TS();
  g1_.noalias() = y_theta_.transpose() * s_;
  g2_.noalias() = gamma_ * g1_;
  theta_ -= T_ * g2_;
  if (project_) physical_projection(theta_, project_inertia_);
  reg_.set_theta(theta_);
  return tau_;
}

// ---------------------------------------------------------------------- Craig-Hsu-Sastry
CraigHsuSastry::CraigHsuSastry(const RegressorConfig& reg, Vec theta0, Mat gamma, Vec psi, Vec kp, Vec kv,
                               bool project, bool project_inertia, double acc_cutoff_hz, double cutoff_hz,
                               std::string name)
    : reg_(reg), theta0_(std::move(theta0)), psi_(std::move(psi)), kp_(std::move(kp)), kv_(std::move(kv)),
      gamma_(std::move(gamma)), project_(project), project_inertia_(project_inertia), acc_cutoff_hz_(acc_cutoff_hz),
      vel_(cutoff_hz), name_(std::move(name)) {
  const Eigen::Index n = reg_.tau.size(), p = reg_.TS().cols();
  if (psi_.size() != n || kp_.size() != n || kv_.size() != n)
    throw std::invalid_argument("CraigHsuSastry: expected one gain per joint");
  if (theta0_.size() != p || gamma_.rows() != p || gamma_.cols() != p)
    throw std::invalid_argument("CraigHsuSastry: theta0 and gamma must match p");
}

void CraigHsuSastry::reset(double, const Vec& q, const Vec*, double T) {
  const Eigen::Index n = q.size(), p = theta0_.size();
  T_ = T;
  theta_ = theta0_;
  if (project_) physical_projection(theta_, project_inertia_);  // GradientEstimator.reset
  reg_.set_theta(theta_);
  vel_.reset(q, T);
  alpha_ = acc_cutoff_hz_ > 0 ? std::exp(-2.0 * M_PI * acc_cutoff_hz_ * T) : 0.0;
  has_prev_ = false;
  for (Vec* v : {&qdd_est_, &raw_, &e_, &ed_, &u_, &tmp_, &e1_, &q_prev_, &qd_prev_, &e1_prev_}) v->setZero(n);
  g1_.setZero(p);
  g2_.setZero(p);
  y_theta_.setZero(n, p);
  b_.setZero(n, 1);
  w_.setZero(n, 1);
  signals_ = {{"theta_hat", theta_.data(), p}, {"qdd_est", qdd_est_.data(), n}};
}

const Vec& CraigHsuSastry::step(double, const Vec& q, const Vec* qd_meas, const Vec& q_ref, const Vec& qd_ref,
                                const Vec& qdd_ref, const Vec&) {
  const Vec& qd = qd_meas ? *qd_meas : vel_.update(q);
  if (has_prev_) {
    // qdd estimate over the last sample: low-passed backward difference of the velocity
    raw_ = qd - qd_prev_;
    raw_ /= T_;
    qdd_est_ *= alpha_;
    qdd_est_ += (1.0 - alpha_) * raw_;
    // theta' = Gamma Y_theta^T M_hat^-1 (e' + psi e), all at the previous sample
    y_theta_.noalias() = reg_.joint_torque_regressor(q_prev_, qd_prev_, qdd_est_).middleCols(reg_.tool_column(), 10) *
                         reg_.TS();
    b_.col(0) = e1_prev_;
    reg_.solve_mass(q_prev_, b_, w_);  // M_hat^-1 E1
    // GradientEstimator: theta += T Gamma psi eps, eps = M_hat^-1 E1, psi = Y_theta^T
    g1_.noalias() = y_theta_.transpose() * w_.col(0);
    g2_.noalias() = gamma_ * g1_;
    theta_ += T_ * g2_;
    if (project_) physical_projection(theta_, project_inertia_);
  }
  e_ = q_ref - q;
  ed_ = qd_ref - qd;
  u_ = kp_.cwiseProduct(e_);  // u = qdd_d + Kv e' + Kp e
  tmp_ = kv_.cwiseProduct(ed_);
  u_ += tmp_;
  u_ += qdd_ref;
  reg_.torque_and_regressor(q, qd, u_, theta_);  // tau = RNEA(q, qd, u; theta_hat)
  e1_ = psi_.cwiseProduct(e_);                   // E1 = e' + psi e
  e1_ += ed_;
  q_prev_ = q;
  qd_prev_ = qd;
  e1_prev_ = e1_;
  has_prev_ = true;
  return reg_.tau;
}

// --------------------------------------------------------------------------- Kim-Shin
KimShinAMFC::KimShinAMFC(KimShinConfig cfg, double cutoff_hz, std::string name)
    : cfg_(std::move(cfg)), n_(cfg_.H.rows()), vel_(cutoff_hz), name_(std::move(name)) {
  const Eigen::Index n = n_;
  if (cfg_.H.cols() != 2 * n || cfg_.K_y.rows() != n || cfg_.K_y.cols() != 2 * n || cfg_.K_r.rows() != n ||
      cfg_.K_r.cols() != n)
    throw std::invalid_argument("KimShinAMFC: H, K_y, K_r must be (n, 2n), (n, 2n), (n, n)");
  if (cfg_.decoupled) {
    for (const Vec* g : {&cfg_.F, &cfg_.F_prime, &cfg_.M, &cfg_.M_prime, &cfg_.N, &cfg_.G_position, &cfg_.G_velocity})
      if (g->size() != n) throw std::invalid_argument("KimShinAMFC: expected one gain per joint");
  } else {
    for (const Mat* g : {&cfg_.F_mat, &cfg_.F_prime_mat, &cfg_.M_mat, &cfg_.M_prime_mat, &cfg_.N_mat})
      if (g->rows() != n || g->cols() != n) throw std::invalid_argument("KimShinAMFC: gains must be (n, n)");
    if (cfg_.G_mat.rows() != 2 * n || cfg_.G_mat.cols() != 2 * n)
      throw std::invalid_argument("KimShinAMFC: G must be (2n, 2n)");
  }
}

void KimShinAMFC::reset(double, const Vec& q, const Vec*, double T) {
  const Eigen::Index n = n_;
  T_ = T;
  vel_.reset(q, T);
  if (cfg_.decoupled) {
    hp_ = cfg_.H.leftCols(n).diagonal();
    hv_ = cfg_.H.rightCols(n).diagonal();
    // Premultiplied integral (T F G, T M N) and proportional (F' G, M' N) coefficients
    aip_ = cfg_.F.cwiseProduct(cfg_.G_position);
    aip_ *= T;
    aiv_ = cfg_.F.cwiseProduct(cfg_.G_velocity);
    aiv_ *= T;
    air_ = cfg_.M.cwiseProduct(cfg_.N);
    air_ *= T;
    app_ = cfg_.F_prime.cwiseProduct(cfg_.G_position);
    apv_ = cfg_.F_prime.cwiseProduct(cfg_.G_velocity);
    apr_ = cfg_.M_prime.cwiseProduct(cfg_.N);
    // Integrator states with the linear gains folded in: I_p = -K_p, I_v = -K_v, I_r = K_r
    kp_lin_ = cfg_.K_y.leftCols(n).diagonal();
    kv_lin_ = cfg_.K_y.rightCols(n).diagonal();
    kr_lin_ = cfg_.K_r.diagonal();
    Ip_ = -kp_lin_;
    Iv_ = -kv_lin_;
    Ir_ = kr_lin_;
  } else {
    Iy_ = -cfg_.K_y;
    Irf_ = cfg_.K_r;
    y_.setZero(2 * n);
    x_.setZero(2 * n);
    gy_.setZero(2 * n);
    fv_.setZero(n);
    nr_.setZero(n);
    outer_.setZero(n, 2 * n);
    ky_.setZero(n, 2 * n);
    kr_.setZero(n, n);
  }
  for (Vec* v : {&v_, &vq_, &vqd_, &vr_, &gp_, &gv_, &gr_, &u_, &tmp_, &dKp_, &dKv_, &dKr_}) v->setZero(n);
  signals_ = {{"dK_p", dKp_.data(), n}, {"dK_v", dKv_.data(), n}, {"dK_r", dKr_.data(), n}, {"v", v_.data(), n}};
}

const Vec& KimShinAMFC::step(double, const Vec& q, const Vec* qd_meas, const Vec& q_ref, const Vec& qd_ref,
                             const Vec&, const Vec& r) {
  const Vec& qd = qd_meas ? *qd_meas : vel_.update(q);
  if (!cfg_.decoupled) return step_full(q, qd, q_ref, qd_ref, r);
  // (7): v = H e, e = x - y, per joint: v = h_p (x_p - q) + h_v (x_v - qd)
  v_ = q_ref - q;
  v_.array() *= hp_.array();
  tmp_ = qd_ref - qd;
  tmp_.array() *= hv_.array();
  v_ += tmp_;
  vq_ = v_.cwiseProduct(q);
  vqd_ = v_.cwiseProduct(qd);
  vr_ = v_.cwiseProduct(r);
  // (10)-(11), integral parts: I += T F G v y, I_r += T M N v r
  Ip_ += aip_.cwiseProduct(vq_);
  Iv_ += aiv_.cwiseProduct(vqd_);
  Ir_ += air_.cwiseProduct(vr_);
  // total gains -K + dK: integral plus proportional parts
  gp_ = Ip_ + app_.cwiseProduct(vq_);
  gv_ = Iv_ + apv_.cwiseProduct(vqd_);
  gr_ = Ir_ + apr_.cwiseProduct(vr_);
  // (6): u = [-K_y + dK_y] y + [K_r + dK_r] r
  u_ = gp_.cwiseProduct(q);
  tmp_ = gv_.cwiseProduct(qd);
  u_ += tmp_;
  tmp_ = gr_.cwiseProduct(r);
  u_ += tmp_;
  // logged adaptive parts: total gain minus the linear one
  dKp_ = gp_ + kp_lin_;
  dKv_ = gv_ + kv_lin_;
  dKr_ = gr_ - kr_lin_;
  return u_;
}

const Vec& KimShinAMFC::step_full(const Vec& q, const Vec& qd, const Vec& q_ref, const Vec& qd_ref, const Vec& r) {
  const Eigen::Index n = n_;
  y_.head(n) = q;
  y_.tail(n) = qd;
  x_.head(n) = q_ref;
  x_.tail(n) = qd_ref;
  x_ -= y_;
  v_.noalias() = cfg_.H * x_;  // (7): v = H (x - y)
  gy_.noalias() = cfg_.G_mat * y_;
  nr_.noalias() = cfg_.N_mat * r;
  // (10): dK_y integral part += T (F v) (G y)^T
  fv_.noalias() = cfg_.F_mat * v_;
  outer_.noalias() = fv_ * gy_.transpose();
  outer_ *= T_;
  Iy_ += outer_;
  // (11): dK_r integral part += T (M v) (N r)^T
  fv_.noalias() = cfg_.M_mat * v_;
  kr_.noalias() = fv_ * nr_.transpose();
  kr_ *= T_;
  Irf_ += kr_;
  // proportional parts
  fv_.noalias() = cfg_.F_prime_mat * v_;
  ky_.noalias() = fv_ * gy_.transpose();
  ky_ += Iy_;
  fv_.noalias() = cfg_.M_prime_mat * v_;
  kr_.noalias() = fv_ * nr_.transpose();
  kr_ += Irf_;
  for (Eigen::Index i = 0; i < n; ++i) {
    dKp_[i] = ky_(i, i) + cfg_.K_y(i, i);
    dKv_[i] = ky_(i, n + i) + cfg_.K_y(i, n + i);
    dKr_[i] = kr_(i, i) - cfg_.K_r(i, i);
  }
  // (6): u = K_y' y + K_r' r
  u_.noalias() = ky_ * y_;
  tmp_.noalias() = kr_ * r;
  u_ += tmp_;
  return u_;
}

// ------------------------------------------------------------------------------ Egeland
EgelandAdaptiveCT::EgelandAdaptiveCT(const RegressorConfig& reg, RPEMConfig est, bool position_velocity,
                                     bool exact_prediction, Vec kp, Vec kd, Vec K1, Vec K2T, std::string name)
    : EgelandAdaptiveCT(reg, std::make_unique<RPEMEstimator>(std::move(est)), position_velocity, exact_prediction,
                        std::move(kp), std::move(kd), std::move(K1), std::move(K2T), std::move(name)) {}

EgelandAdaptiveCT::EgelandAdaptiveCT(const RegressorConfig& reg, RLSConfig est, bool position_velocity,
                                     bool exact_prediction, Vec kp, Vec kd, Vec K1, Vec K2T, std::string name)
    : EgelandAdaptiveCT(reg, std::make_unique<RLSEstimator>(std::move(est)), position_velocity, exact_prediction,
                        std::move(kp), std::move(kd), std::move(K1), std::move(K2T), std::move(name)) {}

EgelandAdaptiveCT::EgelandAdaptiveCT(const RegressorConfig& reg, std::unique_ptr<ParameterEstimator> est,
                                     bool position_velocity, bool exact_prediction, Vec kp, Vec kd, Vec K1, Vec K2T,
                                     std::string name)
    : reg_(reg), est_(std::move(est)), pv_(position_velocity), exact_(exact_prediction), kp_(std::move(kp)),
      kd_(std::move(kd)), K1_(std::move(K1)), K2T_(std::move(K2T)), name_(std::move(name)) {
  const Eigen::Index n = reg_.tau.size();
  for (const Vec* g : {&kp_, &kd_, &K1_, &K2T_})
    if (g->size() != n) throw std::invalid_argument("EgelandAdaptiveCT: expected one gain per joint");
}

void EgelandAdaptiveCT::reset(double, const Vec& q, const Vec* qd, double T) {
  const Eigen::Index n = q.size(), p = est_->p();
  if (pv_ && !qd) throw std::invalid_argument("measurement.mode: position_velocity needs velocity measurements");
  T_ = T;
  K2_ = K2T_ / T;
  a1_ = (1.0 - K1_.array()) - K2T_.array();  // (I - K1 - T K2) in (19a)
  est_->reset();
  xbar1_ = q;
  xbar2_ = qd ? *qd : Vec::Zero(n);
  xhat1_ = xbar1_;
  xhat2_ = xbar2_;
  Z1_.setZero(n, p);
  Z2_.setZero(n, p);
  z1_old_.setZero(n, p);
  A_.setZero(n, p);
  psi_.setZero(p, n);
  u_.setZero(n);
  eps_.setZero(n);
  tmp_.setZero(n);
  x_hat_.setZero(2 * n);
  P_diag_.setZero(p);
  reg_.set_theta(est_->theta);
  signals_ = {{"theta_hat", est_->theta.data(), p},
              {"P_diag", P_diag_.data(), p},
              {"innovation", est_->innovation.data(), est_->innovation.size()},
              {"x_hat", x_hat_.data(), 2 * n}};
  if (est_->tracks_information()) signals_.push_back({"information", est_->information.data(), p * p});
}

const Vec& EgelandAdaptiveCT::step(double, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                                   const Vec& qdd_ref, const Vec&) {
  const double T = T_;
  const Eigen::Index n = q.size();
  if (!pv_) {
    eps_ = q - xbar1_;                     // (16)
    psi_ = Z1_.transpose();
    est_->update(eps_, psi_);  // Psi = Z1^T, (20)
    xhat1_ = K1_.cwiseProduct(eps_);
    xhat1_ += xbar1_;                      // (17a)
    xhat2_ = K2_.cwiseProduct(eps_);
    xhat2_ += xbar2_;                      // (17b)
  } else {
    eps_ = *qd - xbar2_;                   // eps_2 only: eps_1 is insensitive (22)
    psi_ = Z2_.transpose();
    est_->update(eps_, psi_);  // (24)
    xhat1_ = q;                            // (21a)
    xhat2_ = *qd;                          // (21b)
  }
  // (18): u = qdd_r - G1 (q_r - xhat1) - G2 (qd_r - xhat2), G1 = -Kp, G2 = -Kd
  u_ = q_ref - xhat1_;
  u_.array() *= kp_.array();
  tmp_ = qd_ref - xhat2_;
  tmp_.array() *= kd_.array();
  u_ += tmp_;
  u_ += qdd_ref;
  // (2) with the estimate: tau = RNEA(q, qd, u; theta_hat); one Cholesky of M_hat
  reg_.torque_and_regressor(xhat1_, xhat2_, u_, est_->theta);
  reg_.solve_mass(xhat1_, reg_.y_theta, A_);  // M_hat^-1 Y_theta
  if (!pv_) {
    z1_old_ = Z1_;
    Z1_.array().colwise() *= a1_.array();  // (19a): Z1 <- (I - K1 - T K2) Z1 + T Z2
    Z1_ += T * Z2_;
    Z2_ -= (z1_old_.array().colwise() * K2_.array()).matrix();  // (19b): Z2 <- Z2 - K2 Z1_old - T M^-1 Y
    Z2_ -= T * A_;
    if (exact_) Z1_ -= (0.5 * T * T) * A_;
    xbar1_ = xhat2_ * T;  // (14)
    xbar1_ += xhat1_;
    if (exact_) xbar1_ += (0.5 * T * T) * u_;
  } else {
    Z2_ = A_ * (-T);  // (23b) with the minus sign restored
  }
  xbar2_ = u_ * T;  // (14)
  xbar2_ += xhat2_;
  x_hat_.head(n) = xhat1_;
  x_hat_.tail(n) = xhat2_;
  P_diag_ = est_->P.diagonal();
  return reg_.tau;
}

namespace {
constexpr double kAbsurdSignalSq = 1e24;  // simulation.py ABSURD_SIGNAL_SQ

bool finite(double x) { return std::isfinite(x); }
}  // namespace

void run_loop(const LoopInput& in, std::vector<Plant*>& plants, Controller& controller, LoopOutput& out) {
  using Map = Eigen::Map<const Vec>;
  const int n = in.n;
  if (plants.empty() || plants.size() != in.switch_k.size() + 1)
    throw std::invalid_argument("run_loop: need one plant per payload state");
  for (Plant* p : plants)
    if (p->n() != n) throw std::invalid_argument("run_loop: plant size != n");
  const int n_log = in.n_samples - in.n_pre;
  Vec q = Map(in.q0, n), v = Map(in.qd0, n);
  Vec mq(n), mqd(n), rq(n), rqd(n), rqdd(n), rr(n), tau_hold(n);
  const Map tau_lim(in.tau_limits, n);
  const bool check_limits = in.torque_limits != LoopInput::Off;
  const bool clip = in.torque_limits == LoopInput::Clip;
  const double res = in.position_resolution_rad;
  for (int j = 0; j < n; ++j) out.saturated[j] = 0;

  int noise_row = 0;
  auto measure = [&]() {
    mq = q;
    if (in.noise_q) mq += Map(in.noise_q + static_cast<std::ptrdiff_t>(noise_row) * n, n);
    if (res > 0) {
      for (int j = 0; j < n; ++j) mq[j] = std::nearbyint(mq[j] / res);  // np.round: half to even
      mq *= res;
    }
    if (in.has_velocity) {
      mqd = v;
      if (in.noise_qd) mqd += Map(in.noise_qd + static_cast<std::ptrdiff_t>(noise_row) * n, n);
    }
    ++noise_row;
  };
  const Vec* qd_ptr = in.has_velocity ? &mqd : nullptr;

  measure();
  controller.reset(in.times[0], mq, qd_ptr, in.sample_period_s);
  const auto& sigs = controller.signals();
  std::size_t active = 0;
  out.k_end = n_log;
  out.diverged = false;
  const double max_sq = in.max_speed_rad_s * in.max_speed_rad_s;
  for (int idx = 0; idx < in.n_samples; ++idx) {
    const int k = idx - in.n_pre;
    const double t = in.times[idx];
    while (active < in.switch_k.size() && k >= in.switch_k[active]) ++active;
    Plant& p = *plants[active];
    measure();
    const std::ptrdiff_t off = static_cast<std::ptrdiff_t>(idx) * n;
    rq = Map(in.ref_q + off, n);
    rqd = Map(in.ref_qd + off, n);
    rqdd = Map(in.ref_qdd + off, n);
    rr = Map(in.ref_r + off, n);
    const auto c0 = std::chrono::steady_clock::now();
    const Vec& tau = controller.step(t, mq, qd_ptr, rq, rqd, rqdd, rr);
    const auto c1 = std::chrono::steady_clock::now();
    tau_hold = tau;
    if (check_limits) {
      if (k >= 0)
        for (int j = 0; j < n; ++j) out.saturated[j] += std::abs(tau_hold[j]) > tau_lim[j];
      if (clip) tau_hold = tau_hold.cwiseMax(-tau_lim).cwiseMin(tau_lim);
    }
    // simulation.py _first_bad: the first non-finite or absurd signal
    const char* bad = nullptr;
    std::string detail;
    if (!finite(tau_hold.dot(tau_hold))) {
      bad = "tau";
    } else if (!finite(q.dot(q))) {
      bad = "q";
    } else {
      const double vv = v.dot(v);
      if (!finite(vv) || vv > max_sq) {
        bad = "qd";
        detail = "max_speed";
      } else {
        for (const auto& s : sigs) {
          const double x = Eigen::Map<const Vec>(s.data, s.size).squaredNorm();
          if (!finite(x) || x > kAbsurdSignalSq) {
            bad = s.name.c_str();
            detail = "absurd";
            break;
          }
        }
      }
    }
    if (k >= 0) {
      const std::ptrdiff_t lo = static_cast<std::ptrdiff_t>(k) * n;
      Eigen::Map<Vec>(out.q + lo, n) = q;
      Eigen::Map<Vec>(out.qd + lo, n) = v;
      Eigen::Map<Vec>(out.tau + lo, n) = tau_hold;
      out.step_ns[k] = std::chrono::duration_cast<std::chrono::nanoseconds>(c1 - c0).count();
      out.plant_index[k] = static_cast<std::int64_t>(active);
      for (std::size_t s = 0; s < sigs.size() && s < out.signals.size(); ++s)
        if (out.signals[s])
          Eigen::Map<Vec>(out.signals[s] + static_cast<std::ptrdiff_t>(k) * sigs[s].size, sigs[s].size) =
              Eigen::Map<const Vec>(sigs[s].data, sigs[s].size);
    }
    if (bad) {
      out.diverged = true;
      out.bad_t_s = t;
      out.bad_signal = bad;
      out.bad_detail = detail;
      out.k_end = k + 1 > 0 ? k + 1 : 0;
      return;
    }
    if (k < n_log - 1)
      for (int s = 0; s < in.steps_per_sample; ++s) p.rk4(q, v, tau_hold, in.plant_step_s);
  }
}

double floor_step_us(const Model& model, int number, int repeat) {
  Data d(model);
  const Eigen::Index n = model.nv;
  Vec q = Vec::Constant(n, 0.3), v = Vec::Constant(n, 0.2), a = Vec::Constant(n, 0.1);
  double best = std::numeric_limits<double>::infinity();
  volatile double sink = 0.0;
  for (int r = 0; r < repeat; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < number; ++i) {
      for (int s = 0; s < 4; ++s) sink = sink + pinocchio::aba(model, d, CRef(q), CRef(v), CRef(a))[0];
      sink = sink + pinocchio::rnea(model, d, CRef(q), CRef(v), CRef(a))[0];
    }
    const double us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count();
    best = std::min(best, us / number);
  }
  return best;
}

}  // namespace adaptarm
