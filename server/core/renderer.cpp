#include "renderer.h"

#include <omp.h>

#include <algorithm>
#include <atomic>
#include <bit>
#include <chrono>
#include <numeric>

#include "dynamic_resolution.h"
#include "packet.h"

namespace ra {
namespace {

constexpr int kMaxLevels = 8;

using Clock = std::chrono::steady_clock;
inline double ns_since(Clock::time_point t0) {
  return double(std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now() - t0).count());
}

// What one thread counts; padded so threads never share a cache line.
struct alignas(64) ThreadTally {
  int64_t samples = 0;
  int64_t skipped = 0;
  double busy_ns = 0;
  std::vector<int64_t> brick_samples;  // image-order partitions attribute cost by samples
};

}  // namespace

const char* partition_name(Partition p) {
  switch (p) {
    case Partition::image_tiled: return "image-tiled";
    case Partition::object_blocked: return "object-blocked";
    case Partition::bisection: return "bisection";
  }
  return "?";
}

bool parse_partition(const std::string& name, Partition& p) {
  for (Partition q : {Partition::image_tiled, Partition::object_blocked, Partition::bisection})
    if (name == partition_name(q)) {
      p = q;
      return true;
    }
  return false;
}

const char* filter_name(Filter f) { return f == Filter::tricubic ? "tricubic" : "linear"; }

bool parse_filter(const std::string& name, Filter& f) {
  for (Filter g : {Filter::linear, Filter::tricubic})
    if (name == filter_name(g)) {
      f = g;
      return true;
    }
  return false;
}

Status validate(const RenderSettings& s) {
  if (s.width < 1 || s.height < 1 || s.width > kMaxImageSide || s.height > kMaxImageSide)
    return Status::error("image size " + std::to_string(s.width) + "x" + std::to_string(s.height) +
                         " must be between 1x1 and " + std::to_string(kMaxImageSide) + "x" +
                         std::to_string(kMaxImageSide));
  if (!std::isfinite(s.step) || s.step < kMinStep || s.step > kMaxStep)
    return Status::error("sample step must be between 0.01 and 100 voxels");
  if (!std::isfinite(s.ert) || s.ert <= 0 || s.ert > 1)
    return Status::error("early termination opacity must be in (0, 1]");
  if (s.resolution_level < 0 || s.resolution_level > kMaxResolutionLevel)
    return Status::error("resolution level must be between 0 and " +
                         std::to_string(kMaxResolutionLevel));
  if (s.threads < 0 || s.threads > 1024) return Status::error("thread count must be 0..1024");
  if (s.tile_size < 1 || s.tile_size > 1024) return Status::error("tile size must be 1..1024");
  if (!finite(s.clip.normal) || !std::isfinite(s.clip.offset))
    return Status::error("clip plane normal and offset must be finite numbers");
  if (Status st = validate(s.clip_box); !st.ok()) return st;
  if (s.jitter < 0) return Status::error("jitter must be 0 (none) or a frame number");
  if (s.window != PixelRect{} && (s.window.empty() || !contains({0, 0, s.width, s.height}, s.window)))
    return Status::error("the window must be a non-empty rectangle inside the " +
                         std::to_string(s.width) + "x" + std::to_string(s.height) + " image");
  return {};
}

struct Renderer::Frame {
  const RenderSettings& s;
  View view;
  // Per resolution level (one without multiresolution): the volume, and the sample table and
  // kernel constants for its step, 2^level times the frame's.
  int levels = 1;
  const BrickedVolume* volume[kMaxLevels] = {};
  SampleTable table[kMaxLevels];
  KernelParams k[kMaxLevels];
  std::vector<uint8_t> level;  // per brick: the level it is sampled from
  Vec3 inv_spacing;
  int use = 0;  // SampleUse bits of the composite kernel
  std::vector<uint8_t> visible;  // per brick: may contribute (transfer function, clip box)
  int threads = 1;
  const uint8_t* cast = nullptr;  // dynamic-resolution ray mask
  const uint16_t* block_cast = nullptr;  // the same per 4x4 block (Renderer::block_cast_)
  PixelRect window;               // what is rendered: the settings' window, or the whole image
  const Ray* rays = nullptr;      // the object partition's: every window pixel's ray, made once
  const std::atomic<bool>* cancel = nullptr;  // set: stop (project(), render_window())
  bool cancelled() const { return cancel && cancel->load(std::memory_order_relaxed); }

  Frame(const RenderSettings& settings, const Camera& c)
      : s(settings), view(c, s.width, s.height),
        window(s.window == PixelRect{} ? PixelRect{0, 0, s.width, s.height} : s.window) {}

  const Ray& ray_at(int x, int y) const {
    return rays[size_t(y - window.y0) * window.width() + (x - window.x0)];
  }

  Ray ray(int x, int y) const {
    Vec3 o, d;
    view.ray(float(x), float(y), o, d);
    Ray r = make_ray(o, d, inv_spacing, view.near_t(d));
    if (s.clip.enabled()) clip(r, o, d, s.clip);
    if (s.clip_box.enabled) clip(r, o, d, s.clip_box);
    if (s.jitter > 0) jitter(r, x, y);
    return r;
  }

  // Moves the ray's origin ahead by a fraction of the step, its near and far limits back by as
  // much: its samples (whole steps from the origin, in every brick alike) are then that fraction
  // of a step later along the same line.
  void jitter(Ray& r, int x, int y) const {
    const float ign = fract(52.9829189f * fract(0.06711056f * float(x) + 0.00583715f * float(y)));
    const float shift = fract(ign + 0.618034f * float(s.jitter)) * k[0].step;
    r.o = r.o + r.d * shift;
    if (r.t_min < kFar) r.t_min -= shift;
    if (r.t_max < kFar) r.t_max -= shift;
  }
  static float fract(float v) { return v - std::floor(v); }
};

// A ray from pixel to pixel of the image, crossing bricks in order along it (image partitions).
// Brick b is sampled from volume[level[b]] with k[level[b]], its ray scaled to that level.
template <class T, int G, Mode M>
static Rgba trace(const BrickedVolume* const* volume, const KernelParams* k, const uint8_t* level,
                  const Ray& r, const std::vector<uint8_t>& visible, ThreadTally& tally) {
  const BrickedVolume& v = *volume[0];
  Rgba acc{0, 0, 0, 0};
  const Dims& g = v.grid();
  float t_in = -kFar, t_out = kFar;
  for (int a = 0; a < 3; ++a) {
    float s0, s1;
    slab(r, a, v.planes(a)[0], v.planes(a)[g[a]], s0, s1);
    t_in = std::max(t_in, s0);
    t_out = std::min(t_out, s1);
  }
  const float t_start = std::max(t_in, r.t_min);
  t_out = std::min(t_out, r.t_max);
  if (!(t_start < t_out)) return acc;
  // The brick holding t_start: per axis the slab whose t-range contains it, by the same slab
  // expressions brick_interval uses, so the walk agrees exactly with the object partition.
  Dims i{}, dir{};
  for (int a = 0; a < 3; ++a) {
    const std::vector<float>& p = v.planes(a);
    if (r.d[a] == 0) {
      i[a] = int(std::upper_bound(p.begin(), p.end() - 1, r.o[a]) - p.begin()) - 1;
      i[a] = std::clamp(i[a], 0, g[a] - 1);
      continue;
    }
    dir[a] = r.d[a] > 0 ? 1 : -1;
    float pos = r.o[a] + r.d[a] * t_start;
    i[a] = std::clamp(int(pos / float(v.edge())), 0, g[a] - 1);
    float s0, s1;
    for (;;) {
      slab(r, a, p[i[a]], p[i[a] + 1], s0, s1);
      if (s0 > t_start && i[a] - dir[a] >= 0 && i[a] - dir[a] < g[a]) i[a] -= dir[a];
      else if (s1 <= t_start && i[a] + dir[a] >= 0 && i[a] + dir[a] < g[a]) i[a] += dir[a];
      else break;
    }
  }
  const auto& bricks = v.bricks();
  for (;;) {
    int b = i[0] + g[0] * (i[1] + g[1] * i[2]);
    const Brick& brick = bricks[b];
    float t0, t1;
    brick_interval(v, brick, r, t0, t1);
    if (visible[b]) {
      const int l = level[b];
      SampleRange range = sample_range(t0, t1, r, k[l].inv_step);
      if (range.k0 < range.k1) {
        const BrickSampler<T> sampler = sampler_for<T, G>(*volume[l], volume[l]->bricks()[b], k[l]);
        const Ray rl = at_level(r, l);
        int n = M == Mode::mip ? march_mip<T, G>(sampler, rl, range, k[l], acc)
                               : march_composite<T, G>(sampler, rl, range, k[l], acc);
        tally.samples += n;
        tally.brick_samples[b] += n;
        if (M == Mode::composite && acc.a >= k[0].ert) break;
      }
    }
    // Step to the neighbour across the nearest exit plane.
    int axis = -1;
    float nearest = kFar;
    for (int a = 0; a < 3; ++a) {
      if (dir[a] == 0) continue;
      float s0, s1;
      slab(r, a, v.planes(a)[i[a]], v.planes(a)[i[a] + 1], s0, s1);
      if (s1 < nearest) {
        nearest = s1;
        axis = a;
      }
    }
    if (axis < 0 || nearest >= t_out) break;
    i[axis] += dir[axis];
    if (i[axis] < 0 || i[axis] >= g[axis]) break;
  }
  return acc;
}

template <class T, int G, Mode M>
void Renderer::render_image_order(const Frame& f, ImageRGBA& image, FrameStats& stats) {
  const int ts = f.s.tile_size, W = f.s.width, H = f.s.height;
  const int cx = (W + ts - 1) / ts, cy = (H + ts - 1) / ts;
  if (cx != cells_x_ || cy != cells_y_) {
    cells_x_ = cx;
    cells_y_ = cy;
    cell_cost_.assign(size_t(cx) * cy, 0);
  }
  std::vector<ThreadTally> tally(f.threads);
  for (auto& t : tally) t.brick_samples.assign(volume_.bricks().size(), 0);
  // The cells the window meets; the others keep their cost for a later window that has them.
  const PixelRect& w = f.window;
  std::vector<int> cells;
  for (int y = w.y0 / ts; y * ts < w.y1; ++y)
    for (int x = w.x0 / ts; x * ts < w.x1; ++x) cells.push_back(y * cx + x);
  std::vector<double> new_cost = cell_cost_;

  // With packets a cell is rendered brick by brick in visibility order, its rays' accumulators
  // carried from brick to brick, so early termination stays global to the ray.
  const bool use_packets = f.k[0].half_table != nullptr && M == Mode::composite;
  std::vector<int> front_to_back;
  if (use_packets) {
    for (size_t b = 0; b < footprints_.size(); ++b)
      if (!footprints_[b].empty()) front_to_back.push_back(int(b));
    sort_front_to_back(f, front_to_back);
  }
  // `image` covers the window: pixel (x, y) of the screen is its (x - w.x0, y - w.y0).
  auto render_cell = [&](int cell, ThreadTally& t) {
    if (f.cancelled()) return;
    auto t0 = Clock::now();
    int x0 = std::max((cell % cx) * ts, w.x0), y0 = std::max((cell / cx) * ts, w.y0);
    int x1 = std::min((cell % cx) * ts + ts, std::min(W, w.x1));
    int y1 = std::min((cell / cx) * ts + ts, std::min(H, w.y1));
    if (use_packets) {
      // The tile's rays, made here and kept in the thread's caches for all its bricks: only
      // within the bounds of the bricks' footprints on it (elsewhere no ray meets a brick).
      thread_local std::vector<Rgba> acc;
      thread_local std::vector<Ray> rays;
      thread_local std::vector<std::pair<int, PixelRect>> met_by;  // its bricks, front to back
      acc.assign(size_t(ts) * ts, Rgba{0, 0, 0, 0});
      rays.resize(size_t(ts) * ts);
      met_by.clear();
      PixelRect met{x1, y1, x0, y0};
      for (int b : front_to_back) {
        const PixelRect o = intersect(footprints_[b], {x0, y0, x1, y1});
        if (o.empty()) continue;
        met_by.emplace_back(b, o);
        met = {std::min(met.x0, o.x0), std::min(met.y0, o.y0), std::max(met.x1, o.x1),
               std::max(met.y1, o.y1)};
      }
      for (int y = met.y0; y < met.y1; ++y)
        for (int x = met.x0; x < met.x1; ++x)
          if (f.cast[size_t(y) * W + x]) rays[size_t(y - y0) * ts + (x - x0)] = f.ray(x, y);
      for (const auto& [b, o] : met_by) {
        const size_t at = size_t(o.y0 - y0) * ts + (o.x0 - x0);
        PacketCount n = march_region<T>(f, b, o, &acc[at], ts, &rays[at], ts);
        t.samples += n.taken;
        t.skipped += n.skipped;
        t.brick_samples[b] += n.taken;
      }
      for (int y = y0; y < y1; ++y)
        for (int x = x0; x < x1; ++x)
          if (f.cast[size_t(y) * W + x])
            image.at(x - w.x0, y - w.y0) = acc[size_t(y - y0) * ts + (x - x0)];
    } else {
      for (int y = y0; y < y1; ++y)
        for (int x = x0; x < x1; ++x) {
          if (!f.cast[size_t(y) * W + x]) continue;
          image.at(x - w.x0, y - w.y0) = trace<T, G, M>(f.volume, f.k, f.level.data(),
                                                        f.ray(x, y), f.visible, t);
        }
    }
    double ns = ns_since(t0);
    new_cost[cell] = ns;
    t.busy_ns += ns;
  };

  if (f.s.partition == Partition::image_tiled) {
    // Most expensive tiles first, by last frame's cost, so the queue's tail is cheap (§5.1.1).
    // One thread has no tail to even out: it takes the tiles row by row, each next to the last,
    // whose bricks are still in the caches (the MRI at 800x600 on one thread: 0.8x the frame).
    std::vector<int>& order = cells;
    if (f.threads > 1)
      std::stable_sort(order.begin(), order.end(),
                       [&](int a, int b) { return cell_cost_[a] > cell_cost_[b]; });
    std::atomic<size_t> next{0};
#pragma omp parallel num_threads(f.threads)
    {
      ThreadTally& t = tally[omp_get_thread_num()];
      for (size_t n; (n = next.fetch_add(1, std::memory_order_relaxed)) < order.size();)
        render_cell(order[n], t);
    }
  } else {
    std::vector<Rect> regions;
    bisect({w.x0 / ts, w.y0 / ts, (w.x1 + ts - 1) / ts, (w.y1 + ts - 1) / ts}, f.threads, regions);
#pragma omp parallel num_threads(f.threads)
    {
      int id = omp_get_thread_num();
      const Rect& r = regions[id];
      for (int y = r.y0; y < r.y1; ++y)
        for (int x = r.x0; x < r.x1; ++x) render_cell(y * cx + x, tally[id]);
    }
  }
  stats.row_cost_ns.assign(size_t(w.height()), 0);
  for (int cell : cells) {
    const int y0 = std::max((cell / cx) * ts, w.y0), y1 = std::min((cell / cx) * ts + ts, w.y1);
    for (int y = y0; y < y1; ++y) stats.row_cost_ns[size_t(y - w.y0)] += new_cost[cell] / (y1 - y0);
  }
  cell_cost_ = std::move(new_cost);

  std::vector<int64_t> brick_samples(volume_.bricks().size(), 0);
  double busy = 0;
  for (const auto& t : tally) {
    stats.samples += t.samples;
    stats.samples_skipped += t.skipped;
    stats.thread_busy_ms.push_back(t.busy_ns * 1e-6);
    busy += t.busy_ns;
    for (size_t b = 0; b < brick_samples.size(); ++b) brick_samples[b] += t.brick_samples[b];
  }
  double ns_per = stats.samples ? busy / double(stats.samples) : 0;
  stats.brick_cost_ns.resize(brick_samples.size());
  for (size_t b = 0; b < brick_samples.size(); ++b) {
    stats.brick_cost_ns[b] = double(brick_samples[b]) * ns_per;
    if (brick_samples[b] > 0) ++stats.bricks_rendered;
  }
}

// Splits a rectangle of cells into `parts` regions of about equal last-frame cost, cutting the
// longer side each time (Fig. 6.2). With no measured cost every cell counts the same.
void Renderer::bisect(Rect r, int parts, std::vector<Rect>& out) const {
  int w = r.x1 - r.x0, h = r.y1 - r.y0;
  if (parts == 1 || (w <= 1 && h <= 1)) {
    out.push_back(r);
    for (int i = 1; i < parts; ++i) out.push_back({r.x0, r.y0, r.x0, r.y0});
    return;
  }
  bool vertical = w >= h;  // a vertical cut splits x
  int len = vertical ? w : h;
  std::vector<double> line(len, 0);
  bool measured = false;
  for (int y = r.y0; y < r.y1; ++y)
    for (int x = r.x0; x < r.x1; ++x) {
      double c = cell_cost_[size_t(y) * cells_x_ + x];
      measured |= c > 0;
      line[vertical ? x - r.x0 : y - r.y0] += c;
    }
  if (!measured) std::fill(line.begin(), line.end(), 1.0);
  int left_parts = parts / 2;
  double total = std::accumulate(line.begin(), line.end(), 0.0);
  double target = total * left_parts / parts;
  int cut = 1;
  double best = 1e300, run = 0;
  for (int c = 1; c < len; ++c) {
    run += line[c - 1];
    if (std::abs(run - target) < best) {
      best = std::abs(run - target);
      cut = c;
    }
  }
  Rect a = r, b = r;
  if (vertical) a.x1 = b.x0 = r.x0 + cut;
  else a.y1 = b.y0 = r.y0 + cut;
  bisect(a, left_parts, out);
  bisect(b, parts - left_parts, out);
}

// Marches the rays of a screen rectangle through one brick, 16 rays to a packet.
// acc holds the rectangle's accumulators (row stride `stride`); rays already opaque stay idle.
// Brick b is sampled from its level's voxels; its t-interval comes from level 0's planes.
template <class T>
PacketCount Renderer::march_region(const Frame& f, int b, PixelRect r, Rgba* acc, int stride,
                                   const Ray* rays, int ray_stride) const {
  const int lv = f.level[b];
  const Brick& brick = volume_.bricks()[b];
  const Brick& stored = f.volume[lv]->bricks()[b];
  const BrickSampler<T> sampler(*f.volume[lv], stored);
  const KernelParams& k = f.k[lv];
  const float scale = std::ldexp(1.f, -lv);
  const Dims& m = stored.macrocells;
  PacketBrick pb{reinterpret_cast<const uint8_t*>(sampler.base),
                 int(sizeof(T) * 8),
                 sampler.sx,
                 sampler.sxy,
                 {sampler.max_i[0], sampler.max_i[1], sampler.max_i[2]},
                 level_state_[lv].occupancy.data() + stored.macrocell_offset,
                 m[0],
                 m[0] * m[1],
                 {m[0] - 1, m[1] - 1, m[2] - 1},
                 level_state_[lv].dense[b] != 0};
  PacketCount count;
  Packet p;
  int lanes = 0, at[kPacketWidth];  // lanes filled, and each one's accumulator
  auto march = [&] {
    for (int l = lanes; l < kPacketWidth; ++l) p.k0[l] = p.k1[l] = 0;
    PacketCount c = march_packet_composite(pb, k, p, f.use);
    count.taken += c.taken;
    count.skipped += c.skipped;
    for (int l = 0; l < lanes; ++l) acc[at[l]] = {p.r[l], p.g[l], p.b[l], p.a[l]};
    lanes = 0;
  };
  // The screen in 4x4 blocks, the blocks of each 16x16 square in Z order, and each ray to cast
  // takes the next lane: a packet holds 16 neighbouring rays on dynamic resolution's lattice of
  // stride 1 (one block), 2 (2x2 blocks) or 4 (the square), and a reduced frame marches as few
  // packets, and looks at as few pixels, as it has rays. Squares and blocks are aligned to the
  // screen, as the lattices are.
  const int bw = (f.s.width + 3) / 4;
  for (int sy = r.y0 & ~15; sy < r.y1; sy += 16)
    for (int sx = r.x0 & ~15; sx < r.x1 && !f.cancelled(); sx += 16) {
      for (int block = 0; block < 16; ++block) {
        const int bx = sx + 4 * ((block & 1) | ((block >> 1) & 2));
        const int by = sy + 4 * (((block >> 1) & 1) | ((block >> 2) & 2));
        if (bx >= r.x1 || by >= r.y1 || bx + 4 <= r.x0 || by + 4 <= r.y0) continue;
        // The block's cast pixels inside r.
        const int c0 = std::max(r.x0 - bx, 0), c1 = std::min(r.x1 - bx, 4);
        const int r0 = std::max(r.y0 - by, 0), r1 = std::min(r.y1 - by, 4);
        const uint32_t cols = ((1u << c1) - 1) & ~((1u << c0) - 1);
        const uint32_t rows = ((1u << 4 * r1) - 1) & ~((1u << 4 * r0) - 1);
        uint32_t mask = f.block_cast[size_t(by / 4) * bw + bx / 4] & rows & (cols * 0x1111u);
        for (; mask; mask &= mask - 1) {
          const int i = std::countr_zero(mask), x = bx + (i & 3), y = by + (i >> 2);
          const int index = (y - r.y0) * stride + (x - r.x0);
          const Rgba& a = acc[index];
          if (a.a >= k.ert) continue;
          const Ray& ray = rays[(y - r.y0) * ray_stride + (x - r.x0)];
          float t0, t1;
          brick_interval(volume_, brick, ray, t0, t1);
          SampleRange range = sample_range(t0, t1, ray, k.inv_step);
          if (range.k0 >= range.k1) continue;
          const int l = lanes;
          Vec3 o = ray.o * scale - sampler.origin, d = ray.d * scale;
          p.ox[l] = o.x, p.oy[l] = o.y, p.oz[l] = o.z;
          p.dx[l] = d.x, p.dy[l] = d.y, p.dz[l] = d.z;
          p.wx[l] = ray.world_dir.x, p.wy[l] = ray.world_dir.y, p.wz[l] = ray.world_dir.z;
          p.k0[l] = range.k0, p.k1[l] = range.k1;
          p.r[l] = a.r, p.g[l] = a.g, p.b[l] = a.b, p.a[l] = a.a;
          at[l] = index;
          if (++lanes == kPacketWidth) march();
        }
      }
      if (lanes > 0) march();  // the square's last rays
    }
  return count;
}

// Which macrocells of a level the transfer function shows anything in; recomputed only when the
// set of visible values or the level's ranges change. With skip_empty off every macrocell counts
// as occupied.
void Renderer::update_occupancy(int level, const SampleTable& table, bool skip_empty,
                                int threads) {
  const BrickedVolume& v = volume_.level(level);
  LevelState& st = level_state_[level];
  std::vector<int> key = table.visible_prefix;
  key.push_back(skip_empty);
  if (key == st.occupancy_key && v.ranges_version() == st.ranges_version) return;
  const auto& ranges = v.macrocell_ranges();
  st.occupancy.assign(ranges.size() + 4, 1);  // the kernel's 32-bit gathers read 3 bytes past
  if (skip_empty) {
#pragma omp parallel for schedule(static) num_threads(threads)
    for (size_t i = 0; i < ranges.size(); ++i)
      st.occupancy[i] = table.visible(ranges[i].min, ranges[i].max) ? 1 : 0;
  }
  const auto& bricks = v.bricks();
  st.dense.assign(bricks.size(), 1);
  for (size_t b = 0; b < bricks.size(); ++b) {
    const Dims& m = bricks[b].macrocells;
    const uint8_t* o = &st.occupancy[bricks[b].macrocell_offset];
    st.dense[b] = std::all_of(o, o + size_t(m[0]) * m[1] * m[2], [](uint8_t x) { return x != 0; });
  }
  st.occupancy_key = std::move(key);
  st.ranges_version = v.ranges_version();
}

// Screen footprint of each brick that may contribute: the box around its projected corners, or
// the whole screen when a corner is behind the eye, within the window. Empty for hidden and
// culled bricks.
void Renderer::find_footprints(const Frame& f) {
  const auto& bricks = volume_.bricks();
  const int W = f.s.width, H = f.s.height;
  footprints_.assign(bricks.size(), PixelRect{});
  for (size_t b = 0; b < bricks.size(); ++b) {
    if (!f.visible[b]) continue;
    Vec3 lo = volume_.brick_lo_world(bricks[b]), hi = volume_.brick_hi_world(bricks[b]);
    float x0 = 1e30f, y0 = 1e30f, x1 = -1e30f, y1 = -1e30f;
    bool behind = false;
    for (int c = 0; c < 8; ++c) {
      Vec3 p{c & 1 ? hi.x : lo.x, c & 2 ? hi.y : lo.y, c & 4 ? hi.z : lo.z};
      float sx, sy;
      if (!f.view.project(p, sx, sy)) {
        behind = true;
        break;
      }
      x0 = std::min(x0, sx), x1 = std::max(x1, sx), y0 = std::min(y0, sy), y1 = std::max(y1, sy);
    }
    PixelRect& r = footprints_[b];
    if (behind) {
      r = {0, 0, W, H};
    } else {
      // Clamp in float first: a brick just in front of the eye projects far off screen.
      auto clampf = [](float v, int n) { return int(std::clamp(v, -1.f, float(n) + 1)); };
      r = {std::max(0, clampf(std::floor(x0), W) - 1), std::max(0, clampf(std::floor(y0), H) - 1),
           std::min(W, clampf(std::ceil(x1), W) + 2), std::min(H, clampf(std::ceil(y1), H) + 2)};
    }
    r = intersect(r, f.window);
    if (r.empty()) r = {};
  }
}

// Orders bricks front to back. Along any ray the brick index moves away from the eye's slab on
// every axis, so the sum over axes of |index - eye slab| grows along every ray: sorting by it
// orders the bricks front to back for all rays at once.
void Renderer::sort_front_to_back(const Frame& f, std::vector<int>& order) const {
  const auto& bricks = volume_.bricks();
  Dims eye{};
  Vec3 eye_v = mul(f.view.eye, f.inv_spacing);
  for (int a = 0; a < 3; ++a) {
    const auto& p = volume_.planes(a);
    int g = volume_.grid()[a];
    if (f.view.ortho) {
      float d = f.view.forward[a];
      eye[a] = d > 0 ? -1 : (d < 0 ? g : -2);  // -2: no movement along this axis
    } else if (eye_v[a] < p[0]) {
      eye[a] = -1;
    } else if (eye_v[a] >= p[g]) {
      eye[a] = g;
    } else {
      eye[a] = int(std::upper_bound(p.begin(), p.end() - 1, eye_v[a]) - p.begin()) - 1;
    }
  }
  auto depth = [&](int b) {
    int d = 0;
    for (int a = 0; a < 3; ++a)
      if (eye[a] != -2) d += std::abs(bricks[b].index[a] - eye[a]);
    return d;
  };
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return depth(a) < depth(b); });
}

// Reads a brick's voxels into L2 before its rays march: one load a cache line, in address order.
// The hardware streams such a sweep at full bandwidth, and the march then finds every voxel in
// L2 whichever way its rays run. Rays left to fetch for themselves wait at each new line, the
// longer the more lines a packet's gathers span, so views along diagonals suffer most. Loads,
// not prefetch hints: a hint retires at once and the march starts before the voxels arrive
// (bench/RESULTS.md has the measurements). The picture does not change. A brick larger than L2
// (not the auto edge) is left to its rays.
static void fetch_brick(const BrickedVolume& v, int b) {
  const Brick& brick = v.bricks()[b];
  const size_t n = v.brick_bytes(brick);
  if (n > size_t(l2_cache_bytes())) return;
  const uint8_t* c = v.voxels<uint8_t>(brick);
  unsigned sum = c[n - 1];
  for (size_t i = 0; i < n; i += 64) sum += c[i];
  asm volatile("" : : "r"(sum));  // the loads are the point: keep them
}

// The projection step of the object partition: bricks from a queue sorted by last frame's cost
// (§5.1.2), each into its own tile over its footprint.
template <class T, int G, Mode M>
void Renderer::project_queue(const Frame& f, const std::vector<int>& bricks_in,
                             FrameStats& stats) {
  const auto& bricks = volume_.bricks();
  const int W = f.s.width;
  tiles_.resize(bricks.size());
  if (brick_cost_.size() != bricks.size()) brick_cost_.assign(bricks.size(), 0);
  std::vector<int> queue;
  for (int b : bricks_in) {
    tiles_[b].brick = b;
    tiles_[b].rect = footprints_[b];
    tiles_[b].samples = 0;
    if (!footprints_[b].empty()) queue.push_back(b);
  }
  std::stable_sort(queue.begin(), queue.end(),
                   [&](int a, int b) { return brick_cost_[a] > brick_cost_[b]; });
  const bool use_packets = f.k[0].half_table != nullptr && M == Mode::composite;
  std::vector<ThreadTally> tally(f.threads);
  stats.brick_cost_ns.assign(bricks.size(), 0);
  std::atomic<size_t> next{0};
#pragma omp parallel num_threads(f.threads)
  {
    ThreadTally& t = tally[omp_get_thread_num()];
    for (size_t n; (n = next.fetch_add(1, std::memory_order_relaxed)) < queue.size();) {
      auto t0 = Clock::now();
      if (f.cancelled()) break;
      int b = queue[n];
      BrickTile& tile = tiles_[b];
      const PixelRect& r = tile.rect;
      tile.pixels.assign(size_t(r.width()) * r.height(), Rgba{0, 0, 0, 0});
      int64_t taken = 0;
      if (use_packets) {
        if (f.s.prefetch) fetch_brick(*f.volume[f.level[b]], b);
        PacketCount count = march_region<T>(f, b, r, tile.pixels.data(), r.width(),
                                            &f.ray_at(r.x0, r.y0), f.window.width());
        taken = count.taken;
        t.skipped += count.skipped;
      } else {
        const int l = f.level[b];
        const KernelParams& k = f.k[l];
        const BrickSampler<T> sampler = sampler_for<T, G>(*f.volume[l], f.volume[l]->bricks()[b], k);
        for (int y = r.y0; y < r.y1 && !f.cancelled(); ++y)
          for (int x = r.x0; x < r.x1; ++x) {
            if (!f.cast[size_t(y) * W + x]) continue;
            const Ray& ray = f.ray_at(x, y);
            float t0r, t1r;
            brick_interval(volume_, bricks[b], ray, t0r, t1r);
            SampleRange range = sample_range(t0r, t1r, ray, k.inv_step);
            if (range.k0 >= range.k1) continue;
            Rgba& acc = tile.pixels[size_t(y - r.y0) * r.width() + (x - r.x0)];
            const Ray rl = at_level(ray, l);
            taken += M == Mode::mip ? march_mip<T, G>(sampler, rl, range, k, acc)
                                    : march_composite<T, G>(sampler, rl, range, k, acc);
          }
      }
      tile.samples = taken;
      t.samples += taken;
      double ns = ns_since(t0);
      tile.cost_ns = ns;
      stats.brick_cost_ns[b] = ns;
      t.busy_ns += ns;
    }
  }
  for (const auto& t : tally) {
    stats.samples += t.samples;
    stats.samples_skipped += t.skipped;
    stats.thread_busy_ms.push_back(t.busy_ns * 1e-6);
  }
  for (int b : queue) brick_cost_[b] = stats.brick_cost_ns[b];
}

void composite_tiles(const std::vector<const BrickTile*>& front_to_back, PixelRect region,
                     Mode mode, ImageRGBA& image, int threads) {
  RA_CHECK(image.width == region.width() && image.height == region.height());
  const int H = region.height();
#pragma omp parallel num_threads(threads > 0 ? threads : omp_get_max_threads())
  {
    int id = omp_get_thread_num(), n = omp_get_num_threads();
    int ya = region.y0 + H * id / n, yb = region.y0 + H * (id + 1) / n;
    // Each thread clears its own rows: no serial pass over the frame.
    Rgba* rows = image.pixels.data() + size_t(ya - region.y0) * image.width;
    std::fill(rows, rows + size_t(yb - ya) * image.width, Rgba{0, 0, 0, 0});
    for (const BrickTile* tile : front_to_back) {
      const PixelRect& r = tile->rect;
      PixelRect o = intersect(r, {region.x0, ya, region.x1, yb});
      if (o.empty()) continue;
      for (int y = o.y0; y < o.y1; ++y) {
        const Rgba* src = &tile->pixels[size_t(y - r.y0) * r.width() + (o.x0 - r.x0)];
        Rgba* dst = &image.at(o.x0 - region.x0, y - region.y0);
        for (int x = 0; x < o.width(); ++x) {
          const Rgba& c = src[x];
          Rgba& a = dst[x];
          if (mode == Mode::mip) {
            if (c.a > 0 && (a.a == 0 || c.r > a.r)) a = c;
          } else {
            float t = 1 - a.a;
            a.r += t * c.r, a.g += t * c.g, a.b += t * c.b, a.a += t * c.a;
          }
        }
      }
    }
  }
}

// The SampleUse bits of a frame's composite kernel.
static int sample_use(const RenderSettings& s, const TransferFunction& tf) {
  const int cubic = s.filter == Filter::tricubic && !tf.is_labels() ? kCubic : 0;
  if (s.mode != Mode::composite) return cubic;
  return (s.shading ? kShade : 0) | (tf.gradient_opacity.empty() ? 0 : kGradientOpacity) |
         (tf.is_labels() ? kLabels : 0) | cubic;
}

// Levels a frame samples from: coarser levels average their voxels, which a label map's ids
// must never be.
static int level_count(const BrickedVolume& volume, const TransferFunction& tf,
                       const RenderSettings& s) {
  return s.multiresolution && !tf.is_labels() ? std::min(volume.levels(), kMaxLevels) : 1;
}

template <class F>
void Renderer::with_kernel(const Frame& f, F&& fn) {
  auto run = [&]<class T>() {
    constexpr int kBoth = kShade | kGradientOpacity;
    if (f.s.mode == Mode::mip)
      return f.use & kCubic ? fn.template operator()<T, kCubic, Mode::mip>()
                            : fn.template operator()<T, 0, Mode::mip>();
    switch (f.use) {
      case 0: return fn.template operator()<T, 0, Mode::composite>();
      case kShade: return fn.template operator()<T, kShade, Mode::composite>();
      case kGradientOpacity: return fn.template operator()<T, kGradientOpacity, Mode::composite>();
      case kBoth: return fn.template operator()<T, kBoth, Mode::composite>();
      case kCubic: return fn.template operator()<T, kCubic, Mode::composite>();
      case kCubic | kShade: return fn.template operator()<T, kCubic | kShade, Mode::composite>();
      case kCubic | kGradientOpacity:
        return fn.template operator()<T, kCubic | kGradientOpacity, Mode::composite>();
      case kCubic | kBoth: return fn.template operator()<T, kCubic | kBoth, Mode::composite>();
      case kLabels: return fn.template operator()<T, kLabels, Mode::composite>();
      default: return fn.template operator()<T, kLabels | kShade, Mode::composite>();
    }
  };
  if (volume_.bits() == 8) run.template operator()<uint8_t>();
  else run.template operator()<uint16_t>();
}

// Multiresolution (thesis Fig. 8.1): each brick is sampled from the coarsest level whose voxels
// are no farther apart than the rays where they first meet the brick, so a far brick takes fewer
// samples from fewer bytes. Rays diverge from the eye: at distance d they are d * (pixel angle)
// apart (orthographic rays stay a pixel apart).
std::vector<uint8_t> Renderer::levels(const View& view, int count) const {
  const auto& bricks = volume_.bricks();
  std::vector<uint8_t> level(bricks.size(), 0);
  if (count <= 1) return level;
  Vec3 sp = volume_.spacing();
  const float voxel = std::min({sp.x, sp.y, sp.z});
  const float pixel = 2 * view.half_h / float(view.height);  // radians (perspective) or world
  for (const Brick& b : bricks) {
    Vec3 lo = volume_.brick_lo_world(b), hi = volume_.brick_hi_world(b);
    float apart = pixel;
    if (!view.ortho) {
      Vec3 nearest{std::clamp(view.eye.x, lo.x, hi.x), std::clamp(view.eye.y, lo.y, hi.y),
                   std::clamp(view.eye.z, lo.z, hi.z)};
      apart *= length(nearest - view.eye);
    }
    const float voxels_apart = apart / voxel;
    int l = voxels_apart >= 2 ? int(std::floor(std::log2(voxels_apart))) : 0;
    level[b.id] = uint8_t(std::min(l, count - 1));
  }
  return level;
}

std::vector<uint8_t> Renderer::levels(const Camera& camera, const TransferFunction& tf,
                                      const RenderSettings& s) const {
  if (!validate(camera).ok() || !validate(s).ok()) return std::vector<uint8_t>(volume_.bricks().size(), 0);
  return levels(View(camera, s.width, s.height), level_count(volume_, tf, s));
}

// The ray mask of `s`'s size and level, per pixel and per 4x4 block, unless it is made already.
void Renderer::make_ray_mask(const RenderSettings& s) {
  const std::array<int, 3> key{s.width, s.height, s.resolution_level};
  if (key == cast_key_) return;
  build_ray_mask(s.width, s.height, s.resolution_level, cast_);
  const int bw = (s.width + 3) / 4, bh = (s.height + 3) / 4;
  block_cast_.assign(size_t(bw) * bh, 0);
  for (int y = 0; y < s.height; ++y)
    for (int x = 0; x < s.width; ++x)
      if (cast_[size_t(y) * s.width + x])
        block_cast_[size_t(y / 4) * bw + x / 4] |= uint16_t(1u << ((y & 3) * 4 + (x & 3)));
  cast_key_ = key;
}

// Everything a frame needs before the first ray: settings checked, sample table, ray mask,
// rays, which bricks the transfer function hides, and the screen footprints.
Status Renderer::begin(const Camera& camera, const TransferFunction& tf, const RenderSettings& s,
                       Frame& f, FrameStats& stats, bool rays, const std::vector<int>* only) {
  if (Status st = validate(camera); !st.ok()) return st;
  if (Status st = validate(s); !st.ok()) return st;
  Vec3 sp = volume_.spacing();
  float voxel = std::min({sp.x, sp.y, sp.z});
  f.inv_spacing = {1 / sp.x, 1 / sp.y, 1 / sp.z};
  f.threads = s.threads > 0 ? s.threads : omp_get_max_threads();
  f.use = sample_use(s, tf);
  f.levels = level_count(volume_, tf, s);
  if (int(level_state_.size()) < f.levels) level_state_.resize(f.levels);
  static const bool cpu_has_packets = packets_supported();
  // The packet kernel interpolates trilinearly: a label map's rays march one by one, as do those
  // of the tricubic filter.
  const bool packets = rays && s.packets && cpu_has_packets && s.mode == Mode::composite &&
                       !tf.is_labels() && (f.use & kCubic) == 0;
  for (int l = 0; l < f.levels; ++l) {
    // Level l takes samples 2^l times as far apart, its table corrected for that step; its
    // voxels are 2^l times as far apart too (shading's gradients).
    const float step = std::ldexp(s.step * voxel, l);
    f.volume[l] = &volume_.level(l);
    f.table[l] = build_sample_table(tf, volume_.bits(), volume_.value_max(), step, voxel);
    KernelParams& k = f.k[l];
    k.table = f.table[l].entries.data();
    k.scale = f.table[l].scale;
    k.step = step;
    k.inv_step = 1 / step;
    k.ert = s.ert >= 1 ? 2.f : s.ert;
    k.inv_spacing = f.inv_spacing * std::ldexp(1.f, -l);
    k.gradient_factor = f.table[l].gradient_factor.data();
    k.gradient_scale = f.table[l].gradient_scale;
    if (packets) {
      half_table(f.table[l], level_state_[l].half_table);
      k.half_table = level_state_[l].half_table.data();
      shown_entries(level_state_[l].half_table, k);
      update_occupancy(l, f.table[l], s.skip_empty, f.threads);
    } else if (tf.is_labels() && s.skip_empty) {
      update_occupancy(l, f.table[l], true, f.threads);
      k.occupancy = level_state_[l].occupancy.data();
    }
  }
  make_ray_mask(s);
  f.cast = cast_.data();
  f.block_cast = block_cast_.data();
  stats.threads = f.threads;
  const auto& bricks = volume_.bricks();
  f.level = levels(f.view, f.levels);
  f.visible.assign(bricks.size(), 1);
  if (s.clip_box.enabled)
    for (const Brick& b : bricks) {
      // Outside the box: no sample of it is kept, so it is left out of every queue. A brick
      // touching the box's face, or within a hundredth of a voxel of it (the rays' rounding),
      // stays: samples on the face are kept.
      const Vec3 margin = sp * 0.01f;
      const Vec3 lo = volume_.brick_lo_world(b) - margin, hi = volume_.brick_hi_world(b) + margin;
      for (int a = 0; a < 3; ++a)
        if (hi[a] < s.clip_box.min[a] || lo[a] > s.clip_box.max[a]) {
          f.visible[b.id] = 0;
          ++stats.bricks_clipped;
          break;
        }
    }
  if (s.skip_empty && s.mode == Mode::composite)
    for (size_t b = 0; b < bricks.size(); ++b) {
      if (!f.visible[b]) continue;
      const std::vector<Brick>& level = f.volume[f.level[b]]->bricks();
      int lo = level[b].min, hi = level[b].max;  // of its cells' corners
      if (f.use & kCubic) {
        // The spline near a face reaches a voxel into the neighbour, whose corners hold it.
        const Dims& g = volume_.grid();
        const Dims& i = bricks[b].index;
        for (int z = std::max(i[2] - 1, 0); z <= std::min(i[2] + 1, g[2] - 1); ++z)
          for (int y = std::max(i[1] - 1, 0); y <= std::min(i[1] + 1, g[1] - 1); ++y)
            for (int x = std::max(i[0] - 1, 0); x <= std::min(i[0] + 1, g[0] - 1); ++x) {
              const Brick& n = level[size_t(x + g[0] * (y + g[1] * z))];
              lo = std::min(lo, n.min), hi = std::max(hi, n.max);
            }
      }
      if (!f.table[0].visible(lo, hi)) {
        f.visible[b] = 0;
        ++stats.bricks_skipped;
      }
    }
  find_footprints(f);
  if (rays && s.partition == Partition::object_blocked) {
    // A pixel's ray meets many bricks: make it once, and only where the footprints of the
    // frame's bricks (all that may show something, or a worker's share) cover the screen.
    const PixelRect& w = f.window;
    std::vector<int> lo(s.height, s.width), hi(s.height, 0);
    auto cover = [&](const PixelRect& r) {
      for (int y = r.y0; y < r.y1; ++y) lo[y] = std::min(lo[y], r.x0), hi[y] = std::max(hi[y], r.x1);
    };
    if (only) {
      for (int b : *only)
        if (b >= 0 && b < int(footprints_.size())) cover(footprints_[b]);
    } else {
      for (const PixelRect& r : footprints_) cover(r);
    }
    rays_.resize(size_t(w.width()) * w.height());
    f.rays = rays_.data();
#pragma omp parallel for num_threads(f.threads) schedule(static)
    for (int y = w.y0; y < w.y1; ++y)
      for (int x = lo[y]; x < hi[y]; ++x)
        if (cast_[size_t(y) * s.width + x])
          rays_[size_t(y - w.y0) * w.width() + (x - w.x0)] = f.ray(x, y);
  }
  return {};
}

// MIP colouring: the maximum value found along each ray, shown with the transfer function's
// colour and opacity at that value. Then dynamic-resolution upsampling; `image` is the rectangle
// `at` of the frame `cast` is the mask of (all of it by default), on `threads` threads.
static void finish_image(Mode mode, const SampleTable& table, int level,
                         const std::vector<uint8_t>& cast, ImageRGBA& image, int threads,
                         const RenderSettings* at = nullptr) {
  if (mode == Mode::mip) {
    const int n = int(table.raw.size());
    for (Rgba& p : image.pixels) {
      if (p.a <= 0) continue;
      const Rgba& c = table.raw[std::clamp(int(p.r * table.scale + 0.5f), 0, n - 1)];
      p = {c.r * c.a, c.g * c.a, c.b * c.a, c.a};
    }
  }
  if (at) upsample(image, level, cast, at->window.x0, at->window.y0, at->width, at->height, threads);
  else upsample(image, level, cast, 0, 0, 0, 0, threads);
}

static void summarize(FrameStats& stats, double ms, int64_t rays, int bricks) {
  stats.ms = ms;
  stats.rays = rays;
  stats.ns_per_sample = stats.samples ? ms * 1e6 * stats.threads / double(stats.samples) : 0;
  stats.bricks_culled = bricks - stats.bricks_rendered - stats.bricks_skipped - stats.bricks_clipped;
  if (stats.thread_busy_ms.empty()) return;
  double mx = *std::max_element(stats.thread_busy_ms.begin(), stats.thread_busy_ms.end());
  double mean = std::accumulate(stats.thread_busy_ms.begin(), stats.thread_busy_ms.end(), 0.0) /
                double(stats.thread_busy_ms.size());
  stats.load_balance = mx > 0 ? mean / mx : 1;
}

Result<FrameStats> Renderer::render(const Camera& camera, const TransferFunction& tf,
                                    const RenderSettings& s, ImageRGBA& image) {
  auto start = Clock::now();
  Frame f(s, camera);
  FrameStats stats;
  if (Status st = begin(camera, tf, s, f, stats); !st.ok()) return st;
  for (const Brick& b : volume_.bricks())
    if (!f.volume[f.level[b.id]]->resident(b.id))
      return Status::error("a whole frame needs every brick loaded; brick " +
                           std::to_string(b.id) + " is not");
  if (s.window != PixelRect{} && s.partition != Partition::object_blocked)
    return Status::error("a window is rendered by the object partition only");
  image.reshape(s.width, s.height);  // every pixel is written below
  if (s.partition == Partition::object_blocked) {
    std::vector<int> all(volume_.bricks().size());
    std::iota(all.begin(), all.end(), 0);
    with_kernel(f, [&]<class T, int G, Mode M>() { project_queue<T, G, M>(f, all, stats); });
    std::vector<int> order;
    for (size_t b = 0; b < all.size(); ++b)
      if (!footprints_[b].empty() && tiles_[b].samples > 0) order.push_back(int(b));
    sort_front_to_back(f, order);
    stats.bricks_rendered = int(order.size());
    std::vector<const BrickTile*> tiles;
    for (int b : order) tiles.push_back(&tiles_[b]);
    // Composition is timed into the threads' busy time: it is their work too.
    auto t0 = Clock::now();
    composite_tiles(tiles, {0, 0, s.width, s.height}, s.mode, image, f.threads);
    double per_thread = ns_since(t0) * 1e-6;
    for (double& b : stats.thread_busy_ms) b += per_thread;
  } else {
    with_kernel(f, [&]<class T, int G, Mode M>() {
      render_image_order<T, G, M>(f, image, stats);
    });
  }
  finish_image(s.mode, f.table[0], s.resolution_level, cast_, image, f.threads);
  summarize(stats, ns_since(start) * 1e-6, std::count(cast_.begin(), cast_.end(), uint8_t(1)),
            int(volume_.bricks().size()));
  return stats;
}

Result<FrameStats> Renderer::render_accumulated(const Camera& camera, const TransferFunction& tf,
                                                RenderSettings s, int frames, ImageRGBA& image) {
  if (frames <= 1) return render(camera, tf, s, image);
  if (frames > kMaxAccumulate)
    return Status::error("at most " + std::to_string(kMaxAccumulate) + " frames accumulate");
  ImageRGBA frame;
  FrameStats total;
  for (int k = 1; k <= frames; ++k) {
    s.jitter = k;
    auto stats = render(camera, tf, s, k == 1 ? image : frame);
    if (!stats.ok()) return stats;
    if (k > 1)
      for (size_t p = 0; p < image.pixels.size(); ++p) {
        Rgba& a = image.pixels[p];
        const Rgba& b = frame.pixels[p];
        a = {a.r + b.r, a.g + b.g, a.b + b.b, a.a + b.a};
      }
    total.ms += stats->ms, total.rays += stats->rays, total.samples += stats->samples;
    total.samples_skipped += stats->samples_skipped, total.threads = stats->threads;
  }
  const float scale = 1.f / float(frames);
  for (Rgba& a : image.pixels) a = {a.r * scale, a.g * scale, a.b * scale, a.a * scale};
  total.ns_per_sample = total.samples ? total.ms * 1e6 * total.threads / double(total.samples) : 0;
  return total;
}

Result<FrameStats> Renderer::render_window(const Camera& camera, const TransferFunction& tf,
                                           const RenderSettings& s, ImageRGBA& image,
                                           const std::atomic<bool>* cancel) {
  auto start = Clock::now();
  if (s.partition == Partition::object_blocked)
    return Status::error("a window of rays crossing every brick is an image partition's");
  if (Status st = validate(s); !st.ok()) return st;
  // A reduced frame's pixels are filled from lattice points up to kMaxStride away: the rays are
  // traced over the window grown to take those in, then cut back to it.
  const PixelRect want = s.window == PixelRect{} ? PixelRect{0, 0, s.width, s.height} : s.window;
  RenderSettings traced = s;
  if (s.resolution_level > 0) {
    auto down = [](int v) { return v / kMaxStride * kMaxStride; };
    auto up = [](int v, int n) { return std::min((v + kMaxStride - 1) / kMaxStride * kMaxStride + 1, n); };
    traced.window = {down(want.x0), down(want.y0), up(want.x1, s.width), up(want.y1, s.height)};
  }
  Frame f(traced, camera);
  FrameStats stats;
  if (Status st = begin(camera, tf, traced, f, stats); !st.ok()) return st;
  for (const Brick& b : volume_.bricks())
    if (!footprints_[b.id].empty() && !f.volume[f.level[b.id]]->resident(b.id))
      return Status::error("brick " + std::to_string(b.id) + " of level " +
                           std::to_string(f.level[b.id]) + " meets the window and is not loaded");
  const bool grown = traced.window != want;
  ImageRGBA& out = grown ? window_scratch_ : image;
  // Every pixel of the window asked for is written below: a ray's, or upsampled from the rays
  // around it. Only pixels of the margin it was grown by may keep old values, and are cut away.
  out.reshape(f.window.width(), f.window.height());
  f.cancel = cancel;
  with_kernel(f, [&]<class T, int G, Mode M>() { render_image_order<T, G, M>(f, out, stats); });
  if (f.cancelled()) return Status::error("the frame was cancelled");
  finish_image(s.mode, f.table[0], s.resolution_level, cast_, out, f.threads, &traced);
  if (grown) {
    image.reshape(want.width(), want.height());
    for (int y = want.y0; y < want.y1; ++y)
      std::copy_n(&out.at(want.x0 - f.window.x0, y - f.window.y0), want.width(),
                  &image.at(0, y - want.y0));
    std::vector<double>& rows = stats.row_cost_ns;  // the window's rows, as asked for
    rows.erase(rows.begin() + (want.y1 - f.window.y0), rows.end());
    rows.erase(rows.begin(), rows.begin() + (want.y0 - f.window.y0));
  }
  int64_t rays = 0;
  for (int y = f.window.y0; y < f.window.y1; ++y)
    for (int x = f.window.x0; x < f.window.x1; ++x) rays += cast_[size_t(y) * s.width + x];
  summarize(stats, ns_since(start) * 1e-6, rays, int(volume_.bricks().size()));
  return stats;
}

Result<Renderer::Footprints> Renderer::footprints(const Camera& camera,
                                                  const TransferFunction& tf,
                                                  const RenderSettings& s) {
  Frame f(s, camera);
  FrameStats stats;
  if (Status st = begin(camera, tf, s, f, stats, /*rays=*/false); !st.ok()) return st;
  Footprints out;
  out.rect = footprints_;
  out.level = f.level;
  for (size_t b = 0; b < footprints_.size(); ++b)
    if (!footprints_[b].empty()) out.front_to_back.push_back(int(b));
  sort_front_to_back(f, out.front_to_back);
  return out;
}

Result<FrameStats> Renderer::project(const Camera& camera, const TransferFunction& tf,
                                     const RenderSettings& s, const std::vector<int>& bricks,
                                     std::vector<BrickTile>& tiles,
                                     const std::atomic<bool>* cancel) {
  auto start = Clock::now();
  Frame f(s, camera);
  FrameStats stats;
  if (Status st = begin(camera, tf, s, f, stats, /*rays=*/true, &bricks); !st.ok()) return st;
  for (int b : bricks) {
    if (b < 0 || b >= int(volume_.bricks().size()))
      return Status::error("brick " + std::to_string(b) + " is not in the volume");
    if (!f.volume[f.level[b]]->resident(b))
      return Status::error("brick " + std::to_string(b) + " of level " + std::to_string(f.level[b]) +
                           " is not loaded");
  }
  // The caller's old tiles give their buffers back to those of their bricks this projection
  // takes too; the others are freed, so no more than a frame's tiles are ever held.
  tiles_.resize(volume_.bricks().size());
  std::vector<uint8_t> taken(volume_.bricks().size(), 0);
  for (int b : bricks) taken[b] = 1;
  for (BrickTile& t : tiles)
    if (t.brick >= 0 && t.brick < int(taken.size()) && taken[t.brick] &&
        tiles_[t.brick].pixels.capacity() < t.pixels.capacity())
      tiles_[t.brick].pixels.swap(t.pixels);
  tiles.clear();
  f.cancel = cancel;
  with_kernel(f, [&]<class T, int G, Mode M>() { project_queue<T, G, M>(f, bricks, stats); });
  if (f.cancelled()) return Status::error("the projection was cancelled");
  for (int b : bricks)
    if (!footprints_[b].empty() && tiles_[b].samples > 0) {
      tiles.push_back(std::move(tiles_[b]));
      ++stats.bricks_rendered;
    }
  summarize(stats, ns_since(start) * 1e-6, 0, int(volume_.bricks().size()));
  return stats;
}

void Renderer::finish(const TransferFunction& tf, const RenderSettings& s, ImageRGBA& image) {
  // Per frame on the coordinator: nothing to do for a full-resolution composite frame.
  if (s.mode != Mode::mip && s.resolution_level <= 0) return;
  Vec3 sp = volume_.spacing();
  float voxel = std::min({sp.x, sp.y, sp.z});
  SampleTable table;
  if (s.mode == Mode::mip)
    table = build_sample_table(tf, volume_.bits(), volume_.value_max(), s.step * voxel, voxel);
  make_ray_mask(s);
  finish_image(s.mode, table, s.resolution_level, cast_, image, s.threads);
}

}  // namespace ra
