#include "frame.h"

#include <immintrin.h>

#include <algorithm>
#include <bit>
#include <cstring>
#include <numeric>
#include <omp.h>

#include "dynamic_resolution.h"

namespace ra {
namespace {

// IEEE half precision, round to nearest even; values here are finite and non-negative.
uint16_t to_half(float f) {
  uint32_t x = std::bit_cast<uint32_t>(f);
  uint32_t sign = (x >> 16) & 0x8000;
  int exp = int((x >> 23) & 0xff) - 127 + 15;
  uint32_t mant = x & 0x7fffff;
  if (exp >= 31) return uint16_t(sign | 0x7c00);
  if (exp <= 0) {
    if (exp < -10) return uint16_t(sign);
    mant |= 0x800000;
    int shift = 14 - exp;
    uint32_t h = mant >> shift, rem = mant & ((1u << shift) - 1), halfway = 1u << (shift - 1);
    if (rem > halfway || (rem == halfway && (h & 1))) ++h;
    return uint16_t(sign | h);
  }
  uint32_t h = (uint32_t(exp) << 10) | (mant >> 13), rem = mant & 0x1fff;
  if (rem > 0x1000 || (rem == 0x1000 && (h & 1))) ++h;  // a carry rounds up into the exponent
  return uint16_t(sign | h);
}

float from_half(uint16_t h) {
  uint32_t sign = uint32_t(h & 0x8000) << 16, exp = (h >> 10) & 0x1f, mant = h & 0x3ff;
  uint32_t x;
  if (exp == 0) {
    if (mant == 0) return std::bit_cast<float>(sign);
    int e = -1;
    do {
      ++e;
      mant <<= 1;
    } while (!(mant & 0x400));
    x = sign | (uint32_t(127 - 15 - e) << 23) | ((mant & 0x3ff) << 13);
  } else if (exp == 31) {
    x = sign | 0x7f800000 | (mant << 13);
  } else {
    x = sign | ((exp + 127 - 15) << 23) | (mant << 13);
  }
  return std::bit_cast<float>(x);
}

// n floats to halves and back, eight at a time with F16C where the build has it (x86-64-v3 and
// -march=native here); the same rounding, to nearest even, either way.
void to_halves(const float* in, size_t n, uint16_t* out) {
  size_t i = 0;
#ifdef __F16C__
  for (; i + 8 <= n; i += 8)
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out + i),
                     _mm256_cvtps_ph(_mm256_loadu_ps(in + i), _MM_FROUND_TO_NEAREST_INT));
#endif
  for (; i < n; ++i) out[i] = to_half(in[i]);
}

void from_halves(const uint16_t* in, size_t n, float* out) {
  size_t i = 0;
#ifdef __F16C__
  for (; i + 8 <= n; i += 8)
    _mm256_storeu_ps(out + i,
                     _mm256_cvtph_ps(_mm_loadu_si128(reinterpret_cast<const __m128i*>(in + i))));
#endif
  for (; i < n; ++i) out[i] = from_half(in[i]);
}

static_assert(sizeof(Rgba) == 4 * sizeof(float), "pixels are four packed floats");

// Pixels in half precision; MIP's value goes as value and remainder (about 22 bits).
void append_halves(const Rgba* c, size_t n, Mode mode, std::vector<uint16_t>& out) {
  if (n == 0) return;  // an empty region's pixels may be a null pointer
  size_t at = out.size();
  out.resize(at + 4 * n);
  if (mode != Mode::mip) return to_halves(&c->r, 4 * n, out.data() + at);
  for (size_t i = 0; i < n; ++i) {
    Rgba m = c[i];
    m.g = m.r - from_half(to_half(m.r));
    to_halves(&m.r, 4, out.data() + at + 4 * i);
  }
}

void read_halves(const uint16_t* h, size_t n, Mode mode, Rgba* out) {
  if (n == 0) return;
  from_halves(h, 4 * n, &out->r);
  if (mode == Mode::mip)
    for (size_t i = 0; i < n; ++i) out[i] = {out[i].r + out[i].g, 0, 0, out[i].a};
}

}  // namespace

std::vector<uint16_t> encode_region(const ImageRGBA& image, Mode mode) {
  std::vector<uint16_t> out;
  append_halves(image.pixels.data(), image.pixels.size(), mode, out);
  return out;
}

Status decode_region(const std::vector<uint16_t>& halves, Mode mode, ImageRGBA& image) {
  if (halves.size() != image.pixels.size() * 4)
    return Status::error("region image has " + std::to_string(halves.size() / 4) +
                         " pixels, its rectangle " + std::to_string(image.pixels.size()));
  read_halves(halves.data(), image.pixels.size(), mode, image.pixels.data());
  return {};
}

void decode_region_into(const std::vector<uint16_t>& halves, const PixelRect& r, Mode mode,
                        ImageRGBA& frame) {
  RA_CHECK(halves.size() == size_t(r.width()) * r.height() * 4);
  RA_CHECK(r.x0 >= 0 && r.y0 >= 0 && r.x1 <= frame.width && r.y1 <= frame.height);
#pragma omp parallel for schedule(static)
  for (int y = r.y0; y < r.y1; ++y)
    read_halves(&halves[size_t(y - r.y0) * r.width() * 4], size_t(r.width()), mode, &frame.at(r.x0, y));
}

double frame_samples_bound(const BrickedVolume& volume, const RenderSettings& s) {
  const Vec3 sp = volume.spacing();
  const Dims& d = volume.dims();
  const double diagonal = length(Vec3{float(d[0] - 1) * sp.x, float(d[1] - 1) * sp.y,
                                      float(d[2] - 1) * sp.z});
  const double step = double(s.step) * std::min({sp.x, sp.y, sp.z});
  const double rays = double(s.width) * s.height * ray_share(s.resolution_level);
  const double per_sample = s.filter == Filter::tricubic ? 8 : 1;  // 64 voxels against 8
  return rays * (diagonal / step + 1) * per_sample;
}

std::vector<PixelRect> composition_regions(PixelRect a, int workers) {
  std::vector<PixelRect> r;
  const int64_t h = a.height();
  for (int w = 0; w < workers; ++w)
    r.push_back({a.x0, a.y0 + int(h * w / workers), a.x1, a.y0 + int(h * (w + 1) / workers)});
  return r;
}

std::vector<int64_t> tile_bytes(const Renderer::Footprints& fp, const FramePlan& plan,
                                PixelRect area) {
  const int workers = int(plan.projects.size());
  const std::vector<PixelRect> regions = composition_regions(area, workers);
  auto pixels = [](const PixelRect& r) { return r.empty() ? 0 : int64_t(r.width()) * r.height(); };
  std::vector<int64_t> bytes(size_t(workers), 0);  // pixels, until the end
  for (int w = 0; w < workers; ++w)
    for (int b : plan.projects[w]) {
      const PixelRect r = intersect(fp.rect[size_t(b)], area);
      bytes[size_t(w)] += pixels(r);
      for (int o = 0; o < workers; ++o)
        if (o != w) bytes[size_t(o)] += pixels(intersect(r, regions[size_t(o)]));
    }
  for (int64_t& b : bytes) b *= int64_t(sizeof(Rgba));
  return bytes;
}

int tile_strips(const Renderer::Footprints& fp, const FramePlan& plan, PixelRect area,
                int64_t bound) {
  const int most = std::clamp(area.height(), 1, kMaxTileStrips);
  auto fits = [&](int n) {
    for (const PixelRect& strip : composition_regions(area, n))
      for (int64_t b : tile_bytes(fp, plan, strip))
        if (b > bound) return false;
    return true;
  };
  if (bound <= 0 || fits(1)) return 1;
  int lo = 1, hi = 2;  // lo does not fit; find the first n that does by doubling, then halving
  while (hi < most && !fits(hi)) lo = hi, hi = std::min(most, 2 * hi);
  if (hi == most && !fits(hi)) return 0;
  while (hi - lo > 1) {
    const int mid = (lo + hi) / 2;
    (fits(mid) ? hi : lo) = mid;
  }
  return hi;
}

namespace {

// What both partitions' plans start from: the visibility order, ranks and levels.
FramePlan plan_order(const Renderer::Footprints& fp, BrickHistory& history) {
  const int bricks = int(fp.rect.size());
  FramePlan plan;
  plan.front_to_back = fp.front_to_back;
  plan.rank.assign(bricks, -1);
  for (size_t i = 0; i < fp.front_to_back.size(); ++i) plan.rank[fp.front_to_back[i]] = int(i);
  plan.level = fp.level;
  plan.level.resize(bricks, 0);
  history.cost.resize(bricks, 0);
  history.reader.resize(bricks, -1);
  history.level.resize(bricks, 0);
  return plan;
}

// Frame coherence (§2.1.5): last frame's cost predicts this one's, at this frame's level; a
// brick never measured costs in proportion to its footprint, at the time per pixel of the
// bricks measured. Per brick, 0 for those without a footprint.
std::vector<double> estimated_costs(const Renderer::Footprints& fp, const FramePlan& plan,
                                    const BrickHistory& history) {
  auto measured = [&](int b) { return history.cost[b] > 0; };
  auto predicted = [&](int b) { return std::ldexp(history.cost[b], -plan.level[b]); };
  auto pixels = [&](int b) { return double(fp.rect[b].width()) * fp.rect[b].height(); };
  double measured_cost = 0, measured_area = 0;
  for (int b : fp.front_to_back)
    if (measured(b)) measured_cost += predicted(b), measured_area += pixels(b);
  const double per_pixel = measured_area > 0 ? measured_cost / measured_area : 1;
  std::vector<double> cost(fp.rect.size(), 0);
  for (int b : fp.front_to_back) cost[b] = measured(b) ? predicted(b) : pixels(b) * per_pixel;
  return cost;
}

}  // namespace

bool replicated(const Renderer::Footprints& fp, const Holdings& holdings) {
  for (int b : fp.front_to_back) {
    if (b < int(fp.level.size()) && fp.level[b] > 0) continue;
    if (b >= holdings.bricks() || holdings.copies(b) < holdings.workers) return false;
  }
  return holdings.workers > 0;
}

FramePlan plan_image_frame(const Renderer::Footprints& fp, PixelRect area, BrickHistory& history,
                           int workers) {
  FramePlan plan = plan_order(fp, history);
  plan.partition = Partition::image_tiled;
  const std::vector<double> cost = estimated_costs(fp, plan, history);
  // Each brick's cost spread over its footprint's rows, summed over runs of kBandRows rows
  // aligned to the screen: bands cut only between runs keep the packet kernel's squares whole,
  // so every ray marches with the same neighbours, to the same rounding, as in one process.
  const int first = area.y0 / kBandRows, runs = std::max((area.y1 + kBandRows - 1) / kBandRows - first, 0);
  std::vector<double> run_cost(size_t(runs), 0);
  double total = 0;
  for (int b : fp.front_to_back) {
    const PixelRect r = intersect(fp.rect[b], area);
    if (r.empty()) continue;
    for (int y = r.y0; y < r.y1; ++y) run_cost[size_t(y / kBandRows - first)] += cost[b] / r.height();
    total += cost[b];
  }
  const std::vector<double>& measured = history.run_cost;
  if (runs > 0 && measured.size() >= size_t(first + runs) &&
      std::all_of(measured.begin() + first, measured.begin() + first + runs,
                  [](double ns) { return ns > 0; })) {
    std::copy_n(measured.begin() + first, runs, run_cost.begin());
    total = std::accumulate(run_cost.begin(), run_cost.end(), 0.0);
  }
  // cut[w]: the first run of band w. Band w - 1 ends after the run whose middle passes the w-th
  // share (of the cost, or of the runs when nothing shows), after at least one run of its own,
  // and leaves a run to each band after it; with fewer runs than bands, a run each while they
  // last.
  if (total <= 0) std::fill(run_cost.begin(), run_cost.end(), 1.0), total = runs;
  std::vector<int> cut(size_t(workers) + 1, runs);
  cut[0] = 0;
  double sum = 0;  // the cost of runs [0, u)
  for (int w = 1, u = 0; w < workers; ++w) {
    const double share = total * w / workers;
    const int own = u;
    while (u < runs - (workers - w) && (u == own || sum + run_cost[size_t(u)] / 2 < share))
      sum += run_cost[size_t(u++)];
    cut[size_t(w)] = std::min(std::max(u, own + 1), runs);
    u = cut[size_t(w)];
  }
  auto row = [&](int c) { return std::clamp((first + c) * kBandRows, area.y0, area.y1); };
  for (int w = 0; w < workers; ++w)
    plan.regions.push_back({area.x0, row(cut[size_t(w)]), area.x1, row(cut[size_t(w) + 1])});
  plan.projects.assign(workers, {});
  plan.assignment.worker.assign(fp.rect.size(), -1);
  plan.assignment.work.assign(workers, 0);
  for (int w = 0; w < workers; ++w)
    for (int u = cut[size_t(w)]; u < cut[size_t(w) + 1]; ++u) plan.assignment.work[w] += run_cost[size_t(u)];
  for (int b : fp.front_to_back) {
    const PixelRect& r = fp.rect[b];
    int most = 0;  // rows of its footprint in the band with the most
    for (int w = 0; w < workers; ++w) {
      // A reduced frame's band also traces the rays just around it, for its upsampling.
      const PixelRect& band = plan.regions[w];
      if (band.empty() || intersect(r, {band.x0, band.y0 - kMaxStride, band.x1,
                                        band.y1 + kMaxStride + 1}).empty())
        continue;
      plan.projects[w].push_back(b);
      const int rows = intersect(r, band).height();
      if (rows > most) most = rows, plan.assignment.worker[b] = w;
    }
  }
  const double mx = *std::max_element(plan.assignment.work.begin(), plan.assignment.work.end());
  const double mean = total / workers;
  plan.assignment.estimated_balance = mx > 0 ? mean / mx : 1;
  return plan;
}

std::vector<double> resample_runs(const std::vector<double>& runs, std::pair<int, int> from,
                                  std::pair<int, int> to) {
  const auto [fw, fh] = from;
  const auto [tw, th] = to;
  if (fw <= 0 || fh <= 0 || tw <= 0 || th <= 0 || runs.size() < size_t((fh + kBandRows - 1) / kBandRows))
    return {};
  const double scale = double(tw) * th / (double(fw) * fh), rows = double(fh) / th;
  std::vector<double> out(size_t((th + kBandRows - 1) / kBandRows), 0);
  for (size_t r = 0; r < out.size(); ++r) {
    // New rows [y0, y1), in old rows.
    const double y0 = double(r * kBandRows) * rows;
    const double y1 = double(std::min<int64_t>(int64_t(r + 1) * kBandRows, th)) * rows;
    double sum = 0;
    bool measured = true;
    for (size_t u = size_t(y0) / kBandRows; u < runs.size() && double(u * kBandRows) < y1; ++u) {
      const double u0 = double(u * kBandRows), u1 = std::min(double((u + 1) * kBandRows), double(fh));
      const double overlap = std::min(y1, u1) - std::max(y0, u0);
      if (overlap <= 0) continue;
      measured = measured && runs[u] > 0;
      sum += runs[u] * overlap / (u1 - u0);
    }
    out[r] = measured ? sum * scale : 0;
  }
  return out;
}

FramePlan plan_frame(const Renderer::Footprints& fp, PixelRect area,
                     BrickHistory& history, Holdings& holdings, double threshold) {
  const int bricks = int(fp.rect.size()), workers = holdings.workers;
  FramePlan plan = plan_order(fp, history);
  plan.regions = composition_regions(area, workers);
  const std::vector<double> cost = estimated_costs(fp, plan, history);
  std::vector<BrickDemand> demand(bricks);
  for (int b : fp.front_to_back) {
    const PixelRect& r = fp.rect[b];
    demand[b].cost = cost[b];
    for (int w = 0; w < workers; ++w)
      if (!intersect(r, plan.regions[w]).empty()) demand[b].compositors.push_back(w);
    demand[b].anywhere = plan.level[b] > 0;
    if (demand[b].anywhere && history.level[b] == plan.level[b]) demand[b].reader = history.reader[b];
  }
  plan.assignment = balance_load(demand, holdings, threshold);
  for (int b = 0; b < bricks; ++b) {
    const bool coarse = plan.level[b] > 0 && plan.assignment.worker[b] >= 0;
    history.reader[b] = coarse ? plan.assignment.worker[b] : -1;
    history.level[b] = coarse ? plan.level[b] : 0;
  }
  plan.projects.assign(workers, {});
  for (int b = 0; b < bricks; ++b)
    if (plan.assignment.worker[b] >= 0) plan.projects[plan.assignment.worker[b]].push_back(b);
  return plan;
}

std::vector<TilePiece> split_tile(const BrickTile& tile, const std::vector<PixelRect>& regions,
                                  Mode mode) {
  std::vector<TilePiece> pieces(regions.size());
  const PixelRect& t = tile.rect;
  for (size_t w = 0; w < regions.size(); ++w) {
    PixelRect r = intersect(t, regions[w]);
    if (r.empty()) continue;
    // Trim to the pixels that carry something.
    PixelRect used{r.x1, r.y1, r.x0, r.y0};
    for (int y = r.y0; y < r.y1; ++y)
      for (int x = r.x0; x < r.x1; ++x)
        if (tile.pixels[size_t(y - t.y0) * t.width() + (x - t.x0)].a > 0) {
          used.x0 = std::min(used.x0, x), used.x1 = std::max(used.x1, x + 1);
          used.y0 = std::min(used.y0, y), used.y1 = std::max(used.y1, y + 1);
        }
    if (used.empty()) continue;
    TilePiece& p = pieces[w];
    p.brick = tile.brick;
    p.rect = used;
    p.rgba.reserve(size_t(used.width()) * used.height() * 4);
    for (int y = used.y0; y < used.y1; ++y)
      append_halves(&tile.pixels[size_t(y - t.y0) * t.width() + (used.x0 - t.x0)],
                    size_t(used.width()), mode, p.rgba);
  }
  return pieces;
}

BrickTile decode_piece(const TilePiece& p, Mode mode) {
  BrickTile t;
  t.brick = p.brick;
  t.rect = p.rect;
  t.pixels.resize(p.rgba.size() / 4);
  read_halves(p.rgba.data(), t.pixels.size(), mode, t.pixels.data());
  return t;
}

ImageRGBA composite_region(const std::vector<BrickTile>& own, const std::vector<TilePiece>& pieces,
                           const FramePlan& plan, int worker, Mode mode, int threads) {
  std::vector<BrickTile> received;
  received.reserve(pieces.size());
  for (const TilePiece& p : pieces) received.push_back(decode_piece(p, mode));
  std::vector<const BrickTile*> order;
  for (const BrickTile& t : own) order.push_back(&t);
  for (const BrickTile& t : received) order.push_back(&t);
  std::sort(order.begin(), order.end(), [&](const BrickTile* a, const BrickTile* b) {
    return plan.rank[a->brick] < plan.rank[b->brick];
  });
  const PixelRect& region = plan.regions[worker];
  ImageRGBA image;
  image.resize(region.width(), region.height());
  composite_tiles(order, region, mode, image, threads);
  return image;
}

void halves_to_rgb8(const std::vector<uint16_t>& halves, const PixelRect& r, Image8& frame) {
  RA_CHECK(halves.size() == size_t(r.width()) * r.height() * 4);
  RA_CHECK(r.x0 >= 0 && r.y0 >= 0 && r.x1 <= frame.width && r.y1 <= frame.height);
  // Every half's 8-bit value, as to_rgb8 quantizes it: one lookup per channel.
  static const std::vector<uint8_t> table = [] {
    std::vector<uint8_t> t(65536);
    for (uint32_t h = 0; h < 65536; ++h)
      t[h] = uint8_t(std::clamp(from_half(uint16_t(h)), 0.f, 1.f) * 255.f + 0.5f);
    return t;
  }();
  const uint8_t* q = table.data();
#pragma omp parallel for schedule(static)
  for (int y = r.y0; y < r.y1; ++y) {
    const uint16_t* src = &halves[size_t(y - r.y0) * r.width() * 4];
    uint8_t* dst = &frame.rgb[(size_t(y) * frame.width + r.x0) * 3];
    for (int x = 0; x < r.width(); ++x, src += 4, dst += 3) {
      dst[0] = q[src[0]];
      dst[1] = q[src[1]];
      dst[2] = q[src[2]];
    }
  }
}

std::string band_rgb8(const ImageRGBA& band, int threads) {
  std::string out(band.pixels.size() * 3, '\0');
  const Rgba* src = band.pixels.data();
  uint8_t* dst = reinterpret_cast<uint8_t*>(out.data());
  const int64_t n = int64_t(band.pixels.size());
#pragma omp parallel for schedule(static) num_threads(threads > 0 ? threads : omp_get_max_threads())
  for (int64_t i = 0; i < n; ++i) {
    dst[3 * i + 0] = to_8bit(src[i].r);
    dst[3 * i + 1] = to_8bit(src[i].g);
    dst[3 * i + 2] = to_8bit(src[i].b);
  }
  return out;
}

void rgb8_into(const uint8_t* rgb8, const PixelRect& r, Image8& frame) {
  RA_CHECK(r.x0 >= 0 && r.y0 >= 0 && r.x1 <= frame.width && r.y1 <= frame.height);
  for (int y = r.y0; y < r.y1; ++y)
    std::memcpy(&frame.rgb[(size_t(y) * frame.width + r.x0) * 3],
                &rgb8[size_t(y - r.y0) * r.width() * 3], size_t(r.width()) * 3);
}

void assemble(const std::vector<ImageRGBA>& region_images, const std::vector<PixelRect>& regions,
              ImageRGBA& frame) {
  for (size_t w = 0; w < regions.size(); ++w) {
    const PixelRect& r = regions[w];
    for (int y = r.y0; y < r.y1; ++y)
      std::memcpy(&frame.at(r.x0, y), &region_images[w].at(0, y - r.y0),
                  sizeof(Rgba) * size_t(r.width()));
  }
}

}  // namespace ra
