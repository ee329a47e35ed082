// The one place where wire types (proto/rendasunder/v1/render.proto) meet the structs of
// messages.h. Everything else in C++ works on ra:: structs; the processes' ZeroMQ shells call
// encode and decode_* at their sockets, and their cores never see a protobuf type.
//
// encode() turns a message into bytes. decode_*() parse bytes from a socket and validate what a
// message can say about itself (messages.h), once, so what they return is safe to act on; an
// error names the message and the problem. to_proto/from_proto convert the parts; conversions
// that can meet a value the core has no name for (an unknown enum number) return a Result.
#pragma once

#include <string>
#include <string_view>

#include "messages.h"
#include "rendasunder/v1/render.pb.h"
#include "status.h"

namespace ra {

namespace pb = ::rendasunder::v1;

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
std::string encode(const FrameRequest& r);
// Parses and validates a FrameRequest from a socket: malformed or oversized bytes, a missing or
// invalid camera (NaN, infinity, degenerate), settings out of range (image size), unknown enum
// numbers, a bad dataset or transfer function id, an invalid transfer function body and a JPEG
// quality outside 0..100 each give an error naming the problem.
Result<FrameRequest> decode_frame_request(std::string_view bytes);
// The request_id of bytes that decode_frame_request refused, for the error's reply to name (the
// client waits for that id); 0 where even the id cannot be read.
uint64_t frame_request_id(std::string_view bytes);

std::string encode(const FrameResult& r);
Result<FrameResult> decode_frame_result(std::string_view bytes);

// Dataset queries share the client socket with FrameRequests: a query goes as a ClientRequest with
// its dataset_query set, and bytes without one are a FrameRequest (render.proto).
std::string encode(const DatasetQuery& q);
bool is_dataset_query(std::string_view bytes);  // else decode them as a FrameRequest
// A dataset id, when given, must be plain (is_plain_id).
Result<DatasetQuery> decode_dataset_query(std::string_view bytes);
// The request_id of bytes that decode_dataset_query refused; 0 where it cannot be read.
uint64_t dataset_query_id(std::string_view bytes);
std::string encode(const DatasetReply& r);
// At most kMaxDatasetsListed datasets, each with a plain id, a name of at most
// kMaxDatasetNameBytes without control characters, valid dims and bits (validate_dims), positive
// finite spacing, and values (if any) within the bits; at most kMaxDatasetReplyBytes in all.
Result<DatasetReply> decode_dataset_reply(std::string_view bytes);

// Between the coordinator and its workers, and between workers. Plans: a valid camera, settings
// and transfer function, regions inside the image, one tile endpoint a region, the recipient and
// every transfer's workers among them. Regions and tile pieces: pixels for exactly their
// rectangle (in 64-bit arithmetic), one cost a brick. Ids of bricks are not negative; whether
// they exist is the receiver's to check.
std::string encode(WorkerMessage m);  // moved from, where it is a region: no copy of its pixels
std::string encode(const CoordinatorMessage& m);
std::string encode(const PeerMessage& m);
Result<WorkerMessage> decode_worker_message(std::string_view bytes);
Result<CoordinatorMessage> decode_coordinator_message(std::string_view bytes);
Result<PeerMessage> decode_peer_message(std::string_view bytes);

}  // namespace ra
