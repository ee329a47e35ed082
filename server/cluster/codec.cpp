#include "codec.h"

#include <algorithm>
#include <cmath>
#include <cstring>

namespace ra {

bool is_plain_id(const std::string& id) {
  return !id.empty() && id.size() <= kMaxIdLength && id[0] != '.' &&
         std::all_of(id.begin(), id.end(), [](char ch) {
           return (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') ||
                  (ch >= '0' && ch <= '9') || ch == '_' || ch == '-' || ch == '.';
         });
}

namespace {

// Dataset ids are folder names under the data directory: no separators, no "..", no hidden files.
Status check_id(const std::string& id, const char* what, bool required) {
  if (id.empty())
    return required ? Status::error(std::string(what) + " is missing") : Status{};
  if (id.size() > kMaxIdLength)
    return Status::error(std::string(what) + " is longer than " + std::to_string(kMaxIdLength) +
                         " characters");
  if (!is_plain_id(id))
    return Status::error(std::string(what) + " '" + id +
                         "' may only hold letters, digits, '_', '-' and '.' (not first)");
  return {};
}

// A peer's address as the workers connect to it: tcp://HOST:PORT, HOST a name or an IPv4
// address ([A-Za-z0-9.-]) or an IPv6 one in brackets, PORT 1..65535. Anything else would make
// every worker's connect fail, or reach where it should not.
Status check_endpoint(const std::string& e) {
  auto bad = [&] {
    return Status::error("tile endpoint '" + e.substr(0, 64) + "' is not tcp://HOST:PORT");
  };
  if (e.size() > 255 || e.rfind("tcp://", 0) != 0) return bad();
  const size_t colon = e.rfind(':');
  if (colon <= 6) return bad();
  const std::string host = e.substr(6, colon - 6), port = e.substr(colon + 1);
  const bool v6 = host.size() > 2 && host.front() == '[' && host.back() == ']';
  const char* allowed = v6 ? "0123456789abcdefABCDEF:.[]"
                            : "0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ.-";
  if (host.empty() || host.find_first_not_of(allowed) != std::string::npos) return bad();
  if (port.empty() || port.size() > 5 || port.find_first_not_of("0123456789") != std::string::npos)
    return bad();
  if (const int n = std::stoi(port); n < 1 || n > 65535) return bad();
  return {};
}

// Bytes from a socket into `msg`, refused beyond `limit`.
template <class Message>
Status parse(std::string_view bytes, Message& msg, size_t limit = kMaxMessageBytes) {
  if (bytes.size() > limit)
    return Status::error(std::to_string(bytes.size()) + " bytes is more than the limit of " +
                         std::to_string(limit));
  if (!msg.ParseFromArray(bytes.data(), int(bytes.size())))
    return Status::error("malformed protobuf (" + std::to_string(bytes.size()) + " bytes)");
  return {};
}

// What a frame request and a worker's plan both carry: a valid camera, settings (threads 0: each
// process's own) and a transfer function reference.
template <class Message>
Status read_view(const Message& msg, Camera& camera, RenderSettings& settings,
                 TransferFunctionRef& tf) {
  if (!msg.has_camera()) return Status::error("camera is missing");
  camera = from_proto(msg.camera());
  if (Status st = validate(camera); !st.ok()) return st;
  if (msg.has_settings()) {
    Result<RenderSettings> s = from_proto(msg.settings());
    if (!s.ok()) return s.status();
    settings = *s;
  }
  settings.threads = 0;
  if (Status st = validate(settings); !st.ok()) return st;
  if (!msg.has_transfer_function()) return Status::error("transfer function is missing");
  tf = from_proto(msg.transfer_function());
  if (Status st = check_id(tf.id, "transfer function id", true); !st.ok()) return st;
  if (tf.body)
    if (Status st = validate(*tf.body); !st.ok()) return st;
  return {};
}

}  // namespace

void to_proto(Vec3 v, pb::Vec3* out) {
  out->set_x(v.x);
  out->set_y(v.y);
  out->set_z(v.z);
}
Vec3 from_proto(const pb::Vec3& v) { return {v.x(), v.y(), v.z()}; }

void to_proto(const Camera& c, pb::Camera* out) {
  to_proto(c.eye, out->mutable_eye());
  to_proto(c.center, out->mutable_center());
  to_proto(c.up, out->mutable_up());
  out->set_fov_deg(c.fov_deg);
  out->set_ortho_height(c.ortho_height);
  out->set_near(c.near);
}
Camera from_proto(const pb::Camera& c) {
  Camera out;
  out.eye = from_proto(c.eye());
  out.center = from_proto(c.center());
  out.up = from_proto(c.up());
  out.fov_deg = c.fov_deg();
  out.ortho_height = c.ortho_height();
  out.near = c.near();
  return out;
}

void to_proto(const TransferFunction& tf, pb::TransferFunction* out) {
  out->Clear();
  for (const auto& p : tf.opacity) {
    auto* q = out->add_opacity();
    q->set_value(p.value);
    q->set_alpha(p.alpha);
  }
  for (const auto& p : tf.color) {
    auto* q = out->add_color();
    q->set_value(p.value);
    q->set_r(p.r);
    q->set_g(p.g);
    q->set_b(p.b);
  }
  out->set_unit_distance(tf.unit_distance);
  for (const auto& p : tf.gradient_opacity) {
    auto* x = out->add_gradient_opacity();
    x->set_magnitude(p.magnitude);
    x->set_factor(p.factor);
  }
  for (const auto& l : tf.labels) {
    auto* x = out->add_labels();
    x->set_id(uint32_t(l.id));
    x->set_r(l.r);
    x->set_g(l.g);
    x->set_b(l.b);
    x->set_a(l.a);
  }
}
TransferFunction from_proto(const pb::TransferFunction& tf) {
  TransferFunction out;
  out.opacity.reserve(size_t(tf.opacity_size()));
  for (const auto& p : tf.opacity()) out.opacity.push_back({p.value(), p.alpha()});
  out.color.reserve(size_t(tf.color_size()));
  for (const auto& p : tf.color()) out.color.push_back({p.value(), p.r(), p.g(), p.b()});
  out.unit_distance = tf.unit_distance();
  out.gradient_opacity.reserve(size_t(tf.gradient_opacity_size()));
  for (const auto& p : tf.gradient_opacity()) out.gradient_opacity.push_back({p.magnitude(), p.factor()});
  out.labels.reserve(size_t(tf.labels_size()));
  for (const auto& l : tf.labels())  // an id past kMaxLabelId stays past it, for validate()
    out.labels.push_back({int(std::min<uint32_t>(l.id(), kMaxLabelId + 1)), l.r(), l.g(), l.b(), l.a()});
  return out;
}

void to_proto(const TransferFunctionRef& ref, pb::TransferFunctionRef* out) {
  out->set_id(ref.id);
  out->set_version(ref.version);
  if (ref.body)
    to_proto(*ref.body, out->mutable_body());
  else
    out->clear_body();
}
TransferFunctionRef from_proto(const pb::TransferFunctionRef& ref) {
  TransferFunctionRef out;
  out.id = ref.id();
  out.version = ref.version();
  if (ref.has_body()) out.body = from_proto(ref.body());
  return out;
}

void to_proto(const PixelRect& r, pb::PixelRect* out);
PixelRect from_proto(const pb::PixelRect& r);

void to_proto(const RenderSettings& s, pb::RenderSettings* out) {
  out->set_width(s.width);
  out->set_height(s.height);
  out->set_step(s.step);
  out->set_ert(s.ert);
  out->set_shading(s.shading);
  out->set_mode(s.mode == Mode::mip ? pb::MODE_MIP : pb::MODE_COMPOSITE);
  out->set_resolution_level(s.resolution_level);
  out->set_skip_empty(s.skip_empty);
  out->set_packets(s.packets);
  out->set_multiresolution(s.multiresolution);
  switch (s.partition) {
    case Partition::image_tiled: out->set_partition(pb::PARTITION_IMAGE_TILED); break;
    case Partition::object_blocked: out->set_partition(pb::PARTITION_OBJECT_BLOCKED); break;
    case Partition::bisection: out->set_partition(pb::PARTITION_BISECTION); break;
  }
  out->set_tile_size(s.tile_size);
  out->set_filter(s.filter == Filter::tricubic ? pb::FILTER_TRICUBIC : pb::FILTER_LINEAR);
  if (s.clip.enabled()) {
    to_proto(s.clip.normal, out->mutable_clip()->mutable_normal());
    out->mutable_clip()->set_offset(s.clip.offset);
  }
  if (s.window != PixelRect{}) to_proto(s.window, out->mutable_window());
  out->set_jitter(s.jitter);
  if (s.clip_box.enabled) {
    to_proto(s.clip_box.min, out->mutable_clip_box()->mutable_min());
    to_proto(s.clip_box.max, out->mutable_clip_box()->mutable_max());
  }
}
Result<RenderSettings> from_proto(const pb::RenderSettings& s) {
  RenderSettings out;  // the defaults for absent fields
  out.width = s.width();
  out.height = s.height();
  if (s.has_step()) out.step = s.step();
  if (s.has_ert()) out.ert = s.ert();
  out.shading = s.shading();
  // proto3 enums are open: a newer peer's value arrives as its number.
  switch (s.mode()) {
    case pb::MODE_UNSPECIFIED:
    case pb::MODE_COMPOSITE: out.mode = Mode::composite; break;
    case pb::MODE_MIP: out.mode = Mode::mip; break;
    default: return Status::error("unknown render mode " + std::to_string(int(s.mode())));
  }
  out.resolution_level = s.resolution_level();
  if (s.has_skip_empty()) out.skip_empty = s.skip_empty();
  if (s.has_packets()) out.packets = s.packets();
  out.multiresolution = s.multiresolution();
  switch (s.partition()) {
    case pb::PARTITION_UNSPECIFIED: break;
    case pb::PARTITION_IMAGE_TILED: out.partition = Partition::image_tiled; break;
    case pb::PARTITION_OBJECT_BLOCKED: out.partition = Partition::object_blocked; break;
    case pb::PARTITION_BISECTION: out.partition = Partition::bisection; break;
    default: return Status::error("unknown partition " + std::to_string(int(s.partition())));
  }
  switch (s.filter()) {
    case pb::FILTER_UNSPECIFIED:
    case pb::FILTER_LINEAR: out.filter = Filter::linear; break;
    case pb::FILTER_TRICUBIC: out.filter = Filter::tricubic; break;
    default: return Status::error("unknown filter " + std::to_string(int(s.filter())));
  }
  if (s.has_tile_size()) out.tile_size = s.tile_size();
  if (s.has_clip()) out.clip = {from_proto(s.clip().normal()), s.clip().offset()};
  if (s.has_window()) out.window = from_proto(s.window());
  out.jitter = s.jitter();
  if (s.has_clip_box())
    out.clip_box = {true, from_proto(s.clip_box().min()), from_proto(s.clip_box().max())};
  return out;
}

void to_proto(const PixelRect& r, pb::PixelRect* out) {
  out->set_x0(r.x0);
  out->set_y0(r.y0);
  out->set_x1(r.x1);
  out->set_y1(r.y1);
}
PixelRect from_proto(const pb::PixelRect& r) { return {r.x0(), r.y0(), r.x1(), r.y1()}; }

void to_proto(const FrameStats& s, pb::FrameStats* out) {
  out->set_ms(s.ms);
  out->set_rays(s.rays);
  out->set_samples(s.samples);
  out->set_samples_skipped(s.samples_skipped);
  out->set_ns_per_sample(s.ns_per_sample);
  out->set_bricks_rendered(s.bricks_rendered);
  out->set_bricks_skipped(s.bricks_skipped);
  out->set_bricks_culled(s.bricks_culled);
  out->set_load_balance(s.load_balance);
  out->set_threads(s.threads);
  out->mutable_thread_busy_ms()->Assign(s.thread_busy_ms.begin(), s.thread_busy_ms.end());
  out->mutable_brick_cost_ns()->Assign(s.brick_cost_ns.begin(), s.brick_cost_ns.end());
}
void to_proto(const ClusterStats& s, pb::FrameStats* out) {
  out->set_plan_ms(s.plan_ms);
  out->set_assemble_ms(s.assemble_ms);
  out->set_encode_ms(s.encode_ms);
  out->clear_workers();
  for (const WorkerStats& w : s.workers) to_proto(w, out->add_workers());
  out->set_tile_bytes(s.tile_bytes);
  out->set_brick_bytes(s.brick_bytes);
  out->set_bricks_moved(s.bricks_moved);
  out->set_estimated_balance(s.estimated_balance);
  out->set_measured_balance(s.measured_balance);
  out->set_partition(s.partition == Partition::image_tiled ? pb::PARTITION_IMAGE_TILED
                                                            : pb::PARTITION_OBJECT_BLOCKED);
  out->clear_footprints();
  for (const BrickFootprint& f : s.footprints) {
    auto* x = out->add_footprints();
    x->set_brick(f.brick);
    x->set_worker(f.worker);
    to_proto(f.rect, x->mutable_rect());
  }
}
FrameStats frame_stats_from_proto(const pb::FrameStats& s) {
  FrameStats out;
  out.ms = s.ms();
  out.rays = s.rays();
  out.samples = s.samples();
  out.samples_skipped = s.samples_skipped();
  out.ns_per_sample = s.ns_per_sample();
  out.bricks_rendered = s.bricks_rendered();
  out.bricks_skipped = s.bricks_skipped();
  out.bricks_culled = s.bricks_culled();
  out.load_balance = s.load_balance();
  out.threads = s.threads();
  out.thread_busy_ms.assign(s.thread_busy_ms().begin(), s.thread_busy_ms().end());
  out.brick_cost_ns.assign(s.brick_cost_ns().begin(), s.brick_cost_ns().end());
  return out;
}
ClusterStats cluster_stats_from_proto(const pb::FrameStats& s) {
  ClusterStats out;
  out.plan_ms = s.plan_ms();
  out.assemble_ms = s.assemble_ms();
  out.encode_ms = s.encode_ms();
  out.workers.reserve(size_t(s.workers_size()));
  for (const auto& w : s.workers()) out.workers.push_back(from_proto(w));
  out.tile_bytes = s.tile_bytes();
  out.brick_bytes = s.brick_bytes();
  out.bricks_moved = s.bricks_moved();
  out.estimated_balance = s.estimated_balance();
  out.measured_balance = s.measured_balance();
  out.partition = s.partition() == pb::PARTITION_IMAGE_TILED ? Partition::image_tiled
                                                              : Partition::object_blocked;
  for (const auto& f : s.footprints()) out.footprints.push_back({f.brick(), f.worker(), from_proto(f.rect())});
  return out;
}

void to_proto(const WorkerStats& w, pb::WorkerStats* out) {
  out->set_worker(w.worker);
  out->set_project_ms(w.project_ms);
  out->set_composite_ms(w.composite_ms);
  out->set_transfer_ms(w.transfer_ms);
  out->set_exchange_ms(w.exchange_ms);
  out->set_tile_bytes(w.tile_bytes);
  out->set_bricks(w.bricks);
}
WorkerStats from_proto(const pb::WorkerStats& w) {
  WorkerStats out;
  out.worker = w.worker();
  out.project_ms = w.project_ms();
  out.composite_ms = w.composite_ms();
  out.transfer_ms = w.transfer_ms();
  out.exchange_ms = w.exchange_ms();
  out.tile_bytes = w.tile_bytes();
  out.bricks = w.bricks();
  return out;
}

void to_proto(const FrameRequest& r, pb::FrameRequest* out) {
  out->set_request_id(r.request_id);
  out->set_dataset(r.dataset);
  to_proto(r.camera, out->mutable_camera());
  to_proto(r.settings, out->mutable_settings());
  to_proto(r.transfer_function, out->mutable_transfer_function());
  out->set_format(r.format == ImageFormat::png ? pb::IMAGE_FORMAT_PNG : pb::IMAGE_FORMAT_JPEG);
  out->set_jpeg_quality(r.jpeg_quality);
  out->set_session(r.session);
  out->set_timeout_ms(r.timeout_ms);
  out->set_accumulate(r.accumulate);
  out->set_yields(r.yields);
}

std::string encode(const FrameRequest& r) {
  pb::FrameRequest msg;
  to_proto(r, &msg);
  return msg.SerializeAsString();
}

Result<FrameRequest> decode_frame_request(std::string_view bytes) {
  auto fail = [](const std::string& what) { return Status::error("frame request: " + what); };
  pb::FrameRequest msg;
  if (Status st = parse(bytes, msg, kMaxFrameRequestBytes); !st.ok()) return fail(st.message());

  FrameRequest r;
  r.request_id = msg.request_id();
  r.dataset = msg.dataset();
  if (Status st = check_id(r.dataset, "dataset id", true); !st.ok()) return fail(st.message());

  if (Status st = read_view(msg, r.camera, r.settings, r.transfer_function); !st.ok())
    return fail(st.message());

  switch (msg.format()) {
    case pb::IMAGE_FORMAT_UNSPECIFIED:
    case pb::IMAGE_FORMAT_JPEG: r.format = ImageFormat::jpeg; break;
    case pb::IMAGE_FORMAT_PNG: r.format = ImageFormat::png; break;
    default: return fail("unknown image format " + std::to_string(int(msg.format())));
  }
  r.jpeg_quality = msg.jpeg_quality();
  if (r.jpeg_quality < 0 || r.jpeg_quality > 100)
    return fail("JPEG quality " + std::to_string(r.jpeg_quality) + " must be 1..100 (0: default)");
  r.session = msg.session();
  if (Status st = check_id(r.session, "session id", false); !st.ok()) return fail(st.message());
  r.timeout_ms = msg.timeout_ms();
  if (!std::isfinite(r.timeout_ms) || r.timeout_ms < 0 || r.timeout_ms > kMaxTimeoutMs)
    return fail("timeout of " + std::to_string(r.timeout_ms) + " ms must be 0..." +
                std::to_string(int64_t(kMaxTimeoutMs)) + " (0: none)");
  if (r.settings.window != PixelRect{})
    return fail("settings.window is the coordinator's to choose: leave it out");
  r.accumulate = std::max(msg.accumulate(), 1);
  if (r.accumulate > kMaxAccumulate)
    return fail("accumulate " + std::to_string(r.accumulate) + " must be 1.." +
                std::to_string(kMaxAccumulate));
  if (r.accumulate > 1 && r.settings.resolution_level > 0)
    return fail("an accumulated frame is a still frame: resolution level 0");
  r.yields = msg.yields();
  return r;
}

uint64_t frame_request_id(std::string_view bytes) {
  pb::FrameRequest msg;
  return parse(bytes, msg, kMaxFrameRequestBytes).ok() ? msg.request_id() : 0;
}

// --- Errors and frame results --------------------------------------------------------------

std::string error_code_name(ErrorCode code) {
  return std::string(pb::ErrorCode_Name(pb::ErrorCode(int(code))));
}

namespace {

void put_error(const Error& e, pb::Error* out) {
  out->set_code(pb::ErrorCode(int(e.code)));
  out->set_message(e.message);
}

Result<Error> get_error(const pb::Error& e) {
  if (!pb::ErrorCode_IsValid(e.code()) || e.code() == pb::ERROR_CODE_UNSPECIFIED)
    return Status::error("unknown error code " + std::to_string(int(e.code())));
  return Error{ErrorCode(int(e.code())), e.message()};
}

// A rectangle's pixel count in 64 bits; -1 if it is inverted. Coordinates are int32 on the wire,
// so a side is below 2^32; sides are capped at 2^31 so the product cannot overflow (a message
// of kMaxMessageBytes holds far fewer pixels than a capped side).
int64_t pixels(const PixelRect& r) {
  constexpr int64_t kCap = int64_t(1) << 31;
  const int64_t w = int64_t(r.x1) - r.x0, h = int64_t(r.y1) - r.y0;
  return w < 0 || h < 0 ? -1 : std::min(w, kCap) * std::min(h, kCap);
}

// Half-precision pixels (4 halves each) from a bytes field that must hold exactly `count`.
Status read_halves(const std::string& bytes, int64_t count, std::vector<uint16_t>& out) {
  if (count < 0 || bytes.size() % 8 != 0 || int64_t(bytes.size() / 8) != count)
    return Status::error(std::to_string(bytes.size()) + " bytes of pixels for a rectangle of " +
                         std::to_string(std::max<int64_t>(count, 0)) + " pixels");
  out.resize(bytes.size() / 2);
  if (!bytes.empty()) std::memcpy(out.data(), bytes.data(), bytes.size());  // data() may be null
  return {};
}

Status check_bricks(const google::protobuf::RepeatedField<int32_t>& bricks, const char* what) {
  for (int b : bricks)
    if (b < 0) return Status::error(std::string(what) + " names brick " + std::to_string(b));
  return {};
}

}  // namespace

std::string encode(const FrameResult& r) {
  pb::FrameResult msg;
  msg.set_request_id(r.request_id);
  if (r.error) {
    put_error(*r.error, msg.mutable_error());
  } else {
    msg.set_image(r.image.data(), r.image.size());
    msg.set_format(r.format == ImageFormat::png ? pb::IMAGE_FORMAT_PNG : pb::IMAGE_FORMAT_JPEG);
    msg.set_width(r.width);
    msg.set_height(r.height);
    to_proto(r.stats, msg.mutable_stats());
    to_proto(r.cluster, msg.mutable_stats());
  }
  return msg.SerializeAsString();
}

Result<FrameResult> decode_frame_result(std::string_view bytes) {
  auto fail = [](const std::string& what) { return Status::error("frame result: " + what); };
  pb::FrameResult msg;
  if (Status st = parse(bytes, msg); !st.ok()) return fail(st.message());
  FrameResult r;
  r.request_id = msg.request_id();
  if (msg.has_error()) {
    auto e = get_error(msg.error());
    if (!e.ok()) return fail(e.message());
    r.error = *e;
    return r;
  }
  r.image.assign(msg.image().begin(), msg.image().end());
  r.format = msg.format() == pb::IMAGE_FORMAT_PNG ? ImageFormat::png : ImageFormat::jpeg;
  r.width = msg.width();
  r.height = msg.height();
  r.stats = frame_stats_from_proto(msg.stats());
  r.cluster = cluster_stats_from_proto(msg.stats());
  return r;
}

// --- Dataset queries ---------------------------------------------------------------------------

std::string encode(const DatasetQuery& q) {
  pb::ClientRequest msg;
  msg.mutable_dataset_query()->set_request_id(q.request_id);
  msg.mutable_dataset_query()->set_dataset(q.dataset);
  return msg.SerializeAsString();
}

bool is_dataset_query(std::string_view bytes) {
  pb::ClientRequest msg;
  return parse(bytes, msg, kMaxFrameRequestBytes).ok() && msg.has_dataset_query();
}

Result<DatasetQuery> decode_dataset_query(std::string_view bytes) {
  auto fail = [](const std::string& what) { return Status::error("dataset query: " + what); };
  pb::ClientRequest msg;
  if (Status st = parse(bytes, msg, kMaxFrameRequestBytes); !st.ok()) return fail(st.message());
  if (!msg.has_dataset_query()) return fail("dataset_query is missing");
  DatasetQuery q{msg.dataset_query().request_id(), msg.dataset_query().dataset()};
  if (Status st = check_id(q.dataset, "dataset id", false); !st.ok()) return fail(st.message());
  return q;
}

uint64_t dataset_query_id(std::string_view bytes) {
  pb::ClientRequest msg;
  return parse(bytes, msg, kMaxFrameRequestBytes).ok() ? msg.dataset_query().request_id() : 0;
}

namespace {

void put_dataset(const ServedDataset& d, pb::ServedDataset* out) {
  out->set_id(d.id);
  out->set_name(d.name);
  out->mutable_dims()->Assign(d.dims.begin(), d.dims.end());
  to_proto(d.spacing, out->mutable_spacing());
  out->set_bits(d.bits);
  if (d.values) {
    out->mutable_values()->set_min(d.values->min);
    out->mutable_values()->set_max(d.values->max);
  }
}

Result<ServedDataset> get_dataset(const pb::ServedDataset& msg) {
  ServedDataset d;
  d.id = msg.id();
  if (Status st = check_id(d.id, "dataset id", true); !st.ok()) return st;
  auto fail = [&](const std::string& what) {
    return Status::error("dataset '" + d.id + "': " + what);
  };
  d.name = msg.name();
  if (d.name.size() > kMaxDatasetNameBytes)
    return fail("a name of " + std::to_string(d.name.size()) + " bytes is longer than " +
                std::to_string(kMaxDatasetNameBytes));
  if (std::any_of(d.name.begin(), d.name.end(),
                  [](char ch) { return (unsigned char)ch < 0x20 || ch == 0x7f; }))
    return fail("its name holds control characters");
  if (msg.dims_size() != 3) return fail(std::to_string(msg.dims_size()) + " dims, not 3");
  d.dims = {msg.dims(0), msg.dims(1), msg.dims(2)};
  d.bits = msg.bits();
  if (Status st = validate_dims(d.dims, d.bits); !st.ok()) return fail(st.message());
  if (!msg.has_spacing()) return fail("spacing is missing");
  d.spacing = from_proto(msg.spacing());
  for (int a = 0; a < 3; ++a)
    if (!(std::isfinite(d.spacing[a]) && d.spacing[a] > 0))
      return fail("spacing must be 3 positive numbers");
  if (msg.has_values()) {
    const int lo = msg.values().min(), hi = msg.values().max(), top = (1 << d.bits) - 1;
    if (lo < 0 || lo > hi || hi > top)
      return fail("values " + std::to_string(lo) + ".." + std::to_string(hi) +
                  " are not within 0.." + std::to_string(top));
    d.values = ValueRange{uint16_t(lo), uint16_t(hi)};
  }
  return d;
}

}  // namespace

std::string encode(const DatasetReply& r) {
  pb::DatasetReply msg;
  msg.set_request_id(r.request_id);
  if (r.error) {
    put_error(*r.error, msg.mutable_error());
  } else {
    for (const ServedDataset& d : r.datasets) put_dataset(d, msg.add_datasets());
    msg.set_truncated(r.truncated);
  }
  return msg.SerializeAsString();
}

Result<DatasetReply> decode_dataset_reply(std::string_view bytes) {
  auto fail = [](const std::string& what) { return Status::error("dataset reply: " + what); };
  pb::DatasetReply msg;
  if (Status st = parse(bytes, msg, kMaxDatasetReplyBytes); !st.ok()) return fail(st.message());
  DatasetReply r;
  r.request_id = msg.request_id();
  if (msg.has_error()) {
    auto e = get_error(msg.error());
    if (!e.ok()) return fail(e.message());
    r.error = *e;
    return r;
  }
  if (size_t(msg.datasets_size()) > kMaxDatasetsListed)
    return fail(std::to_string(msg.datasets_size()) + " datasets, more than " +
                std::to_string(kMaxDatasetsListed));
  for (const pb::ServedDataset& d : msg.datasets()) {
    auto got = get_dataset(d);
    if (!got.ok()) return fail(got.message());
    r.datasets.push_back(std::move(*got));
  }
  r.truncated = msg.truncated();
  return r;
}

// --- Coordinator and workers --------------------------------------------------------------------

namespace {

void put_plan(const WorkerPlan& p, pb::FramePlan* out) {
  out->set_frame_id(p.frame_id);
  out->set_worker(p.worker);
  out->set_dataset(p.dataset);
  out->set_brick_edge(p.brick_edge);
  to_proto(p.camera, out->mutable_camera());
  to_proto(p.settings, out->mutable_settings());
  to_proto(p.transfer_function, out->mutable_transfer_function());
  for (const PixelRect& r : p.regions) to_proto(r, out->add_regions());
  for (const std::string& e : p.tile_endpoints) out->add_tile_endpoints(e);
  out->mutable_front_to_back()->Assign(p.front_to_back.begin(), p.front_to_back.end());
  out->mutable_projects()->Assign(p.projects.begin(), p.projects.end());
  for (const Transfer& t : p.transfers) {
    auto* x = out->add_transfers();
    x->set_brick(t.brick);
    x->set_from_worker(t.from);
    x->set_to_worker(t.to);
  }
  out->mutable_evictions()->Assign(p.evictions.begin(), p.evictions.end());
  out->mutable_holdings()->Assign(p.holdings.begin(), p.holdings.end());
  out->set_rgb8(p.rgb8);
}

Result<WorkerPlan> get_plan(const pb::FramePlan& msg) {
  WorkerPlan p;
  p.frame_id = msg.frame_id();
  p.worker = msg.worker();
  p.dataset = msg.dataset();
  if (Status st = check_id(p.dataset, "dataset id", true); !st.ok()) return st;
  p.brick_edge = msg.brick_edge();
  if (p.brick_edge < 1 || p.brick_edge > 4096)
    return Status::error("brick edge " + std::to_string(p.brick_edge) + " is not 1..4096");
  if (Status st = read_view(msg, p.camera, p.settings, p.transfer_function); !st.ok()) return st;
  const int n = msg.regions_size();
  if (n < 1 || msg.tile_endpoints_size() != n)
    return Status::error(std::to_string(n) + " regions and " +
                         std::to_string(msg.tile_endpoints_size()) + " tile endpoints");
  if (p.worker < 0 || p.worker >= n)
    return Status::error("worker " + std::to_string(p.worker) + " of " + std::to_string(n));
  for (const auto& r : msg.regions()) {
    p.regions.push_back(from_proto(r));
    if (pixels(p.regions.back()) < 0 ||
        !contains({0, 0, p.settings.width, p.settings.height}, p.regions.back()))
      return Status::error("a region lies outside the image");
  }
  for (const std::string& e : msg.tile_endpoints())
    if (Status st = check_endpoint(e); !st.ok()) return st;
  p.tile_endpoints.assign(msg.tile_endpoints().begin(), msg.tile_endpoints().end());
  for (const auto* list : {&msg.front_to_back(), &msg.projects(), &msg.evictions(), &msg.holdings()})
    if (Status st = check_bricks(*list, "the plan"); !st.ok()) return st;
  p.front_to_back.assign(msg.front_to_back().begin(), msg.front_to_back().end());
  p.projects.assign(msg.projects().begin(), msg.projects().end());
  p.rgb8 = msg.rgb8();
  for (const auto& t : msg.transfers()) {
    if (t.brick() < 0 || t.from_worker() < 0 || t.from_worker() >= n || t.to_worker() < 0 ||
        t.to_worker() >= n)
      return Status::error("a transfer of brick " + std::to_string(t.brick()) + " from worker " +
                           std::to_string(t.from_worker()) + " to " +
                           std::to_string(t.to_worker()) + " of " + std::to_string(n));
    p.transfers.push_back({t.brick(), t.from_worker(), t.to_worker()});
  }
  p.evictions.assign(msg.evictions().begin(), msg.evictions().end());
  p.holdings.assign(msg.holdings().begin(), msg.holdings().end());
  return p;
}

// The 8-bit pixels move into the message; the rest is copied.
void put_region(RegionResult& r, pb::RegionImage* out) {
  out->set_frame_id(r.frame_id);
  out->set_worker(r.worker);
  if (r.error) {
    put_error(*r.error, out->mutable_error());
    return;
  }
  to_proto(r.rect, out->mutable_rect());
  if (!r.rgb8.empty()) out->set_rgb8(std::move(r.rgb8));
  else out->set_rgba(r.rgba.data(), r.rgba.size() * 2);
  out->mutable_bricks()->Assign(r.bricks.begin(), r.bricks.end());
  out->mutable_brick_cost_ns()->Assign(r.brick_cost_ns.begin(), r.brick_cost_ns.end());
  out->mutable_run_cost_ns()->Assign(r.run_cost_ns.begin(), r.run_cost_ns.end());
  to_proto(r.stats, out->mutable_stats());
  to_proto(r.worker_stats, out->mutable_worker_stats());
}

// The 8-bit pixels move out of the message.
Result<RegionResult> get_region(pb::RegionImage& msg) {
  RegionResult r;
  r.frame_id = msg.frame_id();
  r.worker = msg.worker();
  if (msg.has_error()) {
    auto e = get_error(msg.error());
    if (!e.ok()) return e.status();
    r.error = *e;
    return r;
  }
  r.rect = from_proto(msg.rect());
  if (!msg.rgb8().empty()) {  // the frame's own bytes: any value is a colour
    if (!msg.rgba().empty()) return Status::error("a region in both half precision and 8 bits");
    if (int64_t(msg.rgb8().size()) != pixels(r.rect) * 3)
      return Status::error(std::to_string(msg.rgb8().size()) + " bytes of 8-bit pixels for a "
                           "rectangle of " + std::to_string(std::max<int64_t>(pixels(r.rect), 0)) +
                           " pixels");
    r.rgb8 = std::move(*msg.mutable_rgb8());
  } else if (Status st = read_halves(msg.rgba(), pixels(r.rect), r.rgba); !st.ok()) {
    return st;
  }
  if (msg.bricks_size() != msg.brick_cost_ns_size())
    return Status::error(std::to_string(msg.bricks_size()) + " bricks and " +
                         std::to_string(msg.brick_cost_ns_size()) + " costs");
  if (Status st = check_bricks(msg.bricks(), "the region"); !st.ok()) return st;
  for (double ns : msg.brick_cost_ns())
    if (!std::isfinite(ns) || ns < 0 || ns > kMaxTimeoutMs * 1e6)
      return Status::error("a brick cost is not a time within an hour");
  // A region of rows [y0, y1) meets the runs y0 / kBandRows .. (y1 - 1) / kBandRows.
  const int64_t runs =
      r.rect.empty() ? 0 : (int64_t(r.rect.y1) - 1) / kBandRows - r.rect.y0 / kBandRows + 1;
  if (msg.run_cost_ns_size() > runs)
    return Status::error("the region has " + std::to_string(runs) + " runs of rows, not " +
                         std::to_string(msg.run_cost_ns_size()) + " costs");
  for (double ns : msg.run_cost_ns())
    if (!std::isfinite(ns) || ns < 0 || ns > kMaxTimeoutMs * 1e6)
      return Status::error("a run's cost is not a time within an hour");
  r.run_cost_ns.assign(msg.run_cost_ns().begin(), msg.run_cost_ns().end());
  r.bricks.assign(msg.bricks().begin(), msg.bricks().end());
  r.brick_cost_ns.assign(msg.brick_cost_ns().begin(), msg.brick_cost_ns().end());
  r.stats = frame_stats_from_proto(msg.stats());
  r.worker_stats = from_proto(msg.worker_stats());
  return r;
}

}  // namespace

std::string encode(WorkerMessage m) {
  pb::WorkerMessage msg;
  if (const auto* r = std::get_if<Registration>(&m)) {
    auto* x = msg.mutable_registration();
    x->set_threads(r->threads);
    x->set_memory_budget_bytes(r->memory_budget_bytes);
    x->set_tile_endpoint(r->tile_endpoint);
    x->set_host(r->host);
  } else if (std::holds_alternative<Heartbeat>(m)) {
    msg.mutable_heartbeat();
  } else {
    put_region(std::get<RegionResult>(m), msg.mutable_region_image());
  }
  return msg.SerializeAsString();
}

Result<WorkerMessage> decode_worker_message(std::string_view bytes) {
  auto fail = [](const std::string& what) { return Status::error("worker message: " + what); };
  pb::WorkerMessage msg;
  if (Status st = parse(bytes, msg); !st.ok()) return fail(st.message());
  switch (msg.body_case()) {
    case pb::WorkerMessage::kRegistration: {
      const auto& x = msg.registration();
      if (Status st = check_endpoint(x.tile_endpoint()); !st.ok())
        return fail("registration: " + st.message());
      return WorkerMessage{Registration{x.threads(), std::max<int64_t>(0, x.memory_budget_bytes()),
                                        x.tile_endpoint(), x.host()}};
    }
    case pb::WorkerMessage::kHeartbeat: return WorkerMessage{Heartbeat{}};
    case pb::WorkerMessage::kRegionImage: {
      auto r = get_region(*msg.mutable_region_image());
      if (!r.ok()) return fail("region image: " + r.message());
      return WorkerMessage{std::move(*r)};
    }
    default: return fail("no known body");
  }
}

std::string encode(const CoordinatorMessage& m) {
  pb::CoordinatorMessage msg;
  if (const auto* w = std::get_if<Welcome>(&m)) {
    auto* x = msg.mutable_welcome();
    x->set_worker(w->worker);
    x->set_heartbeat_interval_ms(w->heartbeat_ms);
    x->set_heartbeat_liveness(w->liveness);
  } else if (std::holds_alternative<Heartbeat>(m)) {
    msg.mutable_heartbeat();
  } else {
    put_plan(std::get<WorkerPlan>(m), msg.mutable_frame_plan());
  }
  return msg.SerializeAsString();
}

Result<CoordinatorMessage> decode_coordinator_message(std::string_view bytes) {
  auto fail = [](const std::string& what) { return Status::error("coordinator message: " + what); };
  pb::CoordinatorMessage msg;
  if (Status st = parse(bytes, msg); !st.ok()) return fail(st.message());
  switch (msg.body_case()) {
    case pb::CoordinatorMessage::kWelcome: {
      const auto& x = msg.welcome();
      return CoordinatorMessage{
          Welcome{x.worker(), x.heartbeat_interval_ms(), x.heartbeat_liveness()}};
    }
    case pb::CoordinatorMessage::kHeartbeat: return CoordinatorMessage{Heartbeat{}};
    case pb::CoordinatorMessage::kFramePlan: {
      auto p = get_plan(msg.frame_plan());
      if (!p.ok()) return fail("frame plan: " + p.message());
      return CoordinatorMessage{std::move(*p)};
    }
    default: return fail("no known body");
  }
}

std::string encode(const PeerMessage& m) {
  pb::PeerMessage msg;
  if (const auto* b = std::get_if<TileBatch>(&m)) {
    auto* x = msg.mutable_tile_batch();
    x->set_frame_id(b->frame_id);
    x->set_from_worker(b->from_worker);
    x->set_last(b->last);
    for (const TilePiece& piece : b->pieces) {
      auto* p = x->add_pieces();
      p->set_brick(piece.brick);
      to_proto(piece.rect, p->mutable_rect());
      p->set_rgba(piece.rgba.data(), piece.rgba.size() * 2);
    }
  } else {
    const auto& t = std::get<BrickTransfer>(m);
    auto* x = msg.mutable_brick_transfer();
    x->set_frame_id(t.frame_id);
    x->set_dataset(t.dataset);
    x->set_brick(t.brick);
    x->set_from_worker(t.from_worker);
    x->set_voxels(t.voxels);
  }
  return msg.SerializeAsString();
}

Result<PeerMessage> decode_peer_message(std::string_view bytes) {
  auto fail = [](const std::string& what) { return Status::error("peer message: " + what); };
  pb::PeerMessage msg;
  if (Status st = parse(bytes, msg); !st.ok()) return fail(st.message());
  switch (msg.body_case()) {
    case pb::PeerMessage::kTileBatch: {
      const auto& x = msg.tile_batch();
      TileBatch b{x.frame_id(), x.from_worker(), {}, x.last()};
      b.pieces.resize(size_t(x.pieces_size()));
      for (int i = 0; i < x.pieces_size(); ++i) {
        const pb::TilePiece& p = x.pieces(i);
        TilePiece& piece = b.pieces[size_t(i)];
        piece.brick = p.brick();
        piece.rect = from_proto(p.rect());
        if (piece.brick < 0) return fail("a tile piece of brick " + std::to_string(piece.brick));
        if (Status st = read_halves(p.rgba(), pixels(piece.rect), piece.rgba); !st.ok())
          return fail("tile piece of brick " + std::to_string(piece.brick) + ": " + st.message());
      }
      return PeerMessage{std::move(b)};
    }
    case pb::PeerMessage::kBrickTransfer: {
      auto& x = *msg.mutable_brick_transfer();
      if (Status st = check_id(x.dataset(), "dataset id", true); !st.ok()) return fail(st.message());
      if (x.brick() < 0) return fail("a transfer of brick " + std::to_string(x.brick()));
      return PeerMessage{BrickTransfer{x.frame_id(), x.dataset(), x.brick(), x.from_worker(),
                                       std::move(*x.mutable_voxels())}};
    }
    default: return fail("no known body");
  }
}

}  // namespace ra
