// Camera in world units: perspective with a vertical field of view, or orthographic; a near
// clipping plane. The eye may be anywhere, inside the volume included.
#pragma once

#include "status.h"
#include "vec.h"
#include "volume.h"

namespace ra {

struct Camera {
  Vec3 eye{0, 0, 1}, center{0, 0, 0}, up{0, 1, 0};
  float fov_deg = 30;       // vertical field of view (perspective)
  float ortho_height = 0;   // > 0: orthographic, with this visible height in world units
  float near = 0;           // distance from the eye along the view direction

  bool orthographic() const { return ortho_height > 0; }
};

// A clipping plane in world units: the renderer keeps the points p with dot(normal, p) <= offset
// and cuts the rest away. A zero normal: no clipping.
struct ClipPlane {
  Vec3 normal{0, 0, 0};
  float offset = 0;

  bool enabled() const { return normal.x != 0 || normal.y != 0 || normal.z != 0; }
};

// An axis-aligned clip box in world units: the renderer keeps the points with min <= p <= max on
// every axis (and on the clip plane's kept side, when there is one too). Bricks outside it are
// not touched. Not enabled: no box.
struct ClipBox {
  bool enabled = false;
  Vec3 min, max;
};
// Corners beyond this many world units are refused as absurd.
constexpr float kMaxClipBoxCoordinate = 1e9f;
// Finite corners within kMaxClipBoxCoordinate and min <= max on every axis; a disabled box is fine.
Status validate(const ClipBox& b);

// NaN, infinite, degenerate (eye at centre, up along the view) and out-of-range cameras.
Status validate(const Camera& c);

// The eye on a sphere around the volume centre: azimuth about +Y from +Z, elevation towards +Y,
// distance in multiples of the volume's half diagonal.
Camera orbit_camera(const VolumeBox& box, float azimuth_deg, float elevation_deg, float distance,
                    float fov_deg = 30);
// The same orbit about three unit axes of the volume frame: azimuth about `up` from `front`
// towards `side`, elevation towards `up` (the above is front +Z, up +Y, side +X). A dataset with
// an anatomical orientation orbits with anterior, superior and left (the gateway's Dataset.orbit).
Camera orbit_camera(const VolumeBox& box, float azimuth_deg, float elevation_deg, float distance,
                    float fov_deg, Vec3 front, Vec3 up, Vec3 side);

// The first view of a volume when none is given: the CLI's, the gateway's and the browser's.
struct Orbit {
  float azimuth = 30, elevation = 20, distance = 3;  // degrees, degrees, half diagonals
};

// Per-frame ray set-up: pixel (x, y), y down, maps to a ray from `origin` along unit `direction`.
struct View {
  Vec3 eye, forward, right, up;
  float half_w = 0, half_h = 0;  // image-plane half extents: tangents (perspective) or world units
  bool ortho = false;
  float near = 0;
  int width = 0, height = 0;

  View(const Camera& c, int width, int height);
  void ray(float px, float py, Vec3& origin, Vec3& direction) const {
    float u = (2 * (px + 0.5f) / float(width) - 1) * half_w;
    float v = (1 - 2 * (py + 0.5f) / float(height)) * half_h;
    if (ortho) {
      origin = eye + right * u + up * v;
      direction = forward;
    } else {
      origin = eye;
      direction = normalize(forward + right * u + up * v);
    }
  }
  // Parameter along the ray at which the near plane is crossed.
  float near_t(Vec3 direction) const { return near > 0 ? near / dot(direction, forward) : 0; }
  // Screen position (pixels, y down) of a world point; false if it is not in front of the eye.
  bool project(Vec3 p, float& sx, float& sy) const;
};

}  // namespace ra
