// Counts heap allocations during 1000 steps of each native controller and of the plant.
// Usage: alloc_test MODEL.txt  (a Pinocchio text archive, e.g. pin.Model.saveToString()).
// Exit status 0 and "0 allocations" lines when every step is allocation-free.
#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <new>
#include <sstream>

#include "adaptarm/core.hpp"

static std::atomic<long> g_allocations{0};
static std::atomic<bool> g_counting{false};

void* operator new(std::size_t size) {
  if (g_counting) ++g_allocations;
  if (void* p = std::malloc(size ? size : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size) { return operator new(size); }
void* operator new(std::size_t size, std::align_val_t al) {
  if (g_counting) ++g_allocations;
  const std::size_t a = static_cast<std::size_t>(al);
  if (void* p = std::aligned_alloc(a, (size + a - 1) / a * a)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size, std::align_val_t al) { return operator new(size, al); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }

using adaptarm::Vec;

// `clipped`: every step told that the torque held before it was clipped (Controller::set_torque_clipped).
static long count_steps(adaptarm::Controller& c, adaptarm::Plant& plant, bool with_velocity, bool step_plant,
                        bool clipped) {
  const int n = plant.n();
  Vec q = Vec::Constant(n, 0.1), v = Vec::Zero(n), qr = Vec::Constant(n, 0.3), qdr = Vec::Constant(n, 0.2);
  Vec qddr = Vec::Constant(n, -0.1), r = qr, tau(n);
  c.reset(0.0, q, with_velocity ? &v : nullptr, 1e-3);
  g_allocations = 0;
  g_counting = true;
  for (int k = 0; k < 1000; ++k) {
    c.set_torque_clipped(clipped);
    tau = c.step(k * 1e-3, q, with_velocity ? &v : nullptr, qr, qdr, qddr, r);
    if (step_plant) plant.rk4(q, v, tau, 1e-3);
  }
  g_counting = false;
  return g_allocations.load();
}

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s MODEL.txt\n", argv[0]);
    return 2;
  }
  std::ifstream f(argv[1]);
  std::stringstream ss;
  ss << f.rdbuf();
  const adaptarm::Model model = adaptarm::model_from_string(ss.str());
  const int n = static_cast<int>(model.nv);
  adaptarm::Friction fr;
  fr.kind = adaptarm::Friction::ViscousCoulomb;
  fr.viscous = Vec::Constant(n, 0.5);
  fr.coulomb = Vec::Constant(n, 0.2);
  fr.smoothing = Vec::Constant(n, 1e-3);
  adaptarm::Plant plant(model, fr);
  const Vec kp = Vec::Constant(n, 400.0), kd = Vec::Constant(n, 40.0);
  adaptarm::ComputedTorque ct(model, kp, kd, 50.0);
  adaptarm::PDGravity pd(model, kp, kd, 50.0);
  // RPEM with p parameters and n measurements.
  auto rpem = [&](int p) {
    adaptarm::RPEMConfig ec;
    ec.theta0 = Vec::Zero(p);
    ec.P0 = adaptarm::Mat::Identity(p, p);
    ec.V = 1e-4 * adaptarm::Mat::Identity(p, p);
    ec.W = 1e-2 * adaptarm::Mat::Identity(n, n);
    ec.Winv = 1e2 * adaptarm::Mat::Identity(n, n);
    ec.trace_limit = 1e3 * p;
    return ec;
  };
  // Egeland: a payload on the last joint, p = 1 (point mass at the tool origin) and p = 10 (full).
  auto egeland = [&](int p, bool pv) {
    adaptarm::RegressorConfig rc;
    rc.bare_model = ss.str();
    rc.tool_joint = static_cast<int>(model.njoints) - 1;
    rc.TS = p == 1 ? adaptarm::Mat(adaptarm::Mat::Identity(10, 1)) : adaptarm::Mat(adaptarm::Mat::Identity(10, 10));
    rc.pi_link_fixed = model.inertias[static_cast<std::size_t>(rc.tool_joint)].toDynamicParameters();
    rc.pi_all.setZero(10 * (model.njoints - 1));
    for (int i = 1; i < model.njoints; ++i)
      rc.pi_all.segment(10 * (i - 1), 10) = model.inertias[static_cast<std::size_t>(i)].toDynamicParameters();
    adaptarm::RPEMConfig ec = rpem(p);
    ec.track_information = true;
    ec.dead_zone = 1e-9;
    return std::make_unique<adaptarm::EgelandAdaptiveCT>(rc, ec, pv, false, kp, kd, Vec::Constant(n, 1.0),
                                                          Vec::Constant(n, 0.2), "egeland");
  };
  auto eg_pv1 = egeland(1, true), eg_pv10 = egeland(10, true), eg_p1 = egeland(1, false), eg_p10 = egeland(10, false);
  auto slotine = [&](int p, bool freeze = false) {
    adaptarm::RegressorConfig rc;
    rc.bare_model = ss.str();
    rc.tool_joint = static_cast<int>(model.njoints) - 1;
    rc.TS = adaptarm::Mat::Identity(10, p);
    rc.pi_link_fixed = model.inertias[static_cast<std::size_t>(rc.tool_joint)].toDynamicParameters();
    rc.pi_all.setZero(10 * (model.njoints - 1));
    for (int i = 1; i < model.njoints; ++i)
      rc.pi_all.segment(10 * (i - 1), 10) = model.inertias[static_cast<std::size_t>(i)].toDynamicParameters();
    return std::make_unique<adaptarm::SlotineLi>(rc, Vec::Zero(p), adaptarm::Mat::Identity(p, p),
                                                 Vec::Constant(n, 20.0), Vec::Constant(n, 10.0), true, p == 10, 50.0,
                                                 "slotine_li", freeze);
  };
  auto sl1 = slotine(1), sl10 = slotine(10), sl10_frozen = slotine(10, true);
  auto regressor = [&](int p) {
    adaptarm::RegressorConfig rc;
    rc.bare_model = ss.str();
    rc.tool_joint = static_cast<int>(model.njoints) - 1;
    rc.TS = adaptarm::Mat::Identity(10, p);
    rc.pi_link_fixed = model.inertias[static_cast<std::size_t>(rc.tool_joint)].toDynamicParameters();
    rc.pi_all.setZero(10 * (model.njoints - 1));
    for (int i = 1; i < model.njoints; ++i)
      rc.pi_all.segment(10 * (i - 1), 10) = model.inertias[static_cast<std::size_t>(i)].toDynamicParameters();
    return rc;
  };
  // Egeland under clipped torques: "applied" (limits low enough to clip every step, the full map's
  // projection) and "freeze", the loop's flag set as if every torque had been clipped.
  auto egeland_clipped = [&](int p, bool applied) {
    adaptarm::RPEMConfig ec = rpem(p);
    adaptarm::ClippedTorque clipped;
    clipped.freeze = !applied;
    if (applied) clipped.torque_limits = Vec::Constant(n, 0.5);
    clipped.project_inertia = applied && p == 10;
    clipped.project = applied;
    return std::make_unique<adaptarm::EgelandAdaptiveCT>(regressor(p), ec, false, false, kp, kd, Vec::Constant(n, 1.0),
                                                          Vec::Constant(n, 0.2), "egeland", clipped);
  };
  auto eg_applied1 = egeland_clipped(1, true), eg_applied10 = egeland_clipped(10, true);
  auto eg_freeze = egeland_clipped(4, false);
  // Craig-Hsu-Sastry: p = 1 and p = 10 with the full map's inertia projection.
  auto chs = [&](int p, bool freeze = false) {
    Vec theta0 = Vec::Zero(p);
    theta0[0] = 1.0;
    return std::make_unique<adaptarm::CraigHsuSastry>(regressor(p), theta0, 50.0 * adaptarm::Mat::Identity(p, p),
                                                      Vec::Constant(n, 10.0), kp, kd, true, p == 10, 30.0, 50.0,
                                                      "craig_hsu_sastry", freeze);
  };
  auto chs1 = chs(1), chs10 = chs(10), chs10_frozen = chs(10, true);
  // Egeland with recursive least squares (forgetting 0.99).
  auto egeland_rls = [&](int p, bool pv) {
    adaptarm::RLSConfig ec;
    ec.theta0 = Vec::Zero(p);
    ec.P0 = adaptarm::Mat::Identity(p, p);
    ec.W = 1e-2 * adaptarm::Mat::Identity(n, n);
    ec.forgetting = 0.99;
    return std::make_unique<adaptarm::EgelandAdaptiveCT>(regressor(p), ec, pv, false, kp, kd, Vec::Constant(n, 1.0),
                                                          Vec::Constant(n, 0.2), "egeland_rls");
  };
  auto rls_pv1 = egeland_rls(1, true), rls_p10 = egeland_rls(10, false);
  // Kim-Shin AMFC: decoupled and full matrices.
  auto kim_shin = [&](bool decoupled) {
    adaptarm::KimShinConfig c;
    const adaptarm::Mat I = adaptarm::Mat::Identity(n, n);
    c.decoupled = decoupled;
    c.H.setZero(n, 2 * n);
    c.H << 0.5 * I, 0.1 * I;
    c.K_y.setZero(n, 2 * n);
    c.K_y << 9.0 * I, 6.0 * I;
    c.K_r = 9.0 * I;
    for (Vec* g : {&c.F, &c.M, &c.F_prime, &c.M_prime, &c.N, &c.G_position, &c.G_velocity}) *g = Vec::Constant(n, 1.0);
    for (adaptarm::Mat* g : {&c.F_mat, &c.F_prime_mat, &c.M_mat, &c.M_prime_mat, &c.N_mat}) *g = I;
    c.G_mat = adaptarm::Mat::Identity(2 * n, 2 * n);
    return std::make_unique<adaptarm::KimShinAMFC>(c, 50.0);
  };
  auto ks = kim_shin(true), ks_full = kim_shin(false);
  int failures = 0;
  struct Case {
    const char* name;
    adaptarm::Controller* c;
    bool velocity;
    bool plant;
    bool clipped = false;
  } cases[] = {{"computed_torque", &ct, true, false},     {"computed_torque (position only)", &ct, false, false},
               {"pd_gravity", &pd, true, false},          {"pd_gravity (position only)", &pd, false, false},
               {"computed_torque + RK4 plant", &ct, true, true},
               {"egeland position_velocity p = 1", eg_pv1.get(), true, false},
               {"egeland position_velocity p = 10", eg_pv10.get(), true, false},
               {"egeland position p = 1", eg_p1.get(), true, false},
               {"egeland position p = 10", eg_p10.get(), true, false},
               {"egeland position p = 10 + RK4 plant", eg_p10.get(), true, true},
               {"slotine_li p = 1", sl1.get(), true, false},
               {"slotine_li p = 10", sl10.get(), true, false},
               {"slotine_li p = 10 (position only) + RK4 plant", sl10.get(), false, true},
               {"kim_shin_amfc decoupled", ks.get(), true, false},
               {"kim_shin_amfc decoupled (position only) + RK4 plant", ks.get(), false, true},
               {"kim_shin_amfc full matrices", ks_full.get(), true, false},
               {"craig_hsu_sastry p = 1", chs1.get(), true, false},
               {"craig_hsu_sastry p = 10 (full projection)", chs10.get(), true, false},
               {"craig_hsu_sastry p = 10 (position only) + RK4 plant", chs10.get(), false, true},
               {"egeland + rls position_velocity p = 1", rls_pv1.get(), true, false},
               {"egeland + rls position p = 10 + RK4 plant", rls_p10.get(), true, true},
               {"egeland clipped_torque applied p = 1", eg_applied1.get(), true, false},
               {"egeland clipped_torque applied p = 10 (full projection) + RK4 plant", eg_applied10.get(), true, true},
               {"egeland clipped_torque freeze p = 4 (every sample clipped)", eg_freeze.get(), true, false, true},
               {"slotine_li p = 10 frozen (every sample clipped)", sl10_frozen.get(), true, false, true},
               {"craig_hsu_sastry p = 10 frozen (every sample clipped)", chs10_frozen.get(), true, false, true}};
  for (const Case& cs : cases) {
    const long a = count_steps(*cs.c, plant, cs.velocity, cs.plant, cs.clipped);
    std::printf("%s: 1000 steps, %ld allocations\n", cs.name, a);
    failures += a != 0;
  }
  {  // the full map's inertia projection on an infeasible inertia (the eigen-decomposition branch)
    Vec theta(10), bad(10);
    bad << 1.0, 0.0, 0.0, 0.0, -0.1, 0.0, 0.1, 0.0, 0.0, 0.5;
    g_allocations = 0;
    g_counting = true;
    for (int k = 0; k < 1000; ++k) {
      theta = bad;
      adaptarm::physical_projection(theta, true);
    }
    g_counting = false;
    std::printf("physical_projection (full, infeasible inertia): 1000 steps, %ld allocations\n", g_allocations.load());
    failures += g_allocations.load() != 0;
    if (theta[4] == bad[4]) {
      std::printf("physical_projection did not change an infeasible inertia\n");
      ++failures;
    }
  }
  // The counter itself works: an allocation while counting is seen.
  g_allocations = 0;
  g_counting = true;
  auto probe = std::make_unique<Vec>(n);
  g_counting = false;
  std::printf("counter probe: %ld allocations (expect > 0)\n", g_allocations.load());
  if (g_allocations.load() == 0) ++failures;
  return failures == 0 ? 0 : 1;
}
