// The one place where wire types (proto/rendasunder/v1/render.proto) meet the core's structs.
// Everything else in C++ works on ra:: structs; processes call these at their sockets.
//
// to_proto fills a message from a struct; from_proto reads one back. Conversions that can meet a
// value the core has no name for (an unknown enum number) return a Result. decode_* parse bytes
// from a socket and validate everything, so what they return is safe to render.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "camera.h"
#include "renderer.h"
#include "rendasunder/v1/render.pb.h"
#include "status.h"
#include "transfer_function.h"

namespace ra {

namespace pb = ::rendasunder::v1;

// Limits on what a request may carry.
constexpr size_t kMaxFrameRequestBytes = 1 << 20;
constexpr size_t kMaxIdLength = 128;  // dataset, transfer function and session ids

enum class ImageFormat { jpeg, png };

// A transfer function by (id, version); the body comes with the first use of a version.
struct TransferFunctionRef {
  std::string id;
  uint64_t version = 0;
  std::optional<TransferFunction> body;
};

// What a client asks the coordinator for: one frame.
struct FrameRequest {
  uint64_t request_id = 0;
  std::string dataset;
  Camera camera;
  RenderSettings settings;
  TransferFunctionRef transfer_function;
  ImageFormat format = ImageFormat::jpeg;
  int jpeg_quality = 0;  // 1..100; 0: the coordinator's default
  std::string session;
};

// One worker's part of a cluster frame.
struct WorkerStats {
  int worker = -1;
  double project_ms = 0, composite_ms = 0, transfer_ms = 0;
  int64_t tile_bytes = 0;  // tile-piece bytes it sent
  int bricks = 0;          // bricks it projected
};

// A projected brick's screen rectangle and the worker that projected it.
struct BrickFootprint {
  int brick = -1, worker = -1;
  PixelRect rect;
};

// The cluster's figures for a frame, beside the core's FrameStats.
struct ClusterStats {
  double plan_ms = 0, encode_ms = 0;
  std::vector<WorkerStats> workers;
  int64_t tile_bytes = 0, brick_bytes = 0;
  int bricks_moved = 0;
  double estimated_balance = 1, measured_balance = 1;
  std::vector<BrickFootprint> footprints;  // front to back
};

void to_proto(Vec3 v, pb::Vec3* out);
Vec3 from_proto(const pb::Vec3& v);

void to_proto(const Camera& c, pb::Camera* out);
Camera from_proto(const pb::Camera& c);  // not validated: see validate(const Camera&)

void to_proto(const TransferFunction& tf, pb::TransferFunction* out);
TransferFunction from_proto(const pb::TransferFunction& tf);  // not validated: see validate()

void to_proto(const TransferFunctionRef& ref, pb::TransferFunctionRef* out);
TransferFunctionRef from_proto(const pb::TransferFunctionRef& ref);

// Absent optional fields take the core's defaults; the thread count is not sent (it is each
// process's own). Unknown mode or partition numbers are an error; ranges are not checked here
// (validate(const RenderSettings&)).
void to_proto(const RenderSettings& s, pb::RenderSettings* out);
Result<RenderSettings> from_proto(const pb::RenderSettings& s);

void to_proto(const PixelRect& r, pb::PixelRect* out);
PixelRect from_proto(const pb::PixelRect& r);

void to_proto(const FrameStats& stats, pb::FrameStats* out);  // the core's fields
void to_proto(const ClusterStats& stats, pb::FrameStats* out);  // the cluster's fields
FrameStats frame_stats_from_proto(const pb::FrameStats& stats);
ClusterStats cluster_stats_from_proto(const pb::FrameStats& stats);

void to_proto(const WorkerStats& w, pb::WorkerStats* out);
WorkerStats from_proto(const pb::WorkerStats& w);

void to_proto(const FrameRequest& r, pb::FrameRequest* out);
std::string encode_frame_request(const FrameRequest& r);
// Parses and validates a FrameRequest from a socket: malformed or oversized bytes, a missing or
// invalid camera (NaN, infinity, degenerate), settings out of range (image size), unknown enum
// numbers, a bad dataset or transfer function id, an invalid transfer function body and a JPEG
// quality outside 0..100 each give an error naming the problem.
Result<FrameRequest> decode_frame_request(std::string_view bytes);

}  // namespace ra
