// One frame across a cluster, with the transport left out (IceT's injected communicator): the
// coordinator's plan, the tiles that travel between workers, each worker's composition of its
// region. The ZeroMQ processes call these; the tests run them in one process.
#pragma once

#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

#include "load_balancer.h"
#include "renderer.h"

namespace ra {

// The most samples a frame can take, before it is planned: its rays (dynamic resolution's share
// of the pixels) times the samples of a ray through the volume's whole diagonal at its step, a
// tricubic sample counted as the 8 trilinear ones whose voxels it reads. A coordinator refuses a
// frame above its limit, so one request cannot hold the cluster for long, and cuts a costly one
// into strips by it.
double frame_samples_bound(const BrickedVolume& volume, const RenderSettings& s);

// The image partition for composition: one horizontal band of `area`'s rows per worker.
std::vector<PixelRect> composition_regions(PixelRect area, int workers);

// What the coordinator decides for one frame.
struct FramePlan {
  // object_blocked: workers project bricks and composite regions from each other's tiles;
  // image_tiled: each worker traces the rays of its region across every brick (see
  // plan_image_frame).
  Partition partition = Partition::object_blocked;
  bool by_image() const { return partition != Partition::object_blocked; }
  std::vector<PixelRect> regions;  // regions[w]: the screen part worker w composites (or traces)
  std::vector<int> front_to_back;  // visibility order of the bricks with a footprint
  std::vector<int> rank;           // rank[b]: position of brick b in front_to_back, -1 if none
  Assignment assignment;           // who projects which brick, transfers, evictions
  std::vector<std::vector<int>> projects;  // projects[w]: bricks worker w projects
  std::vector<uint8_t> level;      // level[b]: the resolution level brick b is sampled from
};

// A brick's measured cost in full-resolution terms: level k takes 2^k times the step, so half
// the samples per level on the same rays. BrickHistory::cost is in these terms.
inline double full_resolution_cost(double ns, int level) { return std::ldexp(ns, level); }

// What the frames before tell the planner about each brick.
struct BrickHistory {
  std::vector<double> cost;     // the last measured cost, full-resolution terms; 0: never measured
  std::vector<int> reader;      // the worker that last projected it from a coarser level, -1: none
  std::vector<uint8_t> level;   // that level (a worker keeps the brick while its level holds)
  // The image partition's: the measured time of each run of kBandRows rows of the screen, the
  // last time it was rendered at `run_frame`'s size (width, height); 0: not measured.
  std::vector<double> run_cost;
  std::pair<int, int> run_frame{0, 0};
};

// The coordinator's plan (§6.2): footprints and visibility order, regions, each brick's estimated
// cost (last frame's measured cost at this frame's level where there is one, else its
// footprint's area at the measured bricks' time per pixel), and the three-tier assignment.
// `holdings` is updated with the planned transfers and evictions. Bricks sampled from a coarser
// level move nowhere: every worker reads those from the brick store, and the one that read a
// brick at this level last keeps it while the balance allows; `history` records the readers.
// `area` is the part of the image rendered: all of it, or the strip of a frame in strips.
FramePlan plan_frame(const Renderer::Footprints& footprints, PixelRect area,
                     BrickHistory& history, Holdings& holdings, double threshold);

// What the object partition's tiles take in each worker at once, in bytes (an RGBA pixel of 16):
// the tiles of the bricks it projects, and the pieces of the others' tiles that fall in its
// region, which it keeps until it composites. Both are the bricks' footprints within `area`, so
// a close view (every brick covering much of the screen) takes many frames' worth: a 384^3
// volume in bricks of edge 56 at 160x120, 27-42 frames in each of 3 workers.
std::vector<int64_t> tile_bytes(const Renderer::Footprints& footprints, const FramePlan& plan,
                                PixelRect area);

// The fewest strips of `area`'s rows (as composition_regions cuts them), at most
// kMaxTileStrips and its height, in which no worker's tile_bytes, with the bricks assigned as in
// `plan`, exceed `bound`; 0 if no such number does. A strip's own plan may assign differently,
// so the caller keeps a margin in `bound`.
constexpr int kMaxTileStrips = 64;
int tile_strips(const Renderer::Footprints& footprints, const FramePlan& plan, PixelRect area,
                int64_t bound);

// Whether every worker holds every brick the frame samples at full resolution (coarser levels
// come from the brick store, which every worker reads): then any worker can trace a ray across
// all the bricks, and the frame may be partitioned by image (chapter 6's image partition with
// the dataset replicated).
bool replicated(const Renderer::Footprints& footprints, const Holdings& holdings);

// The image partition's plan: one band of `area`'s rows per worker, cut where the cost reaches
// equal shares, so the bands balance as the thesis' recursive bisection does (Fig. 6.2), from
// last frame's measured costs: each run's measured time (history.run_cost, when every run of the
// area has one), else each brick's estimated cost (as plan_frame's) spread over its footprint. projects[w]: the bricks whose footprint meets band w or the rays
// around it that a reduced frame's upsampling takes (kMaxStride), which worker w loads; no
// brick moves. Rays end by early termination across bricks, no tile goes between
// workers and nothing is composited, so a frame costs what one process's costs, split.
// Bands are cut at multiples of kBandRows rows from the top of the screen, where the packet
// kernel's squares of rays end (with fewer such runs than workers, the later bands are empty).
constexpr int kBandRows = 16;
FramePlan plan_image_frame(const Renderer::Footprints& footprints, PixelRect area,
                           BrickHistory& history, int workers);

// Run costs measured at frames of size `from` (width, height) as a frame of size `to` would
// have them: the same view at another size (a stop after moving frames, which are smaller) costs
// the same along the screen's height, in proportion to its pixels. Each new run takes the old
// runs' costs over the same fraction of the height; a new run over an old one not measured (0)
// is not measured either.
std::vector<double> resample_runs(const std::vector<double>& runs, std::pair<int, int> from,
                                  std::pair<int, int> to);

// A piece of a tile as it travels to a compositing worker: its non-empty part within one
// region, premultiplied RGBA in half precision (8 bytes a pixel: compositing 500 of them shows no
// banding at 8 bits).
struct TilePiece {
  int brick = -1;
  PixelRect rect;
  std::vector<uint16_t> rgba;  // 4 halves per pixel, row-major over rect
};

// Cuts a projected tile into the pieces each region needs (pieces[w] for region w; empty where
// the tile has nothing in it). Pixels with zero opacity at the edges are trimmed away. MIP tiles
// carry their maximum value in two halves (value and remainder), exact to about 22 bits.
std::vector<TilePiece> split_tile(const BrickTile& tile, const std::vector<PixelRect>& regions,
                                  Mode mode);
BrickTile decode_piece(const TilePiece& piece, Mode mode);

// A composited region on its way to the coordinator, in the same half precision; decode checks
// the size against image, which must already have the region's size.
std::vector<uint16_t> encode_region(const ImageRGBA& image, Mode mode);
Status decode_region(const std::vector<uint16_t>& halves, Mode mode, ImageRGBA& image);
// The same into `rect` of a larger frame, whose size the halves must match.
void decode_region_into(const std::vector<uint16_t>& halves, const PixelRect& rect, Mode mode,
                        ImageRGBA& frame);

// A compositing worker's step: its region from its own projected tiles, as they are, and the
// pieces the others sent it, front to back by rank.
ImageRGBA composite_region(const std::vector<BrickTile>& own, const std::vector<TilePiece>& pieces,
                           const FramePlan& plan, int worker, Mode mode, int threads = 0);

// The coordinator's last step: regions into one frame (then Renderer::finish).
// The coordinator's fast path for a composite frame at full density (nothing left to finish):
// a region's half-precision pixels straight into the 8-bit frame over a black background, the
// same bytes as decode_region, assemble and to_rgb8 give. The region must fit the frame.
void halves_to_rgb8(const std::vector<uint16_t>& halves, const PixelRect& region, Image8& frame);
// The image partition's band of a frame that is not summed: its finished pixels in the frame's
// own 8 bits over a black background (to_rgb8's bytes), and those into the frame's `region`.
std::string band_rgb8(const ImageRGBA& band, int threads = 0);  // threads 0: all
// 8-bit RGB pixels, row-major over `region`, into the frame.
void rgb8_into(const uint8_t* rgb8, const PixelRect& region, Image8& frame);

void assemble(const std::vector<ImageRGBA>& region_images, const std::vector<PixelRect>& regions,
              ImageRGBA& frame);

}  // namespace ra
