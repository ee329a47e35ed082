// The server's frame over the whole canvas. A frame of the canvas's size (in device pixels) is
// drawn texel for texel, so a still frame reaches the screen byte for byte. A smaller one (a
// moving frame at a reduced size) is upsampled by Catmull-Rom. Measured on real frames of the CT
// head and an MRI against the full still frame (footprint PSNR), it beats bilinear, and is as
// good as a prefiltered cubic B-spline on the moving JPEG frames while being local: 16 texels,
// no prefilter pass, no float texture. Being interpolating, it keeps the frame's own pixels.
//
// The filter works on the bytes as they come, sRGB-encoded, not in linear light: a ray caster's
// pixel is a point sample of a picture it composites in those encoded values, so they are the
// values to interpolate between (measured, closer to the full frame than the same filter in
// linear light, most at the volume's sharp edges). The texture is therefore not marked sRGB, and
// nothing converts on the way out. Texels are fetched, not filtered by the sampler, so the result
// does not depend on the GPU's filtering precision; indices are clamped to the frame's edge.
import * as THREE from "three";

const vertexShader = /* glsl */ `
varying vec2 vUv;
void main() {
  vUv = uv;
  gl_Position = vec4(position.xy, 0.0, 1.0);
}`;

const fragmentShader = /* glsl */ `
uniform sampler2D frame;
uniform bool exact;
varying vec2 vUv;

vec3 texel(ivec2 p, ivec2 size) {
  return texelFetch(frame, clamp(p, ivec2(0), size - 1), 0).rgb;
}

// Catmull-Rom weights of the texels at -1, 0, 1 and 2 from the one below the point, at t in [0, 1).
vec4 catmullRom(float t) {
  float t2 = t * t, t3 = t2 * t;
  return 0.5 * vec4(-t3 + 2.0 * t2 - t, 3.0 * t3 - 5.0 * t2 + 2.0, -3.0 * t3 + 4.0 * t2 + t, t3 - t2);
}

void main() {
  ivec2 size = textureSize(frame, 0);
  vec2 p = vUv * vec2(size); // in texels; texel centres at half-texel offsets
  if (exact) {
    gl_FragColor = vec4(texel(ivec2(p), size), 1.0);
    return;
  }
  p -= 0.5;
  vec2 base = floor(p);
  vec4 wx = catmullRom(p.x - base.x), wy = catmullRom(p.y - base.y);
  ivec2 b = ivec2(base) - 1;
  vec3 sum = vec3(0.0);
  for (int j = 0; j < 4; j++) {
    vec3 row = wx.x * texel(b + ivec2(0, j), size) + wx.y * texel(b + ivec2(1, j), size)
             + wx.z * texel(b + ivec2(2, j), size) + wx.w * texel(b + ivec2(3, j), size);
    sum += wy[j] * row;
  }
  gl_FragColor = vec4(clamp(sum, 0.0, 1.0), 1.0); // the negative lobes overshoot at sharp edges
}`;

export interface Size {
  width: number;
  height: number;
}

// How a frame of one size is drawn on a canvas of another: texel for texel when they match.
export function drawsExactly(frame: Size, canvas: Size): boolean {
  return frame.width === canvas.width && frame.height === canvas.height;
}

// The frame's texture: its bytes unconverted, fetched by texel (no sampler filtering, no mipmaps),
// clamped at the edges; rows bottom up, as the frame is decoded.
export function frameTexture(image: ImageBitmap): THREE.Texture {
  const texture = new THREE.Texture(image);
  texture.colorSpace = THREE.NoColorSpace;
  texture.minFilter = texture.magFilter = THREE.NearestFilter;
  texture.wrapS = texture.wrapT = THREE.ClampToEdgeWrapping;
  texture.generateMipmaps = false;
  texture.flipY = false; // flipped when decoded
  texture.needsUpdate = true;
  return texture;
}

export class FramePlane {
  readonly scene = new THREE.Scene();
  readonly camera = new THREE.OrthographicCamera(-1, 1, 1, -1, 0, 1); // the quad is in clip space already
  private readonly material = new THREE.ShaderMaterial({
    uniforms: { frame: { value: null }, exact: { value: false } },
    vertexShader,
    fragmentShader,
    depthTest: false,
    depthWrite: false,
  });
  private texture: THREE.Texture | null = null;
  private image: ImageBitmap | null = null;

  constructor() {
    const quad = new THREE.Mesh(new THREE.PlaneGeometry(2, 2), this.material);
    quad.frustumCulled = false;
    this.scene.add(quad);
    this.material.visible = false;
  }

  // The new frame replaces the one shown, whose texture and bitmap are freed.
  show(image: ImageBitmap): void {
    this.texture?.dispose();
    this.image?.close?.();
    this.image = image;
    this.texture = frameTexture(image);
    this.material.uniforms.frame.value = this.texture;
    this.material.visible = true;
  }

  // Before a draw on a canvas of `canvas` device pixels. A frame larger than the canvas (one
  // rendered before the window shrank) is resampled by the same filter until the next comes.
  fit(canvas: Size): void {
    this.material.uniforms.exact.value = this.image !== null && drawsExactly(this.image, canvas);
  }
}
