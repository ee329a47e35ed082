// The codec: every struct survives a trip through its message and the wire; bad bytes from a
// socket are refused with an error naming the problem.
#include "codec.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <random>

namespace ra {
namespace {

Camera test_camera() {
  Camera c;
  c.eye = {330, 560, 150.5f};
  c.center = {122, 122, 75};
  c.up = {0, 0, 1};
  c.fov_deg = 42.5f;
  c.ortho_height = 0;
  c.near = 3.25f;
  return c;
}

TransferFunction test_tf() {
  TransferFunction tf;
  tf.opacity = {{0, 0}, {80.5f, 0.25f}, {255, 1}};
  tf.color = {{0, 0.1f, 0.2f, 0.3f}, {128, 1, 0.5f, 0}, {255, 1, 1, 1}};
  tf.unit_distance = 2.5f;
  return tf;
}

RenderSettings test_settings() {
  RenderSettings s;
  s.width = 640;
  s.height = 480;
  s.step = 0.5f;
  s.ert = 0.95f;
  s.shading = true;
  s.mode = Mode::mip;
  s.partition = Partition::bisection;
  s.resolution_level = 2;
  s.tile_size = 32;
  s.skip_empty = false;
  s.packets = false;
  s.clip = {{0, 0.6f, 0.8f}, 42.5f};
  return s;
}

FrameRequest test_request() {
  FrameRequest r;
  r.request_id = 0x1234567890abcdefULL;
  r.dataset = "invesalius_cranium_ct";
  r.camera = test_camera();
  r.settings = test_settings();
  r.transfer_function = {"bone", 7, test_tf()};
  r.format = ImageFormat::png;
  r.jpeg_quality = 90;
  r.session = "tab-3";
  return r;
}

void expect_eq(Vec3 a, Vec3 b) {
  EXPECT_EQ(a.x, b.x);
  EXPECT_EQ(a.y, b.y);
  EXPECT_EQ(a.z, b.z);
}
void expect_eq(const Camera& a, const Camera& b) {
  expect_eq(a.eye, b.eye);
  expect_eq(a.center, b.center);
  expect_eq(a.up, b.up);
  EXPECT_EQ(a.fov_deg, b.fov_deg);
  EXPECT_EQ(a.ortho_height, b.ortho_height);
  EXPECT_EQ(a.near, b.near);
}
void expect_eq(const TransferFunction& a, const TransferFunction& b) {
  ASSERT_EQ(a.opacity.size(), b.opacity.size());
  for (size_t i = 0; i < a.opacity.size(); ++i) {
    EXPECT_EQ(a.opacity[i].value, b.opacity[i].value);
    EXPECT_EQ(a.opacity[i].alpha, b.opacity[i].alpha);
  }
  ASSERT_EQ(a.color.size(), b.color.size());
  for (size_t i = 0; i < a.color.size(); ++i) {
    EXPECT_EQ(a.color[i].value, b.color[i].value);
    EXPECT_EQ(a.color[i].r, b.color[i].r);
    EXPECT_EQ(a.color[i].g, b.color[i].g);
    EXPECT_EQ(a.color[i].b, b.color[i].b);
  }
  EXPECT_EQ(a.unit_distance, b.unit_distance);
  ASSERT_EQ(a.labels.size(), b.labels.size());
  for (size_t i = 0; i < a.labels.size(); ++i) {
    EXPECT_EQ(a.labels[i].id, b.labels[i].id);
    EXPECT_EQ(a.labels[i].r, b.labels[i].r);
    EXPECT_EQ(a.labels[i].a, b.labels[i].a);
  }
}
void expect_eq(const RenderSettings& a, const RenderSettings& b) {
  EXPECT_EQ(a.width, b.width);
  EXPECT_EQ(a.height, b.height);
  EXPECT_EQ(a.step, b.step);
  EXPECT_EQ(a.ert, b.ert);
  EXPECT_EQ(a.shading, b.shading);
  EXPECT_EQ(a.mode, b.mode);
  EXPECT_EQ(a.partition, b.partition);
  EXPECT_EQ(a.resolution_level, b.resolution_level);
  EXPECT_EQ(a.tile_size, b.tile_size);
  EXPECT_EQ(a.skip_empty, b.skip_empty);
  EXPECT_EQ(a.packets, b.packets);
  EXPECT_EQ(a.filter, b.filter);
  EXPECT_EQ(a.clip.normal.y, b.clip.normal.y);
  EXPECT_EQ(a.clip.normal.z, b.clip.normal.z);
  EXPECT_EQ(a.clip.offset, b.clip.offset);
}

// Through the message and through bytes, as a peer would receive it.
template <class Msg, class T>
Msg via_wire(const T& value) {
  Msg msg;
  to_proto(value, &msg);
  Msg back;
  EXPECT_TRUE(back.ParseFromString(msg.SerializeAsString()));
  return back;
}

TEST(Codec, CameraRoundTrip) {
  expect_eq(from_proto(via_wire<pb::Camera>(test_camera())), test_camera());
  Camera ortho = test_camera();
  ortho.ortho_height = 120;
  expect_eq(from_proto(via_wire<pb::Camera>(ortho)), ortho);
}

TEST(Codec, TransferFunctionRoundTrip) {
  TransferFunction tf = test_tf();
  expect_eq(from_proto(via_wire<pb::TransferFunction>(tf)), tf);
  auto bone = transfer_function_preset("bone", 4095);
  ASSERT_TRUE(bone.ok());
  expect_eq(from_proto(via_wire<pb::TransferFunction>(*bone)), *bone);
  EXPECT_TRUE(validate(*bone).ok());
  auto labels = transfer_function_preset("labels", 255);
  ASSERT_TRUE(labels.ok());
  expect_eq(from_proto(via_wire<pb::TransferFunction>(*labels)), *labels);
}

TEST(Codec, TransferFunctionRefCarriesBodyOnlyWhenGiven) {
  TransferFunctionRef with{"bone", 3, test_tf()};
  TransferFunctionRef back = from_proto(via_wire<pb::TransferFunctionRef>(with));
  EXPECT_EQ(back.id, "bone");
  EXPECT_EQ(back.version, 3u);
  ASSERT_TRUE(back.body.has_value());
  expect_eq(*back.body, test_tf());

  TransferFunctionRef without{"bone", 4, std::nullopt};
  back = from_proto(via_wire<pb::TransferFunctionRef>(without));
  EXPECT_EQ(back.version, 4u);
  EXPECT_FALSE(back.body.has_value());
}

TEST(Codec, RenderSettingsRoundTrip) {
  RenderSettings s = test_settings();
  auto back = from_proto(via_wire<pb::RenderSettings>(s));
  ASSERT_TRUE(back.ok()) << back.message();
  expect_eq(*back, s);
  for (Partition p : {Partition::image_tiled, Partition::object_blocked, Partition::bisection})
    for (Mode m : {Mode::composite, Mode::mip}) {
      s.partition = p;
      s.mode = m;
      s.filter = m == Mode::mip ? Filter::tricubic : Filter::linear;
      back = from_proto(via_wire<pb::RenderSettings>(s));
      ASSERT_TRUE(back.ok()) << back.message();
      expect_eq(*back, s);
    }
}

TEST(Codec, AbsentSettingsTakeTheCoreDefaults) {
  pb::RenderSettings msg;
  msg.set_width(320);
  msg.set_height(200);
  auto s = from_proto(msg);
  ASSERT_TRUE(s.ok()) << s.message();
  RenderSettings want;
  want.width = 320;
  want.height = 200;
  expect_eq(*s, want);
}

TEST(Codec, FrameStatsRoundTrip) {
  FrameStats s;
  s.ms = 12.5;
  s.rays = 480000;
  s.samples = int64_t(1) << 40;
  s.samples_skipped = 12345;
  s.ns_per_sample = 3.75;
  s.bricks_rendered = 57;
  s.bricks_skipped = 3;
  s.bricks_culled = 4;
  s.load_balance = 0.93;
  s.threads = 2;
  s.thread_busy_ms = {11.5, 12.25};
  s.brick_cost_ns = {0, 1e6, 2.5e7};
  ClusterStats c;
  c.plan_ms = 0.75;
  c.encode_ms = 2.5;
  c.assemble_ms = 1.5;
  c.workers = {{0, 5.5, 1.25, 0.5, 2.5, 1 << 20, 19}, {1, 6, 1, 0.75, 3.5, 3 << 19, 21}};
  c.tile_bytes = 5 << 19;
  c.brick_bytes = int64_t(3) << 33;
  c.bricks_moved = 4;
  c.estimated_balance = 0.97;
  c.measured_balance = 0.91;
  c.partition = Partition::image_tiled;
  c.footprints = {{7, 1, {0, 16, 128, 96}}, {3, 0, {40, 0, 200, 150}}};

  pb::FrameStats msg;
  to_proto(s, &msg);
  to_proto(c, &msg);
  pb::FrameStats wire;
  ASSERT_TRUE(wire.ParseFromString(msg.SerializeAsString()));

  FrameStats b = frame_stats_from_proto(wire);
  EXPECT_EQ(b.ms, s.ms);
  EXPECT_EQ(b.rays, s.rays);
  EXPECT_EQ(b.samples, s.samples);
  EXPECT_EQ(b.samples_skipped, s.samples_skipped);
  EXPECT_EQ(b.ns_per_sample, s.ns_per_sample);
  EXPECT_EQ(b.bricks_rendered, s.bricks_rendered);
  EXPECT_EQ(b.bricks_skipped, s.bricks_skipped);
  EXPECT_EQ(b.bricks_culled, s.bricks_culled);
  EXPECT_EQ(b.load_balance, s.load_balance);
  EXPECT_EQ(b.threads, s.threads);
  EXPECT_EQ(b.thread_busy_ms, s.thread_busy_ms);
  EXPECT_EQ(b.brick_cost_ns, s.brick_cost_ns);

  ClusterStats d = cluster_stats_from_proto(wire);
  EXPECT_EQ(d.plan_ms, c.plan_ms);
  EXPECT_EQ(d.encode_ms, c.encode_ms);
  EXPECT_EQ(d.assemble_ms, c.assemble_ms);
  ASSERT_EQ(d.workers.size(), c.workers.size());
  for (size_t i = 0; i < c.workers.size(); ++i) {
    EXPECT_EQ(d.workers[i].worker, c.workers[i].worker);
    EXPECT_EQ(d.workers[i].project_ms, c.workers[i].project_ms);
    EXPECT_EQ(d.workers[i].composite_ms, c.workers[i].composite_ms);
    EXPECT_EQ(d.workers[i].transfer_ms, c.workers[i].transfer_ms);
    EXPECT_EQ(d.workers[i].exchange_ms, c.workers[i].exchange_ms);
    EXPECT_EQ(d.workers[i].tile_bytes, c.workers[i].tile_bytes);
    EXPECT_EQ(d.workers[i].bricks, c.workers[i].bricks);
  }
  EXPECT_EQ(d.tile_bytes, c.tile_bytes);
  EXPECT_EQ(d.brick_bytes, c.brick_bytes);
  ASSERT_EQ(d.footprints.size(), 2u);
  EXPECT_EQ(d.footprints[0].brick, 7);
  EXPECT_EQ(d.footprints[0].worker, 1);
  EXPECT_EQ(d.footprints[1].rect.x1, 200);
  EXPECT_EQ(d.footprints[1].rect.y1, 150);
  EXPECT_EQ(d.bricks_moved, c.bricks_moved);
  EXPECT_EQ(d.estimated_balance, c.estimated_balance);
  EXPECT_EQ(d.measured_balance, c.measured_balance);
  EXPECT_EQ(d.partition, c.partition);
}

TEST(Codec, PixelRectRoundTrip) {
  PixelRect r{-3, 4, 800, 601};
  PixelRect b = from_proto(via_wire<pb::PixelRect>(r));
  EXPECT_EQ(b.x0, r.x0);
  EXPECT_EQ(b.y0, r.y0);
  EXPECT_EQ(b.x1, r.x1);
  EXPECT_EQ(b.y1, r.y1);
}

TEST(Codec, FrameRequestRoundTrip) {
  FrameRequest r = test_request();
  r.yields = true;
  auto back = decode_frame_request(encode(r));
  ASSERT_TRUE(back.ok()) << back.message();
  EXPECT_EQ(back->request_id, r.request_id);
  EXPECT_EQ(back->dataset, r.dataset);
  expect_eq(back->camera, r.camera);
  expect_eq(back->settings, r.settings);
  EXPECT_EQ(back->transfer_function.id, "bone");
  EXPECT_EQ(back->transfer_function.version, 7u);
  ASSERT_TRUE(back->transfer_function.body.has_value());
  expect_eq(*back->transfer_function.body, r.transfer_function.body.value());
  EXPECT_EQ(back->format, ImageFormat::png);
  EXPECT_EQ(back->jpeg_quality, 90);
  EXPECT_EQ(back->session, "tab-3");
  EXPECT_TRUE(back->yields);
}

TEST(Codec, MinimalFrameRequestGetsDefaults) {
  pb::FrameRequest msg;
  msg.set_dataset("blobs");
  to_proto(test_camera(), msg.mutable_camera());
  msg.mutable_transfer_function()->set_id("viridis");
  auto r = decode_frame_request(msg.SerializeAsString());
  ASSERT_TRUE(r.ok()) << r.message();
  expect_eq(r->settings, RenderSettings{});
  EXPECT_EQ(r->format, ImageFormat::jpeg);
  EXPECT_EQ(r->jpeg_quality, 0);
  EXPECT_FALSE(r->transfer_function.body.has_value());
}

// Decoding fails, and the message contains `needle`.
void expect_refused(std::string_view bytes, const std::string& needle) {
  auto r = decode_frame_request(bytes);
  ASSERT_FALSE(r.ok()) << "accepted; wanted an error about " << needle;
  EXPECT_NE(r.message().find(needle), std::string::npos) << r.message();
}

std::string with(const std::function<void(pb::FrameRequest&)>& edit) {
  pb::FrameRequest msg;
  to_proto(test_request(), &msg);
  edit(msg);
  return msg.SerializeAsString();
}

TEST(CodecDecode, GarbageBytes) {
  expect_refused("\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff", "malformed");
  std::mt19937 rng(4);
  int refused = 0;
  for (int i = 0; i < 200; ++i) {
    std::string bytes(size_t(rng() % 300), '\0');
    for (char& ch : bytes) ch = char(rng());
    refused += !decode_frame_request(bytes).ok();  // never crashes; almost never a valid request
  }
  EXPECT_EQ(refused, 200);
}

TEST(CodecDecode, EmptyBytesLackEverything) { expect_refused("", "dataset id is missing"); }

TEST(CodecDecode, TruncatedMessages) {
  const std::string full = encode(test_request());
  // Cut inside the camera: its declared length runs past the end.
  pb::FrameRequest head;
  head.set_request_id(test_request().request_id);
  head.set_dataset(test_request().dataset);
  const size_t camera_starts = head.SerializeAsString().size();
  expect_refused(std::string_view(full).substr(0, camera_starts + 5), "malformed");
  // Every prefix: no crash. Protobuf has no end marker, so a cut on a field boundary parses as a
  // shorter message (ZeroMQ frames arrive whole, so this does not happen on our sockets). A cut
  // anywhere before the end of the transfer function is refused: a submessage is cut or a
  // required part is missing. A later cut loses only format, quality, session, timeout or
  // accumulation.
  pb::FrameRequest required;
  to_proto(test_request(), &required);
  required.clear_format();
  required.clear_jpeg_quality();
  required.clear_session();
  required.clear_timeout_ms();
  required.clear_accumulate();
  const size_t required_ends = required.SerializeAsString().size();
  ASSERT_LT(required_ends, full.size());
  for (size_t n = 0; n < full.size(); ++n) {
    auto r = decode_frame_request(std::string_view(full).substr(0, n));
    if (n < required_ends) {
      EXPECT_FALSE(r.ok()) << "prefix of " << n << " bytes";
    } else if (r.ok()) {
      expect_eq(r->camera, test_camera());
      expect_eq(r->settings, test_settings());
    }
  }
}

TEST(CodecDecode, NanAndInfiniteCamera) {
  expect_refused(with([](pb::FrameRequest& m) {
                   m.mutable_camera()->mutable_eye()->set_x(std::nanf(""));
                 }),
                 "finite");
  expect_refused(with([](pb::FrameRequest& m) {
                   m.mutable_camera()->set_fov_deg(std::numeric_limits<float>::infinity());
                 }),
                 "finite");
  expect_refused(with([](pb::FrameRequest& m) { m.mutable_camera()->clear_up(); }), "up");
}

TEST(CodecDecode, MissingCamera) {
  expect_refused(with([](pb::FrameRequest& m) { m.clear_camera(); }), "camera is missing");
}

TEST(CodecDecode, AbsurdImageSize) {
  expect_refused(with([](pb::FrameRequest& m) {
                   m.mutable_settings()->set_width(100000);
                   m.mutable_settings()->set_height(100000);
                 }),
                 "image size 100000x100000");
  expect_refused(with([](pb::FrameRequest& m) { m.mutable_settings()->set_width(-1); }),
                 "image size");
}

TEST(CodecDecode, UnknownEnumValues) {
  expect_refused(with([](pb::FrameRequest& m) { m.mutable_settings()->set_mode(pb::Mode(7)); }),
                 "unknown render mode 7");
  expect_refused(
      with([](pb::FrameRequest& m) { m.mutable_settings()->set_partition(pb::Partition(9)); }),
      "unknown partition 9");
  expect_refused(
      with([](pb::FrameRequest& m) { m.mutable_settings()->set_filter(pb::Filter(3)); }),
      "unknown filter 3");
  expect_refused(with([](pb::FrameRequest& m) { m.set_format(pb::ImageFormat(3)); }),
                 "unknown image format 3");
}

TEST(CodecDecode, SettingsOutOfRange) {
  expect_refused(with([](pb::FrameRequest& m) { m.mutable_settings()->set_step(0); }),
                 "sample step");
  expect_refused(with([](pb::FrameRequest& m) { m.mutable_settings()->set_resolution_level(9); }),
                 "resolution level");
  expect_refused(with([](pb::FrameRequest& m) { m.set_jpeg_quality(101); }), "JPEG quality");
  for (double t : {-1.0, 1e12, std::nan("")})
    expect_refused(with([t](pb::FrameRequest& m) { m.set_timeout_ms(t); }), "timeout");
  // Strips are the coordinator's to cut.
  expect_refused(with([](pb::FrameRequest& m) {
                   m.mutable_settings()->mutable_window()->set_x1(8);
                   m.mutable_settings()->mutable_window()->set_y1(8);
                 }),
                 "settings.window");
}

// A refused request's id is still read, so its error reply reaches the client that waits for it.
TEST(Codec, ARefusedRequestStillHasItsId) {
  const std::string bytes = with([](pb::FrameRequest& m) {
    m.set_request_id(4242);
    m.mutable_transfer_function()->mutable_body()->mutable_opacity(0)->set_alpha(std::nanf(""));
  });
  EXPECT_FALSE(decode_frame_request(bytes).ok());
  EXPECT_EQ(frame_request_id(bytes), 4242u);
  EXPECT_EQ(frame_request_id("junk"), 0u);
}

TEST(Codec, FrameRequestTimeoutJitterAndAccumulation) {
  auto r = decode_frame_request(with([](pb::FrameRequest& m) {
    m.set_timeout_ms(2500);
    m.set_accumulate(8);
    m.set_yields(true);
    m.mutable_settings()->set_jitter(3);
    m.mutable_settings()->set_resolution_level(0);
  }));
  ASSERT_TRUE(r.ok()) << r.message();
  EXPECT_EQ(r->timeout_ms, 2500);
  EXPECT_EQ(r->accumulate, 8);
  EXPECT_TRUE(r->yields);
  EXPECT_FALSE(decode_frame_request(with([](pb::FrameRequest&) {}))->yields);
  EXPECT_EQ(r->settings.jitter, 3);
  EXPECT_EQ(decode_frame_request(with([](pb::FrameRequest&) {}))->accumulate, 1);
  expect_refused(with([](pb::FrameRequest& m) { m.set_accumulate(65); }), "accumulate");
  expect_refused(with([](pb::FrameRequest& m) {
                   m.set_accumulate(2);
                   m.mutable_settings()->set_resolution_level(1);
                 }),
                 "still frame");
  expect_refused(with([](pb::FrameRequest& m) { m.mutable_settings()->set_jitter(-1); }), "jitter");
}

TEST(CodecDecode, DatasetAndTransferFunctionIds) {
  expect_refused(with([](pb::FrameRequest& m) { m.set_dataset("../../etc"); }), "dataset id");
  expect_refused(with([](pb::FrameRequest& m) { m.set_dataset("a/b"); }), "dataset id");
  expect_refused(with([](pb::FrameRequest& m) { m.set_dataset(std::string(200, 'x')); }),
                 "longer than");
  expect_refused(with([](pb::FrameRequest& m) { m.clear_transfer_function(); }),
                 "transfer function is missing");
  expect_refused(with([](pb::FrameRequest& m) { m.mutable_transfer_function()->clear_id(); }),
                 "transfer function id is missing");
}

TEST(CodecDecode, InvalidTransferFunctionBody) {
  expect_refused(with([](pb::FrameRequest& m) {
                   m.mutable_transfer_function()->mutable_body()->mutable_opacity(1)->set_alpha(
                       std::nanf(""));
                 }),
                 "opacity");
  expect_refused(with([](pb::FrameRequest& m) {
                   m.mutable_transfer_function()->mutable_body()->mutable_opacity(0)->set_value(
                       1000);
                 }),
                 "sorted");
  expect_refused(with([](pb::FrameRequest& m) {
                   m.mutable_transfer_function()->mutable_body()->clear_color();
                 }),
                 "no color points");
  // A label map: an id past 65535 (uint32 on the wire), two of one id, a curve beside it.
  auto label_map = [](pb::FrameRequest& m) {
    pb::TransferFunction* body = m.mutable_transfer_function()->mutable_body();
    body->Clear();
    body->add_labels()->set_id(1);
    return body;
  };
  expect_refused(with([&](pb::FrameRequest& m) { label_map(m)->mutable_labels(0)->set_id(4000000000u); }),
                 "label ids must be within");
  expect_refused(with([&](pb::FrameRequest& m) { label_map(m)->add_labels()->set_id(1); }), "unique");
  expect_refused(with([&](pb::FrameRequest& m) { label_map(m)->mutable_labels(0)->set_a(2); }),
                 "within [0, 1]");
  expect_refused(with([&](pb::FrameRequest& m) { label_map(m)->add_gradient_opacity(); }),
                 "gradient_opacity does not apply");
}

TEST(CodecDecode, OversizedMessage) {
  std::string big = with([](pb::FrameRequest& m) {
    m.set_session(std::string(kMaxFrameRequestBytes, 'x'));
  });
  expect_refused(big, "limit");
}

// --- Messages between the coordinator and the workers --------------------------------------

WorkerPlan test_plan() {
  WorkerPlan p;
  p.frame_id = 77;
  p.worker = 1;
  p.dataset = "ct";
  p.brick_edge = 32;
  p.camera = test_camera();
  p.settings.width = 64;
  p.settings.height = 48;
  p.transfer_function = {"bone", 3, test_tf()};
  p.regions = {{0, 0, 64, 24}, {0, 24, 64, 48}};
  p.tile_endpoints = {"tcp://10.0.0.1:5000", "tcp://10.0.0.2:5000"};
  p.front_to_back = {4, 2, 9};
  p.projects = {2, 9};
  p.transfers = {{9, 0, 1}};
  p.evictions = {5};
  p.holdings = {2, 9, 11};
  return p;
}

// A plan edited on the wire, decoded again.
Result<CoordinatorMessage> plan_with(const std::function<void(pb::FramePlan&)>& edit) {
  pb::CoordinatorMessage msg;
  msg.ParseFromString(encode(CoordinatorMessage{test_plan()}));
  edit(*msg.mutable_frame_plan());
  return decode_coordinator_message(msg.SerializeAsString());
}

void expect_error(const Status& st, const std::string& needle) {
  ASSERT_FALSE(st.ok()) << "accepted; wanted an error about " << needle;
  EXPECT_NE(st.message().find(needle), std::string::npos) << st.message();
}

TEST(CodecMessages, PlanRoundTrip) {
  auto m = decode_coordinator_message(encode(CoordinatorMessage{test_plan()}));
  ASSERT_TRUE(m.ok()) << m.message();
  const WorkerPlan& p = std::get<WorkerPlan>(*m);
  const WorkerPlan want = test_plan();
  EXPECT_EQ(p.frame_id, 77u);
  EXPECT_EQ(p.worker, 1);
  EXPECT_EQ(p.dataset, "ct");
  EXPECT_EQ(p.brick_edge, 32);
  EXPECT_EQ(p.camera.eye.y, want.camera.eye.y);
  EXPECT_EQ(p.settings.height, 48);
  ASSERT_TRUE(p.transfer_function.body);
  EXPECT_EQ(transfer_function_to_json(*p.transfer_function.body), transfer_function_to_json(test_tf()));
  ASSERT_EQ(p.regions.size(), 2u);
  EXPECT_EQ(p.regions[1].y0, 24);
  EXPECT_EQ(p.tile_endpoints, want.tile_endpoints);
  EXPECT_EQ(p.front_to_back, want.front_to_back);
  EXPECT_EQ(p.projects, want.projects);
  ASSERT_EQ(p.transfers.size(), 1u);
  EXPECT_EQ(p.transfers[0].brick, 9);
  EXPECT_EQ(p.transfers[0].to, 1);
  EXPECT_EQ(p.evictions, want.evictions);
  EXPECT_EQ(p.holdings, want.holdings);
  EXPECT_EQ(p.settings.window, PixelRect{});
  EXPECT_FALSE(p.rgb8);
  WorkerPlan in_8_bits = want;
  in_8_bits.rgb8 = true;
  auto m8 = decode_coordinator_message(encode(CoordinatorMessage{in_8_bits}));
  ASSERT_TRUE(m8.ok()) << m8.message();
  EXPECT_TRUE(std::get<WorkerPlan>(*m8).rgb8);
}

// A plan's strip window travels; one outside the image is refused.
TEST(CodecMessages, PlanWindows) {
  WorkerPlan plan = test_plan();
  plan.settings.window = {0, 24, plan.settings.width, 48};
  auto m = decode_coordinator_message(encode(CoordinatorMessage{plan}));
  ASSERT_TRUE(m.ok()) << m.message();
  EXPECT_EQ(std::get<WorkerPlan>(*m).settings.window, plan.settings.window);
  plan.settings.window = {0, 24, plan.settings.width, 49};
  m = decode_coordinator_message(encode(CoordinatorMessage{plan}));
  ASSERT_FALSE(m.ok());
  EXPECT_NE(m.message().find("window"), std::string::npos) << m.message();
}

TEST(CodecMessages, PlansThatContradictThemselvesAreRefused) {
  expect_error(plan_with([](pb::FramePlan& p) { p.set_worker(2); }).status(), "worker 2 of 2");
  expect_error(plan_with([](pb::FramePlan& p) { p.add_regions(); }).status(), "3 regions and 2 tile endpoints");
  expect_error(plan_with([](pb::FramePlan& p) { p.mutable_regions(0)->set_y0(INT32_MIN); }).status(),
               "outside the image");
  expect_error(plan_with([](pb::FramePlan& p) { p.mutable_regions(1)->set_y1(49); }).status(),
               "outside the image");
  expect_error(plan_with([](pb::FramePlan& p) { p.mutable_transfers(0)->set_to_worker(5); }).status(),
               "transfer of brick 9");
  expect_error(plan_with([](pb::FramePlan& p) { p.set_projects(0, -1); }).status(), "brick -1");
  expect_error(plan_with([](pb::FramePlan& p) { p.set_brick_edge(0); }).status(), "brick edge");
  expect_error(plan_with([](pb::FramePlan& p) { p.set_dataset("../x"); }).status(), "dataset id");
  expect_error(plan_with([](pb::FramePlan& p) { p.mutable_camera()->mutable_eye()->set_x(NAN); }).status(),
               "coordinator message: frame plan");
  expect_error(decode_coordinator_message("\x22\x03\x0a").status(), "malformed");
  expect_error(decode_coordinator_message("").status(), "no known body");
}

TEST(CodecMessages, RegionRoundTripAndRefusals) {
  RegionResult r;
  r.frame_id = 5;
  r.worker = 1;
  r.rect = {0, 24, 3, 26};
  r.rgba.assign(3 * 2 * 4, 0x3c00);
  r.bricks = {2, 9};
  r.brick_cost_ns = {1500, 20};
  r.run_cost_ns = {700};  // rows 24..26: one run of 16
  r.stats.samples = 1234;
  r.worker_stats.project_ms = 4.5;
  auto back = decode_worker_message(encode(WorkerMessage{r}));
  ASSERT_TRUE(back.ok()) << back.message();
  const auto& got = std::get<RegionResult>(*back);
  EXPECT_EQ(got.rgba, r.rgba);
  EXPECT_EQ(got.bricks, r.bricks);
  EXPECT_EQ(got.brick_cost_ns, r.brick_cost_ns);
  EXPECT_EQ(got.run_cost_ns, r.run_cost_ns);
  EXPECT_EQ(got.stats.samples, 1234);
  EXPECT_EQ(got.worker_stats.project_ms, 4.5);

  RegionResult failed;
  failed.frame_id = 7;
  failed.error = Error{ErrorCode::unknown_transfer_function, "never sent"};
  auto e = decode_worker_message(encode(WorkerMessage{failed}));
  ASSERT_TRUE(e.ok());
  ASSERT_TRUE(std::get<RegionResult>(*e).error);
  EXPECT_EQ(std::get<RegionResult>(*e).error->code, ErrorCode::unknown_transfer_function);

  RegionResult short_ = r;
  short_.rgba.pop_back();
  expect_error(decode_worker_message(encode(WorkerMessage{short_})).status(), "pixels");
  RegionResult huge = r;
  huge.rect = {INT32_MIN, INT32_MIN, INT32_MAX, INT32_MAX};  // no overflow into a small size
  expect_error(decode_worker_message(encode(WorkerMessage{huge})).status(), "pixels");
  RegionResult costs = r;
  costs.brick_cost_ns.pop_back();
  expect_error(decode_worker_message(encode(WorkerMessage{costs})).status(), "2 bricks and 1 costs");
  costs.brick_cost_ns = {1, NAN};
  expect_error(decode_worker_message(encode(WorkerMessage{costs})).status(), "within an hour");
  costs.brick_cost_ns = {1, 1e300};  // finite, and would swamp the planner's sums
  expect_error(decode_worker_message(encode(WorkerMessage{costs})).status(), "within an hour");
  RegionResult runs = r;
  runs.run_cost_ns = {1, 2};  // a region of two rows in one run
  expect_error(decode_worker_message(encode(WorkerMessage{runs})).status(), "1 runs of rows, not 2");
  runs.run_cost_ns = {INFINITY};
  expect_error(decode_worker_message(encode(WorkerMessage{runs})).status(), "run's cost");
}

// A finished band in 8 bits (WorkerPlan::rgb8) travels instead of half precision: 3 bytes a
// pixel of its rectangle, any values; short, long, or beside halves it is refused.
TEST(CodecMessages, RegionsIn8Bits) {
  RegionResult r;
  r.frame_id = 5;
  r.rect = {0, 24, 3, 26};
  for (int i = 0; i < 3 * 2 * 3; ++i) r.rgb8.push_back(char(i * 14));
  auto back = decode_worker_message(encode(WorkerMessage{r}));
  ASSERT_TRUE(back.ok()) << back.message();
  EXPECT_EQ(std::get<RegionResult>(*back).rgb8, r.rgb8);
  EXPECT_TRUE(std::get<RegionResult>(*back).rgba.empty());

  for (int extra : {-1, 1, 3}) {
    RegionResult wrong = r;
    wrong.rgb8.resize(size_t(int(r.rgb8.size()) + extra));
    expect_error(decode_worker_message(encode(WorkerMessage{wrong})).status(),
                 "bytes of 8-bit pixels for a rectangle of 6 pixels");
  }
  pb::WorkerMessage both;
  auto* x = both.mutable_region_image();
  to_proto(r.rect, x->mutable_rect());
  x->set_rgb8(r.rgb8);
  x->set_rgba(std::string(3 * 2 * 8, '\0'));
  expect_error(decode_worker_message(both.SerializeAsString()).status(),
               "both half precision and 8 bits");
}

TEST(CodecMessages, TileBatchesAndBrickTransfers) {
  TileBatch b{9, 2, {}, true};
  b.pieces.push_back({4, {1, 2, 3, 3}, std::vector<uint16_t>(2 * 1 * 4, 7)});
  auto back = decode_peer_message(encode(PeerMessage{b}));
  ASSERT_TRUE(back.ok()) << back.message();
  const auto& got = std::get<TileBatch>(*back);
  EXPECT_EQ(got.frame_id, 9u);
  EXPECT_EQ(got.from_worker, 2);
  EXPECT_TRUE(got.last);
  ASSERT_EQ(got.pieces.size(), 1u);
  EXPECT_EQ(got.pieces[0].rgba, b.pieces[0].rgba);

  TileBatch forged = b;
  forged.pieces[0].rect = {0, INT32_MIN, 1, INT32_MIN + 1};  // one pixel, far away: the
  forged.pieces[0].rgba.assign(4, 0);                        // receiver's region check
  EXPECT_TRUE(decode_peer_message(encode(PeerMessage{forged})).ok());
  forged.pieces[0].rect = {0, INT32_MIN, 1, INT32_MAX};  // 2^32 rows do not fit in 8 bytes
  expect_error(decode_peer_message(encode(PeerMessage{forged})).status(), "pixels");
  forged.pieces[0].rect = {3, 0, 1, 1};  // inverted
  expect_error(decode_peer_message(encode(PeerMessage{forged})).status(), "pixels");
  forged.pieces[0] = {-3, {0, 0, 1, 1}, std::vector<uint16_t>(4, 0)};
  expect_error(decode_peer_message(encode(PeerMessage{forged})).status(), "brick -3");

  BrickTransfer t{9, "ct", 12, 0, std::string(27, '\x05')};
  auto bt = decode_peer_message(encode(PeerMessage{t}));
  ASSERT_TRUE(bt.ok());
  EXPECT_EQ(std::get<BrickTransfer>(*bt).voxels, t.voxels);
  t.dataset = "/etc";
  expect_error(decode_peer_message(encode(PeerMessage{t})).status(), "dataset id");
}

TEST(CodecMessages, FrameResultsAndRegistrations) {
  FrameResult r;
  r.request_id = 3;
  r.image = {0x89, 'P', 'N', 'G'};
  r.format = ImageFormat::png;
  r.width = 4;
  r.height = 2;
  r.cluster.bricks_moved = 6;
  auto back = decode_frame_result(encode(r));
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(back->image, r.image);
  EXPECT_EQ(back->format, ImageFormat::png);
  EXPECT_EQ(back->cluster.bricks_moved, 6);
  FrameResult e;
  e.request_id = 4;
  e.error = Error{ErrorCode::overloaded, "retry"};
  back = decode_frame_result(encode(e));
  ASSERT_TRUE(back.ok() && back->error);
  EXPECT_EQ(error_code_name(back->error->code), "ERROR_CODE_OVERLOADED");

  auto reg = decode_worker_message(encode(WorkerMessage{Registration{2, -5, "tcp://h:1", "h"}}));
  ASSERT_TRUE(reg.ok());
  EXPECT_EQ(std::get<Registration>(*reg).memory_budget_bytes, 0);  // a negative budget: none
  EXPECT_EQ(std::get<Registration>(*reg).tile_endpoint, "tcp://h:1");
}

// A tile endpoint goes into every worker's connect: only tcp://HOST:PORT is accepted.
TEST(CodecMessages, TileEndpointsAreTcpHostPort) {
  auto reg = [](const std::string& e) {
    return decode_worker_message(encode(WorkerMessage{Registration{1, 0, e, "h"}})).status();
  };
  for (const char* good : {"tcp://10.0.0.7:5601", "tcp://worker-3.cluster.local:1", "tcp://[::1]:65535"})
    EXPECT_TRUE(reg(good).ok()) << good;
  for (const char* bad : {"", "tcp://", "tcp://h", "tcp://h:", "tcp://h:0", "tcp://h:65536",
                          "tcp://*:5", "ipc:///tmp/x", "inproc://x", "tcp://a b:5", "tcp://h:5x"})
    expect_error(reg(bad), "is not tcp://HOST:PORT");
  expect_error(plan_with([](pb::FramePlan& p) { p.set_tile_endpoints(0, "tcp://"); }).status(),
               "is not tcp://HOST:PORT");
}

// --- Dataset queries ---------------------------------------------------------------------------

TEST(CodecDatasets, QueriesAreToldFromFrameRequests) {
  const std::string one = encode(DatasetQuery{42, "ct_head"});
  ASSERT_TRUE(is_dataset_query(one));
  auto q = decode_dataset_query(one);
  ASSERT_TRUE(q.ok()) << q.message();
  EXPECT_EQ(q->request_id, 42u);
  EXPECT_EQ(q->dataset, "ct_head");
  // The listing's query carries no field of its own but is still a query.
  const std::string all = encode(DatasetQuery{});
  ASSERT_TRUE(is_dataset_query(all));
  ASSERT_TRUE(decode_dataset_query(all).ok());
  EXPECT_TRUE(decode_dataset_query(all)->dataset.empty());
  // Frame requests, garbage and nothing are not queries (the frame request's decoder says why).
  EXPECT_FALSE(is_dataset_query(encode(test_request())));
  EXPECT_FALSE(is_dataset_query(""));
  EXPECT_FALSE(is_dataset_query("\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff"));
  expect_error(decode_dataset_query(encode(test_request())).status(), "dataset_query is missing");
  // A query read as a frame request (by a coordinator older than queries) is refused there.
  expect_refused(one, "dataset id is missing");
}

TEST(CodecDatasets, QueriesWithBadIdsAreRefusedAndKeepTheirId) {
  for (const char* bad : {"../etc", ".hidden", "a/b", "a b"}) {
    const std::string bytes = encode(DatasetQuery{7, bad});
    ASSERT_TRUE(is_dataset_query(bytes));
    expect_error(decode_dataset_query(bytes).status(), "dataset id");
    EXPECT_EQ(dataset_query_id(bytes), 7u);
  }
  expect_error(decode_dataset_query(encode(DatasetQuery{1, std::string(kMaxIdLength + 1, 'a')}))
                   .status(), "longer than");
  const std::string huge = encode(DatasetQuery{1, std::string(kMaxFrameRequestBytes, 'a')});
  EXPECT_FALSE(is_dataset_query(huge));
  expect_error(decode_dataset_query(huge).status(), "more than the limit");
}

DatasetReply test_reply() {
  DatasetReply r;
  r.request_id = 9;
  r.datasets = {{"ct", "CT head", {256, 256, 113}, {0.5f, 0.5f, 1.25f}, 8, std::nullopt},
                {"mri-2", "IRM \xc3\xa9t\xc3\xa9", {64, 32, 16}, {1, 2, 3}, 16,
                 ValueRange{3, 4000}}};
  r.truncated = true;
  return r;
}

TEST(CodecDatasets, ReplyRoundTrip) {
  const DatasetReply r = test_reply();
  auto back = decode_dataset_reply(encode(r));
  ASSERT_TRUE(back.ok()) << back.message();
  EXPECT_EQ(back->request_id, 9u);
  EXPECT_TRUE(back->truncated);
  EXPECT_FALSE(back->error);
  ASSERT_EQ(back->datasets.size(), 2u);
  for (size_t i = 0; i < 2; ++i) {
    const ServedDataset &a = back->datasets[i], &b = r.datasets[i];
    EXPECT_EQ(a.id, b.id);
    EXPECT_EQ(a.name, b.name);
    EXPECT_EQ(a.dims, b.dims);
    expect_eq(a.spacing, b.spacing);
    EXPECT_EQ(a.bits, b.bits);
    ASSERT_EQ(a.values.has_value(), b.values.has_value());
    if (a.values) {
      EXPECT_EQ(a.values->min, b.values->min);
      EXPECT_EQ(a.values->max, b.values->max);
    }
  }
  DatasetReply e;
  e.request_id = 5;
  e.error = Error{ErrorCode::unknown_dataset, "unknown dataset 'x'"};
  back = decode_dataset_reply(encode(e));
  ASSERT_TRUE(back.ok() && back->error);
  EXPECT_EQ(back->request_id, 5u);
  EXPECT_EQ(back->error->code, ErrorCode::unknown_dataset);
  EXPECT_EQ(back->error->message, "unknown dataset 'x'");
  EXPECT_TRUE(back->datasets.empty());
  // A FrameResult's error (what a coordinator older than queries answers) reads the same.
  FrameResult old;
  old.error = Error{ErrorCode::invalid_request, "frame request: dataset id is missing"};
  back = decode_dataset_reply(encode(old));
  ASSERT_TRUE(back.ok() && back->error);
  EXPECT_EQ(back->error->message, old.error->message);
}

std::string reply_with(const std::function<void(pb::DatasetReply&)>& edit) {
  pb::DatasetReply msg;
  RA_CHECK(msg.ParseFromString(encode(test_reply())));
  edit(msg);
  return msg.SerializeAsString();
}

TEST(CodecDatasets, RepliesBeyondTheirBoundsAreRefused) {
  auto refused = [](const std::function<void(pb::DatasetReply&)>& edit, const std::string& needle) {
    expect_error(decode_dataset_reply(reply_with(edit)).status(), needle);
  };
  auto first = [](pb::DatasetReply& m) { return m.mutable_datasets(0); };
  auto second = [](pb::DatasetReply& m) { return m.mutable_datasets(1); };
  refused([&](pb::DatasetReply& m) {
    for (size_t i = 0; i < kMaxDatasetsListed; ++i) *m.add_datasets() = m.datasets(0);
  }, "more than 256");
  refused([&](pb::DatasetReply& m) { first(m)->set_id("../x"); }, "dataset id");
  refused([&](pb::DatasetReply& m) { first(m)->clear_id(); }, "dataset id is missing");
  refused([&](pb::DatasetReply& m) {
    first(m)->set_name(std::string(kMaxDatasetNameBytes + 1, 'n'));
  }, "longer than 256");
  refused([&](pb::DatasetReply& m) { first(m)->set_name("a\x1b[2Jb"); }, "control characters");
  refused([&](pb::DatasetReply& m) { first(m)->mutable_dims()->RemoveLast(); }, "2 dims, not 3");
  refused([&](pb::DatasetReply& m) { first(m)->set_dims(0, 1); }, "each must be between 2");
  refused([&](pb::DatasetReply& m) { first(m)->set_bits(12); }, "bits must be 8 or 16");
  refused([&](pb::DatasetReply& m) { first(m)->clear_spacing(); }, "spacing is missing");
  for (float bad : {0.0f, -1.0f, std::numeric_limits<float>::quiet_NaN(),
                    std::numeric_limits<float>::infinity()})
    refused([&](pb::DatasetReply& m) { first(m)->mutable_spacing()->set_y(bad); }, "spacing");
  refused([&](pb::DatasetReply& m) { second(m)->mutable_values()->set_max(65536); },
          "not within 0..65535");
  refused([&](pb::DatasetReply& m) { second(m)->mutable_values()->set_min(4001); }, "not within");
  refused([&](pb::DatasetReply& m) { second(m)->mutable_values()->set_min(-1); }, "not within");
  refused([&](pb::DatasetReply& m) {
    second(m)->set_bits(8);  // values up to 4000 for 8-bit data
  }, "not within 0..255");
  refused([&](pb::DatasetReply& m) { m.mutable_error()->set_code(pb::ErrorCode(99)); },
          "error code");
  expect_error(decode_dataset_reply(std::string(kMaxDatasetReplyBytes + 1, '\0')).status(),
               "more than the limit");
  expect_error(decode_dataset_reply("\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff").status(),
               "malformed");
}

}  // namespace
}  // namespace ra
