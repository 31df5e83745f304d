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

// ---------------------------------------------------------------------------- regressor
PayloadRegressor::PayloadRegressor(const RegressorConfig& cfg)
    : model_(model_from_string(cfg.bare_model)), data_(model_), j_(cfg.tool_joint),
      col0_(10 * (cfg.tool_joint - 1)), TS_(cfg.TS), pi_link_fixed_(cfg.pi_link_fixed), pi_all_(cfg.pi_all),
      armature_(model_.armature), minv_upper_only_(cfg.minv_upper_only) {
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

// --------------------------------------------------------------------------- Slotine-Li
SlotineLi::SlotineLi(const RegressorConfig& reg, Vec theta0, Mat gamma, Vec lam, Vec kd, bool project,
                     std::vector<int> mask, double cutoff_hz, std::string name)
    : reg_(reg), theta0_(std::move(theta0)), lam_(std::move(lam)), kd_(std::move(kd)), gamma_(std::move(gamma)),
      project_(project), mask_(std::move(mask)), vel_(cutoff_hz), name_(std::move(name)) {
  const Eigen::Index n = reg_.tau.size(), p = reg_.TS().cols();
  if (lam_.size() != n || kd_.size() != n) throw std::invalid_argument("SlotineLi: expected one gain per joint");
  if (theta0_.size() != p || gamma_.rows() != p || gamma_.cols() != p)
    throw std::invalid_argument("SlotineLi: theta0 and gamma must match p");
}

void SlotineLi::reset(double, const Vec& q, const Vec*, double T) {
  const Eigen::Index n = q.size(), p = theta0_.size();
  T_ = T;
  theta_ = theta0_;
  reg_.set_theta(theta_);
  vel_.reset(q, T);
  for (Vec* v : {&s_, &qd_r_, &qdd_r_, &zero_, &va_, &vb_, &tau_, &tmp_}) v->setZero(n);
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
  // Y = Y_rnea(q, 0, qdd_r) + [Y_rnea(q, qd + qd_r, 0) - Y_rnea(q, qd - qd_r, 0)] / 4
  y_ = reg_.joint_torque_regressor(q, zero_, qdd_r_);
  va_ = qd + qd_r_;
  vb_ = qd - qd_r_;
  y_ += 0.25 * reg_.joint_torque_regressor(q, va_, zero_);
  y_ -= 0.25 * reg_.joint_torque_regressor(q, vb_, zero_);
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
  if (project_)
    for (int i : mask_) theta_[i] = std::max(theta_[i], 0.0);
  reg_.set_theta(theta_);
  return tau_;
}

// ------------------------------------------------------------------------------ Egeland
EgelandAdaptiveCT::EgelandAdaptiveCT(const RegressorConfig& reg, RPEMConfig est, bool position_velocity,
                                     bool exact_prediction, Vec kp, Vec kd, Vec K1, Vec K2T, std::string name)
    : reg_(reg), est_(std::move(est)), pv_(position_velocity), exact_(exact_prediction), kp_(std::move(kp)),
      kd_(std::move(kd)), K1_(std::move(K1)), K2T_(std::move(K2T)), name_(std::move(name)) {
  const Eigen::Index n = reg_.tau.size();
  for (const Vec* g : {&kp_, &kd_, &K1_, &K2T_})
    if (g->size() != n) throw std::invalid_argument("EgelandAdaptiveCT: expected one gain per joint");
}

void EgelandAdaptiveCT::reset(double, const Vec& q, const Vec* qd, double T) {
  const Eigen::Index n = q.size(), p = est_.p();
  if (pv_ && !qd) throw std::invalid_argument("measurement.mode: position_velocity needs velocity measurements");
  T_ = T;
  K2_ = K2T_ / T;
  a1_ = (1.0 - K1_.array()) - K2T_.array();  // (I - K1 - T K2) in (19a)
  est_.reset();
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
  reg_.set_theta(est_.theta);
  signals_ = {{"theta_hat", est_.theta.data(), p},
              {"P_diag", P_diag_.data(), p},
              {"innovation", est_.innovation.data(), est_.innovation.size()},
              {"x_hat", x_hat_.data(), 2 * n}};
  if (est_.tracks_information()) signals_.push_back({"information", est_.information.data(), p * p});
}

const Vec& EgelandAdaptiveCT::step(double, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                                   const Vec& qdd_ref, const Vec&) {
  const double T = T_;
  const Eigen::Index n = q.size();
  if (!pv_) {
    eps_ = q - xbar1_;                     // (16)
    psi_ = Z1_.transpose();
    est_.update(eps_, psi_);  // Psi = Z1^T, (20)
    xhat1_ = K1_.cwiseProduct(eps_);
    xhat1_ += xbar1_;                      // (17a)
    xhat2_ = K2_.cwiseProduct(eps_);
    xhat2_ += xbar2_;                      // (17b)
  } else {
    eps_ = *qd - xbar2_;                   // eps_2 only: eps_1 is insensitive (22)
    psi_ = Z2_.transpose();
    est_.update(eps_, psi_);  // (24)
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
  reg_.torque_and_regressor(xhat1_, xhat2_, u_, est_.theta);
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
  P_diag_ = est_.P.diagonal();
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
