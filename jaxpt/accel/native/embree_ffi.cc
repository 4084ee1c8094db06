// jaxpt's CPU ray-query engine: Embree 4 BVHs behind two XLA FFI handlers.
//
// HOST entry points (plain C, called from Python through ctypes):
//   jaxpt_embree_load(path, err, n)   dlopen Embree 4 (the library that the embreex wheel ships)
//                                     and make one device; 0 on success, else a message in err.
//   jaxpt_embree_build(v, n, err, k)  a BVH over n triangles (v: n x 9 float32, v0 v1 v2 per row,
//                                     the scene's order); returns a scene id > 0, or 0 with err.
//   jaxpt_embree_release(id)          frees the BVH of a scene id (later queries on it fail).
//   jaxpt_embree_trace(...)           the closest-hit kernel called directly, for benchmarks.
//   jaxpt_embree_record/_recorded     keep a copy of the rays that the closest-hit handler traces,
//                                     and jaxpt_embree_counters: rays and time inside the handlers
//                                     (benchmarks: the engine inside a render against it alone).
// DEVICE (XLA:CPU) handlers, registered as FFI targets from Python:
//   JaxptEmbreeClosest(ids, org, dir, tmax, skip, active) -> (t, tri, u, v)
//   JaxptEmbreeOccluded(ids, org, dir, tmax, skip, active) -> blocked
//
// The query contract (that of jaxpt.accel): t in units of |dir|, a hit only when 0 < t < tmax,
// triangles two-sided, the triangle `skip` (an id in the scene's order, -1: none) never hit,
// inactive rays and rays with non-finite or zero-length data miss. Operands: ids (B,) int32, one
// scene per batch; org/dir (B*R*3) float32; tmax (B*R) float32; skip (B*R) int32; active (B*R)
// bool. The scene id is a runtime operand, never a compile-time attribute, so a program loaded
// from the persistent compilation cache never sees a stale handle.
//
// Embree's headers are not shipped with the wheel, so the few entry points used here are declared
// below from Embree 4's documented C API and resolved with dlsym at load time: the build of this
// file needs no Embree at all.

#include <dlfcn.h>

#include <algorithm>
#include <atomic>
#include <cfloat>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>
#include <mutex>
#include <shared_mutex>
#include <thread>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

// ---------------------------------------------------------------------------------------------
// Embree 4: the subset of its C ABI that this file uses

using Handle = void*;  // RTCDevice, RTCScene, RTCGeometry: opaque pointers

struct alignas(16) EmbreeRay {  // RTCRay
  float org_x, org_y, org_z, tnear;
  float dir_x, dir_y, dir_z, time;
  float tfar;
  unsigned mask, id, flags;
};

struct alignas(16) EmbreeHit {  // RTCHit, with room for fields that some Embree builds append
  float ng_x, ng_y, ng_z, u, v;
  unsigned prim_id, geom_id;
  unsigned inst_id[1];
  unsigned spare[12];
};

struct EmbreeRayHit {  // RTCRayHit
  EmbreeRay ray;
  EmbreeHit hit;
};

struct FilterArgs {  // RTCFilterFunctionNArguments
  int* valid;
  void* geometry_user_ptr;
  void* context;
  void* ray;  // RTCRayN: SoA of N rays, field f of ray i at [f * N + i]
  void* hit;  // RTCHitN
  unsigned n;
};

constexpr int kGeometryTriangle = 0;  // RTC_GEOMETRY_TYPE_TRIANGLE
constexpr int kBufferIndex = 0;       // RTC_BUFFER_TYPE_INDEX
constexpr int kBufferVertex = 1;      // RTC_BUFFER_TYPE_VERTEX
constexpr int kFormatUint3 = 0x5003;  // RTC_FORMAT_UINT3
constexpr int kFormatFloat3 = 0x9003; // RTC_FORMAT_FLOAT3
constexpr int kSceneRobust = 1 << 2;  // RTC_SCENE_FLAG_ROBUST
constexpr int kBuildHigh = 2;         // RTC_BUILD_QUALITY_HIGH
constexpr unsigned kInvalidId = 0xffffffffu;

struct Embree {
  Handle (*new_device)(const char*);
  int (*get_device_error)(Handle);
  Handle (*new_scene)(Handle);
  void (*release_scene)(Handle);
  void (*set_scene_flags)(Handle, int);
  void (*set_scene_build_quality)(Handle, int);
  void (*commit_scene)(Handle);
  Handle (*new_geometry)(Handle, int);
  void* (*set_new_geometry_buffer)(Handle, int, unsigned, int, size_t, size_t);
  void (*set_intersect_filter)(Handle, void (*)(const FilterArgs*));
  void (*set_occluded_filter)(Handle, void (*)(const FilterArgs*));
  void (*commit_geometry)(Handle);
  unsigned (*attach_geometry)(Handle, Handle);
  void (*release_geometry)(Handle);
  void (*intersect1)(Handle, EmbreeRayHit*, void*);
  void (*occluded1)(Handle, EmbreeRay*, void*);
  void* library = nullptr;
  Handle device = nullptr;
};

Embree g_embree;
std::mutex g_load_mutex;

// Scenes by id (id - 1 indexes the table; a released slot holds nullptr).
std::shared_mutex g_scenes_mutex;
std::vector<Handle> g_scenes;

Handle scene_of(int32_t id) {
  std::shared_lock<std::shared_mutex> lock(g_scenes_mutex);
  if (id < 1 || static_cast<size_t>(id) > g_scenes.size()) return nullptr;
  return g_scenes[id - 1];
}

void message(char* err, int n, const char* text) {
  if (err != nullptr && n > 0) std::snprintf(err, static_cast<size_t>(n), "%s", text);
}

// The skip test: a ray's `id` field carries the triangle it must not hit (kInvalidId: none).
void skip_filter(const FilterArgs* a) {
  const unsigned n = a->n;
  const unsigned* ray = static_cast<const unsigned*>(a->ray);
  const unsigned* hit = static_cast<const unsigned*>(a->hit);
  for (unsigned i = 0; i < n; ++i) {
    if (a->valid[i] != 0 && hit[5 * n + i] == ray[10 * n + i]) a->valid[i] = 0;
  }
}

// ---------------------------------------------------------------------------------------------
// ray setup shared by both queries

// The ray of lane i, or false for a lane that cannot hit (inactive, tmax <= 0, bad data).
bool make_ray(const float* org, const float* dir, const float* tmax, const int32_t* skip,
              const bool* active, int64_t i, EmbreeRay* r) {
  if (!active[i]) return false;
  const float tm = tmax[i];
  if (!(tm > 0.0f)) return false;
  const float* o = org + 3 * i;
  const float* d = dir + 3 * i;
  const float dmax = std::max(std::fabs(d[0]), std::max(std::fabs(d[1]), std::fabs(d[2])));
  if (!(std::isfinite(o[0]) && std::isfinite(o[1]) && std::isfinite(o[2]) && std::isfinite(d[0]) &&
        std::isfinite(d[1]) && std::isfinite(d[2]) && dmax >= 1e-20f)) {
    return false;
  }
  r->org_x = o[0];
  r->org_y = o[1];
  r->org_z = o[2];
  r->tnear = FLT_MIN;  // Embree accepts t >= tnear: this makes it t > 0
  r->dir_x = d[0];
  r->dir_y = d[1];
  r->dir_z = d[2];
  r->time = 0.0f;
  r->tfar = std::isinf(tm) ? tm : std::nextafter(tm, 0.0f);  // ... and t < tmax
  r->mask = kInvalidId;
  r->id = skip[i] >= 0 ? static_cast<unsigned>(skip[i]) : kInvalidId;
  r->flags = 0;
  return true;
}

struct Rays {
  const Handle* scenes;  // one per batch
  int64_t batches;
  const float* org;
  const float* dir;
  const float* tmax;
  const int32_t* skip;
  const bool* active;
  int64_t count;  // all rays, every batch
};

int64_t closest_range(const Rays& q, int64_t begin, int64_t end, float* t, int32_t* tri, float* u, float* v) {
  const int64_t per = q.count / q.batches;
  int64_t traced = 0;
  EmbreeRayHit rh;
  for (int64_t i = begin; i < end; ++i) {
    t[i] = INFINITY;
    tri[i] = -1;
    u[i] = 0.0f;
    v[i] = 0.0f;
    Handle scene = q.scenes[per > 0 ? i / per : 0];
    if (!make_ray(q.org, q.dir, q.tmax, q.skip, q.active, i, &rh.ray)) continue;
    rh.hit.geom_id = kInvalidId;
    rh.hit.prim_id = kInvalidId;
    rh.hit.inst_id[0] = kInvalidId;
    g_embree.intersect1(scene, &rh, nullptr);
    ++traced;
    if (rh.hit.geom_id != kInvalidId) {
      t[i] = rh.ray.tfar;
      tri[i] = static_cast<int32_t>(rh.hit.prim_id);
      u[i] = rh.hit.u;
      v[i] = rh.hit.v;
    }
  }
  return traced;
}

int64_t occluded_range(const Rays& q, int64_t begin, int64_t end, bool* blocked) {
  const int64_t per = q.count / q.batches;
  int64_t traced = 0;
  EmbreeRay r;
  for (int64_t i = begin; i < end; ++i) {
    blocked[i] = false;
    Handle scene = q.scenes[per > 0 ? i / per : 0];
    if (!make_ray(q.org, q.dir, q.tmax, q.skip, q.active, i, &r)) continue;
    g_embree.occluded1(scene, &r, nullptr);
    ++traced;
    blocked[i] = r.tfar == -INFINITY;  // Embree marks an occluded ray with tfar = -inf
  }
  return traced;
}


// ---------------------------------------------------------------------------------------------
// a parallel loop over XLA's own thread pool

constexpr int64_t kGrain = 128;         // lanes per task
constexpr int64_t kRaysPerThread = 2048;  // active rays below which one more thread does not pay

// State shared with the scheduled tasks. A task that starts after the loop finished finds no
// chunk left and returns without touching the caller's (by then gone) stack.
struct Loop {
  std::atomic<int64_t> next{0};
  std::atomic<int64_t> done{0};
  int64_t chunks = 0;
};

template <typename F>
void run_chunks(Loop& loop, int64_t n, const F& f) {
  for (;;) {
    const int64_t c = loop.next.fetch_add(1);
    if (c >= loop.chunks) return;
    f(c * kGrain, std::min(n, (c + 1) * kGrain));
    loop.done.fetch_add(1, std::memory_order_release);
  }
}

// f(begin, end) over [0, n) in chunks of kGrain lanes, on the calling thread and up to
// (threads - 1) of XLA's pool, one thread per kRaysPerThread of the `active` lanes: a wake-up
// costs tens of microseconds, more than tracing a few hundred rays. The caller waits for
// the chunks that helpers took by spinning (they are short), never for a helper to start.
template <typename F>
void parallel_for(ffi::ThreadPool& pool, int64_t n, int64_t active, const F& f) {
  const int64_t chunks = (n + kGrain - 1) / kGrain;
  const int64_t helpers = std::min<int64_t>({pool.num_threads() - 1, chunks - 1, active / kRaysPerThread});
  if (helpers <= 0) {
    f(0, n);
    return;
  }
  auto loop = std::make_shared<Loop>();
  loop->chunks = chunks;
  const F* body = &f;
  for (int64_t k = 0; k < helpers; ++k) {
    pool.Schedule([loop, n, body] { run_chunks(*loop, n, *body); });
  }
  run_chunks(*loop, n, f);
  while (loop->done.load(std::memory_order_acquire) != loop->chunks) std::this_thread::yield();
}

int64_t count_active(const Rays& q) {
  int64_t k = 0;
  for (int64_t i = 0; i < q.count; ++i) k += (q.active[i] && q.tmax[i] > 0.0f) ? 1 : 0;
  return k;
}

// ---------------------------------------------------------------------------------------------
// optional recording of the traced rays (benchmarks: the same rays traced again alone)

std::mutex g_record_mutex;
int64_t g_record_limit = 0;
std::vector<float> g_record;  // rows of (ox, oy, oz, dx, dy, dz, tmax, skip as float bits)
// Per query kind (0: closest hit, 1: occlusion): rays traced (active lanes) and nanoseconds
// spent inside the handler, since the last reset (benchmarks: the engine inside a render).
std::atomic<int64_t> g_traced_rays[2];
std::atomic<int64_t> g_traced_ns[2];

void record(const Rays& q) {
  std::lock_guard<std::mutex> lock(g_record_mutex);
  for (int64_t i = 0; i < q.count && static_cast<int64_t>(g_record.size()) < 8 * g_record_limit; ++i) {
    if (!q.active[i] || !(q.tmax[i] > 0.0f)) continue;
    float skip_bits;
    std::memcpy(&skip_bits, &q.skip[i], sizeof(float));
    const float row[8] = {q.org[3 * i], q.org[3 * i + 1], q.org[3 * i + 2], q.dir[3 * i],
                          q.dir[3 * i + 1], q.dir[3 * i + 2], q.tmax[i], skip_bits};
    g_record.insert(g_record.end(), row, row + 8);
  }
}

// The rays of a call, with each batch's scene looked up once (into `scenes`), after checking
// the operands' sizes against each other.
ffi::Error rays_of(ffi::Buffer<ffi::S32>& ids, ffi::Buffer<ffi::F32>& org, ffi::Buffer<ffi::F32>& dir,
                   ffi::Buffer<ffi::F32>& tmax, ffi::Buffer<ffi::S32>& skip, ffi::Buffer<ffi::PRED>& active,
                   std::vector<Handle>& scenes, Rays* q) {
  if (g_embree.library == nullptr) {
    return ffi::Error(ffi::ErrorCode::kFailedPrecondition, "jaxpt embree: the engine is not loaded");
  }
  const int64_t n = static_cast<int64_t>(tmax.element_count());
  const int64_t batches = static_cast<int64_t>(ids.element_count());
  if (static_cast<int64_t>(org.element_count()) != 3 * n || static_cast<int64_t>(dir.element_count()) != 3 * n ||
      static_cast<int64_t>(skip.element_count()) != n || static_cast<int64_t>(active.element_count()) != n ||
      batches < 1 || n % batches != 0) {
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "jaxpt embree: operand shapes disagree");
  }
  scenes.resize(static_cast<size_t>(batches));
  for (int64_t b = 0; b < batches; ++b) {
    scenes[b] = scene_of(ids.typed_data()[b]);
    if (scenes[b] == nullptr) {
      return ffi::Error(ffi::ErrorCode::kInvalidArgument,
                        "jaxpt embree: a scene id that is not (or no longer) built in this process");
    }
  }
  *q = Rays{scenes.data(), batches, org.typed_data(), dir.typed_data(), tmax.typed_data(), skip.typed_data(),
            active.typed_data(), n};
  return ffi::Error::Success();
}

// Adds a handler call's active rays and duration to the counters of its query kind.
struct Timer {
  std::chrono::steady_clock::time_point start = std::chrono::steady_clock::now();
  int kind;
  std::atomic<int64_t> rays{0};
  explicit Timer(int k) : kind(k) {}
  ~Timer() {
    const auto ns = std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - start);
    g_traced_ns[kind].fetch_add(ns.count());
    g_traced_rays[kind].fetch_add(rays.load());
  }
};

ffi::Error closest_impl(ffi::ThreadPool pool, ffi::Buffer<ffi::S32> ids, ffi::Buffer<ffi::F32> org,
                        ffi::Buffer<ffi::F32> dir, ffi::Buffer<ffi::F32> tmax, ffi::Buffer<ffi::S32> skip,
                        ffi::Buffer<ffi::PRED> active, ffi::ResultBuffer<ffi::F32> t,
                        ffi::ResultBuffer<ffi::S32> tri, ffi::ResultBuffer<ffi::F32> u,
                        ffi::ResultBuffer<ffi::F32> v) {
  std::vector<Handle> scenes;
  Rays q;
  if (ffi::Error e = rays_of(ids, org, dir, tmax, skip, active, scenes, &q); e.failure()) return e;
  if (g_record_limit > 0) record(q);
  Timer timer(0);
  float* pt = t->typed_data();
  int32_t* ptri = tri->typed_data();
  float* pu = u->typed_data();
  float* pv = v->typed_data();
  parallel_for(pool, q.count, count_active(q),
               [&](int64_t b, int64_t e) { timer.rays += closest_range(q, b, e, pt, ptri, pu, pv); });
  return ffi::Error::Success();
}

ffi::Error occluded_impl(ffi::ThreadPool pool, ffi::Buffer<ffi::S32> ids, ffi::Buffer<ffi::F32> org,
                         ffi::Buffer<ffi::F32> dir, ffi::Buffer<ffi::F32> tmax, ffi::Buffer<ffi::S32> skip,
                         ffi::Buffer<ffi::PRED> active, ffi::ResultBuffer<ffi::PRED> blocked) {
  std::vector<Handle> scenes;
  Rays q;
  if (ffi::Error e = rays_of(ids, org, dir, tmax, skip, active, scenes, &q); e.failure()) return e;
  Timer timer(1);
  bool* pb = blocked->typed_data();
  parallel_for(pool, q.count, count_active(q), [&](int64_t b, int64_t e) { timer.rays += occluded_range(q, b, e, pb); });
  return ffi::Error::Success();
}

template <typename T>
bool resolve(void* lib, const char* name, T* fn) {
  *fn = reinterpret_cast<T>(dlsym(lib, name));
  return *fn != nullptr;
}

}  // namespace

#define JAXPT_EXPORT __attribute__((visibility("default")))

// The FFI handlers (exported: XLA_FFI_DEFINE_HANDLER_SYMBOL declares them extern "C").
extern "C" JAXPT_EXPORT XLA_FFI_Error* JaxptEmbreeClosest(XLA_FFI_CallFrame* call_frame);
extern "C" JAXPT_EXPORT XLA_FFI_Error* JaxptEmbreeOccluded(XLA_FFI_CallFrame* call_frame);

namespace {

// The operands both handlers take: XLA's thread pool, then ids, org, dir, tmax, skip, active.
auto query_binding() {
  return ffi::Ffi::Bind()
      .Ctx<ffi::ThreadPool>()
      .Arg<ffi::Buffer<ffi::S32>>()
      .Arg<ffi::Buffer<ffi::F32>>()
      .Arg<ffi::Buffer<ffi::F32>>()
      .Arg<ffi::Buffer<ffi::F32>>()
      .Arg<ffi::Buffer<ffi::S32>>()
      .Arg<ffi::Buffer<ffi::PRED>>();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxptEmbreeClosest, closest_impl,
                              query_binding()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::S32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>());

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxptEmbreeOccluded, occluded_impl, query_binding().Ret<ffi::Buffer<ffi::PRED>>());

extern "C" {

JAXPT_EXPORT int jaxpt_embree_load(const char* path, char* err, int err_len) {
  std::lock_guard<std::mutex> lock(g_load_mutex);
  if (g_embree.library != nullptr) return 0;
  void* lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
  if (lib == nullptr) {
    message(err, err_len, dlerror());
    return 1;
  }
  Embree e;
  const bool ok = resolve(lib, "rtcNewDevice", &e.new_device) &&
                  resolve(lib, "rtcGetDeviceError", &e.get_device_error) &&
                  resolve(lib, "rtcNewScene", &e.new_scene) && resolve(lib, "rtcReleaseScene", &e.release_scene) &&
                  resolve(lib, "rtcSetSceneFlags", &e.set_scene_flags) &&
                  resolve(lib, "rtcSetSceneBuildQuality", &e.set_scene_build_quality) &&
                  resolve(lib, "rtcCommitScene", &e.commit_scene) && resolve(lib, "rtcNewGeometry", &e.new_geometry) &&
                  resolve(lib, "rtcSetNewGeometryBuffer", &e.set_new_geometry_buffer) &&
                  resolve(lib, "rtcSetGeometryIntersectFilterFunction", &e.set_intersect_filter) &&
                  resolve(lib, "rtcSetGeometryOccludedFilterFunction", &e.set_occluded_filter) &&
                  resolve(lib, "rtcCommitGeometry", &e.commit_geometry) &&
                  resolve(lib, "rtcAttachGeometry", &e.attach_geometry) &&
                  resolve(lib, "rtcReleaseGeometry", &e.release_geometry) &&
                  resolve(lib, "rtcIntersect1", &e.intersect1) && resolve(lib, "rtcOccluded1", &e.occluded1);
  if (!ok) {
    message(err, err_len, "the library lacks an Embree 4 entry point (not Embree 4?)");
    dlclose(lib);
    return 1;
  }
  e.device = e.new_device(nullptr);
  if (e.device == nullptr) {
    message(err, err_len, "rtcNewDevice failed (unsupported CPU?)");
    dlclose(lib);
    return 1;
  }
  e.library = lib;
  g_embree = e;
  return 0;
}

JAXPT_EXPORT int32_t jaxpt_embree_build(const float* triangles, int64_t n, char* err, int err_len) {
  if (g_embree.library == nullptr) {
    message(err, err_len, "the engine is not loaded");
    return 0;
  }
  if (n < 1 || n > (INT64_C(1) << 31) / 3) {
    message(err, err_len, "triangle count out of range");
    return 0;
  }
  Handle scene = g_embree.new_scene(g_embree.device);
  Handle geom = g_embree.new_geometry(g_embree.device, kGeometryTriangle);
  if (scene == nullptr || geom == nullptr) {
    message(err, err_len, "could not make an Embree scene");
    return 0;
  }
  g_embree.set_scene_flags(scene, kSceneRobust);
  g_embree.set_scene_build_quality(scene, kBuildHigh);
  auto* vertex = static_cast<float*>(g_embree.set_new_geometry_buffer(
      geom, kBufferVertex, 0, kFormatFloat3, 3 * sizeof(float), static_cast<size_t>(3 * n)));
  auto* index = static_cast<uint32_t*>(g_embree.set_new_geometry_buffer(
      geom, kBufferIndex, 0, kFormatUint3, 3 * sizeof(uint32_t), static_cast<size_t>(n)));
  if (vertex == nullptr || index == nullptr) {
    g_embree.release_geometry(geom);
    g_embree.release_scene(scene);
    message(err, err_len, "Embree could not allocate the geometry buffers (out of memory?)");
    return 0;
  }
  std::memcpy(vertex, triangles, static_cast<size_t>(9 * n) * sizeof(float));
  for (int64_t i = 0; i < 3 * n; ++i) index[i] = static_cast<uint32_t>(i);
  g_embree.set_intersect_filter(geom, skip_filter);
  g_embree.set_occluded_filter(geom, skip_filter);
  g_embree.commit_geometry(geom);
  g_embree.attach_geometry(scene, geom);
  g_embree.release_geometry(geom);
  g_embree.commit_scene(scene);
  if (const int code = g_embree.get_device_error(g_embree.device); code != 0) {
    g_embree.release_scene(scene);
    char text[96];
    std::snprintf(text, sizeof(text), "Embree reported error %d while building the BVH", code);
    message(err, err_len, text);
    return 0;
  }
  std::unique_lock<std::shared_mutex> lock(g_scenes_mutex);
  g_scenes.push_back(scene);
  return static_cast<int32_t>(g_scenes.size());
}

JAXPT_EXPORT void jaxpt_embree_release(int32_t id) {
  Handle scene = nullptr;
  {
    std::unique_lock<std::shared_mutex> lock(g_scenes_mutex);
    if (id < 1 || static_cast<size_t>(id) > g_scenes.size()) return;
    scene = g_scenes[id - 1];
    g_scenes[id - 1] = nullptr;
  }
  if (scene != nullptr) g_embree.release_scene(scene);
}

// The closest-hit kernel on one thread, outside XLA (benchmarks: the engine alone).
JAXPT_EXPORT int jaxpt_embree_trace(int32_t id, const float* org, const float* dir, const float* tmax, const int32_t* skip,
                       const bool* active, int64_t n, float* t, int32_t* tri, float* u, float* v) {
  Handle scene = scene_of(id);
  if (scene == nullptr) return 1;
  const Rays q{&scene, 1, org, dir, tmax, skip, active, n};
  closest_range(q, 0, n, t, tri, u, v);
  return 0;
}

// Keep a copy of up to `limit` rays that the closest-hit handler traces (0: stop recording).
JAXPT_EXPORT void jaxpt_embree_record(int64_t limit) {
  std::lock_guard<std::mutex> lock(g_record_mutex);
  g_record_limit = limit;
  g_record.clear();
}

// The recorded rays: copies up to `max_rows` rows of 8 floats into `out`; returns the row count.
JAXPT_EXPORT int64_t jaxpt_embree_recorded(float* out, int64_t max_rows) {
  std::lock_guard<std::mutex> lock(g_record_mutex);
  const int64_t rows = std::min<int64_t>(max_rows, static_cast<int64_t>(g_record.size() / 8));
  std::memcpy(out, g_record.data(), static_cast<size_t>(8 * rows) * sizeof(float));
  return rows;
}

// Rays traced (active lanes) and nanoseconds spent inside the handler of query kind `kind` (0:
// closest hit, 1: occlusion) since the last reset; `reset` zeroes them afterwards.
JAXPT_EXPORT void jaxpt_embree_counters(int kind, int64_t* rays, int64_t* ns, int reset) {
  if (kind < 0 || kind > 1) return;
  *rays = g_traced_rays[kind].load();
  *ns = g_traced_ns[kind].load();
  if (reset) {
    g_traced_rays[kind].store(0);
    g_traced_ns[kind].store(0);
  }
}

}  // extern "C"
