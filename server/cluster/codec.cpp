#include "codec.h"

#include <algorithm>
#include <cmath>

namespace ra {

namespace {

// Dataset ids are folder names under the data directory: no separators, no "..", no hidden files.
Status check_id(const std::string& id, const char* what, bool required) {
  if (id.empty())
    return required ? Status::error(std::string(what) + " is missing") : Status{};
  if (id.size() > kMaxIdLength)
    return Status::error(std::string(what) + " is longer than " + std::to_string(kMaxIdLength) +
                         " characters");
  bool plain = std::all_of(id.begin(), id.end(), [](char ch) {
    return (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') || (ch >= '0' && ch <= '9') ||
           ch == '_' || ch == '-' || ch == '.';
  });
  if (!plain || id[0] == '.')
    return Status::error(std::string(what) + " '" + id +
                         "' may only hold letters, digits, '_', '-' and '.' (not first)");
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
}
TransferFunction from_proto(const pb::TransferFunction& tf) {
  TransferFunction out;
  out.opacity.reserve(size_t(tf.opacity_size()));
  for (const auto& p : tf.opacity()) out.opacity.push_back({p.value(), p.alpha()});
  out.color.reserve(size_t(tf.color_size()));
  for (const auto& p : tf.color()) out.color.push_back({p.value(), p.r(), p.g(), p.b()});
  out.unit_distance = tf.unit_distance();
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
  if (s.clip.enabled()) {
    to_proto(s.clip.normal, out->mutable_clip()->mutable_normal());
    out->mutable_clip()->set_offset(s.clip.offset);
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
  if (s.has_tile_size()) out.tile_size = s.tile_size();
  if (s.has_clip()) out.clip = {from_proto(s.clip().normal()), s.clip().offset()};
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
  out->set_encode_ms(s.encode_ms);
  out->clear_workers();
  for (const WorkerStats& w : s.workers) to_proto(w, out->add_workers());
  out->set_tile_bytes(s.tile_bytes);
  out->set_brick_bytes(s.brick_bytes);
  out->set_bricks_moved(s.bricks_moved);
  out->set_estimated_balance(s.estimated_balance);
  out->set_measured_balance(s.measured_balance);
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
  out.encode_ms = s.encode_ms();
  out.workers.reserve(size_t(s.workers_size()));
  for (const auto& w : s.workers()) out.workers.push_back(from_proto(w));
  out.tile_bytes = s.tile_bytes();
  out.brick_bytes = s.brick_bytes();
  out.bricks_moved = s.bricks_moved();
  out.estimated_balance = s.estimated_balance();
  out.measured_balance = s.measured_balance();
  for (const auto& f : s.footprints()) out.footprints.push_back({f.brick(), f.worker(), from_proto(f.rect())});
  return out;
}

void to_proto(const WorkerStats& w, pb::WorkerStats* out) {
  out->set_worker(w.worker);
  out->set_project_ms(w.project_ms);
  out->set_composite_ms(w.composite_ms);
  out->set_transfer_ms(w.transfer_ms);
  out->set_tile_bytes(w.tile_bytes);
  out->set_bricks(w.bricks);
}
WorkerStats from_proto(const pb::WorkerStats& w) {
  WorkerStats out;
  out.worker = w.worker();
  out.project_ms = w.project_ms();
  out.composite_ms = w.composite_ms();
  out.transfer_ms = w.transfer_ms();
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
}

std::string encode_frame_request(const FrameRequest& r) {
  pb::FrameRequest msg;
  to_proto(r, &msg);
  return msg.SerializeAsString();
}

Result<FrameRequest> decode_frame_request(std::string_view bytes) {
  auto fail = [](const std::string& what) { return Status::error("frame request: " + what); };
  if (bytes.size() > kMaxFrameRequestBytes)
    return fail(std::to_string(bytes.size()) + " bytes is more than the limit of " +
                std::to_string(kMaxFrameRequestBytes));
  pb::FrameRequest msg;
  if (!msg.ParseFromArray(bytes.data(), int(bytes.size())))
    return fail("malformed protobuf (" + std::to_string(bytes.size()) + " bytes)");

  FrameRequest r;
  r.request_id = msg.request_id();
  r.dataset = msg.dataset();
  if (Status st = check_id(r.dataset, "dataset id", true); !st.ok()) return fail(st.message());

  if (!msg.has_camera()) return fail("camera is missing");
  r.camera = from_proto(msg.camera());
  if (Status st = validate(r.camera); !st.ok()) return fail(st.message());

  if (msg.has_settings()) {
    Result<RenderSettings> s = from_proto(msg.settings());
    if (!s.ok()) return fail(s.message());
    r.settings = *s;
  }
  r.settings.threads = 0;  // each process's own
  if (Status st = validate(r.settings); !st.ok()) return fail(st.message());

  if (!msg.has_transfer_function()) return fail("transfer function is missing");
  r.transfer_function = from_proto(msg.transfer_function());
  if (Status st = check_id(r.transfer_function.id, "transfer function id", true); !st.ok())
    return fail(st.message());
  if (r.transfer_function.body)
    if (Status st = validate(*r.transfer_function.body); !st.ok()) return fail(st.message());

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
  return r;
}

}  // namespace ra
