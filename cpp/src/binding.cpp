// nanobind module adaptarm_native._core: thin wrappers over the C++ library.
//
// Every entry point checks its arguments before touching memory: the constructors and
// LoopInput.validate in the library, the per-call methods (reset, step, rk4, acceleration) here.
// A size, kind or finite-value violation raises ValueError (std::invalid_argument) naming the
// argument; nothing reads out of bounds.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <limits>
#include <optional>
#include <stdexcept>

#include "adaptarm/core.hpp"
#include "adaptarm/csv.hpp"

namespace nb = nanobind;
using namespace adaptarm;

namespace {

Friction make_friction(int kind, const Vec& viscous, const Vec& coulomb, const Vec& smoothing, const Vec& a,
                       const Vec& b, const Vec& c) {
  Friction f;
  f.kind = Friction::from_int(kind);
  f.viscous = viscous;
  f.coulomb = coulomb;
  f.smoothing = smoothing;
  f.a = a;
  f.b = b;
  f.c = c;
  return f;
}

/// A model read once from its text archive (adaptarm_native.Model): every twin built from it
/// takes its own copy, so that a sweep worker reads the same robot's archive once, not once a run.
struct ParsedModel {
  std::shared_ptr<const Model> model;
};

/// A twin's model argument: a text archive (str) or a Model (its model, shared until copied).
std::shared_ptr<const Model> model_arg(const nb::object& model, const char* field) {
  if (nb::isinstance<ParsedModel>(model)) return nb::cast<const ParsedModel&>(model).model;
  if (!nb::isinstance<nb::str>(model)) check::fail(field, "must be a model text archive or an adaptarm_native.Model");
  return std::make_shared<const Model>(model_from_string(nb::cast<std::string>(model), field));
}

/// The regressor's configuration with its bare model from a text archive or a Model.
RegressorConfig regressor_config(const nb::object& bare_model, int tool_joint, const Mat& TS, const Vec& pi_link_fixed,
                                 const Vec& pi_all, bool minv_upper_only) {
  return RegressorConfig{"", tool_joint, TS, pi_link_fixed, pi_all, minv_upper_only,
                         model_arg(bare_model, "bare_model")};
}

/// A copy of `base` whose body `joint` has the inertia (mass, lever, rotational inertia about the
/// centre of mass): the plant of a robot whose payload changes that body only. The six entries of
/// the symmetric 3x3 are taken as they are (the lower triangle, Pinocchio's order), so the
/// inertia equals the Python one bit for bit.
ParsedModel with_inertia(const ParsedModel& base, int joint, double mass, const Eigen::Vector3d& lever,
                         const Eigen::Matrix3d& inertia) {
  const Model& m = *base.model;
  if (joint < 1 || joint >= m.njoints)
    check::fail("joint", "must be a joint id in 1.." + std::to_string(m.njoints - 1) + ", got " + std::to_string(joint));
  auto out = std::make_shared<Model>(m);
  const pinocchio::Symmetric3 sym(inertia(0, 0), inertia(1, 0), inertia(1, 1), inertia(2, 0), inertia(2, 1),
                                  inertia(2, 2));
  out->inertias[static_cast<std::size_t>(joint)] = pinocchio::Inertia(mass, lever, sym);
  return ParsedModel{std::move(out)};
}

/// The optional measured velocity of reset and step: None or a vector.
std::optional<Vec> optional_velocity(const nb::object& qd) {
  if (qd.is_none()) return std::nullopt;
  return nb::cast<Vec>(qd);
}

/// One (n_log, size) log per controller signal: sizes from a reset on the first sample (run_loop
/// resets again, so the probe leaves nothing behind).
std::vector<RowMat> signal_logs(Controller& controller, const LoopInput& in) {
  controller.reset(in.times[0], in.q0, in.has_velocity ? &in.qd0 : nullptr, in.sample_period_s);
  std::vector<RowMat> logs;
  for (const auto& s : controller.signals())
    logs.emplace_back(RowMat::Constant(in.n_log(), s.size, std::numeric_limits<double>::quiet_NaN()));
  return logs;
}

/// Controller::state as a dict: name -> float, (n,) or (rows, cols) array (copies).
nb::dict state_dict(const Controller& controller) {
  nb::dict d;
  for (StateEntry& e : controller.state().entries) {
    if (e.kind == StateEntry::Scalar) {
      d[e.name.c_str()] = e.value(0, 0);
    } else if (e.kind == StateEntry::Vector) {
      d[e.name.c_str()] = nb::cast(Vec(e.value.col(0)), nb::rv_policy::move);
    } else {
      d[e.name.c_str()] = nb::cast(std::move(e.value), nb::rv_policy::move);
    }
  }
  return d;
}

/// Egeland's clipped-torque options (core.hpp ClippedTorque).
ClippedTorque clipped_torque(bool freeze, const Vec& torque_limits, bool project_inertia, bool project) {
  return ClippedTorque{freeze, torque_limits, project_inertia, project};
}

nb::dict run(std::vector<Plant*> plants, Controller& controller, const LoopInput& in) {
  in.validate();
  const Eigen::Index n = in.n(), n_log = in.n_log();
  if (controller.n() != n)
    check::fail("controller", "has " + std::to_string(controller.n()) + " joints, q0 " + std::to_string(n));
  std::vector<RowMat> sig = signal_logs(controller, in);
  RowMat q = RowMat::Zero(n_log, n), qd = RowMat::Zero(n_log, n), tau = RowMat::Zero(n_log, n);
  Eigen::Matrix<std::int64_t, Eigen::Dynamic, 1> step_ns = decltype(step_ns)::Zero(n_log);
  Eigen::Matrix<std::int64_t, Eigen::Dynamic, 1> plant_index = decltype(plant_index)::Zero(n_log);
  Eigen::Matrix<std::int64_t, Eigen::Dynamic, 1> saturated = decltype(saturated)::Zero(n);
  LoopOutput out;
  out.q = q.data();
  out.qd = qd.data();
  out.tau = tau.data();
  for (auto& s : sig) out.signals.push_back(s.data());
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
  const auto mv = nb::rv_policy::move;
  d["q"] = nb::cast(std::move(q), mv);
  d["qd"] = nb::cast(std::move(qd), mv);
  d["tau"] = nb::cast(std::move(tau), mv);
  d["step_ns"] = nb::cast(std::move(step_ns), mv);
  d["plant_index"] = nb::cast(std::move(plant_index), mv);
  d["saturated"] = nb::cast(std::move(saturated), mv);
  nb::list names, logs;
  for (std::size_t s = 0; s < sig.size(); ++s) {
    names.append(controller.signals()[s].name);
    logs.append(nb::cast(std::move(sig[s]), mv));
  }
  d["signal_names"] = names;
  d["signals"] = logs;
  return d;
}

/// LoopInput's fields as read-write attributes, and their names in LoopInput.FIELDS (the
/// names of the exported case, adaptarm.sim.native.write_case).
void bind_loop_input(nb::module_& m) {
  nb::class_<LoopInput> cls(m, "LoopInput", "The inputs of the sampled-data loop (see core.hpp LoopInput).");
  cls.def(nb::init<>());
  std::vector<std::string> fields;
  auto field = [&](const char* name, auto member) {
    cls.def_rw(name, member);
    fields.emplace_back(name);
  };
  field("times", &LoopInput::times);
  field("ref_q", &LoopInput::ref_q);
  field("ref_qd", &LoopInput::ref_qd);
  field("ref_qdd", &LoopInput::ref_qdd);
  field("ref_r", &LoopInput::ref_r);
  field("noise_q", &LoopInput::noise_q);
  field("noise_qd", &LoopInput::noise_qd);
  field("q0", &LoopInput::q0);
  field("qd0", &LoopInput::qd0);
  field("tau_limits", &LoopInput::tau_limits);
  field("switch_k", &LoopInput::switch_k);
  field("n_pre", &LoopInput::n_pre);
  field("sample_period_s", &LoopInput::sample_period_s);
  field("steps_per_sample", &LoopInput::steps_per_sample);
  field("plant_step_s", &LoopInput::plant_step_s);
  field("torque_limits", &LoopInput::torque_limits);
  field("max_speed_rad_s", &LoopInput::max_speed_rad_s);
  field("has_velocity", &LoopInput::has_velocity);
  field("position_resolution_rad", &LoopInput::position_resolution_rad);
  cls.attr("FIELDS") = nb::module_::import_("builtins").attr("tuple")(nb::cast(fields));
  cls.def("validate", &LoopInput::validate, "ValueError naming the first bad field.");
}

/// A (rows, cols) float64 NumPy array of any strides, as read by csv_rows.
using CsvArray = nb::ndarray<const double, nb::ndim<2>, nb::device::cpu>;

/// The CSV lines of the blocks side by side (csv_rows), formatted without the GIL.
nb::bytes format_csv_rows(const std::vector<CsvArray>& blocks, int precision) {
  std::vector<CsvBlock> views;
  const std::size_t rows = blocks.empty() ? 0 : blocks[0].shape(0);
  for (const CsvArray& b : blocks) {
    if (b.shape(0) != rows) throw std::invalid_argument("format_csv_rows: the blocks have different row counts");
    views.push_back({b.data(), static_cast<std::ptrdiff_t>(b.stride(0)), static_cast<std::ptrdiff_t>(b.stride(1)),
                     b.shape(1)});
  }
  std::string text;
  {
    nb::gil_scoped_release release;
    text = csv_rows(views, rows, precision);
  }
  return nb::bytes(text.data(), text.size());
}

}  // namespace

NB_MODULE(_core, m) {
  m.doc() = "adaptarm native core (C++ on Pinocchio): plant, controllers and the sampled-data loop";

  nb::class_<ParsedModel>(m, "Model", "A Pinocchio model read once from its text archive; twins copy it.")
      .def(
          "__init__",
          [](ParsedModel* self, const std::string& text) {
            new (self) ParsedModel{std::make_shared<const Model>(model_from_string(text))};
          },
          nb::arg("text"))
      .def_prop_ro("nv", [](const ParsedModel& p) { return static_cast<int>(p.model->nv); })
      .def("to_string", [](const ParsedModel& p) { return model_to_string(*p.model); },
           "The model's text archive (what pin.Model.saveToString writes).")
      .def("with_inertia", &with_inertia, nb::arg("joint"), nb::arg("mass"), nb::arg("lever"), nb::arg("inertia"),
           "A copy whose body `joint` has this inertia (mass [kg], centre of mass [m], 3x3 about it [kg m^2]).");

  nb::class_<Plant>(m, "Plant")
      .def(
          "__init__",
          [](Plant* self, const nb::object& model, int kind, const Vec& viscous, const Vec& coulomb,
             const Vec& smoothing, const Vec& a, const Vec& b, const Vec& c) {
            new (self) Plant(*model_arg(model, "model"), make_friction(kind, viscous, coulomb, smoothing, a, b, c));
          },
          nb::arg("model"), nb::arg("friction_kind"), nb::arg("viscous"), nb::arg("coulomb"), nb::arg("smoothing"),
          nb::arg("a"), nb::arg("b"), nb::arg("c"))
      .def_prop_ro("n", &Plant::n)
      .def(
          "rk4",
          [](Plant& p, Vec q, Vec v, const Vec& tau, double h) {
            p.check_state(q, v, tau);
            check::positive("Plant.h", h);
            p.rk4(q, v, tau, h);
            return nb::make_tuple(q, v);
          },
          nb::arg("q"), nb::arg("v"), nb::arg("tau"), nb::arg("h"), "One RK4 step; returns the new (q, v).")
      .def(
          "acceleration",
          [](Plant& p, const Vec& q, const Vec& v, const Vec& tau) -> Vec {
            p.check_state(q, v, tau);
            return p.acceleration(q, v, tau, 0);
          },
          nb::arg("q"), nb::arg("v"), nb::arg("tau"));

  nb::class_<Controller>(m, "Controller")
      .def_prop_ro("name", &Controller::name)
      .def_prop_ro("n", &Controller::n)
      .def(
          "reset",
          [](Controller& c, double t, const Vec& q, nb::object qd, double T) {
            const std::optional<Vec> v = optional_velocity(qd);
            c.reset(t, q, v ? &*v : nullptr, T);
          },
          nb::arg("t_s"), nb::arg("q"), nb::arg("qd").none(), nb::arg("sample_period_s"))
      .def(
          "step",
          [](Controller& c, double t, const Vec& q, nb::object qd, const Vec& qr, const Vec& qdr, const Vec& qddr,
             const Vec& r, bool torque_clipped) -> Vec {
            const std::optional<Vec> v = optional_velocity(qd);
            const Vec* vp = v ? &*v : nullptr;
            c.check_step(t, q, vp, qr, qdr, qddr, r);
            c.set_torque_clipped(torque_clipped);
            return c.step(t, q, vp, qr, qdr, qddr, r);
          },
          nb::arg("t_s"), nb::arg("q"), nb::arg("qd").none(), nb::arg("q_ref"), nb::arg("qd_ref"),
          nb::arg("qdd_ref"), nb::arg("r"), nb::arg("torque_clipped") = false,
          "One sample; torque_clipped: the torque held since the last one was clipped (Measurement.torque_clipped).")
      .def("state", &state_dict,
           "Everything the controller carries between samples (name -> float or array, copies); after reset.")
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
          [](ComputedTorque* self, const nb::object& model, const Vec& kp, const Vec& kd, double cutoff,
             const std::string& name) { new (self) ComputedTorque(*model_arg(model, "model"), kp, kd, cutoff, name); },
          nb::arg("model"), nb::arg("kp_per_s2"), nb::arg("kd_per_s"), nb::arg("velocity_filter_cutoff_hz"),
          nb::arg("name"));

  nb::class_<PDGravity, Controller>(m, "PDGravity")
      .def(
          "__init__",
          [](PDGravity* self, const nb::object& model, const Vec& kp, const Vec& kd, double cutoff,
             const std::string& name) { new (self) PDGravity(*model_arg(model, "model"), kp, kd, cutoff, name); },
          nb::arg("model"), nb::arg("kp_Nm_per_rad"), nb::arg("kd_Nms_per_rad"),
          nb::arg("velocity_filter_cutoff_hz"), nb::arg("name"));

  nb::class_<EgelandAdaptiveCT, Controller>(m, "EgelandAdaptiveCT")
      .def(
          "__init__",
          [](EgelandAdaptiveCT* self, const nb::object& bare_model, int tool_joint, const Mat& TS,
             const Vec& pi_link_fixed, const Vec& pi_all, bool minv_upper_only, const Vec& theta0, const Mat& P0,
             const Mat& V, const Mat& W, const Mat& Winv, double trace_limit, const Vec& theta_min,
             const Vec& theta_max, double dead_zone, bool track_information, bool position_velocity,
             bool exact_prediction, const Vec& kp, const Vec& kd, const Vec& K1, const Vec& K2T,
             const std::string& name, bool freeze, const Vec& torque_limits, bool project_inertia, bool project) {
            RegressorConfig rc = regressor_config(bare_model, tool_joint, TS, pi_link_fixed, pi_all, minv_upper_only);
            RPEMConfig ec{theta0, P0, V, W, Winv, trace_limit, theta_min, theta_max, dead_zone, track_information};
            new (self) EgelandAdaptiveCT(rc, ec, position_velocity, exact_prediction, kp, kd, K1, K2T, name,
                                         clipped_torque(freeze, torque_limits, project_inertia, project));
          },
          nb::arg("bare_model"), nb::arg("tool_joint"), nb::arg("TS"), nb::arg("pi_link_fixed"), nb::arg("pi_all"),
          nb::arg("minv_upper_only"), nb::arg("theta0"), nb::arg("P0"), nb::arg("V"), nb::arg("W"), nb::arg("Winv"),
          nb::arg("trace_limit"), nb::arg("theta_min"), nb::arg("theta_max"), nb::arg("dead_zone"),
          nb::arg("track_information"), nb::arg("position_velocity"), nb::arg("exact_prediction"), nb::arg("kp"),
          nb::arg("kd"), nb::arg("K1"), nb::arg("K2_times_T"), nb::arg("name"), nb::arg("freeze_while_clipped"),
          nb::arg("torque_limits_Nm"), nb::arg("project_inertia"), nb::arg("project"))
      .def(
          "__init__",
          [](EgelandAdaptiveCT* self, const nb::object& bare_model, int tool_joint, const Mat& TS,
             const Vec& pi_link_fixed, const Vec& pi_all, bool minv_upper_only, const Vec& theta0, const Mat& P0,
             const Mat& W, double forgetting, bool position_velocity, bool exact_prediction, const Vec& kp,
             const Vec& kd, const Vec& K1, const Vec& K2T, const std::string& name, bool freeze,
             const Vec& torque_limits, bool project_inertia, bool project) {
            RegressorConfig rc = regressor_config(bare_model, tool_joint, TS, pi_link_fixed, pi_all, minv_upper_only);
            RLSConfig ec{theta0, P0, W, forgetting};
            new (self) EgelandAdaptiveCT(rc, ec, position_velocity, exact_prediction, kp, kd, K1, K2T, name,
                                         clipped_torque(freeze, torque_limits, project_inertia, project));
          },
          nb::arg("bare_model"), nb::arg("tool_joint"), nb::arg("TS"), nb::arg("pi_link_fixed"), nb::arg("pi_all"),
          nb::arg("minv_upper_only"), nb::arg("theta0"), nb::arg("P0"), nb::arg("W"), nb::arg("forgetting"),
          nb::arg("position_velocity"), nb::arg("exact_prediction"), nb::arg("kp"), nb::arg("kd"), nb::arg("K1"),
          nb::arg("K2_times_T"), nb::arg("name"), nb::arg("freeze_while_clipped"), nb::arg("torque_limits_Nm"),
          nb::arg("project_inertia"), nb::arg("project"), "The same predictor feeding recursive least squares.")
      .def_prop_ro("theta", [](const EgelandAdaptiveCT& c) -> Vec { return c.estimator().theta; })
      .def_prop_ro("P", [](const EgelandAdaptiveCT& c) -> Mat { return c.estimator().P; });

  nb::class_<SlotineLi, Controller>(m, "SlotineLi")
      .def(
          "__init__",
          [](SlotineLi* self, const nb::object& bare_model, int tool_joint, const Mat& TS, const Vec& pi_link_fixed,
             const Vec& pi_all, const Vec& theta0, const Mat& gamma, const Vec& lam, const Vec& kd, bool project,
             bool project_inertia, double cutoff, const std::string& name, bool freeze) {
            RegressorConfig rc = regressor_config(bare_model, tool_joint, TS, pi_link_fixed, pi_all, false);
            new (self) SlotineLi(rc, theta0, gamma, lam, kd, project, project_inertia, cutoff, name, freeze);
          },
          nb::arg("bare_model"), nb::arg("tool_joint"), nb::arg("TS"), nb::arg("pi_link_fixed"), nb::arg("pi_all"),
          nb::arg("theta0"), nb::arg("gamma"), nb::arg("lambda_per_s"), nb::arg("kd_Nms_per_rad"), nb::arg("project"),
          nb::arg("project_inertia"), nb::arg("velocity_filter_cutoff_hz"), nb::arg("name"),
          nb::arg("freeze_while_clipped"));

  nb::class_<CraigHsuSastry, Controller>(m, "CraigHsuSastry")
      .def(
          "__init__",
          [](CraigHsuSastry* self, const nb::object& bare_model, int tool_joint, const Mat& TS,
             const Vec& pi_link_fixed, const Vec& pi_all, bool minv_upper_only, const Vec& theta0, const Mat& gamma,
             const Vec& psi, const Vec& kp, const Vec& kv, bool project, bool project_inertia, double acc_cutoff,
             double cutoff, const std::string& name, bool freeze) {
            RegressorConfig rc = regressor_config(bare_model, tool_joint, TS, pi_link_fixed, pi_all, minv_upper_only);
            new (self)
                CraigHsuSastry(rc, theta0, gamma, psi, kp, kv, project, project_inertia, acc_cutoff, cutoff, name, freeze);
          },
          nb::arg("bare_model"), nb::arg("tool_joint"), nb::arg("TS"), nb::arg("pi_link_fixed"), nb::arg("pi_all"),
          nb::arg("minv_upper_only"), nb::arg("theta0"), nb::arg("gamma"), nb::arg("lambda_per_s"),
          nb::arg("kp_per_s2"), nb::arg("kd_per_s"), nb::arg("project"), nb::arg("project_inertia"),
          nb::arg("acceleration_filter_cutoff_hz"), nb::arg("velocity_filter_cutoff_hz"), nb::arg("name"),
          nb::arg("freeze_while_clipped"), "acceleration_filter_cutoff_hz <= 0: the raw backward difference.");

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

  bind_loop_input(m);

  m.def(
      "floor_step_us",
      [](const std::string& model, int number, int repeat) {
        const Model md = model_from_string(model);
        check::model("model", md);
        nb::gil_scoped_release release;
        return floor_step_us(md, number, repeat);
      },
      nb::arg("model"), nb::arg("number"), nb::arg("repeat") = 7,
      "Time of four ABA calls plus one RNEA call [us], timed in C++ (best of repeat batches).");
  m.def("format_csv_rows", &format_csv_rows, nb::arg("blocks"), nb::arg("precision"),
        "The CSV lines of (rows, cols) float64 blocks side by side, every cell Python's \"%.<precision>g\" % x "
        "(numpy.savetxt's bytes), formatted without the GIL.");
  m.def("run", &run, nb::arg("plants"), nb::arg("controller"), nb::arg("loop"),
        "The sampled-data loop of adaptarm.sim.loop.simulate on a LoopInput; returns the logs and the status.");
}
