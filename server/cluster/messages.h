// The cluster's protocol written down as plain structs: every message between client,
// coordinator and workers (proto/rendasunder/v1/render.proto is their wire form, and codec.h the
// one place that converts). The coordinator's and worker's cores take and return only these.
//
//   client -> coordinator   FrameRequest                 coordinator -> client   FrameResult
//                           DatasetQuery                                         DatasetReply
//   worker -> coordinator   Registration, Heartbeat, RegionResult
//   coordinator -> worker   Welcome, Heartbeat, WorkerPlan
//   worker -> worker        TileBatch, BrickTransfer
//
// What a decoder returns is consistent in itself (sizes match their rectangles, indices are in
// range of the message's own lists, cameras and settings are valid); what only the receiver
// knows (the dataset's brick count, the plan a region answers) its core checks.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "camera.h"
#include "frame.h"
#include "renderer.h"
#include "transfer_function.h"

namespace ra {

// Limits on what a message may carry.
constexpr size_t kMaxFrameRequestBytes = 1 << 20;
constexpr size_t kMaxMessageBytes = size_t(256) << 20;  // a 4K frame of half-float tiles fits
constexpr size_t kMaxIdLength = 128;  // dataset, transfer function and session ids
// Whether `id` may name a dataset, transfer function or session: 1..kMaxIdLength letters, digits,
// '_', '-' and '.', not '.' first (dataset ids are folder names: no separators, no "..").
bool is_plain_id(const std::string& id);
// A DatasetReply: the datasets it lists, and the bytes of each one's name.
constexpr size_t kMaxDatasetsListed = 256;
constexpr size_t kMaxDatasetNameBytes = 256;
constexpr size_t kMaxDatasetReplyBytes = 1 << 20;  // 256 datasets of 128 + 256 bytes fit

// How long a frame (or one strip of a frame rendered in strips) may take, at the coordinator
// and at each worker, before it is given up; a request's own timeout_ms is at most an hour.
constexpr double kFrameTimeoutMs = 30000;
constexpr double kMaxTimeoutMs = 3600e3;

// render.proto's ErrorCode, number for number: one list for the cluster, the gateway and the
// browser.
enum class ErrorCode {
  unspecified = 0,
  invalid_request = 1,            // malformed, out of range or inconsistent
  unknown_dataset = 2,
  unknown_transfer_function = 3,  // resend the TransferFunctionRef with its body
  overloaded = 4,                 // too many frames pending; retry later
  unavailable = 5,                // no workers, or the dataset cannot be served now
  internal = 6,
  unauthorized = 7,
  not_found = 8,
  too_large = 9,
  rate_limited = 10,
  conflict = 11,
  deadline_exceeded = 12,
};
std::string error_code_name(ErrorCode code);  // "ERROR_CODE_INVALID_REQUEST", as render.proto has it

struct Error {
  ErrorCode code = ErrorCode::internal;
  std::string message;
};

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
  double timeout_ms = 0;  // how long the client waits, from arrival; 0: no limit
  int accumulate = 1;     // the mean of this many jittered frames (1..kMaxAccumulate; level 0)
  bool yields = false;    // the accumulation ends early for a newer request of its session
};

// One worker's part of a cluster frame.
struct WorkerStats {
  int worker = -1;
  double project_ms = 0, composite_ms = 0;
  double transfer_ms = 0;  // waiting for the bricks moved to it, before projecting
  double exchange_ms = 0;  // from its projection's end to the last tile batch for its region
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
  double plan_ms = 0, assemble_ms = 0, encode_ms = 0;
  std::vector<WorkerStats> workers;
  int64_t tile_bytes = 0, brick_bytes = 0;
  int bricks_moved = 0;
  double estimated_balance = 1, measured_balance = 1;
  std::vector<BrickFootprint> footprints;  // front to back
  // How the frame went across the workers: image_tiled, each traced a band of rows across every
  // brick; object_blocked, they projected bricks and composited each other's tiles.
  Partition partition = Partition::object_blocked;
};

// The coordinator's answer to a FrameRequest: the encoded frame, or an error.
struct FrameResult {
  uint64_t request_id = 0;
  std::optional<Error> error;  // set instead of the image
  std::vector<uint8_t> image;  // encoded in `format`
  ImageFormat format = ImageFormat::jpeg;
  int width = 0, height = 0;
  FrameStats stats;
  ClusterStats cluster;
};

// What a client asks the coordinator about the datasets it serves: one, or (dataset empty) all.
struct DatasetQuery {
  uint64_t request_id = 0;
  std::string dataset;
};

// A dataset the coordinator serves, as a client sets up views of it: the camera from its box
// (dims, spacing), transfer-function presets from its bits and values.
struct ServedDataset {
  std::string id;
  std::string name;  // at most kMaxDatasetNameBytes, no control characters
  Dims dims{0, 0, 0};
  Vec3 spacing{1, 1, 1};
  int bits = 8;
  std::optional<ValueRange> values;  // the values present: in the answer about one dataset only
};

// The coordinator's answer to a DatasetQuery: the dataset asked about, or every one it serves
// (sorted by id, at most kMaxDatasetsListed), or an error (UNKNOWN_DATASET for an unknown id).
struct DatasetReply {
  uint64_t request_id = 0;
  std::optional<Error> error;
  std::vector<ServedDataset> datasets;
  bool truncated = false;  // the listing stopped at a bound: the coordinator serves more
};

// A worker introduces itself; the coordinator answers with a Welcome.
struct Registration {
  int threads = 1;
  int64_t memory_budget_bytes = 0;  // for brick cache slots; 0: unlimited
  std::string tile_endpoint;        // where peers reach it, e.g. tcp://10.0.0.7:5601
  std::string host;                 // for logs
};

struct Welcome {
  int worker = -1;  // its registration's number, for logs; plans carry the index per frame
  int heartbeat_ms = 250;
  int liveness = 4;  // intervals without any message before the peer is dead
};

// Any message counts as a heartbeat; this one is sent when nothing else is.
struct Heartbeat {};

// One worker's part of a frame plan (§6.2).
struct WorkerPlan {
  uint64_t frame_id = 0;  // the coordinator's, unique per frame; on every log line about it
  int worker = 0;         // the recipient's index in regions, tile_endpoints and transfers
  std::string dataset;
  int brick_edge = 0;  // the bricking every process of the cluster uses
  Camera camera;
  RenderSettings settings;                 // threads: 0 (each process's own)
  TransferFunctionRef transfer_function;   // with its body the first time this worker needs it
  std::vector<PixelRect> regions;          // regions[w]: the part of the screen worker w composites
  std::vector<std::string> tile_endpoints; // tile_endpoints[w]: where worker w takes tile batches
  std::vector<int> front_to_back;  // bricks with a footprint, in visibility order (rank = index)
  std::vector<int> projects;       // bricks this worker projects
  std::vector<Transfer> transfers; // those this worker sends or receives, before projecting
  std::vector<int> evictions;      // bricks it drops after its transfers
  // Not empty when the caches start afresh (a new set of workers): every brick it holds now;
  // it drops the rest.
  std::vector<int> holdings;
  // The image partition's, for a frame the coordinator does not sum: the band comes back in the
  // frame's own 8 bits (RegionResult::rgb8) instead of half precision.
  bool rgb8 = false;
};

// A worker's composited region and what its bricks cost, or why it could not do its part.
struct RegionResult {
  uint64_t frame_id = 0;
  int worker = 0;
  std::optional<Error> error;   // set instead of the image
  PixelRect rect;               // the region
  std::vector<uint16_t> rgba;   // half precision, 4 a pixel, row-major over rect (encode_region)
  std::string rgb8;             // or (WorkerPlan::rgb8) 8-bit RGB over black, 3 a pixel, the same way
  std::vector<int> bricks;      // bricks it projected ...
  std::vector<double> brick_cost_ns;  // ... and what each cost (frame coherence)
  // The image partition's: the measured time of each run of kBandRows rows of the screen that
  // the region holds, from the run of its first row on (frame coherence for the bands' cuts).
  std::vector<double> run_cost_ns;
  FrameStats stats;             // its projection
  WorkerStats worker_stats;
};

// Tile pieces from one worker for the region of the one it goes to; every worker sends each
// other exactly one batch a frame, marked last.
struct TileBatch {
  uint64_t frame_id = 0;
  int from_worker = 0;
  std::vector<TilePiece> pieces;
  bool last = true;
};

// A brick's voxels, moved to the worker the plan has project it.
struct BrickTransfer {
  uint64_t frame_id = 0;
  std::string dataset;
  int brick = 0;
  int from_worker = 0;
  // Little-endian, X fastest, 1 or 2 bytes a voxel as the dataset's bits; empty: the sender has
  // not read the brick, and the receiver reads it from the dataset file.
  std::string voxels;
};

using WorkerMessage = std::variant<Registration, Heartbeat, RegionResult>;
using CoordinatorMessage = std::variant<Welcome, Heartbeat, WorkerPlan>;
using PeerMessage = std::variant<TileBatch, BrickTransfer>;

}  // namespace ra
