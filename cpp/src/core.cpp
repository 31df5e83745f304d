// The one translation unit that includes Pinocchio's algorithms. Every call passes
// Eigen::Ref<const VectorXd> arguments, so it binds to the instantiations compiled into
// libpinocchio_default (PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION): the same machine code that
// Python's pin.aba / pin.rnea run, and a short compile.
#include "adaptarm/core.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <sstream>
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

// ------------------------------------------------------------------------------- checks
namespace check {
void fail(const std::string& field, const std::string& problem) { throw std::invalid_argument(field + ": " + problem); }

void size(const std::string& field, Eigen::Index got, Eigen::Index want) {
  if (got != want) fail(field, "expected " + std::to_string(want) + " values, got " + std::to_string(got));
}

void shape(const std::string& field, Eigen::Index rows, Eigen::Index cols, Eigen::Index want_rows,
           Eigen::Index want_cols) {
  if (rows != want_rows || cols != want_cols)
    fail(field, "expected shape (" + std::to_string(want_rows) + ", " + std::to_string(want_cols) + "), got (" +
                    std::to_string(rows) + ", " + std::to_string(cols) + ")");
}

void positive(const std::string& field, double x, bool allow_inf) {
  if (!(x > 0.0) || (!allow_inf && !std::isfinite(x))) {
    std::ostringstream os;
    os << "must be " << (allow_inf ? "> 0" : "finite and > 0") << ", got " << x;
    fail(field, os.str());
  }
}

void model(const std::string& field, const Model& m) {
  if (m.nv < 1 || m.njoints < 2) fail(field, "the model has no joint");
  if (m.nq != m.nv) fail(field, "nq != nv (joints whose configuration is not one angle)");
  if (!m.mimicking_joints.empty() || m.nvExtended != m.nv) fail(field, "mimic joints have no native dynamics");
  // A text archive is trusted by Pinocchio's loader: check that its per-joint tables agree.
  const auto nj = static_cast<std::size_t>(m.njoints);
  for (std::size_t size : {m.joints.size(), m.parents.size(), m.inertias.size(), m.jointPlacements.size(),
                           m.nqs.size(), m.idx_qs.size(), m.nvs.size(), m.idx_vs.size(), m.subtrees.size(),
                           m.supports.size(), m.children.size()})
    if (size != nj) fail(field, "inconsistent model (per-joint tables of different lengths)");
  int nq = 0, nv = 0;
  for (std::size_t i = 1; i < nj; ++i) {
    const auto& j = m.joints[i];
    if (m.parents[i] >= i || j.nq() != m.nqs[i] || j.nv() != m.nvs[i] || j.idx_q() != m.idx_qs[i] ||
        j.idx_v() != m.idx_vs[i] || j.idx_q() < 0 || j.idx_v() < 0 || j.idx_q() + j.nq() > m.nq ||
        j.idx_v() + j.nv() > m.nv)
      fail(field, "inconsistent model (joint " + std::to_string(i) + ")");
    nq += j.nq();
    nv += j.nv();
  }
  if (nq != m.nq || nv != m.nv) fail(field, "inconsistent model (joint sizes do not add up to nq, nv)");
  if (m.armature.size() != m.nv) fail(field, "inconsistent model (armature size != nv)");
  for (std::size_t i = 1; i < m.inertias.size(); ++i)
    if (!m.inertias[i].toDynamicParameters().allFinite()) fail(field, "a body's inertia is not finite");
  if (!m.armature.allFinite()) fail(field, "the armature is not finite");
  if (!m.gravity.toVector().allFinite()) fail(field, "the gravity is not finite");
}
}  // namespace check

Model model_from_string(const std::string& text, const std::string& field) {
  Model m;
  try {
    m.loadFromString(text);
  } catch (const std::exception& exc) {
    check::fail(field, std::string("not a Pinocchio model text archive (") + exc.what() + ")");
  }
  return m;
}

std::string model_to_string(const Model& model) { return model.saveToString(); }

// -------------------------------------------------------------------------------- plant
Friction::Kind Friction::from_int(int kind) {
  if (kind < None || kind > Sigmoid)
    check::fail("friction_kind", "must be 0 (none), 1 (viscous_coulomb) or 2 (sigmoid), got " + std::to_string(kind));
  return static_cast<Kind>(kind);
}

void Friction::check(Eigen::Index n) const {
  from_int(static_cast<int>(kind));
  const std::pair<const char*, const Vec*> all[] = {{"viscous", &viscous}, {"coulomb", &coulomb},
                                                    {"smoothing", &smoothing}, {"a", &a},
                                                    {"b", &b},             {"c", &c}};
  for (int i = 0; i < 6; ++i) {
    const auto& [name, v] = all[i];
    // the parameters of the kind: n entries; the others: n or none
    const bool used = (kind == ViscousCoulomb && i < 3) || (kind == Sigmoid && i >= 3);
    if (used || v->size() != 0) check::size(std::string("friction.") + name, v->size(), n);
    check::finite(std::string("friction.") + name, *v);
  }
  if (kind == ViscousCoulomb && !(smoothing.array() > 0.0).all())
    check::fail("friction.smoothing", "must be > 0 (the tanh smoothing velocity)");
}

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
  check::model("Plant.model", model_);
  const int n = static_cast<int>(model_.nv);
  friction_.check(n);
  for (int i = 0; i < 4; ++i) datas_.emplace_back(model_);
  for (Vec* v : {&tau_f_, &qt_, &v2_, &v3_, &v4_, &a1_, &a2_, &a3_, &a4_}) v->setZero(n);
}

void Plant::check_state(const Vec& q, const Vec& v, const Vec& tau) const {
  const std::pair<const char*, const Vec*> args[] = {{"q", &q}, {"v", &v}, {"tau", &tau}};
  for (const auto& [name, x] : args) {
    check::size(std::string("Plant.") + name, x->size(), model_.nv);
    check::finite(std::string("Plant.") + name, *x);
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


VelocityFromPosition::VelocityFromPosition(double cutoff_hz) : cutoff_hz_(cutoff_hz) {
  check::positive("velocity_filter_cutoff_hz", cutoff_hz, true);
}

void VelocityFromPosition::state(State& out, const std::string& prefix) const {
  out.add(prefix + "q_prev", q_prev_);
  out.add(prefix + "v", v_);
}

// --------------------------------------------------------------------------- controllers
void Controller::reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) {
  if (!std::isfinite(t_s)) check::fail("reset.t_s", "must be finite");
  check::size("reset.q", q.size(), n_);
  check::finite("reset.q", q);
  if (qd) {
    check::size("reset.qd", qd->size(), n_);
    check::finite("reset.qd", *qd);
  } else if (needs_velocity()) {
    check::fail("measurement.mode", "position_velocity needs velocity measurements");
  }
  check::positive("reset.sample_period_s", sample_period_s);
  ready_ = false;
  torque_clipped_ = false;
  do_reset(t_s, q, qd, sample_period_s);
  ready_ = true;
}

State Controller::state() const {
  if (!ready_) check::fail("state", "called before reset");
  State out;
  do_state(out);
  return out;
}

void Controller::check_step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                            const Vec& qdd_ref, const Vec& r) const {
  if (!ready_) check::fail("step", "called before reset");
  if (!std::isfinite(t_s)) check::fail("step.t_s", "must be finite");
  const std::pair<const char*, const Vec*> args[] = {{"q", &q},           {"qd", qd},          {"q_ref", &q_ref},
                                                     {"qd_ref", &qd_ref}, {"qdd_ref", &qdd_ref}, {"r", &r}};
  for (const auto& [name, x] : args) {
    if (!x) {
      if (needs_velocity()) check::fail("step.qd", "this controller needs velocity measurements");
      continue;
    }
    check::size(std::string("step.") + name, x->size(), n_);
    check::finite(std::string("step.") + name, *x);
  }
}

namespace {
void check_gains(const char* field, const Vec& g, Eigen::Index n) {
  check::size(field, g.size(), n);
  check::finite(field, g);
}
}  // namespace

FixedGainLaw::FixedGainLaw(Model model, Vec kp, Vec kd, const char* kp_field, const char* kd_field,
                           double cutoff_hz, std::string name)
    : model_(std::move(model)), kp_(std::move(kp)), kd_(std::move(kd)), vel_(cutoff_hz), name_(std::move(name)) {
  check::model("controller.model", model_);
  n_ = model_.nv;
  data_ = Data(model_);
  check_gains(kp_field, kp_, n_);
  check_gains(kd_field, kd_, n_);
}

void FixedGainLaw::do_reset(double, const Vec& q, const Vec*, double T) {
  data_ = Data(model_);
  tau_.setZero(n_);
  tmp_.setZero(n_);
  vel_.reset(q, T);
  signals_.clear();
}

void FixedGainLaw::law_state(State& out, const char* buffer) const {
  vel_.state(out, "velocity_filter.");
  out.add(buffer, tau_);
}

void FixedGainLaw::feedback(const Vec& q, const Vec& qd, const Vec& q_ref, const Vec& qd_ref, const Vec* qdd_ref) {
  tau_ = q_ref - q;
  tau_.array() *= kp_.array();
  if (qdd_ref) tau_ += *qdd_ref;
  tmp_ = qd_ref - qd;
  tmp_.array() *= kd_.array();
  tau_ += tmp_;
}

ComputedTorque::ComputedTorque(Model model, Vec kp, Vec kd, double cutoff_hz, std::string name)
    : FixedGainLaw(std::move(model), std::move(kp), std::move(kd), "controller.kp_per_s2", "controller.kd_per_s",
                   cutoff_hz, std::move(name)) {}

void ComputedTorque::do_reset(double t_s, const Vec& q, const Vec* qd, double T) {
  FixedGainLaw::do_reset(t_s, q, qd, T);
  signals_ = {{"u", tau_.data(), tau_.size()}};
}

const Vec& ComputedTorque::step(double, const Vec& q, const Vec* qd_meas, const Vec& q_ref, const Vec& qd_ref,
                                const Vec& qdd_ref, const Vec&) {
  const Vec& qd = vel_.source(q, qd_meas);
  feedback(q, qd, q_ref, qd_ref, &qdd_ref);  // Egeland (1987) eq. 2: u = qdd_r + Kp e + Kd e'
  // tau = M(q) u + C(q, qd) qd + g(q)
  return pinocchio::rnea(model_, data_, CRef(q), CRef(qd), CRef(tau_));
}

PDGravity::PDGravity(Model model, Vec kp, Vec kd, double cutoff_hz, std::string name)
    : FixedGainLaw(std::move(model), std::move(kp), std::move(kd), "controller.kp_Nm_per_rad",
                   "controller.kd_Nms_per_rad", cutoff_hz, std::move(name)) {}

const Vec& PDGravity::step(double, const Vec& q, const Vec* qd_meas, const Vec& q_ref, const Vec& qd_ref,
                           const Vec&, const Vec&) {
  const Vec& qd = vel_.source(q, qd_meas);
  feedback(q, qd, q_ref, qd_ref, nullptr);  // tau = Kp e + Kd e' + g(q)
  tau_ += pinocchio::computeGeneralizedGravity(model_, data_, CRef(q));
  return tau_;
}

// ---------------------------------------------------------------------------- estimators
void ParameterEstimator::state(State& out, const std::string& prefix) const {
  out.add(prefix + "theta", theta);
  out.add(prefix + "innovation", innovation);
  out.add(prefix + "P", P);
  out.add(prefix + "K", K);
  if (tracks_information()) out.add(prefix + "information", information);
}

// ---------------------------------------------------------------------------------- RPEM
namespace {
/// The shared configuration of the covariance estimators (Python's CovarianceEstimator):
/// theta0 (p >= 1), P0 (p x p) and W (m x m, m >= 1), finite.
void check_covariance(const Vec& theta0, const Mat& P0, const Mat& W) {
  const Eigen::Index p = theta0.size(), m = W.rows();
  if (p < 1) check::fail("estimator.theta0", "needs at least one parameter");
  if (m < 1) check::fail("estimator.W", "needs at least one measurement");
  check::shape("estimator.P0", P0.rows(), P0.cols(), p, p);
  check::shape("estimator.W", W.rows(), W.cols(), m, m);
  check::finite("estimator.theta0", theta0);
  check::finite("estimator.P0", P0);
  check::finite("estimator.W", W);
}
}  // namespace

RPEMEstimator::RPEMEstimator(RPEMConfig cfg) : cfg_(std::move(cfg)) {
  check_covariance(cfg_.theta0, cfg_.P0, cfg_.W);
  const Eigen::Index p = cfg_.theta0.size(), m = cfg_.W.rows();
  check::shape("estimator.V", cfg_.V.rows(), cfg_.V.cols(), p, p);
  check::shape("estimator.Winv", cfg_.Winv.rows(), cfg_.Winv.cols(), m, m);
  if (cfg_.theta_min.size() != 0) check::size("estimator.theta_min", cfg_.theta_min.size(), p);
  if (cfg_.theta_max.size() != 0) check::size("estimator.theta_max", cfg_.theta_max.size(), p);
  check::finite("estimator.V", cfg_.V);
  check::finite("estimator.Winv", cfg_.Winv);
  check::not_nan("estimator.theta_min", cfg_.theta_min);
  check::not_nan("estimator.theta_max", cfg_.theta_max);
  check::positive("estimator.trace_limit", cfg_.trace_limit, true);
  if (!(std::isfinite(cfg_.dead_zone) && cfg_.dead_zone >= 0.0))
    check::fail("estimator.dead_zone", "must be finite and >= 0");
}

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
RLSEstimator::RLSEstimator(RLSConfig cfg) : cfg_(std::move(cfg)) {
  check_covariance(cfg_.theta0, cfg_.P0, cfg_.W);
  if (!(cfg_.forgetting > 0.0 && cfg_.forgetting <= 1.0))
    check::fail("estimator.forgetting", "must be in (0, 1]");
}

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
    : model_(cfg.model ? *cfg.model : model_from_string(cfg.bare_model, "bare_model")), data_(model_),
      j_(cfg.tool_joint),
      col0_(10 * (static_cast<Eigen::Index>(cfg.tool_joint) - 1)), TS_(cfg.TS), pi_link_fixed_(cfg.pi_link_fixed),
      pi_all_(cfg.pi_all), armature_(model_.armature), minv_upper_only_(cfg.minv_upper_only) {
  check::model("bare_model", model_);
  gravity_ = model_.gravity;
  const Eigen::Index n = model_.nv, p = TS_.cols();
  if (j_ < 1 || j_ >= model_.njoints)
    check::fail("tool_joint", "must be a joint id in 1.." + std::to_string(model_.njoints - 1) + ", got " +
                                  std::to_string(j_));
  if (p < 1) check::fail("TS", "needs at least one parameter column");
  check::shape("TS", TS_.rows(), p, 10, p);
  check::size("pi_link_fixed", pi_link_fixed_.size(), 10);
  check::size("pi_all", pi_all_.size(), 10 * (static_cast<Eigen::Index>(model_.njoints) - 1));
  check::finite("TS", TS_);
  check::finite("pi_link_fixed", pi_link_fixed_);
  check::finite("pi_all", pi_all_);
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


// ------------------------------------------------------------------------------ gradient
GradientEstimator::GradientEstimator(GradientConfig cfg) : cfg_(std::move(cfg)) {
  const Eigen::Index p = cfg_.theta0.size();
  if (p < 1) check::fail("estimator.theta0", "needs at least one parameter");
  check::shape("estimator.gamma", cfg_.gamma.rows(), cfg_.gamma.cols(), p, p);
  check::finite("estimator.theta0", cfg_.theta0);
  check::finite("estimator.gamma", cfg_.gamma);
  if (cfg_.project_inertia && p != 10) check::fail("project_inertia", "needs the 'full' map (p = 10)");
}

void GradientEstimator::start(double T, Eigen::Index m) {
  T_ = T;
  m_ = m;
  reset();
}

void GradientEstimator::reset() {
  const Eigen::Index p = cfg_.theta0.size();
  theta = cfg_.theta0;
  if (cfg_.project) physical_projection(theta, cfg_.project_inertia);
  innovation.setZero(m_);
  g1_.setZero(p);
  g2_.setZero(p);
}

void GradientEstimator::state(State& out, const std::string& prefix) const {
  out.add(prefix + "theta", theta);
  out.add(prefix + "innovation", innovation);
}

void GradientEstimator::update(const Vec& eps, const Eigen::Ref<const Mat>& psi) {
  innovation = eps;
  g1_.noalias() = psi * eps;  // theta += T Gamma (psi eps)
  g2_.noalias() = cfg_.gamma * g1_;
  theta += T_ * g2_;
  if (cfg_.project) physical_projection(theta, cfg_.project_inertia);
}

// --------------------------------------------------------------------------- predictor
SensitivityPredictor::SensitivityPredictor(Eigen::Index n, Eigen::Index p, bool position_velocity,
                                           bool exact_prediction, Vec K1, Vec K2T)
    : n_(n), p_(p), pv_(position_velocity), exact_(exact_prediction), K1_(std::move(K1)), K2T_(std::move(K2T)) {
  check::size("controller.K1", K1_.size(), n);
  check::size("controller.K2_times_T", K2T_.size(), n);
  check::finite("controller.K1", K1_);
  check::finite("controller.K2_times_T", K2T_);
}

void SensitivityPredictor::reset(const Vec& q0, const Vec* qd0, double T) {
  T_ = T;
  K2_ = K2T_ / T;
  a1_ = (1.0 - K1_.array()) - K2T_.array();  // (I - K1 - T K2) in (19a)
  xbar1 = q0;
  xbar2 = qd0 ? *qd0 : Vec::Zero(n_);
  xhat1 = xbar1;
  xhat2 = xbar2;
  Z1.setZero(n_, p_);
  Z2.setZero(n_, p_);
  z1_old_.setZero(n_, p_);
  psi.setZero(p_, n_);
  eps.setZero(n_);
}

void SensitivityPredictor::error(const Vec& q, const Vec* qd) {
  if (!pv_) {
    eps = q - xbar1;       // (16)
    psi = Z1.transpose();  // (20)
  } else {
    eps = *qd - xbar2;     // eps_2 only: eps_1 is insensitive (22)
    psi = Z2.transpose();  // (24)
  }
}

void SensitivityPredictor::correct(const Vec& q, const Vec* qd) {
  if (!pv_) {
    xhat1 = K1_.cwiseProduct(eps);
    xhat1 += xbar1;  // (17a)
    xhat2 = K2_.cwiseProduct(eps);
    xhat2 += xbar2;  // (17b)
  } else {
    xhat1 = q;    // (21a)
    xhat2 = *qd;  // (21b)
  }
}

void SensitivityPredictor::state(State& out, const std::string& prefix) const {
  out.add(prefix + "xbar1", xbar1);
  out.add(prefix + "xbar2", xbar2);
  out.add(prefix + "xhat1", xhat1);
  out.add(prefix + "xhat2", xhat2);
  out.add(prefix + "Z1", Z1);
  out.add(prefix + "Z2", Z2);
  out.add(prefix + "_z1_old", z1_old_);
  out.add(prefix + "eps", eps);
}

void SensitivityPredictor::propagate(const Vec& u, const Mat& A) {
  const double T = T_;
  if (!pv_) {
    z1_old_ = Z1;
    Z1.array().colwise() *= a1_.array();  // (19a): Z1 <- (I - K1 - T K2) Z1 + T Z2
    Z1 += T * Z2;
    Z2 -= (z1_old_.array().colwise() * K2_.array()).matrix();  // (19b): Z2 <- Z2 - K2 Z1_old - T M^-1 Y
    Z2 -= T * A;
    if (exact_) Z1 -= (0.5 * T * T) * A;
    xbar1 = xhat2 * T;  // (14a)
    xbar1 += xhat1;
    if (exact_) xbar1 += (0.5 * T * T) * u;
  } else {
    Z2 = A * (-T);  // (23b) with the minus sign restored
  }
  xbar2 = u * T;  // (14b)
  xbar2 += xhat2;
}

// ------------------------------------------------------------------- gradient baselines
PayloadAdaptive::PayloadAdaptive(const RegressorConfig& reg, Vec theta0, Mat gamma, bool project,
                                 bool project_inertia, double cutoff_hz, std::string name,
                                 std::initializer_list<std::pair<const char*, const Vec*>> gains, bool freeze)
    : reg_(reg), est_(GradientConfig{std::move(theta0), std::move(gamma), project, project_inertia}),
      vel_(cutoff_hz), name_(std::move(name)), freeze_(freeze) {
  n_ = reg_.n();
  if (est_.p() != reg_.p())
    check::fail("estimator.theta0",
                "has " + std::to_string(est_.p()) + " entries, the parameterization " + std::to_string(reg_.p()));
  for (const auto& [field, g] : gains) check_gains(field, *g, n_);
}

void PayloadAdaptive::start(const Vec& q, double T) {
  T_ = T;
  est_.start(T, n_);  // GradientEstimator.reset: theta0, projected
  reg_.set_theta(est_.theta);
  vel_.reset(q, T);
  psi_.setZero(est_.p(), n_);
}

void PayloadAdaptive::adaptive_state(State& out) const {
  vel_.state(out, "velocity_filter.");
  est_.state(out, "estimator.");
}

SlotineLi::SlotineLi(const RegressorConfig& reg, Vec theta0, Mat gamma, Vec lam, Vec kd, bool project,
                     bool project_inertia, double cutoff_hz, std::string name, bool freeze_while_clipped)
    : PayloadAdaptive(reg, std::move(theta0), std::move(gamma), project, project_inertia, cutoff_hz, std::move(name),
                      {{"controller.lambda_per_s", &lam}, {"controller.kd_Nms_per_rad", &kd}}, freeze_while_clipped),
      lam_(std::move(lam)), kd_(std::move(kd)) {}

void SlotineLi::do_reset(double, const Vec& q, const Vec*, double T) {
  start(q, T);
  for (Vec* v : {&s_, &qd_r_, &qdd_r_, &a2_, &va_, &vb_, &tau_, &tmp_}) v->setZero(n_);
  y_.setZero(n_, reg_.pi_all().size());
  y_theta_.setZero(n_, est_.p());
  signals_ = {{"theta_hat", est_.theta.data(), est_.p()}, {"s", s_.data(), n_}};
}

void SlotineLi::do_state(State& out) const {
  adaptive_state(out);
  out.add("s", s_);
  out.add("_qd_r", qd_r_);
  out.add("_qdd_r", qdd_r_);
  out.add("_va", va_);
  out.add("_vb", vb_);
}

const Vec& SlotineLi::step(double, const Vec& q, const Vec* qd_meas, const Vec& q_ref, const Vec& qd_ref,
                           const Vec& qdd_ref, const Vec&) {
  const Vec& qd = vel_.source(q, qd_meas);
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
  // Adaptation, after the torque: theta' = -Gamma Y_theta^T s (eps = s, psi = -Y_theta^T)
  y_theta_.noalias() = y_.middleCols(reg_.tool_column(), 10) * reg_.TS();
  psi_ = -y_theta_.transpose();
  if (adapts()) est_.update(s_, psi_);
  reg_.set_theta(est_.theta);
  return tau_;
}

CraigHsuSastry::CraigHsuSastry(const RegressorConfig& reg, Vec theta0, Mat gamma, Vec psi, Vec kp, Vec kv,
                               bool project, bool project_inertia, double acc_cutoff_hz, double cutoff_hz,
                               std::string name, bool freeze_while_clipped)
    : PayloadAdaptive(reg, std::move(theta0), std::move(gamma), project, project_inertia, cutoff_hz, std::move(name),
                      {{"controller.lambda_per_s", &psi}, {"controller.kp_per_s2", &kp}, {"controller.kd_per_s", &kv}},
                      freeze_while_clipped),
      psi_gain_(std::move(psi)), kp_(std::move(kp)), kv_(std::move(kv)), acc_cutoff_hz_(acc_cutoff_hz) {
  if (std::isnan(acc_cutoff_hz)) check::fail("controller.acceleration_filter_cutoff_hz", "must not be NaN");
}

void CraigHsuSastry::do_reset(double, const Vec& q, const Vec*, double T) {
  start(q, T);
  alpha_ = acc_cutoff_hz_ > 0 ? std::exp(-2.0 * M_PI * acc_cutoff_hz_ * T) : 0.0;
  has_prev_ = false;
  for (Vec* v : {&qdd_est_, &raw_, &e_, &ed_, &u_, &tmp_, &e1_, &q_prev_, &qd_prev_, &e1_prev_}) v->setZero(n_);
  b_.setZero(n_, 1);
  w_.setZero(n_, 1);
  y_theta_.setZero(n_, est_.p());
  signals_ = {{"theta_hat", est_.theta.data(), est_.p()}, {"qdd_est", qdd_est_.data(), n_}};
}

void CraigHsuSastry::do_state(State& out) const {
  adaptive_state(out);
  out.add("qdd_est", qdd_est_);
  out.add("_has_prev", has_prev_ ? 1.0 : 0.0);
  out.add("_q_prev", q_prev_);
  out.add("_qd_prev", qd_prev_);
  out.add("_e1_prev", e1_prev_);
  out.add("_u", u_);
  out.add("_e1", e1_);
  out.add("_tmp", b_);
}

const Vec& CraigHsuSastry::step(double, const Vec& q, const Vec* qd_meas, const Vec& q_ref, const Vec& qd_ref,
                                const Vec& qdd_ref, const Vec&) {
  const Vec& qd = vel_.source(q, qd_meas);
  if (has_prev_) {
    // qdd estimate over the last sample: low-passed backward difference of the velocity
    raw_ = qd - qd_prev_;
    raw_ /= T_;
    qdd_est_ *= alpha_;
    qdd_est_ += (1.0 - alpha_) * raw_;
    // theta' = Gamma Y_theta^T M_hat^-1 (e' + psi e), all at the previous sample
    y_theta_.noalias() = reg_.joint_torque_regressor(q_prev_, qd_prev_, qdd_est_).middleCols(reg_.tool_column(), 10) *
                         reg_.TS();
    psi_ = y_theta_.transpose();
    b_.col(0) = e1_prev_;
    reg_.solve_mass(q_prev_, b_, w_);  // M_hat^-1 E1
    tmp_ = w_.col(0);
    if (adapts()) est_.update(tmp_, psi_);  // eps = M_hat^-1 E1, psi = Y_theta^T
  }
  e_ = q_ref - q;
  ed_ = qd_ref - qd;
  u_ = kp_.cwiseProduct(e_);  // u = qdd_d + Kv e' + Kp e
  tmp_ = kv_.cwiseProduct(ed_);
  u_ += tmp_;
  u_ += qdd_ref;
  reg_.torque_and_regressor(q, qd, u_, est_.theta);  // tau = RNEA(q, qd, u; theta_hat)
  e1_ = psi_gain_.cwiseProduct(e_);                   // E1 = e' + psi e
  e1_ += ed_;
  q_prev_ = q;
  qd_prev_ = qd;
  e1_prev_ = e1_;
  has_prev_ = true;
  return reg_.tau;
}
// --------------------------------------------------------------------------- Kim-Shin
KimShinAMFC::KimShinAMFC(KimShinConfig cfg, double cutoff_hz, std::string name)
    : cfg_(std::move(cfg)), vel_(cutoff_hz), name_(std::move(name)) {
  const Eigen::Index n = cfg_.H.rows();
  if (n < 1) check::fail("controller.H", "must be (n, 2n) with n >= 1 joints, got an empty matrix");
  n_ = n;
  check::shape("controller.H", cfg_.H.rows(), cfg_.H.cols(), n, 2 * n);
  check::shape("controller.K_y", cfg_.K_y.rows(), cfg_.K_y.cols(), n, 2 * n);
  check::shape("controller.K_r", cfg_.K_r.rows(), cfg_.K_r.cols(), n, n);
  check::finite("controller.H", cfg_.H);
  check::finite("controller.K_y", cfg_.K_y);
  check::finite("controller.K_r", cfg_.K_r);
  // The gains of the mode: one per joint (decoupled) or matrices; the others: the same or empty.
  const std::pair<const char*, const Vec*> vecs[] = {
      {"controller.F", &cfg_.F}, {"controller.F_prime", &cfg_.F_prime}, {"controller.M", &cfg_.M},
      {"controller.M_prime", &cfg_.M_prime}, {"controller.N", &cfg_.N}, {"controller.G_position", &cfg_.G_position},
      {"controller.G_velocity", &cfg_.G_velocity}};
  for (const auto& [field, g] : vecs) {
    if (cfg_.decoupled || g->size() != 0) check::size(field, g->size(), n);
    check::finite(field, *g);
  }
  const std::pair<const char*, const Mat*> mats[] = {
      {"controller.F", &cfg_.F_mat}, {"controller.F_prime", &cfg_.F_prime_mat}, {"controller.M", &cfg_.M_mat},
      {"controller.M_prime", &cfg_.M_prime_mat}, {"controller.N", &cfg_.N_mat}, {"controller.G", &cfg_.G_mat}};
  for (const auto& [field, g] : mats) {
    const Eigen::Index k = g == &cfg_.G_mat ? 2 * n : n;
    if (!cfg_.decoupled || g->size() != 0) check::shape(field, g->rows(), g->cols(), k, k);
    check::finite(field, *g);
  }
}

void KimShinAMFC::do_reset(double, const Vec& q, const Vec*, double T) {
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

void KimShinAMFC::do_state(State& out) const {
  vel_.state(out, "velocity_filter.");
  if (cfg_.decoupled) {
    out.add("Ip", Ip_);
    out.add("Iv", Iv_);
    out.add("Ir", Ir_);
    out.add("_gp", gp_);
    out.add("_gv", gv_);
    out.add("_gr", gr_);
  } else {
    out.add("Iy", Iy_);
    out.add("Ir_full", Irf_);
  }
  out.add("_v", v_);
  out.add("_dKp", dKp_);
  out.add("_dKv", dKv_);
  out.add("_dKr", dKr_);
}

const Vec& KimShinAMFC::step(double, const Vec& q, const Vec* qd_meas, const Vec& q_ref, const Vec& qd_ref,
                             const Vec&, const Vec& r) {
  const Vec& qd = vel_.source(q, qd_meas);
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
                                     bool exact_prediction, Vec kp, Vec kd, Vec K1, Vec K2T, std::string name,
                                     ClippedTorque clipped)
    : EgelandAdaptiveCT(reg, std::make_unique<RPEMEstimator>(std::move(est)), position_velocity, exact_prediction,
                        std::move(kp), std::move(kd), std::move(K1), std::move(K2T), std::move(name),
                        std::move(clipped)) {}

EgelandAdaptiveCT::EgelandAdaptiveCT(const RegressorConfig& reg, RLSConfig est, bool position_velocity,
                                     bool exact_prediction, Vec kp, Vec kd, Vec K1, Vec K2T, std::string name,
                                     ClippedTorque clipped)
    : EgelandAdaptiveCT(reg, std::make_unique<RLSEstimator>(std::move(est)), position_velocity, exact_prediction,
                        std::move(kp), std::move(kd), std::move(K1), std::move(K2T), std::move(name),
                        std::move(clipped)) {}

EgelandAdaptiveCT::EgelandAdaptiveCT(const RegressorConfig& reg, std::unique_ptr<ParameterEstimator> est,
                                     bool position_velocity, bool exact_prediction, Vec kp, Vec kd, Vec K1, Vec K2T,
                                     std::string name, ClippedTorque clipped)
    : reg_(reg), est_(std::move(est)),
      pred_(reg_.n(), reg_.p(), position_velocity, exact_prediction, std::move(K1), std::move(K2T)),
      kp_(std::move(kp)), kd_(std::move(kd)), name_(std::move(name)), clipped_(std::move(clipped)) {
  n_ = reg_.n();
  if (est_->p() != reg_.p())
    check::fail("estimator.theta0",
                "has " + std::to_string(est_->p()) + " entries, the parameterization " + std::to_string(reg_.p()));
  if (est_->m() != n_)  // the prediction error has one entry per joint
    check::shape("estimator.W", est_->m(), est_->m(), n_, n_);
  check_gains("controller.kp_per_s2", kp_, n_);
  check_gains("controller.kd_per_s", kd_, n_);
  const Vec& lim = clipped_.torque_limits;
  if (lim.size() != 0) {  // "applied": the limits the loop clips at, as LoopInput's tau_limits
    check::size("torque_limits_Nm", lim.size(), n_);
    if (lim.hasNaN() || (lim.array() < 0.0).any()) check::fail("torque_limits_Nm", "must be >= 0 (inf: none)");
  }
  if (clipped_.project_inertia && est_->p() != 10) check::fail("project_inertia", "needs the 'full' map (p = 10)");
}

void EgelandAdaptiveCT::do_reset(double, const Vec& q, const Vec* qd, double T) {
  const Eigen::Index n = n_, p = est_->p();
  est_->reset();
  pred_.reset(q, qd, T);
  A_.setZero(n, p);
  u_.setZero(n);
  tmp_.setZero(n);
  x_hat_.setZero(2 * n);
  P_diag_.setZero(p);
  u_a_.setZero(n);
  b_.setZero(n, 1);
  w_.setZero(n, 1);
  reg_.set_theta(est_->theta);
  signals_ = {{"theta_hat", est_->theta.data(), p},
              {"P_diag", P_diag_.data(), p},
              {"innovation", est_->innovation.data(), est_->innovation.size()},
              {"x_hat", x_hat_.data(), 2 * n}};
  if (est_->tracks_information()) signals_.push_back({"information", est_->information.data(), p * p});
}

const Vec& EgelandAdaptiveCT::step(double, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                                   const Vec& qdd_ref, const Vec&) {
  const Eigen::Index n = n_;
  pred_.error(q, qd);  // (16) and (20), or (22) and (24)
  if (!(torque_clipped_ && clipped_.freeze)) {
    est_->update(pred_.eps, pred_.psi);  // (8)-(10)
    if (clipped_.project) physical_projection(est_->theta, clipped_.project_inertia);
  }
  pred_.correct(q, qd);  // (17) or (21)
  // (18): u = qdd_r - G1 (q_r - xhat1) - G2 (qd_r - xhat2), G1 = -Kp, G2 = -Kd
  u_ = q_ref - pred_.xhat1;
  u_.array() *= kp_.array();
  tmp_ = qd_ref - pred_.xhat2;
  tmp_.array() *= kd_.array();
  u_ += tmp_;
  u_ += qdd_ref;
  // (2) with the estimate: tau = RNEA(q, qd, u; theta_hat); one Cholesky of M_hat
  reg_.torque_and_regressor(pred_.xhat1, pred_.xhat2, u_, est_->theta);
  const Vec& lim = clipped_.torque_limits;
  if (lim.size() != 0 && (reg_.tau.array().abs() > lim.array()).any()) {
    propagate_applied();  // "applied": predict with the clipped torque
  } else {
    reg_.solve_mass(pred_.xhat1, reg_.y_theta, A_);  // M_hat^-1 Y_theta
    pred_.propagate(u_, A_);                         // (14), (19) or (23)
  }
  x_hat_.head(n) = pred_.xhat1;
  x_hat_.tail(n) = pred_.xhat2;
  P_diag_ = est_->P.diagonal();
  return reg_.tau;
}

void EgelandAdaptiveCT::propagate_applied() {
  const Vec& lim = clipped_.torque_limits;
  const Vec& tau = reg_.tau;
  b_.col(0) = tau.cwiseMax(-lim).cwiseMin(lim) - tau;  // tau_a - tau
  reg_.solve_mass(pred_.xhat1, b_, w_);
  u_a_ = u_ + w_.col(0);  // u_a = u + M_hat^-1 (tau_a - tau)
  // M_hat^-1 Y_theta(x, u_a): the regressor at the applied acceleration (reg_.tau is kept)
  reg_.y_theta.noalias() =
      reg_.joint_torque_regressor(pred_.xhat1, pred_.xhat2, u_a_).middleCols(reg_.tool_column(), 10) * reg_.TS();
  reg_.solve_mass(pred_.xhat1, reg_.y_theta, A_);
  pred_.propagate(u_a_, A_);
}

void EgelandAdaptiveCT::do_state(State& out) const {
  est_->state(out, "estimator.");
  pred_.state(out, "predictor.");
  out.add("u", u_);
  out.add("_A", A_);
  out.add("_x_hat", x_hat_);
  out.add("_P_diag", P_diag_);
}

// --------------------------------------------------------------------------------- loop
namespace {
constexpr double kAbsurdSignalSq = 1e24;     // simulation.py ABSURD_SIGNAL_SQ
constexpr double kMaxPlantSteps = 1e8;       // timing.py MAX_PLANT_STEPS

bool finite(double x) { return std::isfinite(x); }

void check_rows(const std::string& field, const RowMat& a, Eigen::Index rows, Eigen::Index n, bool optional) {
  if (optional && a.rows() == 0) return;
  check::shape(field, a.rows(), a.cols(), rows, n);
  check::finite(field, a);
}
}  // namespace

void LoopInput::validate() const {
  const Eigen::Index n = q0.size(), rows = times.size();
  if (n < 1) check::fail("q0", "needs at least one joint");
  if (rows < 1) check::fail("times", "needs at least one sample");
  check::finite("times", times);
  check_rows("ref_q", ref_q, rows, n, false);
  check_rows("ref_qd", ref_qd, rows, n, false);
  check_rows("ref_qdd", ref_qdd, rows, n, false);
  check_rows("ref_r", ref_r, rows, n, false);
  check_rows("noise_q", noise_q, rows + 1, n, true);
  check_rows("noise_qd", noise_qd, rows + 1, n, true);
  check::size("qd0", qd0.size(), n);
  check::size("tau_limits", tau_limits.size(), n);
  check::finite("q0", q0);
  check::finite("qd0", qd0);
  if (tau_limits.hasNaN() || (tau_limits.array() < 0.0).any()) check::fail("tau_limits", "must be >= 0 (inf: none)");
  if (n_pre < 0 || n_pre >= rows)
    check::fail("n_pre", "must be in 0.." + std::to_string(rows - 1) + ", got " + std::to_string(n_pre));
  check::positive("sample_period_s", sample_period_s);
  check::positive("plant_step_s", plant_step_s);
  if (steps_per_sample < 1) check::fail("steps_per_sample", "must be >= 1, got " + std::to_string(steps_per_sample));
  if (static_cast<double>(steps_per_sample) * static_cast<double>(rows) > kMaxPlantSteps)
    check::fail("steps_per_sample", "more than 1e8 RK4 steps per run");
  if (std::abs(steps_per_sample * plant_step_s - sample_period_s) > 1e-6 * sample_period_s)
    check::fail("plant_step_s", "steps_per_sample * plant_step_s must equal sample_period_s");
  if (torque_limits < Clip || torque_limits > Off)
    check::fail("torque_limits", "must be 0 (clip), 1 (flag) or 2 (off), got " + std::to_string(torque_limits));
  check::positive("max_speed_rad_s", max_speed_rad_s, true);
  if (!(std::isfinite(position_resolution_rad) && position_resolution_rad >= 0.0))
    check::fail("position_resolution_rad", "must be finite and >= 0");
}

namespace {
/// The checks of run_loop's other arguments.
void check_loop(const LoopInput& in, const std::vector<Plant*>& plants, const Controller& controller,
                const LoopOutput& out) {
  in.validate();
  const int n = in.n();
  if (plants.empty() || plants.size() != in.switch_k.size() + 1)
    check::fail("plants", "need one plant per payload state (switch_k has " + std::to_string(in.switch_k.size()) +
                              " entries, plants " + std::to_string(plants.size()) + ")");
  for (const Plant* p : plants) {
    if (!p) check::fail("plants", "a plant is None");
    if (p->n() != n) check::fail("plants", "a plant has " + std::to_string(p->n()) + " joints, q0 " + std::to_string(n));
  }
  if (controller.n() != n)
    check::fail("controller", "has " + std::to_string(controller.n()) + " joints, q0 " + std::to_string(n));
  if (!out.q || !out.qd || !out.tau || !out.step_ns || !out.plant_index || !out.saturated)
    check::fail("LoopOutput", "every log needs a buffer");
}
}  // namespace

void run_loop(const LoopInput& in, std::vector<Plant*>& plants, Controller& controller, LoopOutput& out) {
  using Map = Eigen::Map<const Vec>;
  check_loop(in, plants, controller, out);
  const int n = in.n(), n_log = in.n_log(), n_samples = in.n_samples();
  Vec q = in.q0, v = in.qd0;
  Vec mq(n), mqd(n), rq(n), rqd(n), rqdd(n), rr(n), tau_hold(n);
  const Vec& tau_lim = in.tau_limits;
  const bool check_limits = in.torque_limits != LoopInput::Off;
  const bool clip = in.torque_limits == LoopInput::Clip;
  const double res = in.position_resolution_rad;
  for (int j = 0; j < n; ++j) out.saturated[j] = 0;

  int noise_row = 0;
  auto measure = [&]() {
    mq = q;
    if (in.noise_q.rows() > 0) mq += in.noise_q.row(noise_row).transpose();
    if (res > 0) {
      for (int j = 0; j < n; ++j) mq[j] = std::nearbyint(mq[j] / res);  // np.round: half to even
      mq *= res;
    }
    if (in.has_velocity) {
      mqd = v;
      if (in.noise_qd.rows() > 0) mqd += in.noise_qd.row(noise_row).transpose();
    }
    ++noise_row;
  };
  const Vec* qd_ptr = in.has_velocity ? &mqd : nullptr;

  measure();
  controller.reset(in.times[0], mq, qd_ptr, in.sample_period_s);
  const auto& sigs = controller.signals();
  std::size_t active = 0;
  bool clipped = false;  // whether the torque now held was clipped (Python's _PythonLoop.clipped)
  out.k_end = n_log;
  out.diverged = false;
  const double max_sq = in.max_speed_rad_s * in.max_speed_rad_s;
  for (int idx = 0; idx < n_samples; ++idx) {
    const int k = idx - in.n_pre;
    const double t = in.times[idx];
    while (active < in.switch_k.size() && k >= in.switch_k[active]) ++active;
    Plant& p = *plants[active];
    measure();
    rq = in.ref_q.row(idx).transpose();
    rqd = in.ref_qd.row(idx).transpose();
    rqdd = in.ref_qdd.row(idx).transpose();
    rr = in.ref_r.row(idx).transpose();
    controller.set_torque_clipped(clipped);  // over the interval that ends now
    const auto c0 = std::chrono::steady_clock::now();
    const Vec& tau = controller.step(t, mq, qd_ptr, rq, rqd, rqdd, rr);
    const auto c1 = std::chrono::steady_clock::now();
    tau_hold = tau;
    if (check_limits) {
      if (k >= 0)
        for (int j = 0; j < n; ++j) out.saturated[j] += std::abs(tau_hold[j]) > tau_lim[j];
      if (clip) {
        clipped = (tau_hold.array().abs() > tau_lim.array()).any();
        tau_hold = tau_hold.cwiseMax(-tau_lim).cwiseMin(tau_lim);
      }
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
          const double x = Map(s.data, s.size).squaredNorm();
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
              Map(sigs[s].data, sigs[s].size);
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
  check::model("model", model);
  if (number < 1 || number > 10000000) check::fail("number", "must be in 1..1e7, got " + std::to_string(number));
  if (repeat < 1 || repeat > 1000) check::fail("repeat", "must be in 1..1000, got " + std::to_string(repeat));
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
