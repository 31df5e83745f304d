// Runs a scenario's sampled-data loop with the native core alone (no Python), from the inputs
// that adaptarm.sim.native.write_case exported, and prints the final payload estimate.
//
//   adaptarm run-free usage:  egeland_example CASE_DIR
//
// CASE_DIR holds plant_I.txt and controller_model.txt (Pinocchio text archives) and arrays.txt
// (NAME ROWS COLS VALUES... per line, values as hexadecimal floats). Prints
//   theta_hat_final v1 ... vp
//   theta_true_final v1 ... vp
//   status ok|diverged samples N
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "adaptarm/core.hpp"

using adaptarm::Mat;
using adaptarm::Vec;

namespace {

struct Array {
  long rows = 0, cols = 0;
  std::vector<double> v;  // row-major
  Vec vec() const { return Eigen::Map<const Vec>(v.data(), static_cast<Eigen::Index>(v.size())); }
  Mat mat() const {
    Mat m(rows, cols);
    for (long i = 0; i < rows; ++i)
      for (long j = 0; j < cols; ++j) m(i, j) = v[static_cast<std::size_t>(i * cols + j)];
    return m;
  }
  double scalar() const { return v.at(0); }
};

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw std::runtime_error("cannot read " + path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::map<std::string, Array> read_arrays(const std::string& path) {
  std::map<std::string, Array> out;
  std::ifstream f(path);
  if (!f) throw std::runtime_error("cannot read " + path);
  std::string line;
  while (std::getline(f, line)) {
    std::istringstream is(line);
    std::string name;
    Array a;
    is >> name >> a.rows >> a.cols;
    std::string tok;
    while (is >> tok) a.v.push_back(std::strtod(tok.c_str(), nullptr));  // exact: hex floats
    if (static_cast<long>(a.v.size()) != a.rows * a.cols) throw std::runtime_error("bad array " + name);
    out[name] = std::move(a);
  }
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s CASE_DIR\n", argv[0]);
    return 2;
  }
  const std::string dir = argv[1];
  auto A = read_arrays(dir + "/arrays.txt");
  auto at = [&](const char* k) -> const Array& {
    auto it = A.find(k);
    if (it == A.end()) throw std::runtime_error(std::string("missing array ") + k);
    return it->second;
  };
  // The plants, one per payload state.
  std::vector<std::unique_ptr<adaptarm::Plant>> owned;
  std::vector<adaptarm::Plant*> plants;
  const int n_plants = static_cast<int>(at("n_plants").scalar());
  for (int i = 0; i < n_plants; ++i) {
    const std::string key = "plant_" + std::to_string(i);
    const Mat fr = at((key + "_friction").c_str()).mat();
    adaptarm::Friction f;
    f.kind = adaptarm::Friction::from_int(static_cast<int>(at((key + "_friction_kind").c_str()).scalar()));
    f.viscous = fr.row(0).transpose();
    f.coulomb = fr.row(1).transpose();
    f.smoothing = fr.row(2).transpose();
    f.a = fr.row(3).transpose();
    f.b = fr.row(4).transpose();
    f.c = fr.row(5).transpose();
    owned.push_back(std::make_unique<adaptarm::Plant>(adaptarm::model_from_string(slurp(dir + "/" + key + ".txt")), f));
    plants.push_back(owned.back().get());
  }
  const int n = plants[0]->n();
  if (static_cast<int>(at("controller_kind").scalar()) != 2) {
    std::fprintf(stderr, "this example runs Egeland's controller (controller_kind 2)\n");
    return 2;
  }
  adaptarm::RegressorConfig rc;
  rc.bare_model = slurp(dir + "/controller_model.txt");
  rc.tool_joint = static_cast<int>(at("tool_joint").scalar());
  rc.TS = at("TS").mat();
  rc.pi_link_fixed = at("pi_link_fixed").vec();
  rc.pi_all = at("pi_all").vec();
  adaptarm::RPEMConfig ec;
  ec.theta0 = at("theta0").vec();
  ec.P0 = at("P0").mat();
  ec.V = at("V").mat();
  ec.W = at("W").mat();
  ec.Winv = at("Winv").mat();
  ec.trace_limit = at("trace_limit").scalar();
  ec.theta_min = at("theta_min").vec();
  ec.theta_max = at("theta_max").vec();
  ec.dead_zone = at("dead_zone").scalar();
  ec.track_information = at("track_information").scalar() != 0;
  adaptarm::ClippedTorque clipped;  // estimator.clipped_torque
  clipped.freeze = at("freeze_while_clipped").scalar() != 0;
  clipped.torque_limits = at("torque_limits_Nm").vec();
  clipped.project_inertia = at("project_inertia").scalar() != 0;
  clipped.project = at("project").scalar() != 0;
  adaptarm::EgelandAdaptiveCT ctrl(rc, ec, at("position_velocity").scalar() != 0,
                                   at("exact_prediction").scalar() != 0, at("kp").vec(), at("kd").vec(),
                                   at("K1").vec(), at("K2_times_T").vec(), "egeland", clipped);

  adaptarm::LoopInput in;
  auto rows = [&](const char* k) -> adaptarm::RowMat {
    const Array& x = at(k);
    if (x.v.empty()) return adaptarm::RowMat(0, n);
    return Eigen::Map<const adaptarm::RowMat>(x.v.data(), x.rows, x.cols);
  };
  in.times = at("times").vec();
  in.ref_q = rows("ref_q");
  in.ref_qd = rows("ref_qd");
  in.ref_qdd = rows("ref_qdd");
  in.ref_r = rows("ref_r");
  in.noise_q = rows("noise_q");
  in.noise_qd = rows("noise_qd");
  in.q0 = at("q0").vec();
  in.qd0 = at("qd0").vec();
  in.tau_limits = at("tau_limits").vec();
  for (double k : at("switch_k").v) in.switch_k.push_back(static_cast<int>(k));
  in.n_pre = static_cast<int>(at("n_pre").scalar());
  in.sample_period_s = at("sample_period_s").scalar();
  in.steps_per_sample = static_cast<int>(at("steps_per_sample").scalar());
  in.plant_step_s = at("plant_step_s").scalar();
  in.torque_limits = static_cast<int>(at("torque_limits").scalar());
  in.max_speed_rad_s = at("max_speed_rad_s").scalar();
  in.has_velocity = at("has_velocity").scalar() != 0;
  in.position_resolution_rad = at("position_resolution_rad").scalar();

  const int n_log = in.n_log();
  std::vector<double> q(static_cast<std::size_t>(n_log * n)), qd(q.size()), tau(q.size());
  std::vector<std::int64_t> step_ns(static_cast<std::size_t>(n_log)), plant_index(step_ns.size()),
      saturated(static_cast<std::size_t>(n));
  adaptarm::LoopOutput out;
  out.q = q.data();
  out.qd = qd.data();
  out.tau = tau.data();
  out.step_ns = step_ns.data();
  out.plant_index = plant_index.data();
  out.saturated = saturated.data();
  // Log theta_hat only (the controller's first signal).
  const Vec zero = Vec::Zero(n);
  ctrl.reset(0.0, zero, &zero, in.sample_period_s);
  const auto p = static_cast<std::size_t>(ctrl.signals().at(0).size);
  std::vector<double> theta_log(static_cast<std::size_t>(n_log) * p);
  out.signals = {theta_log.data()};
  adaptarm::run_loop(in, plants, ctrl, out);

  const std::size_t last = static_cast<std::size_t>(out.k_end - 1);
  std::printf("theta_hat_final");
  for (std::size_t i = 0; i < p; ++i) std::printf(" %.17g", theta_log[last * p + i]);
  std::printf("\ntheta_true_final");
  const Mat truth = at("theta_true").mat();
  const auto active = static_cast<Eigen::Index>(plant_index[last]);
  for (Eigen::Index i = 0; i < truth.cols(); ++i) std::printf(" %.17g", truth(active, i));
  std::printf("\nstatus %s samples %d\n", out.diverged ? "diverged" : "ok", out.k_end);
  return out.diverged ? 1 : 0;
}
