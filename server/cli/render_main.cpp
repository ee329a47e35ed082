// rendasunder-render: renders a volume from the command line, one picture or a suite of frames.
// Parses options into one struct and calls the core library; all logic lives there.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "bricks.h"
#include "flight_path.h"
#include "renderer.h"

namespace {

const char* kUsage = R"(usage: rendasunder-render INPUT [CAMERA] [OPTIONS] (--out FILE | --suite NAME)

input (one of):
  --meta PATH/meta.json              a dataset in the ../shared/data format
  --raw FILE --dims X Y Z [--bits 8|16] [--spacing SX SY SZ]
  --synthetic KIND:N|KIND:XxYxZ      blobs, sphere, cube, ramp, empty (deterministic)
camera (world units; voxel (i,j,k) is at (i*sx, j*sy, k*sz)):
  --eye X Y Z --center X Y Z --up X Y Z [--fov DEG]
  --orbit AZIMUTH ELEVATION DISTANCE around the volume centre, DISTANCE in half diagonals
  --ortho HEIGHT                     orthographic, HEIGHT world units tall
  --near D                           near clipping plane distance (default 0)
rendering:
  --size WxH (800x600)  --step VOXELS (1)  --threads N (all)  --ert OPACITY (0.98; 1 = off)
  --partition image-tiled|object-blocked|bisection (object-blocked)
  --bricks auto|EDGE|whole (auto)  --tile-size PIXELS (16)  --no-skip-empty
  --no-packets                       scalar kernel only (the reference for the AVX-512 packets)
  --shading  --mode composite|mip  --resolution-level 0..3  --background R G B (0..1)
  --tf PRESET|FILE.json              grayscale, bone, hot, viridis, cool-warm (grayscale)
output:
  --out FILE.png|.ppm|.jpg           one frame (with --suite: a pattern such as f%03d.png)
  --quality Q                        JPEG quality (90)
  --suite axisorbit|typicalview|FILE.json [--frames K]   K frames spread over the suite
  --repeat N                         render each frame N times (for timing)
  --stats                            one JSON line of statistics per frame on stdout
)";

struct Options {
  std::string meta, raw, synthetic;
  ra::Dims dims{0, 0, 0};
  int bits = 8;
  ra::Vec3 spacing{1, 1, 1};
  std::optional<ra::Vec3> eye, center, up;
  std::optional<std::array<float, 3>> orbit;
  float fov = 30, ortho = 0, near = 0;
  ra::RenderSettings render;
  std::string bricks = "auto";
  ra::Vec3 background{0, 0, 0};
  std::string tf = "grayscale";
  std::string out, suite;
  int frames = 0, quality = 90, repeat = 1;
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
    if (f == "--meta") o.meta = a.value(f);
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
    else if (f == "--shading") o.render.shading = true;
    else if (f == "--resolution-level") o.render.resolution_level = a.integer(f);
    else if (f == "--partition") {
      std::string v = a.value(f);
      if (!ra::parse_partition(v, o.render.partition))
        fail("unknown partition '" + v + "' (image-tiled, object-blocked, bisection)", 2);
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
    else if (f == "--stats") o.stats = true;
    else fail("unknown option '" + f + "' (see --help)", 2);
  }
  int inputs = !o.meta.empty() + !o.raw.empty() + !o.synthetic.empty();
  if (inputs != 1) fail("give exactly one input: --meta, --raw or --synthetic", 2);
  if (!o.raw.empty() && o.dims[0] == 0) fail("--raw needs --dims X Y Z", 2);
  if (o.suite.empty() && o.out.empty()) fail("nothing to do: give --out FILE or --suite NAME", 2);
  if (!o.suite.empty() && !o.out.empty() && o.out.find('%') == std::string::npos)
    fail("with --suite, --out must be a pattern with a frame number, e.g. frame%03d.png", 2);
  if (o.frames < 0) fail("--frames must not be negative", 2);
  if (o.repeat < 1) fail("--repeat must be at least 1", 2);
  if (o.quality < 1 || o.quality > 100) fail("--quality must be between 1 and 100", 2);
  bool look = o.eye || o.center || o.up;
  if (look && !(o.eye && o.center && o.up)) fail("--eye, --center and --up go together", 2);
  if (look && o.orbit) fail("give either --eye/--center/--up or --orbit, not both", 2);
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

ra::TransferFunction transfer_function(const Options& o, int value_max) {
  bool file = o.tf.size() > 5 && o.tf.compare(o.tf.size() - 5, 5, ".json") == 0;
  auto tf = file ? ra::load_transfer_function(o.tf) : ra::transfer_function_preset(o.tf, value_max);
  if (!tf.ok()) fail(tf.message());
  return *tf;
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
    auto [az, el, dist] = o.orbit.value_or(std::array<float, 3>{30, 20, 3});
    c = ra::orbit_camera(box, az, el, dist, o.fov);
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

int main(int argc, char** argv) {
  Options o = parse(argc, argv);
  if (ra::Status s = ra::validate(o.render); !s.ok()) fail(s.message(), 2);
  ra::Volume volume = load_volume(o);
  ra::VolumeBox box = ra::volume_box(volume.dims, volume.spacing);
  std::vector<ra::Camera> cams = cameras(o, box);
  ra::TransferFunction tf = transfer_function(o, volume.bits == 8 ? 255 : volume.value_max());
  int edge = brick_edge(o, volume.bits, volume.dims);
  ra::BrickedVolume bricked(volume, edge);
  volume = {};  // the bricks hold their own copy
  ra::Renderer renderer(bricked);
  ra::ImageRGBA image;
  for (size_t i = 0; i < cams.size(); ++i) {
    for (int r = 0; r < o.repeat; ++r) {
      auto stats = renderer.render(cams[i], tf, o.render, image);
      if (!stats.ok()) fail(stats.message());
      if (o.stats) {
        nlohmann::json j{{"frame", i + 1},
                         {"ms", stats->ms},
                         {"rays", stats->rays},
                         {"samples", stats->samples},
                         {"samples_skipped", stats->samples_skipped},
                         {"ns_per_sample", stats->ns_per_sample},
                         {"bricks_rendered", stats->bricks_rendered},
                         {"bricks_skipped", stats->bricks_skipped},
                         {"bricks_culled", stats->bricks_culled},
                         {"load_balance", stats->load_balance},
                         {"threads", stats->threads},
                         {"thread_busy_ms", stats->thread_busy_ms},
                         {"partition", ra::partition_name(o.render.partition)},
                         {"brick_edge", bricked.edge()},
                         {"bricks", bricked.bricks().size()}};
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
