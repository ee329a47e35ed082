// rendasunder-render: renders a volume from the command line, one picture or a suite of frames.
// Parses options into one struct and calls the core library; all logic lives there.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "bricks.h"
#include "flight_path.h"
#include "codec.h"
#include "dynamic_resolution.h"
#include "curve.h"
#include "renderer.h"

#include <zmq.hpp>

namespace {

const char* kUsage = R"(usage: rendasunder-render INPUT [CAMERA] [OPTIONS] (--out FILE | --suite NAME)

input (one of):
  --meta PATH/meta.json              a dataset: raw (the ../shared/data format) or a brick store
  --coordinator tcp://HOST:PORT --dataset ID [--timeout S] [--curve-key FILE]
                                     through a running cluster, which describes the dataset
                                     (no local copy needed); --timeout: per answer (60)
  --coordinator tcp://HOST:PORT --list-datasets
                                     print the datasets the cluster serves, one a line:
                                     id, dims, bits, name (tab-separated)
  --raw FILE --dims X Y Z [--bits 8|16] [--spacing SX SY SZ]
  --synthetic KIND:N|KIND:XxYxZ      blobs, sphere, cube, ramp, labels, empty (deterministic)
camera (world units; voxel (i,j,k) is at (i*sx, j*sy, k*sz)):
  --eye X Y Z --center X Y Z --up X Y Z [--fov DEG]
  --orbit AZIMUTH ELEVATION DISTANCE around the volume centre, DISTANCE in half diagonals
  --orientation RAS|LPS|...          the volume's anatomical axes (meta.json's orientation.axes):
                                     --orbit turns about superior from anterior towards left, and
                                     without it the first view is the anterior one, superior up
  --ortho HEIGHT                     orthographic, HEIGHT world units tall
  --near D                           near clipping plane distance (default 0)
rendering:
  --size WxH (800x600)  --step VOXELS (1)  --threads N (all)  --ert OPACITY (0.98; 1 = off)
  --partition image-tiled|object-blocked|bisection (image-tiled)
  --bricks auto|EDGE|whole (auto)  --tile-size PIXELS (32)  --no-skip-empty
  --no-packets                       scalar kernel only (the reference for the SIMD packets)
  --no-prefetch                      leave each brick to its rays (the object partition reads
                                     it whole into L2 before they march, by default)
  --multires                         sample far bricks from coarser levels (rays farther apart
                                     than voxels); the bricks' edge must be even
  --shading  --mode composite|mip  --resolution-level 0..3  --background R G B (0..1)
  --filter linear|tricubic           trilinear (default), or the tricubic B-spline: smooth
                                     surfaces and no steps at thick slices, 8x the reads
  --clip NX NY NZ OFFSET             keep only the world points p with dot(N, p) <= OFFSET
  --clip-box X0 Y0 Z0 X1 Y1 Z1       keep only the world points inside the box (with --clip too)
  --tf PRESET|FILE.json              grayscale, bone, hot, viridis, cool-warm, labels
                                     (labels for a label map, else grayscale)
  --print-presets BITS               print every preset for BITS-bit data as one JSON object
  --print-defaults                   print the limits and defaults other programs share, as JSON
output:
  --out FILE.png|.ppm|.jpg           one frame (with --suite: a pattern such as f%03d.png)
  --quality Q                        JPEG quality (90)
  --suite axisorbit|typicalview|FILE.json [--frames K]   K frames spread over the suite
  --repeat N                         render each frame N times, back to back (for timing; through
                                     a cluster too, one request after another)
  --jitter N                         jittered sampling, frame N of a sequence (0: none)
  --accumulate N                     the mean of N jittered frames (1..64): no sampling grain
  --stats                            one JSON line of statistics per frame on stdout
)";

struct Options {
  std::string meta, raw, synthetic;
  std::string coordinator, dataset;  // rendering through a cluster
  bool list_datasets = false;
  int timeout_s = 60;
  std::string curve_key;  // the cluster key, when the cluster uses CURVE
  ra::Dims dims{0, 0, 0};
  int bits = 8;
  ra::Vec3 spacing{1, 1, 1};
  std::optional<ra::Vec3> eye, center, up;
  std::optional<std::array<float, 3>> orbit;
  std::optional<std::string> orientation;  // anatomical axes code; none: the volume's own
  float fov = 30, ortho = 0, near = 0;
  // The core's defaults but the image partition: in one process the fastest on every volume
  // measured (bench/RESULTS.md, 2026-12-15), with the same picture. A cluster's workers always
  // project bricks.
  ra::RenderSettings render = [] {
    ra::RenderSettings s;
    s.partition = ra::Partition::image_tiled;
    return s;
  }();
  std::string bricks = "auto";
  ra::Vec3 background{0, 0, 0};
  std::string tf;  // empty: labels for a label map, grayscale otherwise
  std::string out, suite;
  int frames = 0, quality = 90, repeat = 1, accumulate = 1;
  bool stats = false;
};

[[noreturn]] void fail(const std::string& message, int code = 1) {
  std::fprintf(stderr, "rendasunder-render: error: %s\n", message.c_str());
  std::exit(code);
}

class Args {
 public:
  Args(int argc, char** argv) : argc_(argc), argv_(argv) {}
  bool done() const { return i_ >= argc_; }
  std::string next_flag() { return argv_[i_++]; }
  std::string value(const std::string& flag) {
    if (i_ >= argc_) fail(flag + " needs a value", 2);
    return argv_[i_++];
  }
  float number(const std::string& flag) {
    std::string v = value(flag);
    char* end = nullptr;
    float f = std::strtof(v.c_str(), &end);
    if (v.empty() || *end != '\0') fail(flag + ": '" + v + "' is not a number", 2);
    return f;  // NaN and infinity pass here; the camera and settings checks name them
  }
  int integer(const std::string& flag) {
    std::string v = value(flag);
    char* end = nullptr;
    long n = std::strtol(v.c_str(), &end, 10);
    if (v.empty() || *end != '\0' || n < INT32_MIN || n > INT32_MAX)
      fail(flag + ": '" + v + "' is not an integer", 2);
    return int(n);
  }
  ra::Vec3 vec3(const std::string& flag) {
    float x = number(flag), y = number(flag), z = number(flag);
    return {x, y, z};
  }

 private:
  int argc_, i_ = 1;
  char** argv_;
};

// What the gateway and the browser take from the core instead of copying: what validate()
// accepts, the settings' defaults, the first view and dynamic resolution's share of rays.
std::string defaults_json() {
  const ra::RenderSettings s;
  const ra::Orbit first;
  auto decimal = [](float x) {  // 0.01, not the float's 0.009999999776
    char text[32];
    std::snprintf(text, sizeof text, "%.7g", double(x));
    return std::strtod(text, nullptr);
  };
  nlohmann::json ray_share = nlohmann::json::array();
  for (int level = 0; level <= ra::kMaxResolutionLevel; ++level)
    ray_share.push_back(ra::ray_share(level));
  nlohmann::json doc = {
      {"limits",
       {{"image_side", ra::kMaxImageSide},
        {"step", {decimal(ra::kMinStep), decimal(ra::kMaxStep)}},
        {"ert", {0, 1}},  // 0 < ert <= 1
        {"resolution_level", ra::kMaxResolutionLevel},
        {"transfer_function_points", ra::kMaxTransferFunctionPoints},
        {"accumulate", ra::kMaxAccumulate}}},
      {"defaults",
       {{"width", s.width},
        {"height", s.height},
        {"step", decimal(s.step)},
        {"ert", decimal(s.ert)},
        {"orbit", {{"azimuth", decimal(first.azimuth)},
                   {"elevation", decimal(first.elevation)},
                   {"distance", decimal(first.distance)}}}}},
      {"ray_share", ray_share}};
  return doc.dump();
}

Options parse(int argc, char** argv) {
  Options o;
  Args a(argc, argv);
  if (a.done()) fail(std::string("no input given\n") + kUsage, 2);
  while (!a.done()) {
    std::string f = a.next_flag();
    if (f == "--help" || f == "-h") {
      std::fputs(kUsage, stdout);
      std::exit(0);
    }
    if (f == "--print-presets") {
      int bits = a.integer(f);
      if (bits != 8 && bits != 16) fail("--print-presets needs 8 or 16", 2);
      std::string out = "{";
      for (const auto& name : ra::transfer_function_presets())
        out += (out.size() > 1 ? ", \"" : "\"") + name + "\": " +
               ra::transfer_function_to_json(*ra::transfer_function_preset(name, (1 << bits) - 1));
      std::printf("%s}\n", out.c_str());
      std::exit(0);
    }
    if (f == "--print-defaults") {
      std::printf("%s\n", defaults_json().c_str());
      std::exit(0);
    }
    if (f == "--meta") o.meta = a.value(f);
    else if (f == "--coordinator") o.coordinator = a.value(f);
    else if (f == "--dataset") o.dataset = a.value(f);
    else if (f == "--list-datasets") o.list_datasets = true;
    else if (f == "--data") {  // older scripts pass it
      (void)a.value(f);
      std::fputs("rendasunder-render: note: --data is not needed: the coordinator describes the "
                 "dataset\n", stderr);
    }
    else if (f == "--timeout") o.timeout_s = a.integer(f);
    else if (f == "--curve-key") o.curve_key = a.value(f);
    else if (f == "--raw") o.raw = a.value(f);
    else if (f == "--synthetic") o.synthetic = a.value(f);
    else if (f == "--dims") o.dims = {a.integer(f), a.integer(f), a.integer(f)};
    else if (f == "--bits") o.bits = a.integer(f);
    else if (f == "--spacing") o.spacing = a.vec3(f);
    else if (f == "--eye") o.eye = a.vec3(f);
    else if (f == "--center") o.center = a.vec3(f);
    else if (f == "--up") o.up = a.vec3(f);
    else if (f == "--fov") o.fov = a.number(f);
    else if (f == "--ortho") {
      o.ortho = a.number(f);
      if (!(o.ortho > 0)) fail("--ortho height must be a positive number", 2);
    } else if (f == "--near") o.near = a.number(f);
    else if (f == "--orbit") o.orbit = {a.number(f), a.number(f), a.number(f)};
    else if (f == "--orientation") o.orientation = a.value(f);
    else if (f == "--size") {
      std::string v = a.value(f);
      int w = 0, h = 0;
      char tail = 0;
      if (std::sscanf(v.c_str(), "%dx%d%c", &w, &h, &tail) != 2)
        fail("--size must be WxH, e.g. 800x600, not '" + v + "'", 2);
      o.render.width = w;
      o.render.height = h;
    } else if (f == "--step") o.render.step = a.number(f);
    else if (f == "--threads") o.render.threads = a.integer(f);
    else if (f == "--ert") o.render.ert = a.number(f);
    else if (f == "--tile-size") o.render.tile_size = a.integer(f);
    else if (f == "--no-skip-empty") o.render.skip_empty = false;
    else if (f == "--no-packets") o.render.packets = false;
    else if (f == "--no-prefetch") o.render.prefetch = false;
    else if (f == "--multires") o.render.multiresolution = true;
    else if (f == "--shading") o.render.shading = true;
    else if (f == "--clip") {
      ra::Vec3 n = a.vec3(f);
      o.render.clip = {n, a.number(f)};
      if (!o.render.clip.enabled()) fail("--clip needs a non-zero normal", 2);
    }
    else if (f == "--clip-box") {
      ra::Vec3 lo = a.vec3(f), hi = a.vec3(f);
      o.render.clip_box = {true, lo, hi};
      if (ra::Status s = ra::validate(o.render.clip_box); !s.ok()) fail("--clip-box: " + s.message(), 2);
    }
    else if (f == "--resolution-level") o.render.resolution_level = a.integer(f);
    else if (f == "--partition") {
      std::string v = a.value(f);
      if (!ra::parse_partition(v, o.render.partition))
        fail("unknown partition '" + v + "' (image-tiled, object-blocked, bisection)", 2);
    } else if (f == "--filter") {
      std::string v = a.value(f);
      if (!ra::parse_filter(v, o.render.filter))
        fail("unknown filter '" + v + "' (linear, tricubic)", 2);
    } else if (f == "--mode") {
      std::string v = a.value(f);
      if (v == "composite") o.render.mode = ra::Mode::composite;
      else if (v == "mip") o.render.mode = ra::Mode::mip;
      else fail("unknown mode '" + v + "' (composite, mip)", 2);
    } else if (f == "--bricks") o.bricks = a.value(f);
    else if (f == "--background") {
      o.background = a.vec3(f);
      for (int i = 0; i < 3; ++i)
        if (!(o.background[i] >= 0 && o.background[i] <= 1))
          fail("--background components must be between 0 and 1", 2);
    } else if (f == "--tf") o.tf = a.value(f);
    else if (f == "--out") o.out = a.value(f);
    else if (f == "--quality") o.quality = a.integer(f);
    else if (f == "--suite") o.suite = a.value(f);
    else if (f == "--frames") o.frames = a.integer(f);
    else if (f == "--repeat") o.repeat = a.integer(f);
    else if (f == "--jitter") o.render.jitter = a.integer(f);
    else if (f == "--accumulate") o.accumulate = a.integer(f);
    else if (f == "--stats") o.stats = true;
    else fail("unknown option '" + f + "' (see --help)", 2);
  }
  int inputs = !o.meta.empty() + !o.raw.empty() + !o.synthetic.empty() + !o.coordinator.empty();
  if (inputs != 1) fail("give exactly one input: --meta, --raw, --synthetic or --coordinator", 2);
  if (o.list_datasets && o.coordinator.empty())
    fail("--list-datasets asks a cluster: give --coordinator tcp://HOST:PORT", 2);
  if (!o.coordinator.empty() && o.dataset.empty() && !o.list_datasets)
    fail("--coordinator needs --dataset ID (or --list-datasets)", 2);
  if (o.timeout_s < 1) fail("--timeout must be at least 1 second", 2);
  if (!o.raw.empty() && o.dims[0] == 0) fail("--raw needs --dims X Y Z", 2);
  if (o.suite.empty() && o.out.empty() && !o.list_datasets)
    fail("nothing to do: give --out FILE or --suite NAME", 2);
  if (!o.suite.empty() && !o.out.empty() && o.out.find('%') == std::string::npos)
    fail("with --suite, --out must be a pattern with a frame number, e.g. frame%03d.png", 2);
  if (o.frames < 0) fail("--frames must not be negative", 2);
  if (o.repeat < 1) fail("--repeat must be at least 1", 2);
  if (o.accumulate < 1 || o.accumulate > ra::kMaxAccumulate)
    fail("--accumulate must be 1.." + std::to_string(ra::kMaxAccumulate), 2);
  if (o.quality < 1 || o.quality > 100) fail("--quality must be between 1 and 100", 2);
  bool look = o.eye || o.center || o.up;
  if (look && !(o.eye && o.center && o.up)) fail("--eye, --center and --up go together", 2);
  if (look && o.orbit) fail("give either --eye/--center/--up or --orbit, not both", 2);
  if (look && o.orientation) fail("--orientation goes with --orbit, not with --eye/--center/--up", 2);
  return o;
}

ra::Volume load_volume(const Options& o) {
  ra::Result<ra::Volume> v = !o.meta.empty()  ? ra::load_meta(o.meta)
                             : !o.raw.empty() ? ra::load_raw(o.raw, o.dims, o.bits, o.spacing)
                                              : ra::make_synthetic(o.synthetic);
  if (!v.ok()) fail(v.message());
  return std::move(*v);
}

int brick_edge(const Options& o, int bits, const ra::Dims& dims) {
  if (o.bricks == "whole") return 0;
  if (o.bricks == "auto") {
    ra::AutoBrick a = ra::auto_brick_edge(bits);
    std::fprintf(stderr, "rendasunder-render: bricks: auto chose edge %d from L2 = %ld KiB\n",
                 a.edge, a.l2_bytes / 1024);
    return a.edge;
  }
  char* end = nullptr;
  long e = std::strtol(o.bricks.c_str(), &end, 10);
  if (o.bricks.empty() || *end != '\0' || e < 1 || e > 1 << 15)
    fail("--bricks must be auto, whole or an edge length in voxels, not '" + o.bricks + "'", 2);
  (void)dims;
  return int(e);
}

ra::TransferFunction transfer_function(const Options& o, int value_max, bool label_map = false) {
  const std::string name = !o.tf.empty() ? o.tf : label_map ? "labels" : "grayscale";
  bool file = name.size() > 5 && name.compare(name.size() - 5, 5, ".json") == 0;
  auto tf = file ? ra::load_transfer_function(name) : ra::transfer_function_preset(name, value_max);
  if (!tf.ok()) fail(tf.message());
  return *tf;
}

// The unit axis of the volume frame towards anatomical direction `letter` (one of LRPAIS) by an
// orientation code: for +x, +y, +z, one letter of each of L/R, P/A, I/S (server/ingest/FORMAT.md).
ra::Vec3 toward(const std::string& code, char letter) {
  static const std::string pairs[] = {"LR", "PA", "IS"};
  bool seen[3] = {false, false, false};
  ra::Vec3 v{0, 0, 0};
  for (size_t axis = 0; axis < 3 && code.size() == 3; ++axis)
    for (int p = 0; p < 3; ++p)
      if (pairs[p].find(code[axis]) != std::string::npos) {
        seen[p] = true;
        if (pairs[p].find(letter) != std::string::npos) v[int(axis)] = code[axis] == letter ? 1 : -1;
      }
  if (!(seen[0] && seen[1] && seen[2]))
    fail("--orientation must be 3 letters, one of each of L/R, P/A, I/S (such as RAS), not '" +
         code + "'", 2);
  return v;
}

std::vector<ra::Camera> cameras(const Options& o, const ra::VolumeBox& box) {
  if (!o.suite.empty()) {
    bool file = o.suite.find('/') != std::string::npos || o.suite.find(".json") != std::string::npos;
    std::string path = file ? o.suite : ra::flight_path_dir() + "/" + o.suite + ".json";
    auto fp = ra::load_flight_path(path, box);
    if (!fp.ok()) fail(file ? fp.message() : "unknown suite '" + o.suite + "': " + fp.message());
    const auto& k = fp->keyframes;
    std::vector<ra::Camera> out;
    size_t n = o.frames > 0 ? std::min(size_t(o.frames), k.size()) : k.size();
    for (size_t i = 0; i < n; ++i) {
      size_t j = n == 1 ? 0 : i * (k.size() - 1) / (n - 1);
      ra::Camera c = k[j].camera;
      if (o.ortho > 0) c.ortho_height = o.ortho;
      c.near = o.near;
      out.push_back(c);
    }
    return out;
  }
  ra::Camera c;
  if (o.eye) {
    c.eye = *o.eye;
    c.center = *o.center;
    c.up = *o.up;
    c.fov_deg = o.fov;
  } else {
    const ra::Orbit first;
    if (!o.orientation) {
      auto [az, el, dist] = o.orbit.value_or(std::array<float, 3>{first.azimuth, first.elevation, first.distance});
      c = ra::orbit_camera(box, az, el, dist, o.fov);
    } else {  // the gateway's first view of an oriented dataset: the anterior one
      auto [az, el, dist] = o.orbit.value_or(std::array<float, 3>{0, 0, first.distance});
      const std::string& code = *o.orientation;
      c = ra::orbit_camera(box, az, el, dist, o.fov, toward(code, 'A'), toward(code, 'S'),
                           toward(code, 'L'));
    }
  }
  c.ortho_height = o.ortho;
  c.near = o.near;
  if (ra::Status s = ra::validate(c); !s.ok()) fail(s.message());
  return {c};
}

std::string frame_path(const std::string& pattern, int frame) {
  if (pattern.find('%') == std::string::npos) return pattern;
  std::vector<char> buf(pattern.size() + 32);
  std::snprintf(buf.data(), buf.size(), pattern.c_str(), frame);
  return buf.data();
}

}  // namespace

nlohmann::json stats_json(size_t frame, const ra::FrameStats& s) {
  return {{"frame", frame},
          {"ms", s.ms},
          {"rays", s.rays},
          {"samples", s.samples},
          {"samples_skipped", s.samples_skipped},
          {"ns_per_sample", s.ns_per_sample},
          {"bricks_rendered", s.bricks_rendered},
          {"bricks_skipped", s.bricks_skipped},
          {"bricks_clipped", s.bricks_clipped},
          {"bricks_culled", s.bricks_culled},
          {"load_balance", s.load_balance},
          {"threads", s.threads},
          {"thread_busy_ms", s.thread_busy_ms}};
}

bool ends_with(const std::string& s, const char* tail) {
  std::string t(tail);
  return s.size() >= t.size() && s.compare(s.size() - t.size(), t.size(), t) == 0;
}

// The cluster's client socket: a request out, its answer back within --timeout, else an error.
class ClusterLink {
 public:
  explicit ClusterLink(const Options& o) : o_(o), socket_(ctx_, zmq::socket_type::dealer) {
    socket_.set(zmq::sockopt::linger, 0);
    if (!o.curve_key.empty()) {
      auto keys = ra::load_curve_keys(o.curve_key);
      if (!keys.ok()) fail(keys.message(), 2);
      ra::curve_client(socket_, *keys);
    }
    socket_.connect(o.coordinator);
  }
  zmq::message_t ask(const std::string& bytes) {
    (void)socket_.send(zmq::buffer(bytes), zmq::send_flags::none);
    zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
    if (zmq::poll(&item, 1, std::chrono::seconds(o_.timeout_s)) == 0)
      fail("no answer from the cluster at " + o_.coordinator + " within " +
           std::to_string(o_.timeout_s) + " s" +
           (o_.curve_key.empty() ? " (if it uses CURVE, pass its key with --curve-key FILE)"
                                 : " (is --curve-key the cluster's key?)"));
    zmq::message_t reply;
    (void)socket_.recv(reply, zmq::recv_flags::none);
    return reply;
  }

 private:
  const Options& o_;
  zmq::context_t ctx_;
  zmq::socket_t socket_;
};

// The cluster's answer to a DatasetQuery for `dataset` (empty: all it serves).
ra::DatasetReply ask_datasets(ClusterLink& link, const std::string& dataset) {
  constexpr uint64_t kQueryId = 1;
  zmq::message_t bytes = link.ask(ra::encode(ra::DatasetQuery{kQueryId, dataset}));
  auto reply = ra::decode_dataset_reply(
      std::string_view(static_cast<const char*>(bytes.data()), bytes.size()));
  if (!reply.ok()) fail("the cluster sent a malformed reply: " + reply.message());
  if (reply->error) {
    // A coordinator older than queries reads one as a FrameRequest without an id.
    const char* hint = reply->error->code == ra::ErrorCode::unknown_dataset
                           ? " (--list-datasets shows what it serves)"
                       : reply->request_id != kQueryId
                           ? " (the coordinator does not know dataset queries: is it older?)"
                           : "";
    fail((dataset.empty() ? "" : "dataset '" + dataset + "': ") + "cluster: " +
         ra::error_code_name(reply->error->code) + ": " + reply->error->message + hint);
  }
  return std::move(*reply);
}

// --list-datasets: one line a dataset, tab-separated: id, dims, bits, name.
int list_datasets(const Options& o) {
  ClusterLink link(o);
  ra::DatasetReply reply = ask_datasets(link, "");
  for (const ra::ServedDataset& d : reply.datasets)
    std::printf("%s\t%dx%dx%d\t%d\t%s\n", d.id.c_str(), d.dims[0], d.dims[1], d.dims[2], d.bits,
                d.name.c_str());
  if (reply.truncated)
    std::fprintf(stderr, "rendasunder-render: the cluster serves more datasets than one answer "
                         "holds: these are the first %zu\n", reply.datasets.size());
  return 0;
}

// --stats for a frame the cluster rendered: the frame's figures and the cluster's split.
void print_cluster_stats(int frame, const ra::FrameResult& result) {
  nlohmann::json j = stats_json(frame, result.stats);
  const ra::ClusterStats& c = result.cluster;
  j["plan_ms"] = c.plan_ms;
  j["assemble_ms"] = c.assemble_ms;
  j["encode_ms"] = c.encode_ms;
  j["tile_bytes"] = c.tile_bytes;
  j["brick_bytes"] = c.brick_bytes;
  j["bricks_moved"] = c.bricks_moved;
  j["estimated_balance"] = c.estimated_balance;
  j["measured_balance"] = c.measured_balance;
  j["cluster_partition"] = ra::partition_name(c.partition);
  nlohmann::json workers = nlohmann::json::array();
  for (const ra::WorkerStats& w : c.workers)
    workers.push_back({{"worker", w.worker}, {"project_ms", w.project_ms},
                       {"composite_ms", w.composite_ms}, {"transfer_ms", w.transfer_ms},
                       {"exchange_ms", w.exchange_ms},
                       {"tile_bytes", w.tile_bytes},
                       {"bricks", w.bricks}});
  j["workers"] = workers;
  std::printf("%s\n", j.dump().c_str());
  std::fflush(stdout);
}

// The same frames through a cluster: one FrameRequest per camera, the encoded frame back. The
// cluster describes the dataset: its box places the camera, its values span the presets as the
// local render's do.
int render_through_cluster(const Options& o) {
  ClusterLink link(o);
  ra::DatasetReply described = ask_datasets(link, o.dataset);
  if (described.datasets.size() != 1 || described.datasets[0].id != o.dataset ||
      !described.datasets[0].values)
    fail("the cluster's answer does not describe dataset '" + o.dataset + "'");
  const ra::ServedDataset& served = described.datasets[0];
  ra::VolumeBox box = ra::volume_box(served.dims, served.spacing);
  std::vector<ra::Camera> cams = cameras(o, box);
  ra::TransferFunction tf = transfer_function(o, served.bits == 8 ? 255 : served.values->max);
  uint64_t request_id = 0;
  for (size_t i = 0; i < cams.size(); ++i) {
    ra::FrameRequest req;
    req.dataset = o.dataset;
    req.camera = cams[i];
    req.settings = o.render;
    // Named by its content: (id, version) must identify one body for every client.
    req.transfer_function = {"cli-" + std::to_string(std::hash<std::string>{}(
                                          ra::transfer_function_to_json(tf))),
                             1, tf};
    // Lossless for .png and .ppm; JPEG otherwise, as the cluster streams frames.
    req.format = ends_with(o.out, ".png") || ends_with(o.out, ".ppm") ? ra::ImageFormat::png
                                                                      : ra::ImageFormat::jpeg;
    req.jpeg_quality = o.quality;
    // --repeat: the same frame again, back to back as a session asks; the last one is written.
    std::optional<ra::FrameResult> result;
    for (int r = 0; r < o.repeat; ++r) {
      req.request_id = ++request_id;
      zmq::message_t reply = link.ask(ra::encode(req));
      auto got = ra::decode_frame_result(
          std::string_view(static_cast<const char*>(reply.data()), reply.size()));
      if (!got.ok()) fail("the cluster sent a malformed reply: " + got.message());
      if (got->error)
        fail("cluster: " + ra::error_code_name(got->error->code) + ": " + got->error->message);
      if (o.stats) print_cluster_stats(int(i + 1), *got);
      result = std::move(*got);
    }
    if (o.out.empty()) continue;
    std::string path = frame_path(o.out, int(i + 1));
    const std::vector<uint8_t>& bytes = result->image;
    ra::Status st;
    if (ends_with(path, ".ppm")) {
      auto image = ra::decode_png(bytes);
      if (!image.ok()) fail(image.message());
      st = ra::write_ppm(path, *image);
    } else {
      std::FILE* f = std::fopen(path.c_str(), "wb");
      if (!f || std::fwrite(bytes.data(), 1, bytes.size(), f) != bytes.size())
        st = ra::Status::error("cannot write '" + path + "'");
      if (f) std::fclose(f);
    }
    if (!st.ok()) fail(st.message());
  }
  return 0;
}

int main(int argc, char** argv) {
  Options o = parse(argc, argv);
  if (ra::Status s = ra::validate(o.render); !s.ok()) fail(s.message(), 2);
  if (o.list_datasets) return list_datasets(o);
  if (!o.coordinator.empty()) return render_through_cluster(o);
  ra::Volume volume = load_volume(o);
  ra::VolumeBox box = ra::volume_box(volume.dims, volume.spacing);
  std::vector<ra::Camera> cams = cameras(o, box);
  ra::TransferFunction tf =
      transfer_function(o, volume.bits == 8 ? 255 : volume.value_max(), volume.labels);
  int edge = brick_edge(o, volume.bits, volume.dims);
  ra::BrickedVolume bricked(volume, edge, o.render.multiresolution ? 8 : 1);
  volume = {};  // the bricks hold their own copy
  ra::Renderer renderer(bricked);
  ra::ImageRGBA image;
  for (size_t i = 0; i < cams.size(); ++i) {
    for (int r = 0; r < o.repeat; ++r) {
      auto stats = renderer.render_accumulated(cams[i], tf, o.render, o.accumulate, image);
      if (!stats.ok()) fail(stats.message());
      if (o.stats) {
        nlohmann::json j = stats_json(i + 1, *stats);
        j["partition"] = ra::partition_name(o.render.partition);
        j["brick_edge"] = bricked.edge();
        j["bricks"] = bricked.bricks().size();
        j["levels"] = o.render.multiresolution ? bricked.levels() : 1;
        std::printf("%s\n", j.dump().c_str());
        std::fflush(stdout);
      }
    }
    if (!o.out.empty()) {
      std::string path = frame_path(o.out, int(i + 1));
      if (ra::Status s = ra::write_image(path, ra::to_rgb8(image, o.background), o.quality); !s.ok())
        fail(s.message());
    }
  }
  return 0;
}
