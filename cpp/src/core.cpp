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
  signals_ = {{"u", &u_}};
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
          const double x = s.second->squaredNorm();
          if (!finite(x) || x > kAbsurdSignalSq) {
            bad = s.first.c_str();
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
        if (out.signals[s]) Eigen::Map<Vec>(out.signals[s] + lo, n) = *sigs[s].second;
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
