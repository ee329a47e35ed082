// The renderer: one frame of a bricked volume from a camera, with a choice of parallel partition
// (thesis chapter 5) and per-frame statistics. It keeps last frame's measured costs (frame
// coherence, §2.1.5) to order this frame's work queues and to place the bisection cuts.
#pragma once

#include <algorithm>
#include <array>
#include <atomic>
#include <cstdint>
#include <string>
#include <vector>

#include "bricks.h"
#include "camera.h"
#include "image.h"
#include "packet.h"
#include "raycast.h"
#include "transfer_function.h"

namespace ra {

enum class Partition {
  image_tiled,     // screen tiles on a queue sorted by last frame's cost; rays cross all bricks
  object_blocked,  // bricks on a cost-sorted queue, each projected into a tile, tiles composited
  bisection,       // one screen region per thread from recursive cuts balanced by measured cost
};
const char* partition_name(Partition p);
bool parse_partition(const std::string& name, Partition& p);

// How a sample's value comes from the voxels around it.
enum class Filter {
  linear,  // trilinear: the 8 corners of its cell
  // The tricubic B-spline of the 4x4x4 voxels around it (OSPRay's and VTK's cubic filter): a
  // smooth field, whose gradients shade without facets and which shows a volume of thick slices
  // without steps at them; it blurs by about half a voxel (it does not pass through the voxels'
  // values). 8 times the reads: a still frame's option, on the scalar kernel.
  tricubic,
};
const char* filter_name(Filter f);
bool parse_filter(const std::string& name, Filter& f);

// A screen rectangle in pixels, half-open.
struct PixelRect {
  int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  bool empty() const { return x0 >= x1 || y0 >= y1; }
  int width() const { return x1 - x0; }
  int height() const { return y1 - y0; }
  bool operator==(const PixelRect&) const = default;
};

struct RenderSettings {
  int width = 800, height = 600;
  float step = 1;          // sample distance in voxels (of the smallest spacing)
  float ert = 0.98f;       // early ray termination opacity; 1 turns it off
  bool shading = false;
  Mode mode = Mode::composite;
  Partition partition = Partition::object_blocked;
  int resolution_level = 0;  // dynamic resolution, 0 = full everywhere
  int threads = 0;           // 0: all OpenMP threads
  // Pixels per side of an image tile (image-tiled and bisection cells). 32: the MRI at 800x600
  // on 2 threads took 0.92x the time of 16 (and as the packets' squares are 16, the same rays
  // march together, to the same picture).
  int tile_size = 32;
  bool skip_empty = true;    // skip bricks and macrocells the transfer function hides
  Filter filter = Filter::linear;  // label maps are never filtered: a sample is one of the ids
  bool packets = true;       // SIMD packets of 16 rays where the CPU has AVX-512 or AVX2 (composite)
  // The object partition reads each brick whole into L2 before its rays march. Off: the rays
  // fetch what they touch. Same picture.
  bool prefetch = true;
  ClipPlane clip;            // none by default
  ClipBox clip_box;          // none by default; with a clip plane, both cut
  // Sample far bricks from coarser levels (BrickedVolume::level, thesis §8.1): fewer samples
  // and bytes where rays are farther apart than voxels, at a small cost in detail. Off: the
  // exact image.
  bool multiresolution = false;
  // The part of the image rendered, inside it; {} (all zero): the whole image. A cluster
  // renders a costly frame as a sequence of windows, each a strip of rows, so other requests
  // take turns between them, and with the image partition gives each worker a window of its
  // own. The pixels inside are those of the whole frame. render() takes a window with the
  // object partition only, render_window() with the image partitions.
  PixelRect window;
  // Jittered sampling: n > 0 offsets each ray's samples by a fraction of the step that varies
  // from pixel to pixel (interleaved gradient noise) and with n (the golden ratio's sequence), so
  // the sampling's grain becomes fine noise, and the mean of frames 1..N converges to the picture
  // of a finer step. 0: every ray samples at whole steps from the eye. The same n, the same picture.
  int jitter = 0;
};

// Frames of an accumulation at most (the frames 1..N of RenderSettings::jitter, averaged).
constexpr int kMaxAccumulate = 64;

// What validate(RenderSettings) accepts; `rendasunder-render --print-defaults` tells the gateway
// and the client, so nobody copies them.
constexpr int kMaxImageSide = 16384;
constexpr float kMinStep = 0.01f, kMaxStep = 100;  // voxels; early termination is in (0, 1]

Status validate(const RenderSettings& s);

struct FrameStats {
  double ms = 0;              // wall time of the frame
  int64_t rays = 0;           // rays cast (pixels with a ray, after dynamic resolution)
  int64_t samples = 0;        // samples taken
  int64_t samples_skipped = 0;  // samples known transparent from their macrocell, not taken
  double ns_per_sample = 0;   // thread time per sample: ms * threads / samples
  int bricks_rendered = 0;    // bricks that took at least one sample
  int bricks_skipped = 0;     // bricks skipped because the transfer function hides them
  int bricks_clipped = 0;     // bricks outside the clip box, left out of the work queues
  int bricks_culled = 0;      // the rest: outside the view
  double load_balance = 1;    // mean / max of thread busy time (§5.5)
  int threads = 1;
  std::vector<double> thread_busy_ms;
  std::vector<double> brick_cost_ns;  // measured cost of each brick this frame
  // Image partitions: the measured thread time of each row of the window (its screen tiles'
  // time, spread over their rows), row 0 the window's first (render_window: the one asked for).
  std::vector<double> row_cost_ns;
};

inline bool contains(const PixelRect& outer, const PixelRect& r) {
  return r.x0 >= outer.x0 && r.y0 >= outer.y0 && r.x1 <= outer.x1 && r.y1 <= outer.y1;
}
inline PixelRect intersect(const PixelRect& a, const PixelRect& b) {
  return {std::max(a.x0, b.x0), std::max(a.y0, b.y0), std::min(a.x1, b.x1), std::min(a.y1, b.y1)};
}

// A brick projected by the object partition: premultiplied RGBA over its screen footprint. The
// cluster moves these between workers; compositing them front to back gives the frame.
struct BrickTile {
  int brick = -1;
  PixelRect rect;
  std::vector<Rgba> pixels;  // rect.width() x rect.height(), row-major
  double cost_ns = 0;        // measured cost of projecting it
  int64_t samples = 0;
};

// "Over" of tiles given front to back into `image`, which covers `region` of the screen (its size
// is the region's) and is overwritten. MIP keeps the largest value instead. Parallel over rows.
void composite_tiles(const std::vector<const BrickTile*>& front_to_back, PixelRect region,
                     Mode mode, ImageRGBA& image, int threads = 0);

class Renderer {
 public:
  explicit Renderer(const BrickedVolume& volume) : volume_(volume) {}

  // Renders premultiplied RGBA (before any background) into image; bad cameras and settings get
  // an error naming the problem.
  Result<FrameStats> render(const Camera& camera, const TransferFunction& tf, const RenderSettings& s,
                    ImageRGBA& image);
  // The mean of `frames` jittered frames (jitter 1..frames; one frame: render() as it is): a still
  // frame without the sampling's grain. Its statistics are the frames' sums.
  Result<FrameStats> render_accumulated(const Camera& camera, const TransferFunction& tf,
                                        RenderSettings s, int frames, ImageRGBA& image);

  const BrickedVolume& volume() const { return volume_; }

  // The pieces of a frame for a cluster (object partition across workers):
  // Each brick's screen footprint for this camera, empty for bricks hidden by the transfer
  // function or outside the view, and the non-empty ones in front-to-back order.
  struct Footprints {
    std::vector<PixelRect> rect;
    std::vector<int> front_to_back;
    std::vector<uint8_t> level;  // the level each brick is sampled from (see levels())
  };
  Result<Footprints> footprints(const Camera& camera, const TransferFunction& tf,
                                const RenderSettings& s);
  // The projection step for `bricks` only: one tile for each that took a sample, in `tiles`.
  // The pixel buffers of the tiles `tiles` holds on entry (the last projection's) are reused for
  // the same bricks, so a frame's tiles do not take fresh pages every frame. `cancel`, when given and set (from
  // another thread), ends it within a few rows of packets, with an error.
  Result<FrameStats> project(const Camera& camera, const TransferFunction& tf,
                             const RenderSettings& s, const std::vector<int>& bricks,
                             std::vector<BrickTile>& tiles,
                             const std::atomic<bool>* cancel = nullptr);
  // The image partition's step for a cluster (each worker holds every brick): the rays of
  // s.window, each across all the bricks it meets with early termination, finished (MIP
  // colouring, dynamic-resolution upsampling from the rays just around the window too), into
  // `image` of the window's size. The pixels are render()'s in that window. The bricks whose
  // footprint meets the traced rays must be loaded at their levels; the others need not be.
  // `cancel` as for project().
  Result<FrameStats> render_window(const Camera& camera, const TransferFunction& tf,
                                   const RenderSettings& s, ImageRGBA& image,
                                   const std::atomic<bool>* cancel = nullptr);
  // The last step, on the assembled frame: MIP colouring and dynamic-resolution upsampling.
  void finish(const TransferFunction& tf, const RenderSettings& s, ImageRGBA& image);
  // The level each brick is sampled from (all 0 without multiresolution, or for a label map):
  // a cluster worker loads these bricks of those levels before project().
  std::vector<uint8_t> levels(const Camera& camera, const TransferFunction& tf,
                              const RenderSettings& s) const;

 private:
  struct Frame;  // per-frame constants, see renderer.cpp
  struct Rect { int x0, y0, x1, y1; };  // in cells, half-open

  template <class T, int G, Mode M>
  void render_image_order(const Frame& f, ImageRGBA& image, FrameStats& stats);
  template <class T, int G, Mode M>
  void project_queue(const Frame& f, const std::vector<int>& queue, FrameStats& stats);
  // Calls fn.template operator()<T, G, M>() for the frame's voxel type and kernel (G: its
  // SampleUse bits).
  template <class F>
  void with_kernel(const Frame& f, F&& fn);
  // rays: also make the rays and the kernel's tables (not needed for footprints alone); only:
  // the bricks the frame projects, if not all (rays are made where their footprints are).
  Status begin(const Camera& camera, const TransferFunction& tf, const RenderSettings& s,
               Frame& f, FrameStats& stats, bool rays = true,
               const std::vector<int>* only = nullptr);
  template <class T>
  // rays: the ray of pixel (r.x0, r.y0), those of the rectangle's other pixels at `ray_stride`.
  PacketCount march_region(const Frame& f, int brick, PixelRect r, Rgba* acc, int stride,
                           const Ray* rays, int ray_stride) const;
  std::vector<uint8_t> levels(const View& view, int count) const;
  void find_footprints(const Frame& f);
  void make_ray_mask(const RenderSettings& s);
  void update_occupancy(int level, const SampleTable& table, bool skip_empty, int threads);
  void sort_front_to_back(const Frame& f, std::vector<int>& order) const;
  void bisect(Rect r, int parts, std::vector<Rect>& out) const;

  const BrickedVolume& volume_;
  std::vector<double> brick_cost_;  // last frame's measured cost per brick, ns
  std::vector<double> cell_cost_;   // last frame's measured cost per screen cell, ns
  int cells_x_ = 0, cells_y_ = 0;
  std::vector<BrickTile> tiles_;    // one per brick, reused across frames
  ImageRGBA window_scratch_;        // render_window's grown window, reused
  std::vector<PixelRect> footprints_;  // this frame's screen footprint of each brick
  // Dynamic resolution's ray mask, per pixel and per 4x4 block of pixels (bit i: pixel
  // (i % 4, i / 4) of the block), kept while the image size and level stay.
  std::vector<uint8_t> cast_;
  std::vector<uint16_t> block_cast_;
  std::array<int, 3> cast_key_{};   // width, height, level they were made for
  std::vector<Ray> rays_;           // per-pixel rays of the object partition, over the window
  // Per resolution level, what the packet kernel reads.
  struct LevelState {
    std::vector<uint16_t> half_table;  // the level's sample table in half precision
    std::vector<uint8_t> occupancy;    // per macrocell: shows something under the transfer function
    std::vector<uint8_t> dense;        // per brick: no empty macrocell
    std::vector<int> occupancy_key;    // the table visibility occupancy was made for
    uint64_t ranges_version = ~uint64_t(0);  // and the level's value ranges
  };
  std::vector<LevelState> level_state_;
};

}  // namespace ra
