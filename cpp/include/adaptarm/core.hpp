// adaptarm native core: the RK4 zero-order-hold plant and the built-in controllers on
// Pinocchio's C++ API. Python (src/adaptarm) is the readable reference; every class here is the
// twin of one Python class (named in its comment) and follows its order of operations, so that
// both backends agree to rounding.
//
// Real-time contract: `reset` sizes every buffer; `step` (controllers) and `Plant::rk4` perform
// no heap allocation (checked by cpp/tests/alloc_test.cpp).
//
// Input contract: every constructor, `Controller::reset`, `LoopInput::validate` and `run_loop`
// check sizes, kinds and finite values and throw std::invalid_argument (Python: ValueError)
// naming the field; `Controller::check_step` and `Plant::check_state` are the per-call checks of
// the Python binding (the loop, whose inputs are checked once, skips them).
//
// State contract: `Controller::state` lists everything a controller carries from one sample to
// the next, under the names its Python twin's `load_native_state` reads, so that after a native
// run the Python object can be brought to the state a Python run leaves.
#pragma once

#include <cmath>
#include <cstdint>
#include <memory>
#include <stdexcept>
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
using Mat = Eigen::MatrixXd;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Model = pinocchio::Model;
using Data = pinocchio::Data;

/// The argument checks of the entry points: std::invalid_argument naming the field.
namespace check {
[[noreturn]] void fail(const std::string& field, const std::string& problem);
/// A vector of `want` entries.
void size(const std::string& field, Eigen::Index got, Eigen::Index want);
/// A (rows, cols) matrix.
void shape(const std::string& field, Eigen::Index rows, Eigen::Index cols, Eigen::Index want_rows,
           Eigen::Index want_cols);
/// x > 0 and finite (`allow_inf`: +inf too).
void positive(const std::string& field, double x, bool allow_inf = false);
/// A model the native loop can run: nq == nv >= 1, finite inertias, armature and gravity.
void model(const std::string& field, const Model& m);
/// Every entry finite.
template <class Derived>
void finite(const std::string& field, const Eigen::DenseBase<Derived>& a) {
  if (!a.derived().allFinite()) fail(field, "must be finite (got NaN or Inf)");
}
/// No entry NaN (+-inf allowed: bounds).
template <class Derived>
void not_nan(const std::string& field, const Eigen::DenseBase<Derived>& a) {
  if (a.derived().hasNaN()) fail(field, "must not be NaN");
}
}  // namespace check

/// A Pinocchio model from the text archive that Python's `pin.Model.saveToString()` writes
/// (std::invalid_argument naming `field` when the text is not one).
Model model_from_string(const std::string& text, const std::string& field = "model");
/// A model saved as text (round trip of model_from_string).
std::string model_to_string(const Model& model);

/// Joint friction tau_f(qd) (src/adaptarm/model/robots/friction.py FrictionModel): the plant
/// accelerates under tau - tau_f(qd).
struct Friction {
  enum Kind { None = 0, ViscousCoulomb = 1, Sigmoid = 2 };
  Kind kind = None;
  Vec viscous, coulomb, smoothing;  // tau_f = B qd + Fc tanh(qd / s)
  Vec a, b, c;                      // Gaz et al. (2019) eq. 5, offset so that tau_f(0) = 0
  /// The kind as an integer of the binding (0, 1, 2), refused otherwise.
  static Kind from_int(int kind);
  /// The parameters of `kind` have n entries (s > 0), every given one is finite.
  void check(Eigen::Index n) const;
  /// out = tau_f(qd); no allocation.
  void torque(const Vec& qd, Vec& out) const;
};

/// Classical RK4 on ABA with the torque held (src/adaptarm/sim/plant.py Plant); one Data per stage.
class Plant {
 public:
  Plant(Model model, Friction friction);
  int n() const { return static_cast<int>(model_.nv); }
  const Model& model() const { return model_; }
  /// qdd = ABA(q, v, tau - tau_f(v)), into the stage's Data.
  const Vec& acceleration(const Vec& q, const Vec& v, const Vec& tau, int stage);
  /// Advance (q, v) in place by one RK4 step of length h with tau held.
  void rk4(Vec& q, Vec& v, const Vec& tau, double h);
  /// The binding's check of one call: q, v, tau of n finite entries.
  void check_state(const Vec& q, const Vec& v, const Vec& tau) const;

 private:
  Model model_;
  Friction friction_;
  std::vector<Data> datas_;
  Vec tau_f_, qt_, v2_, v3_, v4_, a1_, a2_, a3_, a4_;
};

/// One named part of a controller's state (a copy): a scalar, a vector or a matrix.
struct StateEntry {
  enum Kind { Scalar = 0, Vector = 1, Matrix = 2 };
  std::string name;
  Mat value;  // vectors (size, 1), scalars (1, 1)
  Kind kind;
};
/// A controller's state: its entries in a fixed order (Controller::state).
struct State {
  std::vector<StateEntry> entries;
  void add(std::string name, double x) {
    entries.push_back({std::move(name), Mat::Constant(1, 1, x), StateEntry::Scalar});
  }
  void add(std::string name, const Vec& v) { entries.push_back({std::move(name), v, StateEntry::Vector}); }
  void add(std::string name, const Mat& m) { entries.push_back({std::move(name), m, StateEntry::Matrix}); }
  void add(std::string name, const RowMat& m) { entries.push_back({std::move(name), Mat(m), StateEntry::Matrix}); }
};

/// Velocity from sampled positions: v_k = a v_{k-1} + (1 - a) (q_k - q_{k-1}) / T,
/// a = exp(-2 pi f_c T) (src/adaptarm/control/controllers/base.py VelocityFromPosition).
class VelocityFromPosition {
 public:
  explicit VelocityFromPosition(double cutoff_hz = 50.0);
  void reset(const Vec& q, double sample_period_s);
  const Vec& update(const Vec& q);
  /// The measured velocity if there is one, else the filtered difference (velocity_source).
  const Vec& source(const Vec& q, const Vec* qd) { return qd ? *qd : update(q); }
  /// `prefix`q_prev and `prefix`v (Python's q_prev and v).
  void state(State& out, const std::string& prefix) const;

 private:
  double cutoff_hz_, T_ = 0.0, alpha_ = 0.0;
  Vec q_prev_, v_, diff_;
};

/// The controller protocol of src/adaptarm/control/controllers/base.py. `qd` is nullptr when
/// only positions are measured.
class Controller {
 public:
  virtual ~Controller() = default;
  virtual std::string name() const = 0;
  /// Joints: the size of q, qd and of every reference.
  Eigen::Index n() const { return n_; }
  /// Whether step needs measured velocities.
  virtual bool needs_velocity() const { return false; }
  /// Whether reset has run (step before reset is refused by check_step).
  bool ready() const { return ready_; }
  /// Checks q (n finite), qd (n finite or nullptr) and T (finite > 0), then resets.
  void reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s);
  /// Whether the torque held since the previous sample was clipped at a limit (Python's
  /// Measurement.torque_clipped): the loop sets it before every step; reset clears it.
  void set_torque_clipped(bool clipped) { torque_clipped_ = clipped; }
  bool torque_clipped() const { return torque_clipped_; }
  /// Everything the controller carries from one sample to the next (after reset; refused
  /// before): the entries its Python twin's load_native_state reads, by name.
  State state() const;
  virtual const Vec& step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                          const Vec& qdd_ref, const Vec& r) = 0;
  /// The binding's check of one step: reset done, sizes n, finite values, qd when needed.
  void check_step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                  const Vec& qdd_ref, const Vec& r) const;
  /// An internal signal logged every sample: `size` doubles at `data` (row-major for matrices).
  struct Signal {
    std::string name;
    const double* data;
    Eigen::Index size;
  };
  /// The signals, valid after reset (their storage is not reallocated by step).
  const std::vector<Signal>& signals() const { return signals_; }

 protected:
  virtual void do_reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) = 0;
  /// The entries of state(), after reset.
  virtual void do_state(State& out) const = 0;
  Eigen::Index n_ = 0;  // set by the constructor
  std::vector<Signal> signals_;
  bool torque_clipped_ = false;

 private:
  bool ready_ = false;
};

/// The fixed-gain joint-space laws (src/adaptarm/control/controllers/base.py FixedGainLaw):
/// the controller's model, a position and a velocity gain per joint, the velocity filter.
class FixedGainLaw : public Controller {
 public:
  std::string name() const override { return name_; }

 protected:
  /// `kp_field`, `kd_field`: the gains' keys in error messages.
  FixedGainLaw(Model model, Vec kp, Vec kd, const char* kp_field, const char* kd_field, double cutoff_hz,
               std::string name);
  /// Pinocchio data for the model, the velocity filter, the buffers.
  void do_reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) override;
  /// The shared feedback, in Python's order: tau_ = Kp (q_r - q) [+ qdd_r] + Kd (qd_r - qd).
  void feedback(const Vec& q, const Vec& qd, const Vec& q_ref, const Vec& qd_ref, const Vec* qdd_ref);
  /// The velocity filter and tau_ under `buffer`, the name of Python's buffer (u or tau).
  void law_state(State& out, const char* buffer) const;
  Model model_;
  Data data_;
  Vec kp_, kd_, tau_, tmp_;
  VelocityFromPosition vel_;
  std::string name_;
};

/// Computed torque on a fixed model (src/adaptarm/control/controllers/computed_torque.py;
/// Egeland 1987, eq. 2): tau = M(q) u + C(q, qd) qd + g(q) = RNEA(q, qd, u), u = qdd_r + Kp e + Kd e'.
class ComputedTorque : public FixedGainLaw {
 public:
  ComputedTorque(Model model, Vec kp_per_s2, Vec kd_per_s, double velocity_filter_cutoff_hz = 50.0,
                 std::string name = "computed_torque");
  const Vec& step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                  const Vec& qdd_ref, const Vec& r) override;

 protected:
  void do_reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) override;
  void do_state(State& out) const override { law_state(out, "u"); }
};

/// PD plus gravity: tau = Kp e + Kd e' + g(q) (src/adaptarm/control/controllers/pd_gravity.py).
class PDGravity : public FixedGainLaw {
 public:
  PDGravity(Model model, Vec kp_Nm_per_rad, Vec kd_Nms_per_rad, double velocity_filter_cutoff_hz = 50.0,
            std::string name = "pd_gravity");
  const Vec& step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                  const Vec& qdd_ref, const Vec& r) override;

 protected:
  void do_state(State& out) const override { law_state(out, "tau"); }
};

/// What an estimating controller needs from an estimator
/// (src/adaptarm/control/estimators/base.py ParameterEstimator): theta, the last innovation
/// and gain, the covariance P.
class ParameterEstimator {
 public:
  virtual ~ParameterEstimator() = default;
  virtual int p() const = 0;
  /// The measurement size m of eps (the rows of W).
  virtual Eigen::Index m() const = 0;
  virtual bool tracks_information() const { return false; }
  /// Back to the initial estimate; sizes every buffer.
  virtual void reset() = 0;
  /// One update with prediction error eps (m) and sensitivity psi = -d eps / d theta (p x m).
  virtual void update(const Vec& eps, const Eigen::Ref<const Mat>& psi) = 0;
  /// `prefix`theta, innovation, P and K (and information when tracked): the Python estimator's.
  virtual void state(State& out, const std::string& prefix) const;
  Vec theta, innovation;
  Mat P, K;
  RowMat information;  // p x p when tracked, else 0 x 0
};

/// Recursive prediction error method in EKF form (Egeland 1987, sec. 3;
/// src/adaptarm/control/estimators/rpem.py RPEMEstimator), eqs. (8)-(10), with the same safeguards.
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
  /// Checks the shapes (theta0 p >= 1, P0 and V p x p, W and Winv m x m, bounds p or empty) and values.
  explicit RPEMEstimator(RPEMConfig cfg);
  int p() const override { return static_cast<int>(cfg_.theta0.size()); }
  Eigen::Index m() const override { return cfg_.W.rows(); }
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

/// Recursive least squares with forgetting (src/adaptarm/control/estimators/rls.py RLSEstimator;
/// Ljung & Soederstroem 1983, eqs. 2.18 and 2.116).
struct RLSConfig {
  Vec theta0;
  Mat P0;
  Mat W;  // m x m, as the Python estimator holds it after reset(m)
  double forgetting = 1.0;
};

class RLSEstimator : public ParameterEstimator {
 public:
  /// Checks the shapes (theta0 p >= 1, P0 p x p, W m x m), the values and 0 < forgetting <= 1.
  explicit RLSEstimator(RLSConfig cfg);
  int p() const override { return static_cast<int>(cfg_.theta0.size()); }
  Eigen::Index m() const override { return cfg_.W.rows(); }
  void reset() override;
  void update(const Vec& eps, const Eigen::Ref<const Mat>& psi) override;

 private:
  RLSConfig cfg_;
  Mat pphi_, s_, kt_, kp_, pt_;
  Eigen::PartialPivLU<Mat> lu_;
};

/// src/adaptarm/control/estimators/projection.py PhysicalProjection, in place: the mass
/// theta[0] >= 0; with `full` (p = 10) also a physically consistent inertia about the centre of
/// mass (eigenvalues clipped at 0, the largest lowered to the sum of the other two). No allocation.
void physical_projection(Vec& theta, bool full);

/// The gradient law theta += T Gamma psi eps, then the optional physical projection
/// (src/adaptarm/control/estimators/gradient.py GradientEstimator).
struct GradientConfig {
  Vec theta0;
  Mat gamma;  // p x p
  bool project = false;
  bool project_inertia = false;  // the 'full' map's inertia projection
};

class GradientEstimator : public ParameterEstimator {
 public:
  /// Checks theta0 (p >= 1) and Gamma (p x p), finite.
  explicit GradientEstimator(GradientConfig cfg);
  int p() const override { return static_cast<int>(cfg_.theta0.size()); }
  Eigen::Index m() const override { return m_; }
  /// The period T of the discretisation and the size m of eps, then reset.
  void start(double sample_period_s, Eigen::Index m);
  /// theta = theta0, projected.
  void reset() override;
  void update(const Vec& eps, const Eigen::Ref<const Mat>& psi) override;
  /// theta and innovation (the gradient law has no P or K).
  void state(State& out, const std::string& prefix) const override;

 private:
  GradientConfig cfg_;
  double T_ = 0.0;
  Eigen::Index m_ = 0;
  Vec g1_, g2_;
};

/// tau = RNEA(q, qd, qdd; theta) and Y_theta = d tau / d theta from Pinocchio's joint-torque
/// regressor; M(q; theta)^-1 products (src/adaptarm/model/regressor.py PayloadRegressor).
struct RegressorConfig {
  std::string bare_model;  // text archive of the bare model (unless `model` is given)
  int tool_joint = 0;      // joint id j: columns 10 (j - 1) .. 10 j of the regressor
  Mat TS;                  // 10 x p: payload transform times the parameter map's S
  Vec pi_link_fixed;       // 10: tool link's parameters plus the transformed pi0
  Vec pi_all;              // 10 (njoints - 1): every body's parameters
  bool minv_upper_only = false;
  std::shared_ptr<const Model> model;  // the bare model already read (then bare_model is not)
};

class PayloadRegressor {
 public:
  explicit PayloadRegressor(const RegressorConfig& cfg);
  Eigen::Index n() const { return model_.nv; }
  Eigen::Index p() const { return TS_.cols(); }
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

/// Egeland's (1987) predictor of the decoupled double integrator and its parameter
/// sensitivities (src/adaptarm/control/estimators/prediction.py SensitivityPredictor):
/// (14), (16)-(17), (19)-(20) in position mode, (21)-(24) in position-velocity mode.
class SensitivityPredictor {
 public:
  /// Checks K1 and K2 T (n finite entries).
  SensitivityPredictor(Eigen::Index n, Eigen::Index p, bool position_velocity, bool exact_prediction, Vec K1,
                       Vec K2_times_T);
  bool position_velocity() const { return pv_; }
  /// Predictions start at the first measurement; sensitivities at zero.
  void reset(const Vec& q0, const Vec* qd0, double sample_period_s);
  /// The prediction error eps and its regressor psi: (16), (20) or (22), (24).
  void error(const Vec& q, const Vec* qd);
  /// The state the control law uses: (17) from the last error, or the measurement (21).
  void correct(const Vec& q, const Vec* qd);
  /// Predict the next sample under u; minv_y_theta = M_hat^-1 Y_theta (n x p): (14), (19) or (23).
  void propagate(const Vec& u, const Mat& minv_y_theta);
  /// `prefix`xbar1, xbar2, xhat1, xhat2, Z1, Z2, eps and the Z1 of the last propagate (_z1_old).
  void state(State& out, const std::string& prefix) const;
  Vec xbar1, xbar2, xhat1, xhat2, eps;
  Mat Z1, Z2, psi;  // psi: p x n

 private:
  Eigen::Index n_, p_;
  bool pv_, exact_;
  Vec K1_, K2T_, K2_, a1_;
  double T_ = 0.0;
  Mat z1_old_;
};

/// What Egeland's estimator learns when the loop clips the torque (Python's
/// estimator.clipped_torque): `freeze` skips the update on a sample after a clipped torque;
/// non-empty `torque_limits` (n, >= 0, +inf allowed) predicts with the torque actually applied,
/// clip(tau, +-limits); neither: learn as if the command had been applied ("ignore"). `project`
/// projects the estimate onto the physical set after every update (Python: always for the mass
/// map, under "applied" for the others; `project_inertia`: the full map's inertia projection too).
struct ClippedTorque {
  bool freeze = false;
  Vec torque_limits;  // empty: not "applied"
  bool project_inertia = false;
  bool project = false;
};

/// Egeland (1987) adaptive computed torque with RPEM or RLS load estimation
/// (src/adaptarm/control/controllers/egeland.py EgelandAdaptiveCT): the control law (18)
/// and eq. (2) on the estimate around a SensitivityPredictor feeding the estimator.
class EgelandAdaptiveCT : public Controller {
 public:
  EgelandAdaptiveCT(const RegressorConfig& reg, RPEMConfig est, bool position_velocity, bool exact_prediction,
                    Vec kp_per_s2, Vec kd_per_s, Vec K1, Vec K2_times_T, std::string name,
                    ClippedTorque clipped = {});
  /// The same predictor feeding recursive least squares (any ParameterEstimator fits).
  EgelandAdaptiveCT(const RegressorConfig& reg, RLSConfig est, bool position_velocity, bool exact_prediction,
                    Vec kp_per_s2, Vec kd_per_s, Vec K1, Vec K2_times_T, std::string name,
                    ClippedTorque clipped = {});
  std::string name() const override { return name_; }
  bool needs_velocity() const override { return pred_.position_velocity(); }
  const Vec& step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                  const Vec& qdd_ref, const Vec& r) override;
  const ParameterEstimator& estimator() const { return *est_; }

 protected:
  void do_reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) override;
  void do_state(State& out) const override;

 private:
  EgelandAdaptiveCT(const RegressorConfig& reg, std::unique_ptr<ParameterEstimator> est, bool position_velocity,
                    bool exact_prediction, Vec kp_per_s2, Vec kd_per_s, Vec K1, Vec K2_times_T, std::string name,
                    ClippedTorque clipped);
  /// "applied": propagate with u_a = u + M_hat^-1 (clip(tau) - tau) and M_hat^-1 Y_theta(x, u_a).
  void propagate_applied();
  PayloadRegressor reg_;
  std::unique_ptr<ParameterEstimator> est_;
  SensitivityPredictor pred_;
  Vec kp_, kd_;
  std::string name_;
  ClippedTorque clipped_;
  Vec u_, x_hat_, P_diag_, tmp_, u_a_;
  Mat A_, b_, w_;
};

/// The two gradient-adaptive baselines' common state (src/adaptarm/control/controllers/baselines.py
/// _PayloadAdaptive): the regressor, the gradient estimator, the velocity filter.
class PayloadAdaptive : public Controller {
 public:
  std::string name() const override { return name_; }

 protected:
  /// `gains`: the per-joint gains with their keys, each checked (n finite entries).
  PayloadAdaptive(const RegressorConfig& reg, Vec theta0, Mat gamma, bool project, bool project_inertia,
                  double velocity_filter_cutoff_hz, std::string name,
                  std::initializer_list<std::pair<const char*, const Vec*>> gains, bool freeze_while_clipped);
  /// The estimate back to theta0 (projected), the regressor on it, the velocity filter.
  void start(const Vec& q, double sample_period_s);
  /// Whether this sample adapts: not when frozen after a clipped torque.
  bool adapts() const { return !(freeze_ && torque_clipped_); }
  /// The velocity filter and the estimator (the shared part of state()).
  void adaptive_state(State& out) const;
  PayloadRegressor reg_;
  GradientEstimator est_;
  VelocityFromPosition vel_;
  std::string name_;
  bool freeze_;
  double T_ = 0.0;
  Mat psi_;  // p x n
};

/// Slotine & Li (1987) adaptive control of the payload parameters
/// (src/adaptarm/control/controllers/baselines.py SlotineLi):
/// tau = Y(q, qd, qd_r, qdd_r) pi_hat - K_D s, theta_hat' = -Gamma Y_theta^T s (explicit Euler),
/// Y from two regressor calls: polarisation of the Christoffel C, with the acceleration and
/// gravity terms split between the two calls (Y is linear in them jointly).
class SlotineLi : public PayloadAdaptive {
 public:
  /// `project`: PhysicalProjection after every update (and of theta0 at reset); `project_inertia`:
  /// with the 'full' map's inertia projection.
  /// `freeze_while_clipped`: no adaptation on a sample after a clipped torque.
  SlotineLi(const RegressorConfig& reg, Vec theta0, Mat gamma, Vec lambda_per_s, Vec kd_Nms_per_rad, bool project,
            bool project_inertia, double velocity_filter_cutoff_hz = 50.0, std::string name = "slotine_li",
            bool freeze_while_clipped = false);
  const Vec& step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                  const Vec& qdd_ref, const Vec& r) override;

 protected:
  void do_reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) override;
  void do_state(State& out) const override;

 private:
  Vec lam_, kd_;
  Vec s_, qd_r_, qdd_r_, a2_, va_, vb_, tau_, tmp_;
  Mat y_, y_theta_;
};

/// Craig, Hsu & Sastry (1986) adaptive computed torque
/// (src/adaptarm/control/controllers/baselines.py CraigHsuSastry):
/// tau = RNEA(q, qd, qdd_d + Kv e' + Kp e; theta_hat), e = q_d - q;
/// theta_hat' = Gamma Y_theta^T M_hat^-1 (e' + psi e) (explicit Euler), evaluated at the previous
/// sample with the low-passed backward difference of the velocity as the acceleration.
class CraigHsuSastry : public PayloadAdaptive {
 public:
  /// `acceleration_cutoff_hz` <= 0: the raw backward difference (Python's None).
  CraigHsuSastry(const RegressorConfig& reg, Vec theta0, Mat gamma, Vec psi_per_s, Vec kp_per_s2, Vec kd_per_s,
                 bool project, bool project_inertia, double acceleration_cutoff_hz,
                 double velocity_filter_cutoff_hz = 50.0, std::string name = "craig_hsu_sastry",
                 bool freeze_while_clipped = false);
  const Vec& step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                  const Vec& qdd_ref, const Vec& r) override;

 protected:
  void do_reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) override;
  void do_state(State& out) const override;

 private:
  Vec psi_gain_, kp_, kv_;
  double acc_cutoff_hz_;
  double alpha_ = 0.0;
  bool has_prev_ = false;
  Vec qdd_est_, raw_, e_, ed_, u_, tmp_, e1_, q_prev_, qd_prev_, e1_prev_;
  Mat y_theta_, b_, w_;
};

/// Kim & Shin (1983) adaptive model following control
/// (src/adaptarm/control/controllers/kim_shin.py KimShinAMFC): v = H e (7),
/// u = [-K_y + dK_y] y + [K_r + dK_r] r (6), dK_y and dK_r by the integral-plus-proportional
/// laws (10)-(11) discretised with T. Decoupled (one loop per joint) or full matrices.
struct KimShinConfig {
  bool decoupled = true;
  Mat H;                       // (n, 2n) = B_m^T P, eqs. (12)-(13)
  Mat K_y, K_r;                // (n, 2n), (n, n): linear model-following gains from D(q_design)
  Vec F, F_prime, M, M_prime;  // (n): diagonals (decoupled)
  Vec N, G_position, G_velocity;
  Mat F_mat, F_prime_mat, M_mat, M_prime_mat, N_mat, G_mat;  // full matrices: (n, n), G (2n, 2n)
};

class KimShinAMFC : public Controller {
 public:
  /// Checks every gain: n = H.rows() >= 1, the shapes above, finite values.
  KimShinAMFC(KimShinConfig cfg, double velocity_filter_cutoff_hz = 50.0, std::string name = "kim_shin_amfc");
  std::string name() const override { return name_; }
  const Vec& step(double t_s, const Vec& q, const Vec* qd, const Vec& q_ref, const Vec& qd_ref,
                  const Vec& qdd_ref, const Vec& r) override;

 protected:
  void do_reset(double t_s, const Vec& q, const Vec* qd, double sample_period_s) override;
  void do_state(State& out) const override;

 private:
  const Vec& step_full(const Vec& q, const Vec& qd, const Vec& q_ref, const Vec& qd_ref, const Vec& r);
  KimShinConfig cfg_;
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

/// Inputs of the sampled-data loop (src/adaptarm/sim/loop.py LoopPlan and simulate), everything
/// precomputed, owned. Row i of the reference and time arrays is sample i of the loop (pre-roll
/// first); noise rows: row 0 is the measurement before `reset`, row i + 1 sample i. The field
/// names are the binding's keyword names and the names of the exported case (write_case).
struct LoopInput {
  enum TorqueLimits { Clip = 0, Flag = 1, Off = 2 };
  Vec times;                             // (n_samples)
  RowMat ref_q, ref_qd, ref_qdd, ref_r;  // (n_samples, n)
  RowMat noise_q, noise_qd;              // (n_samples + 1, n) added to q, qd; 0 rows: no noise
  Vec q0, qd0;                           // (n) the initial state
  Vec tau_limits;                        // (n) >= 0, +inf allowed
  std::vector<int> switch_k;             // plant index p is active from sample k >= switch_k[p - 1]
  int n_pre = 0;                         // pre-roll samples (not logged)
  double sample_period_s = 0.0;
  int steps_per_sample = 1;
  double plant_step_s = 0.0;  // steps_per_sample * plant_step_s = sample_period_s
  int torque_limits = Flag;   // TorqueLimits
  double max_speed_rad_s = 1e3;
  bool has_velocity = true;
  double position_resolution_rad = 0.0;

  int n() const { return static_cast<int>(q0.size()); }
  int n_samples() const { return static_cast<int>(times.size()); }
  int n_log() const { return n_samples() - n_pre; }
  /// Every size, kind and value (std::invalid_argument naming the field); at most 1e8 RK4 steps.
  void validate() const;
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
/// 1 <= number <= 1e7, 1 <= repeat <= 1000.
double floor_step_us(const Model& model, int number, int repeat = 7);

/// The loop of src/adaptarm/sim/loop.py simulate, with the same order of operations. Validates
/// `in`, the plants (one per payload state, n joints each) and the controller (n joints).
void run_loop(const LoopInput& in, std::vector<Plant*>& plants, Controller& controller, LoopOutput& out);

}  // namespace adaptarm
