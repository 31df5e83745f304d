// adaptarm native core: the RK4 zero-order-hold plant and the built-in fixed-model controllers
// on Pinocchio's C++ API. Python (src/adaptarm) is the readable reference; every operation
// here follows the order of its Python twin so that both backends agree to rounding.
//
// Real-time contract: `reset` sizes every buffer; `step` (controllers) and `Plant::rk4` perform
// no heap allocation (checked by cpp/tests/alloc_test.cpp).
#pragma once

#include <cstdint>
#include <memory>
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

/// What Egeland's predictor needs from an estimator (src/adaptarm/estimators/base.py
/// ParameterEstimator): theta, the last innovation and gain, the covariance P.
class ParameterEstimator {
 public:
  virtual ~ParameterEstimator() = default;
  virtual int p() const = 0;
  virtual bool tracks_information() const { return false; }
  /// Back to the initial estimate; sizes every buffer.
  virtual void reset() = 0;
  /// One update with prediction error eps (m) and sensitivity psi = -d eps / d theta (p x m).
  virtual void update(const Vec& eps, const Eigen::Ref<const Mat>& psi) = 0;
  Vec theta, innovation;
  Mat P, K;
  RowMat information;  // p x p when tracked, else 0 x 0
};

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

class RPEMEstimator : public ParameterEstimator {
 public:
  explicit RPEMEstimator(RPEMConfig cfg) : cfg_(std::move(cfg)) {}
  int p() const override { return static_cast<int>(cfg_.theta0.size()); }
  bool tracks_information() const override { return cfg_.track_information; }
  void reset() override;
  void update(const Vec& eps, const Eigen::Ref<const Mat>& psi) override;

 private:
  void bound();
  RPEMConfig cfg_;
  Mat ppsi_, s_, kt_, pt_, kppsi_;
  Vec a_;
  Eigen::LLT<Mat> llt_;
  Eigen::PartialPivLU<Mat> lu_;
};

/// Recursive least squares with forgetting (src/adaptarm/estimators/rls.py RLSEstimator;
/// Ljung & Soederstroem 1983, eqs. 2.18 and 2.116).
struct RLSConfig {
  Vec theta0;
  Mat P0;
  Mat W;  // m x m, as the Python estimator holds it after reset(m)
  double forgetting = 1.0;
};

class RLSEstimator : public ParameterEstimator {
 public:
  explicit RLSEstimator(RLSConfig cfg) : cfg_(std::move(cfg)) {}
  int p() const override { return static_cast<int>(cfg_.theta0.size()); }
  void reset() override;
  void update(const Vec& eps, const Eigen::Ref<const Mat>& psi) override;

 private:
  RLSConfig cfg_;
  Mat pphi_, s_, kt_, kp_, pt_;
  Eigen::PartialPivLU<Mat> lu_;
};

/// src/adaptarm/estimators/projection.py PhysicalProjection, in place: the mass theta[0] >= 0;
/// with `full` (p = 10) also a physically consistent inertia about the centre of mass
/// (eigenvalues clipped at 0, the largest lowered to the sum of the other two). No allocation.
void physical_projection(Vec& theta, bool full);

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
  /// The same with the model's gravity scaled by `gravity_scale` (restored afterwards).
  const Mat& joint_torque_regressor(const Vec& q, const Vec& v, const Vec& a, double gravity_scale);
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
  pinocchio::Motion gravity_;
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
  /// The same predictor feeding recursive least squares (any ParameterEstimator fits).
  EgelandAdaptiveCT(const RegressorConfig& reg, RLSConfig est, bool position_velocity, bool exact_prediction,
                    Vec kp_per_s2, Vec kd_per_s, Vec K1, Vec K2_times_T, std::string name);
  std::string name() const override { return name_; }
  void reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) override;
  const Vec& step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                  const Vec& qdd_ref, const Vec& r) override;
  const ParameterEstimator& estimator() const { return *est_; }

 private:
  EgelandAdaptiveCT(const RegressorConfig& reg, std::unique_ptr<ParameterEstimator> est, bool position_velocity,
                    bool exact_prediction, Vec kp_per_s2, Vec kd_per_s, Vec K1, Vec K2_times_T, std::string name);
  PayloadRegressor reg_;
  std::unique_ptr<ParameterEstimator> est_;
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
/// Y from two regressor calls: polarisation of the Christoffel C, with the acceleration and
/// gravity terms split between the two calls (Y is linear in them jointly).
class SlotineLi : public Controller {
 public:
  /// `project`: PhysicalProjection after every update (and of theta0 at reset); `project_inertia`:
  /// with the 'full' map's inertia projection.
  SlotineLi(const RegressorConfig& reg, Vec theta0, Mat gamma, Vec lambda_per_s, Vec kd_Nms_per_rad, bool project,
            bool project_inertia, double velocity_filter_cutoff_hz = 50.0, std::string name = "slotine_li");
  std::string name() const override { return name_; }
  void reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) override;
  const Vec& step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                  const Vec& qdd_ref, const Vec& r) override;

 private:
  PayloadRegressor reg_;
  Vec theta0_, lam_, kd_;
  Mat gamma_;
  bool project_, project_inertia_;
  VelocityFromPosition vel_;
  std::string name_;
  double T_ = 0.0;
  Vec theta_, s_, qd_r_, qdd_r_, a2_, va_, vb_, tau_, tmp_, g1_, g2_;
  Mat y_, y_theta_;
};

/// Craig, Hsu & Sastry (1986) adaptive computed torque
/// (src/adaptarm/controllers/baselines.py CraigHsuSastry):
/// tau = RNEA(q, qd, qdd_d + Kv e' + Kp e; theta_hat), e = q_d - q;
/// theta_hat' = Gamma Y_theta^T M_hat^-1 (e' + psi e) (explicit Euler), evaluated at the previous
/// sample with the low-passed backward difference of the velocity as the acceleration.
class CraigHsuSastry : public Controller {
 public:
  /// `acceleration_cutoff_hz` <= 0: the raw backward difference (Python's None).
  CraigHsuSastry(const RegressorConfig& reg, Vec theta0, Mat gamma, Vec psi_per_s, Vec kp_per_s2, Vec kd_per_s,
                 bool project, bool project_inertia, double acceleration_cutoff_hz,
                 double velocity_filter_cutoff_hz = 50.0, std::string name = "craig_hsu_sastry");
  std::string name() const override { return name_; }
  void reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) override;
  const Vec& step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                  const Vec& qdd_ref, const Vec& r) override;

 private:
  PayloadRegressor reg_;
  Vec theta0_, psi_, kp_, kv_;
  Mat gamma_;
  bool project_, project_inertia_;
  double acc_cutoff_hz_;
  VelocityFromPosition vel_;
  std::string name_;
  double T_ = 0.0, alpha_ = 0.0;
  bool has_prev_ = false;
  Vec theta_, qdd_est_, raw_, e_, ed_, u_, tmp_, e1_, q_prev_, qd_prev_, e1_prev_, g1_, g2_;
  Mat y_theta_, b_, w_;
};

/// Kim & Shin (1983) adaptive model following control
/// (src/adaptarm/controllers/kim_shin.py KimShinAMFC): v = H e (7),
/// u = [-K_y + dK_y] y + [K_r + dK_r] r (6), dK_y and dK_r by the integral-plus-proportional
/// laws (10)-(11) discretised with T. Decoupled (one loop per joint) or full matrices.
struct KimShinConfig {
  bool decoupled = true;
  Mat H;                       // (n, 2n) = B_m^T P, eqs. (12)-(13)
  Mat K_y, K_r;                // (n, 2n), (n, n): linear model-following gains from D(q_design)
  Vec F, F_prime, M, M_prime;  // (n): diagonals (decoupled)
  Vec N, G_position, G_velocity;
  Mat F_mat, F_prime_mat, M_mat, M_prime_mat, N_mat, G_mat;  // full matrices (not decoupled)
};

class KimShinAMFC : public Controller {
 public:
  KimShinAMFC(KimShinConfig cfg, double velocity_filter_cutoff_hz = 50.0, std::string name = "kim_shin_amfc");
  std::string name() const override { return name_; }
  void reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) override;
  const Vec& step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                  const Vec& qdd_ref, const Vec& r) override;

 private:
  const Vec& step_full(const Vec& q, const Vec& qd, const Vec& q_ref, const Vec& qd_ref, const Vec& r);
  KimShinConfig cfg_;
  Eigen::Index n_;
  VelocityFromPosition vel_;
  std::string name_;
  double T_ = 0.0;
  // decoupled: per-joint coefficients and integrator states (linear gains folded in)
  Vec hp_, hv_, aip_, aiv_, air_, app_, apv_, apr_, Ip_, Iv_, Ir_, kp_lin_, kv_lin_, kr_lin_;
  Vec v_, vq_, vqd_, vr_, gp_, gv_, gr_, u_, tmp_, dKp_, dKv_, dKr_;
  // full
  Vec y_, x_, fv_, gy_, nr_;
  Mat Iy_, Irf_, outer_, ky_, kr_;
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
