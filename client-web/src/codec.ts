// The WebSocket protocol (proto/rendasunder/v1/session.proto), from the code protoc-gen-es
// generates into src/gen at build time: binary ClientMessage out, ServerMessage in.
import { create, fromBinary, toBinary } from "@bufbuild/protobuf";
import type { MessageInitShape } from "@bufbuild/protobuf";
import { CameraSchema, TransferFunctionSchema } from "./gen/rendasunder/v1/render_pb";
import type { Camera, TransferFunction } from "./gen/rendasunder/v1/render_pb";
import { ClientMessageSchema, ServerMessageSchema } from "./gen/rendasunder/v1/session_pb";
import type { ServerMessage } from "./gen/rendasunder/v1/session_pb";
import type { Cam } from "./camera";

export type ClientBody = MessageInitShape<typeof ClientMessageSchema>["body"];

export function encodeClient(body: ClientBody): Uint8Array {
  return toBinary(ClientMessageSchema, create(ClientMessageSchema, { body }));
}

export function decodeServer(bytes: Uint8Array): ServerMessage {
  return fromBinary(ServerMessageSchema, bytes);
}

export function cameraToProto(c: Cam): Camera {
  const v = (p: number[]) => ({ x: p[0], y: p[1], z: p[2] });
  return create(CameraSchema, { eye: v(c.eye), center: v(c.center), up: v(c.up), fovDeg: c.fov });
}

export function cameraFromProto(c: Camera): Cam {
  const v = (p?: { x: number; y: number; z: number }): [number, number, number] =>
    p ? [p.x, p.y, p.z] : [0, 0, 0];
  return { eye: v(c.eye), center: v(c.center), up: v(c.up), fov: c.fovDeg || 30 };
}

// The CLI's JSON form of a transfer function, as the REST API takes it.
export interface TfJson {
  opacity: [number, number][];
  color: [number, number, number, number][];
}

export function tfToProto(tf: TfJson): TransferFunction {
  return create(TransferFunctionSchema, {
    opacity: tf.opacity.map(([value, alpha]) => ({ value, alpha })),
    color: tf.color.map(([value, r, g, b]) => ({ value, r, g, b })),
  });
}
