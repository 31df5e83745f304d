// nanobind module adaptarm_native._core: thin wrappers over the C++ library.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <stdexcept>

#include "adaptarm/core.hpp"

namespace nb = nanobind;
using namespace adaptarm;

using In1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using In2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Out2 = nb::ndarray<double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using OutI1 = nb::ndarray<std::int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

namespace {

Friction make_friction(int kind, const Vec& viscous, const Vec& coulomb, const Vec& smoothing, const Vec& a,
                       const Vec& b, const Vec& c) {
  Friction f;
  f.kind = static_cast<Friction::Kind>(kind);
  f.viscous = viscous;
  f.coulomb = coulomb;
  f.smoothing = smoothing;
  f.a = a;
  f.b = b;
  f.c = c;
  return f;
}

nb::dict run(std::vector<Plant*> plants, std::vector<int> switch_k, Controller& controller, In1 times, In2 ref_q,
             In2 ref_qd, In2 ref_qdd, In2 ref_r, In2 noise_q, In2 noise_qd, bool has_velocity,
             double resolution, In1 q0, In1 qd0, int n_pre, double T, int sub, double h, int torque_limits,
             In1 tau_limits, double max_speed, Out2 log_q, Out2 log_qd, Out2 log_tau, std::vector<Out2> log_signals,
             OutI1 step_ns, OutI1 plant_index, OutI1 saturated) {
  LoopInput in;
  in.n = static_cast<int>(q0.shape(0));
  in.n_samples = static_cast<int>(times.shape(0));
  in.n_pre = n_pre;
  in.sample_period_s = T;
  in.steps_per_sample = sub;
  in.plant_step_s = h;
  in.times = times.data();
  in.ref_q = ref_q.data();
  in.ref_qd = ref_qd.data();
  in.ref_qdd = ref_qdd.data();
  in.ref_r = ref_r.data();
  const std::size_t n = q0.shape(0), rows = times.shape(0);
  for (const In2* a : {&ref_q, &ref_qd, &ref_qdd, &ref_r})
    if (a->shape(0) != rows || a->shape(1) != n) throw std::invalid_argument("run: reference arrays must be (samples, n)");
  for (const In2* a : {&noise_q, &noise_qd})
    if (a->shape(0) != 0 && (a->shape(0) != rows + 1 || a->shape(1) != n))
      throw std::invalid_argument("run: noise arrays must be (samples + 1, n) or empty");
  if (qd0.shape(0) != n || tau_limits.shape(0) != n || saturated.shape(0) != n)
    throw std::invalid_argument("run: q0, qd0, tau_limits and saturated must have n entries");
  if (n_pre < 0 || static_cast<std::size_t>(n_pre) >= rows) throw std::invalid_argument("run: bad n_pre");
  const std::size_t n_log = rows - static_cast<std::size_t>(n_pre);
  for (const Out2* a : {&log_q, &log_qd, &log_tau})
    if (a->shape(0) != n_log || a->shape(1) != n) throw std::invalid_argument("run: logs must be (n_log, n)");
  if (log_signals.size() != controller.signals().size())
    throw std::invalid_argument("run: one signal log per controller signal");
  for (std::size_t s = 0; s < log_signals.size(); ++s)
    if (log_signals[s].shape(0) != n_log ||
        log_signals[s].shape(1) != static_cast<std::size_t>(controller.signals()[s].size))
      throw std::invalid_argument("run: signal logs must be (n_log, signal size)");
  if (step_ns.shape(0) != n_log || plant_index.shape(0) != n_log)
    throw std::invalid_argument("run: step_ns and plant_index must have n_log entries");
  // An empty (0, n) noise array means no noise.
  if (noise_q.shape(0) > 0) in.noise_q = noise_q.data();
  if (noise_qd.shape(0) > 0) in.noise_qd = noise_qd.data();
  in.has_velocity = has_velocity;
  in.position_resolution_rad = resolution;
  in.q0 = q0.data();
  in.qd0 = qd0.data();
  in.torque_limits = static_cast<LoopInput::TorqueLimits>(torque_limits);
  in.tau_limits = tau_limits.data();
  in.max_speed_rad_s = max_speed;
  in.switch_k = std::move(switch_k);
  LoopOutput out;
  out.q = log_q.data();
  out.qd = log_qd.data();
  out.tau = log_tau.data();
  for (auto& s : log_signals) out.signals.push_back(s.data());
  out.step_ns = step_ns.data();
  out.plant_index = plant_index.data();
  out.saturated = saturated.data();
  {
    nb::gil_scoped_release release;
    run_loop(in, plants, controller, out);
  }
  nb::dict d;
  d["k_end"] = out.k_end;
  d["diverged"] = out.diverged;
  d["bad_t_s"] = out.bad_t_s;
  d["bad_signal"] = out.bad_signal;
  d["bad_detail"] = out.bad_detail;
  return d;
}

}  // namespace

NB_MODULE(_core, m) {
  m.doc() = "adaptarm native core (C++ on Pinocchio): plant, controllers and the sampled-data loop";

  nb::class_<Plant>(m, "Plant")
      .def(
          "__init__",
          [](Plant* self, const std::string& model, int kind, const Vec& viscous, const Vec& coulomb,
             const Vec& smoothing, const Vec& a, const Vec& b, const Vec& c) {
            new (self) Plant(model_from_string(model), make_friction(kind, viscous, coulomb, smoothing, a, b, c));
          },
          nb::arg("model"), nb::arg("friction_kind"), nb::arg("viscous"), nb::arg("coulomb"), nb::arg("smoothing"),
          nb::arg("a"), nb::arg("b"), nb::arg("c"))
      .def_prop_ro("n", &Plant::n)
      .def(
          "rk4",
          [](Plant& p, Vec q, Vec v, const Vec& tau, double h) {
            p.rk4(q, v, tau, h);
            return nb::make_tuple(q, v);
          },
          "One RK4 step; returns the new (q, v).")
      .def(
          "acceleration", [](Plant& p, const Vec& q, const Vec& v, const Vec& tau) -> Vec {
            return p.acceleration(q, v, tau, 0);
          });

  nb::class_<Controller>(m, "Controller")
      .def_prop_ro("name", &Controller::name)
      .def(
          "reset",
          [](Controller& c, double t, const Vec& q, nb::object qd, double T) {
            if (qd.is_none()) {
              c.reset(t, q, nullptr, T);
            } else {
              Vec v = nb::cast<Vec>(qd);
              c.reset(t, q, &v, T);
            }
          },
          nb::arg("t_s"), nb::arg("q"), nb::arg("qd").none(), nb::arg("sample_period_s"))
      .def(
          "step",
          [](Controller& c, double t, const Vec& q, nb::object qd, const Vec& qr, const Vec& qdr, const Vec& qddr,
             const Vec& r) -> Vec {
            if (qd.is_none()) return c.step(t, q, nullptr, qr, qdr, qddr, r);
            Vec v = nb::cast<Vec>(qd);
            return c.step(t, q, &v, qr, qdr, qddr, r);
          },
          nb::arg("t_s"), nb::arg("q"), nb::arg("qd").none(), nb::arg("q_ref"), nb::arg("qd_ref"),
          nb::arg("qdd_ref"), nb::arg("r"))
      .def_prop_ro("signal_names",
                   [](const Controller& c) {
                     std::vector<std::string> names;
                     for (const auto& s : c.signals()) names.push_back(s.name);
                     return names;
                   })
      .def_prop_ro("signal_sizes", [](const Controller& c) {
        std::vector<long> sizes;
        for (const auto& s : c.signals()) sizes.push_back(static_cast<long>(s.size));
        return sizes;
      });

  nb::class_<ComputedTorque, Controller>(m, "ComputedTorque")
      .def(
          "__init__",
          [](ComputedTorque* self, const std::string& model, const Vec& kp, const Vec& kd, double cutoff,
             const std::string& name) { new (self) ComputedTorque(model_from_string(model), kp, kd, cutoff, name); },
          nb::arg("model"), nb::arg("kp_per_s2"), nb::arg("kd_per_s"), nb::arg("velocity_filter_cutoff_hz"),
          nb::arg("name"));

  nb::class_<PDGravity, Controller>(m, "PDGravity")
      .def(
          "__init__",
          [](PDGravity* self, const std::string& model, const Vec& kp, const Vec& kd, double cutoff,
             const std::string& name) { new (self) PDGravity(model_from_string(model), kp, kd, cutoff, name); },
          nb::arg("model"), nb::arg("kp_Nm_per_rad"), nb::arg("kd_Nms_per_rad"),
          nb::arg("velocity_filter_cutoff_hz"), nb::arg("name"));

  nb::class_<EgelandAdaptiveCT, Controller>(m, "EgelandAdaptiveCT")
      .def(
          "__init__",
          [](EgelandAdaptiveCT* self, const std::string& bare_model, int tool_joint, const Mat& TS,
             const Vec& pi_link_fixed, const Vec& pi_all, bool minv_upper_only, const Vec& theta0, const Mat& P0,
             const Mat& V, const Mat& W, const Mat& Winv, double trace_limit, const Vec& theta_min,
             const Vec& theta_max, double dead_zone, bool track_information, bool position_velocity,
             bool exact_prediction, const Vec& kp, const Vec& kd, const Vec& K1, const Vec& K2T,
             const std::string& name) {
            RegressorConfig rc{bare_model, tool_joint, TS, pi_link_fixed, pi_all, minv_upper_only};
            RPEMConfig ec{theta0, P0, V, W, Winv, trace_limit, theta_min, theta_max, dead_zone, track_information};
            new (self) EgelandAdaptiveCT(rc, ec, position_velocity, exact_prediction, kp, kd, K1, K2T, name);
          },
          nb::arg("bare_model"), nb::arg("tool_joint"), nb::arg("TS"), nb::arg("pi_link_fixed"), nb::arg("pi_all"),
          nb::arg("minv_upper_only"), nb::arg("theta0"), nb::arg("P0"), nb::arg("V"), nb::arg("W"), nb::arg("Winv"),
          nb::arg("trace_limit"), nb::arg("theta_min"), nb::arg("theta_max"), nb::arg("dead_zone"),
          nb::arg("track_information"), nb::arg("position_velocity"), nb::arg("exact_prediction"), nb::arg("kp"),
          nb::arg("kd"), nb::arg("K1"), nb::arg("K2_times_T"), nb::arg("name"))
      .def(
          "__init__",
          [](EgelandAdaptiveCT* self, const std::string& bare_model, int tool_joint, const Mat& TS,
             const Vec& pi_link_fixed, const Vec& pi_all, bool minv_upper_only, const Vec& theta0, const Mat& P0,
             const Mat& W, double forgetting, bool position_velocity, bool exact_prediction, const Vec& kp,
             const Vec& kd, const Vec& K1, const Vec& K2T, const std::string& name) {
            RegressorConfig rc{bare_model, tool_joint, TS, pi_link_fixed, pi_all, minv_upper_only};
            RLSConfig ec{theta0, P0, W, forgetting};
            new (self) EgelandAdaptiveCT(rc, ec, position_velocity, exact_prediction, kp, kd, K1, K2T, name);
          },
          nb::arg("bare_model"), nb::arg("tool_joint"), nb::arg("TS"), nb::arg("pi_link_fixed"), nb::arg("pi_all"),
          nb::arg("minv_upper_only"), nb::arg("theta0"), nb::arg("P0"), nb::arg("W"), nb::arg("forgetting"),
          nb::arg("position_velocity"), nb::arg("exact_prediction"), nb::arg("kp"), nb::arg("kd"), nb::arg("K1"),
          nb::arg("K2_times_T"), nb::arg("name"), "The same predictor feeding recursive least squares.")
      .def_prop_ro("theta", [](const EgelandAdaptiveCT& c) -> Vec { return c.estimator().theta; })
      .def_prop_ro("P", [](const EgelandAdaptiveCT& c) -> Mat { return c.estimator().P; });

  nb::class_<SlotineLi, Controller>(m, "SlotineLi")
      .def(
          "__init__",
          [](SlotineLi* self, const std::string& bare_model, int tool_joint, const Mat& TS, const Vec& pi_link_fixed,
             const Vec& pi_all, const Vec& theta0, const Mat& gamma, const Vec& lam, const Vec& kd, bool project,
             bool project_inertia, double cutoff, const std::string& name) {
            RegressorConfig rc{bare_model, tool_joint, TS, pi_link_fixed, pi_all, false};
            new (self) SlotineLi(rc, theta0, gamma, lam, kd, project, project_inertia, cutoff, name);
          },
          nb::arg("bare_model"), nb::arg("tool_joint"), nb::arg("TS"), nb::arg("pi_link_fixed"), nb::arg("pi_all"),
          nb::arg("theta0"), nb::arg("gamma"), nb::arg("lambda_per_s"), nb::arg("kd_Nms_per_rad"), nb::arg("project"),
          nb::arg("project_inertia"), nb::arg("velocity_filter_cutoff_hz"), nb::arg("name"));

  nb::class_<CraigHsuSastry, Controller>(m, "CraigHsuSastry")
      .def(
          "__init__",
          [](CraigHsuSastry* self, const std::string& bare_model, int tool_joint, const Mat& TS,
             const Vec& pi_link_fixed, const Vec& pi_all, bool minv_upper_only, const Vec& theta0, const Mat& gamma,
             const Vec& psi, const Vec& kp, const Vec& kv, bool project, bool project_inertia, double acc_cutoff,
             double cutoff, const std::string& name) {
            RegressorConfig rc{bare_model, tool_joint, TS, pi_link_fixed, pi_all, minv_upper_only};
            new (self) CraigHsuSastry(rc, theta0, gamma, psi, kp, kv, project, project_inertia, acc_cutoff, cutoff, name);
          },
          nb::arg("bare_model"), nb::arg("tool_joint"), nb::arg("TS"), nb::arg("pi_link_fixed"), nb::arg("pi_all"),
          nb::arg("minv_upper_only"), nb::arg("theta0"), nb::arg("gamma"), nb::arg("lambda_per_s"),
          nb::arg("kp_per_s2"), nb::arg("kd_per_s"), nb::arg("project"), nb::arg("project_inertia"),
          nb::arg("acceleration_filter_cutoff_hz"), nb::arg("velocity_filter_cutoff_hz"), nb::arg("name"),
          "acceleration_filter_cutoff_hz <= 0: the raw backward difference.");

  nb::class_<KimShinAMFC, Controller>(m, "KimShinAMFC")
      .def(
          "__init__",
          [](KimShinAMFC* self, bool decoupled, const Mat& H, const Mat& K_y, const Mat& K_r, const Vec& F,
             const Vec& F_prime, const Vec& M, const Vec& M_prime, const Vec& N, const Vec& G_position,
             const Vec& G_velocity, const Mat& F_mat, const Mat& F_prime_mat, const Mat& M_mat,
             const Mat& M_prime_mat, const Mat& N_mat, const Mat& G_mat, double cutoff, const std::string& name) {
            KimShinConfig c{decoupled, H,          K_y,        K_r,   F,           F_prime,     M,
                            M_prime,   N,          G_position, G_velocity, F_mat, F_prime_mat, M_mat,
                            M_prime_mat, N_mat,    G_mat};
            new (self) KimShinAMFC(std::move(c), cutoff, name);
          },
          nb::arg("decoupled"), nb::arg("H"), nb::arg("K_y"), nb::arg("K_r"), nb::arg("F"), nb::arg("F_prime"),
          nb::arg("M"), nb::arg("M_prime"), nb::arg("N"), nb::arg("G_position"), nb::arg("G_velocity"),
          nb::arg("F_mat"), nb::arg("F_prime_mat"), nb::arg("M_mat"), nb::arg("M_prime_mat"), nb::arg("N_mat"),
          nb::arg("G_mat"), nb::arg("velocity_filter_cutoff_hz"), nb::arg("name"));

  m.def(
      "floor_step_us",
      [](const std::string& model, int number, int repeat) {
        const Model md = model_from_string(model);
        nb::gil_scoped_release release;
        return floor_step_us(md, number, repeat);
      },
      nb::arg("model"), nb::arg("number"), nb::arg("repeat") = 7,
      "Time of four ABA calls plus one RNEA call [us], timed in C++ (best of repeat batches).");
  m.def("run", &run, "The sampled-data loop of adaptarm.sim.loop.simulate, written into the log arrays.");
}
