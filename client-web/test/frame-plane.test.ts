import * as THREE from "three";
import { describe, expect, it } from "vitest";
import { drawsExactly, frameTexture } from "../src/frame-plane";

// The shader's output is checked in Chromium (tests/python/test_client_upsampling.py); here, what
// it relies on: when a frame is drawn texel for texel, and a texture that hands it the bytes.
describe("frame plane", () => {
  it("draws a frame texel for texel only when it has the canvas's device pixels", () => {
    expect(drawsExactly({ width: 1920, height: 1080 }, { width: 1920, height: 1080 })).toBe(true);
    expect(drawsExactly({ width: 960, height: 540 }, { width: 1920, height: 1080 })).toBe(false);
    expect(drawsExactly({ width: 1920, height: 1080 }, { width: 1920, height: 1079 })).toBe(false);
  });

  it("keeps the frame's sRGB bytes as they are: no decoding, no sampler filtering, clamped edges", () => {
    const t = frameTexture({ width: 4, height: 2 } as ImageBitmap);
    expect(t.colorSpace).toBe(THREE.NoColorSpace);
    expect([t.minFilter, t.magFilter]).toEqual([THREE.NearestFilter, THREE.NearestFilter]);
    expect([t.wrapS, t.wrapT]).toEqual([THREE.ClampToEdgeWrapping, THREE.ClampToEdgeWrapping]);
    expect(t.generateMipmaps).toBe(false);
    expect(t.flipY).toBe(false);
  });
});
