import { create, fromBinary, toBinary } from "@bufbuild/protobuf";
import { describe, expect, it } from "vitest";
import { volumeBox } from "../src/camera";
import { cameraFromProto, cameraToProto, decodeServer, encodeClient, tfToProto } from "../src/codec";
import { ErrorCode } from "../src/gen/rendasunder/v1/render_pb";
import { ClientMessageSchema, ServerMessageSchema } from "../src/gen/rendasunder/v1/session_pb";
import { orbitCamera } from "./orbit";

describe("protobuf codec", () => {
  it("round-trips a camera update as the gateway reads it", () => {
    const cam = orbitCamera(volumeBox([10, 10, 10], [1, 1, 1]), 30, 20, 2);
    const bytes = encodeClient({ case: "camera", value: { camera: cameraToProto(cam), moving: true, sequence: 42n } });
    const back = fromBinary(ClientMessageSchema, bytes);
    expect(back.body.case).toBe("camera");
    if (back.body.case !== "camera") return;
    expect(back.body.value.sequence).toBe(42n);
    expect(back.body.value.moving).toBe(true);
    const c = cameraFromProto(back.body.value.camera!);
    for (let a = 0; a < 3; a++) expect(c.eye[a]).toBeCloseTo(cam.eye[a], 4); // float32 on the wire
  });

  it("decodes a server frame and an error", () => {
    const frame = create(ServerMessageSchema, {
      body: { case: "frame", value: { sequence: 3n, image: new Uint8Array([0xff, 0xd8]), width: 800, height: 600, scale: 0.5 } },
    });
    const m = decodeServer(toBinary(ServerMessageSchema, frame));
    expect(m.body.case).toBe("frame");
    if (m.body.case === "frame") expect(m.body.value.width).toBe(800);
    const err = decodeServer(toBinary(ServerMessageSchema, create(ServerMessageSchema, {
      body: { case: "error", value: { code: ErrorCode.UNKNOWN_DATASET, message: "unknown dataset 'x'" } },
    })));
    expect(err.body.case === "error" && err.body.value.message).toBe("unknown dataset 'x'");
  });

  it("refuses garbage instead of returning half a message", () => {
    expect(() => decodeServer(new Uint8Array([0xff, 0xff, 0xff, 0xff]))).toThrow();
  });

  it("converts the CLI's transfer-function JSON", () => {
    const tf = tfToProto({ opacity: [[0, 0], [255, 0.5]], color: [[0, 0, 0, 0], [255, 1, 1, 1]] });
    expect(tf.opacity[1].alpha).toBe(0.5);
    expect(tf.color[1].value).toBe(255);
  });
});
