// The MuJoCo plant's step as a compiled XLA FFI handler (birotor.plants.mujoco_engine).
//
// Built by birotor.plants.mujoco_build against the headers jaxlib ships (jax.ffi.include_dir())
// and MuJoCo's (the mujoco wheel's include/), linked to the wheel's libmujoco.  One call steps
// every run of a batch: operand (..., P + 18 [+ 9]) float64, one row per run,
//   [params (P), x (13), act (4), (ext (9): force, torque, air velocity,) active]
// result (..., 14): [x_new (13), fault]; attributes substeps (n), h, nparams (P), has_ext.
// Each run is loaded and stepped exactly as mujoco_engine.Engine does it through the Python
// bindings (same model, same writes, same mj_step calls), so both give the same bits.
//
// Python is called only (a) to build the model of a vehicle this library has no copy of and
// (b) at most every 50 ms to read the cancel request (Ctrl-C), both through ctypes function
// pointers that take the GIL for the call and give it back.

#include <mujoco/mujoco.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <deque>
#include <memory>
#include <mutex>
#include <string>
#include <system_error>
#include <thread>
#include <unordered_map>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

constexpr int kAbi = 2;  // mujoco_engine.ABI
constexpr int kFaultNonfiniteState = 1 << 8;
constexpr int kFaultNonfiniteInput = 1 << 9;
constexpr int kFaultCallback = 1 << 10;
constexpr int kFaultEngine = 1 << 11;
constexpr int kFaultBadQuaternion = 1 << 12;
constexpr size_t kKept = 1024;  // cached model copies (vehicle x timestep x thread)
constexpr int64_t kPollNs = 50'000'000;  // read the cancel request at most every 50 ms

using Builder = int (*)(const double* row, int n, double h, void** address, char* error, int size);
using Poll = int (*)();

std::atomic<Builder> g_builder{nullptr};
std::atomic<Poll> g_poll{nullptr};
std::atomic<int> g_threads{1};
std::atomic<int64_t> g_last_poll{0};
std::atomic<bool> g_tracing{false};
std::mutex g_trace_mu;
std::vector<int64_t> g_trace;

// One copy of a vehicle's model and its data, for one thread at a time.
struct Slot {
  mjModel* m = nullptr;
  mjData* d = nullptr;
  int tilt1 = -1, tilt2 = -1;
  bool spin = false;
  std::mutex mu;
  ~Slot() {
    if (d) mj_deleteData(d);
    if (m) mj_deleteModel(m);
  }
};

std::mutex g_cache_mu;  // the map and the order
std::mutex g_build_mu;  // one build at a time (the builder's model lives until the next build)
std::unordered_map<std::string, std::shared_ptr<Slot>> g_cache;
std::deque<std::string> g_order;

int64_t Now() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

// True when a cancel was requested (asks Python at most every kPollNs).
bool Cancelled() {
  int64_t now = Now();
  int64_t last = g_last_poll.load(std::memory_order_relaxed);
  if (now - last < kPollNs) return false;
  if (!g_last_poll.compare_exchange_strong(last, now)) return false;  // another thread asks
  Poll poll = g_poll.load();
  return poll != nullptr && poll() != 0;
}

std::string Key(const double* row, int64_t n, double h, int slot) {
  std::string key(reinterpret_cast<const char*>(row), n * sizeof(double));
  key.append(reinterpret_cast<const char*>(&h), sizeof(double));
  key.append(reinterpret_cast<const char*>(&slot), sizeof(int));
  return key;
}

std::shared_ptr<Slot> Find(const std::string& key) {
  std::lock_guard<std::mutex> lock(g_cache_mu);
  auto it = g_cache.find(key);
  return it == g_cache.end() ? nullptr : it->second;
}

// The slot of a vehicle (row of nparams values), timestep and thread; nullptr and *error set
// when the model cannot be built.
std::shared_ptr<Slot> GetSlot(const double* row, int64_t nparams, double h, int slot,
                              std::string* error) {
  std::string key = Key(row, nparams, h, slot);
  if (auto s = Find(key)) return s;
  std::lock_guard<std::mutex> build(g_build_mu);
  if (auto s = Find(key)) return s;
  Builder builder = g_builder.load();
  if (builder == nullptr) {
    *error = "the MuJoCo handler has no model builder (import birotor.plants.mujoco_engine)";
    return nullptr;
  }
  void* address = nullptr;
  char text[1024] = "";
  if (builder(row, static_cast<int>(nparams), h, &address, text, sizeof(text)) != 0 ||
      address == nullptr) {
    *error = text[0] ? text : "the MuJoCo model could not be built";
    return nullptr;
  }
  auto s = std::make_shared<Slot>();
  s->m = mj_copyModel(nullptr, static_cast<const mjModel*>(address));
  if (s->m == nullptr) {
    *error = "MuJoCo could not copy the model";
    return nullptr;
  }
  s->d = mj_makeData(s->m);
  if (s->d == nullptr) {
    *error = "MuJoCo could not allocate the model's data";
    return nullptr;
  }
  s->tilt1 = mj_name2id(s->m, mjOBJ_BODY, "tilt1");
  s->tilt2 = mj_name2id(s->m, mjOBJ_BODY, "tilt2");
  s->spin = s->m->nv == 8;
  if (s->tilt1 < 0 || s->tilt2 < 0 || !((s->m->nq == 9 && s->m->nv == 8) ||
                                         (s->m->nq == 7 && s->m->nv == 6))) {
    *error = "the MuJoCo model is not one of birotor.plants.mjcf";
    return nullptr;
  }
  std::lock_guard<std::mutex> lock(g_cache_mu);
  if (g_cache.size() >= kKept && !g_order.empty()) {  // drop the oldest (still valid for its users)
    g_cache.erase(g_order.front());
    g_order.pop_front();
  }
  g_cache.emplace(key, s);
  g_order.push_back(key);
  return s;
}

// n steps of one run, as mujoco_engine.Engine.advance; returns the fault code.
int AdvanceRun(Slot& s, const double* x, const double* act, const double* ext, int64_t n,
               double* out) {
  std::memcpy(out, x, 13 * sizeof(double));
  for (int i = 0; i < 13; ++i)
    if (!std::isfinite(x[i])) return kFaultNonfiniteState;
  for (int i = 0; i < 4; ++i)
    if (!std::isfinite(act[i])) return kFaultNonfiniteInput;
  if (ext != nullptr)
    for (int i = 0; i < 9; ++i)
      if (!std::isfinite(ext[i])) return kFaultNonfiniteInput;
  const double* q = x + 3;
  if (!(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] > 1e-20)) return kFaultBadQuaternion;
  if (mjcb_passive != nullptr || mjcb_control != nullptr) return kFaultCallback;  // global
  mjModel* m = s.m;
  mjData* d = s.d;
  const double w1 = act[0], w2 = act[1];
  const double h1 = 0.5 * act[2], h2 = 0.5 * act[3];
  double* q1 = m->body_quat + 4 * s.tilt1;  // eq. (2): the tilt, held (mjcf.tilt_quat)
  double* q2 = m->body_quat + 4 * s.tilt2;  // eq. (3)
  q1[0] = std::cos(h1), q1[1] = 0.0, q1[2] = std::sin(h1), q1[3] = 0.0;
  q2[0] = std::cos(h2), q2[1] = 0.0, q2[2] = std::sin(h2), q2[3] = 0.0;
  const double zero[3] = {0.0, 0.0, 0.0};
  const double* air = ext != nullptr ? ext + 6 : zero;  // the air's frame (Engine._load)
  std::memcpy(d->qpos, x, 7 * sizeof(double));
  std::memcpy(d->qvel, x + 7, 6 * sizeof(double));
  for (int i = 0; i < 3; ++i) d->qvel[i] = x[7 + i] - air[i];
  if (s.spin) {
    d->qpos[7] = 0.0, d->qpos[8] = 0.0;  // spin angles 0: nothing left from earlier calls
    d->qvel[6] = w1, d->qvel[7] = w2;
  }
  d->ctrl[0] = w1 * w1, d->ctrl[1] = w2 * w2;  // thrust eq. (11), drag torque eq. (18)
  if (m->nu == 6)  // the rotor drag actuators (mjcf.spec_from_vehicle)
    d->ctrl[2] = w1 * w1, d->ctrl[3] = w1 * w1, d->ctrl[4] = w2 * w2, d->ctrl[5] = w2 * w2;
  std::fill(d->qfrc_applied, d->qfrc_applied + m->nv, 0.0);
  if (ext != nullptr) {  // the damping's -gamma (v - air) holds the force's gamma * air
    for (int i = 0; i < 3; ++i) d->qfrc_applied[i] = ext[i] - m->dof_damping[i] * air[i];
    for (int i = 3; i < 6; ++i) d->qfrc_applied[i] = ext[i];
  }
  d->time = 0.0;
  for (int w = 0; w < mjNWARNING; ++w) d->warning[w].number = 1;  // a rise is a warning
  if (n == 0) return 0;
  int code = 0;
  int64_t steps = 0;
  try {
    for (int64_t i = 0; i < n; ++i) {
      if (i && s.spin) d->qvel[6] = w1, d->qvel[7] = w2;
      mj_step(m, d);
      ++steps;
      bool warned = false;
      for (int w = 0; w < mjNWARNING; ++w) warned |= d->warning[w].number > 1;
      if (warned) break;
    }
  } catch (...) {  // mju_error through the Python bindings' handler: reported, not raised
    code |= kFaultEngine;
  }
  std::memcpy(out, d->qpos, 7 * sizeof(double));
  std::memcpy(out + 7, d->qvel, 6 * sizeof(double));
  if (ext != nullptr)  // back from the air's frame
    for (int i = 0; i < 3; ++i) {
      out[i] = out[i] + air[i] * (static_cast<double>(steps) * m->opt.timestep);
      out[7 + i] = out[7 + i] + air[i];
    }
  for (int w = 0; w < mjNWARNING; ++w)
    if (d->warning[w].number > 1) code |= 1 << w;
  for (int i = 0; i < 13; ++i)
    if (!std::isfinite(out[i])) {
      code |= kFaultNonfiniteState;
      break;
    }
  return code;
}

struct Work {
  const double* in;
  double* out;
  int64_t rows, width, nparams, n;
  double h;
  bool has_ext;
  std::atomic<bool> cancelled{false};
  std::mutex error_mu;
  std::string error;
};

// Rows t, t + T, t + 2T, ... of the call, on slot t.
void Worker(Work* w, int t, int T) {
  const int64_t a = w->nparams, ext_at = a + 17, active_at = a + 17 + (w->has_ext ? 9 : 0);
  for (int64_t r = t; r < w->rows; r += T) {
    if (w->cancelled.load(std::memory_order_relaxed)) return;
    if (t == 0 && Cancelled()) {
      w->cancelled = true;
      return;
    }
    const double* row = w->in + r * w->width;
    double* out = w->out + r * 14;
    if (row[active_at] == 0.0) {  // a run that has ended is not stepped
      std::memcpy(out, row + a, 13 * sizeof(double));
      out[13] = 0.0;
      continue;
    }
    std::string error;
    std::shared_ptr<Slot> s = GetSlot(row, a, w->h, t, &error);
    if (!s) {
      std::lock_guard<std::mutex> lock(w->error_mu);
      if (w->error.empty()) w->error = error;
      return;
    }
    std::lock_guard<std::mutex> lock(s->mu);
    out[13] = AdvanceRun(*s, row + a, row + a + 13, w->has_ext ? row + ext_at : nullptr, w->n, out);
  }
}

ffi::Error Advance(ffi::Buffer<ffi::F64> in, ffi::ResultBuffer<ffi::F64> out, int64_t substeps,
                   double h, int64_t nparams, bool has_ext) {
  auto dims = in.dimensions();
  if (dims.size() == 0) return ffi::Error::InvalidArgument("birotor_mujoco_advance: a scalar operand");
  const int64_t width = dims[dims.size() - 1];
  const int64_t need = nparams + 18 + (has_ext ? 9 : 0);
  if (width != need || substeps < 0 || nparams < 1)
    return ffi::Error::InvalidArgument("birotor_mujoco_advance: operand width " +
                                       std::to_string(width) + ", expected " + std::to_string(need));
  const int64_t rows = width ? static_cast<int64_t>(in.element_count()) / width : 0;
  if (static_cast<int64_t>(out->element_count()) != rows * 14)
    return ffi::Error::InvalidArgument("birotor_mujoco_advance: result is not (..., 14)");
  if (Cancelled()) return ffi::Error(ffi::ErrorCode::kCancelled, "cancelled by Ctrl-C");
  Work w;
  w.in = in.typed_data();
  w.out = out->typed_data();
  w.rows = rows, w.width = width, w.nparams = nparams, w.n = substeps, w.h = h, w.has_ext = has_ext;
  if (g_tracing.load()) {
    int64_t active = 0;
    for (int64_t r = 0; r < rows; ++r) active += w.in[r * width + width - 1] != 0.0;
    std::lock_guard<std::mutex> lock(g_trace_mu);
    g_trace.push_back(active);
  }
  // threads only where the work pays for starting them (about 20 us each)
  int T = static_cast<int>(std::min<int64_t>(g_threads.load(), rows));
  if (rows * std::max<int64_t>(substeps, 1) < 16) T = 1;
  std::vector<std::thread> pool;
  bool spawned = true;
  for (int t = 1; t < T && spawned; ++t) {
    try {
      pool.emplace_back(Worker, &w, t, T);
    } catch (const std::system_error&) {  // no thread to be had: the whole call on this one
      spawned = false;
    }
  }
  if (spawned) Worker(&w, 0, T);
  for (auto& th : pool) th.join();
  if (!spawned) Worker(&w, 0, 1);  // the engine is stateless: rows stepped twice give the same bits
  if (w.cancelled) return ffi::Error(ffi::ErrorCode::kCancelled, "cancelled by Ctrl-C");
  if (!w.error.empty()) return ffi::Error::InvalidArgument(w.error);
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(BirotorMujocoAdvance, Advance,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F64>>()
                                  .Ret<ffi::Buffer<ffi::F64>>()
                                  .Attr<int64_t>("substeps")
                                  .Attr<double>("h")
                                  .Attr<int64_t>("nparams")
                                  .Attr<bool>("has_ext"));

extern "C" {

__attribute__((visibility("default"))) int birotor_mujoco_abi() { return kAbi; }
__attribute__((visibility("default"))) int birotor_mujoco_version() { return mj_version(); }
__attribute__((visibility("default"))) void birotor_mujoco_set_builder(Builder b) { g_builder = b; }
__attribute__((visibility("default"))) void birotor_mujoco_set_poll(Poll p) { g_poll = p; }
__attribute__((visibility("default"))) void birotor_mujoco_set_threads(int n) {
  g_threads = std::max(1, n);
}

// Start (1) or stop (0) recording the active runs of each call; stopping clears the record.
__attribute__((visibility("default"))) void birotor_mujoco_trace(int on) {
  std::lock_guard<std::mutex> lock(g_trace_mu);
  g_tracing = on != 0;
  if (!on) g_trace.clear();
}

// Copy up to size recorded counts into buf (may be null); returns how many are recorded.
__attribute__((visibility("default"))) int64_t birotor_mujoco_traced(int64_t* buf, int64_t size) {
  std::lock_guard<std::mutex> lock(g_trace_mu);
  const int64_t n = static_cast<int64_t>(g_trace.size());
  for (int64_t i = 0; buf != nullptr && i < std::min(n, size); ++i) buf[i] = g_trace[i];
  return n;
}

// Drop every cached model copy (the ones in use are freed by their last user).
__attribute__((visibility("default"))) void birotor_mujoco_clear() {
  std::lock_guard<std::mutex> lock(g_cache_mu);
  g_cache.clear();
  g_order.clear();
}

}  // extern "C"
