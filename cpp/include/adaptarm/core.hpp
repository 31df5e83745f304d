// adaptarm native core: the RK4 zero-order-hold plant and the built-in fixed-model controllers
// on Pinocchio's C++ API. Python (src/adaptarm) is the readable reference; every operation
// here follows the order of its Python twin so that both backends agree to rounding.
//
// Real-time contract: `reset` sizes every buffer; `step` (controllers) and `Plant::rk4` perform
// no heap allocation (checked by cpp/tests/alloc_test.cpp).
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/LU>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>

namespace adaptarm {

using Vec = Eigen::VectorXd;
using Model = pinocchio::Model;
using Data = pinocchio::Data;

/// A Pinocchio model from the text archive that Python's `pin.Model.saveToString()` writes.
Model model_from_string(const std::string& text);
/// A model saved as text (round trip of model_from_string).
std::string model_to_string(const Model& model);

/// Joint friction tau_f(qd) (src/adaptarm/robots/friction.py): the plant accelerates under
/// tau - tau_f(qd).
struct Friction {
  enum Kind { None = 0, ViscousCoulomb = 1, Sigmoid = 2 };
  Kind kind = None;
  Vec viscous, coulomb, smoothing;  // tau_f = B qd + Fc tanh(qd / s)
  Vec a, b, c;                      // Gaz et al. (2019) eq. 5, offset so that tau_f(0) = 0
  /// out = tau_f(qd); no allocation.
  void torque(const Vec& qd, Vec& out) const;
};

/// Classical RK4 on ABA with the torque held (src/adaptarm/simulation.py Plant); one Data per stage.
class Plant {
 public:
  Plant(Model model, Friction friction);
  int n() const { return static_cast<int>(model_.nv); }
  const Model& model() const { return model_; }
  /// qdd = ABA(q, v, tau - tau_f(v)), into the stage's Data.
  const Vec& acceleration(const Vec& q, const Vec& v, const Vec& tau, int stage);
  /// Advance (q, v) in place by one RK4 step of length h with tau held.
  void rk4(Vec& q, Vec& v, const Vec& tau, double h);

 private:
  Model model_;
  Friction friction_;
  std::vector<Data> datas_;
  Vec tau_f_, qt_, v2_, v3_, v4_, a1_, a2_, a3_, a4_;
};

/// Velocity from sampled positions: v_k = a v_{k-1} + (1 - a) (q_k - q_{k-1}) / T,
/// a = exp(-2 pi f_c T) (src/adaptarm/controllers/base.py VelocityFromPosition).
class VelocityFromPosition {
 public:
  explicit VelocityFromPosition(double cutoff_hz = 50.0) : cutoff_hz_(cutoff_hz) {}
  void reset(const Vec& q, double sample_period_s);
  const Vec& update(const Vec& q);

 private:
  double cutoff_hz_, T_ = 0.0, alpha_ = 0.0;
  Vec q_prev_, v_, diff_;
};

/// The controller protocol of src/adaptarm/controllers/base.py. `qd` is nullptr when only
/// positions are measured.
class Controller {
 public:
  virtual ~Controller() = default;
  virtual std::string name() const = 0;
  virtual void reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) = 0;
  virtual const Vec& step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref,
                          const Vec& qd_ref, const Vec& qdd_ref, const Vec& r) = 0;
  /// An internal signal logged every sample: `size` doubles at `data` (row-major for matrices).
  struct Signal {
    std::string name;
    const double* data;
    Eigen::Index size;
  };
  /// The signals, valid after reset (their storage is not reallocated by step).
  const std::vector<Signal>& signals() const { return signals_; }

 protected:
  std::vector<Signal> signals_;
};

/// Computed torque on a fixed model (Egeland 1987, eq. 2):
/// tau = M(q) u + C(q, qd) qd + g(q) = RNEA(q, qd, u), u = qdd_r + Kp e + Kd e', e = q_r - q.
class ComputedTorque : public Controller {
 public:
  ComputedTorque(Model model, Vec kp_per_s2, Vec kd_per_s, double velocity_filter_cutoff_hz = 50.0,
                 std::string name = "computed_torque");
  std::string name() const override { return name_; }
  void reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) override;
  const Vec& step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                  const Vec& qdd_ref, const Vec& r) override;

 private:
  Model model_;
  Data data_;
  Vec kp_, kd_, u_, tmp_;
  VelocityFromPosition vel_;
  std::string name_;
};

/// PD plus gravity: tau = Kp e + Kd e' + g(q) (src/adaptarm/controllers/pd_gravity.py).
class PDGravity : public Controller {
 public:
  PDGravity(Model model, Vec kp_Nm_per_rad, Vec kd_Nms_per_rad, double velocity_filter_cutoff_hz = 50.0,
            std::string name = "pd_gravity");
  std::string name() const override { return name_; }
  void reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) override;
  const Vec& step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                  const Vec& qdd_ref, const Vec& r) override;

 private:
  Model model_;
  Data data_;
  Vec kp_, kd_, tau_, tmp_;
  VelocityFromPosition vel_;
  std::string name_;
};

using Mat = Eigen::MatrixXd;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

/// Recursive prediction error method in EKF form (Egeland 1987, sec. 3;
/// src/adaptarm/estimators/rpem.py RPEMEstimator), eqs. (8)-(10), with the same safeguards.
struct RPEMConfig {
  Vec theta0;
  Mat P0, V;
  Mat W, Winv;  // m x m, as the Python estimator holds them after reset(m)
  double trace_limit = 0.0;
  Vec theta_min, theta_max;  // empty: no bound
  double dead_zone = 0.0;
  bool track_information = false;
};

class RPEMEstimator {
 public:
  explicit RPEMEstimator(RPEMConfig cfg) : cfg_(std::move(cfg)) {}
  int p() const { return static_cast<int>(cfg_.theta0.size()); }
  bool tracks_information() const { return cfg_.track_information; }
  void reset();
  /// One update with prediction error eps (m) and sensitivity psi = -d eps / d theta (p x m).
  void update(const Vec& eps, const Eigen::Ref<const Mat>& psi);
  Vec theta, innovation;
  Mat P, K;
  RowMat information;

 private:
  void bound();
  RPEMConfig cfg_;
  Mat ppsi_, s_, kt_, pt_, kppsi_;
  Vec a_;
  Eigen::LLT<Mat> llt_;
  Eigen::PartialPivLU<Mat> lu_;
};

/// tau = RNEA(q, qd, qdd; theta) and Y_theta = d tau / d theta from Pinocchio's joint-torque
/// regressor; M(q; theta)^-1 products (src/adaptarm/regressor.py PayloadRegressor).
struct RegressorConfig {
  std::string bare_model;  // text archive of the bare model
  int tool_joint = 0;      // joint id j: columns 10 (j - 1) .. 10 j of the regressor
  Mat TS;                  // 10 x p: payload transform times the parameter map's S
  Vec pi_link_fixed;       // 10: tool link's parameters plus the transformed pi0
  Vec pi_all;              // 10 (njoints - 1): every body's parameters
  bool minv_upper_only = false;
};

class PayloadRegressor {
 public:
  explicit PayloadRegressor(const RegressorConfig& cfg);
  void set_theta(const Vec& theta);
  /// tau and Y_theta at (q, qd, qdd) with the payload theta, from one regressor call.
  void torque_and_regressor(const Vec& q, const Vec& qd, const Vec& qdd, const Vec& theta);
  /// out = M(q; theta)^-1 B, B (n x p).
  void solve_mass(const Vec& q, const Mat& B, Mat& out);
  /// Pinocchio's joint-torque regressor Y(q, v, a) (n x 10 (njoints - 1)), in the Data's buffer.
  const Mat& joint_torque_regressor(const Vec& q, const Vec& v, const Vec& a);
  const Vec& pi_all() const { return pi_all_; }
  const Vec& armature() const { return armature_; }
  const Mat& TS() const { return TS_; }
  Eigen::Index tool_column() const { return col0_; }
  Vec tau;
  Mat y_theta;

 private:
  Model model_;
  Data data_;
  int j_;
  Eigen::Index col0_;
  Mat TS_, minv_;
  Vec pi_link_fixed_, pi_all_, armature_, theta_, pi_tool_, col_;
  bool minv_upper_only_;
};

/// Egeland (1987) adaptive computed torque with RPEM load estimation
/// (src/adaptarm/controllers/egeland.py EgelandAdaptiveCT): eqs. (14)-(20) in position mode,
/// (21)-(24) in position-velocity mode, any p.
class EgelandAdaptiveCT : public Controller {
 public:
  EgelandAdaptiveCT(const RegressorConfig& reg, RPEMConfig est, bool position_velocity, bool exact_prediction,
                    Vec kp_per_s2, Vec kd_per_s, Vec K1, Vec K2_times_T, std::string name);
  std::string name() const override { return name_; }
  void reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) override;
  const Vec& step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                  const Vec& qdd_ref, const Vec& r) override;
  const RPEMEstimator& estimator() const { return est_; }

 private:
  PayloadRegressor reg_;
  RPEMEstimator est_;
  bool pv_, exact_;
  Vec kp_, kd_, K1_, K2T_, K2_, a1_;
  std::string name_;
  double T_ = 0.0;
  Vec xbar1_, xbar2_, xhat1_, xhat2_, u_, eps_, x_hat_, P_diag_, tmp_;
  Mat Z1_, Z2_, A_, z1_old_, psi_;
};

/// Slotine & Li (1987) adaptive control of the payload parameters
/// (src/adaptarm/controllers/baselines.py SlotineLi):
/// tau = Y(q, qd, qd_r, qdd_r) pi_hat - K_D s, theta_hat' = -Gamma Y_theta^T s (explicit Euler),
/// Y from three regressor calls by polarisation of the Christoffel C.
class SlotineLi : public Controller {
 public:
  SlotineLi(const RegressorConfig& reg, Vec theta0, Mat gamma, Vec lambda_per_s, Vec kd_Nms_per_rad, bool project,
            std::vector<int> projection_mask, double velocity_filter_cutoff_hz = 50.0, std::string name = "slotine_li");
  std::string name() const override { return name_; }
  void reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) override;
  const Vec& step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                  const Vec& qdd_ref, const Vec& r) override;

 private:
  PayloadRegressor reg_;
  Vec theta0_, lam_, kd_;
  Mat gamma_;
  bool project_;
  std::vector<int> mask_;
  VelocityFromPosition vel_;
  std::string name_;
  double T_ = 0.0;
  Vec theta_, s_, qd_r_, qdd_r_, zero_, va_, vb_, tau_, tmp_, g1_, g2_;
  Mat y_, y_theta_;
};

/// Inputs of the sampled-data loop (src/adaptarm/simulation.py simulate), everything precomputed:
/// row-major (rows x n) arrays. Row i of the reference and time arrays is sample i of the loop
/// (pre-roll first); noise rows: row 0 is the measurement before `reset`, row i + 1 sample i.
struct LoopInput {
  int n = 0;
  int n_samples = 0;  // pre-roll + logged
  int n_pre = 0;
  double sample_period_s = 0.0;
  int steps_per_sample = 1;
  double plant_step_s = 0.0;
  const double* times = nullptr;                                           // (n_samples)
  const double *ref_q = nullptr, *ref_qd = nullptr, *ref_qdd = nullptr, *ref_r = nullptr;  // (n_samples, n)
  const double* noise_q = nullptr;   // (n_samples + 1, n) added to q, or nullptr
  const double* noise_qd = nullptr;  // (n_samples + 1, n) added to qd, or nullptr
  bool has_velocity = true;
  double position_resolution_rad = 0.0;
  const double* q0 = nullptr;
  const double* qd0 = nullptr;
  enum TorqueLimits { Clip = 0, Flag = 1, Off = 2 } torque_limits = Flag;
  const double* tau_limits = nullptr;  // (n)
  double max_speed_rad_s = 1e3;
  std::vector<int> switch_k;  // plant index p is active from sample k >= switch_k[p - 1]
};

/// Logs, written into caller-owned (n_log, n) arrays; n_log = n_samples - n_pre.
struct LoopOutput {
  double* q = nullptr;
  double* qd = nullptr;
  double* tau = nullptr;
  std::vector<double*> signals;  // one (n_log, size) array per controller signal, or nullptr
  std::int64_t* step_ns = nullptr;
  std::int64_t* plant_index = nullptr;
  std::int64_t* saturated = nullptr;  // (n)
  // Filled by run_loop:
  int k_end = 0;
  bool diverged = false;
  double bad_t_s = 0.0;
  std::string bad_signal, bad_detail;
};

/// The hardware floor of one simulated step: the time of four ABA calls plus one RNEA call on
/// `model` [us], best of `repeat` batches of `number` (arguments: a fixed non-trivial state).
double floor_step_us(const Model& model, int number, int repeat = 7);

/// The loop of src/adaptarm/simulation.py simulate, with the same order of operations.
void run_loop(const LoopInput& in, std::vector<Plant*>& plants, Controller& controller, LoopOutput& out);

}  // namespace adaptarm
