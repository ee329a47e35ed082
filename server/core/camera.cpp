#include "camera.h"

#include <cmath>
#include <numbers>

namespace ra {

static constexpr float kDegrees = std::numbers::pi_v<float> / 180;

Status validate(const Camera& c) {
  if (!finite(c.eye) || !finite(c.center) || !finite(c.up))
    return Status::error("camera eye, center and up must be finite numbers (got NaN or infinity)");
  if (!std::isfinite(c.fov_deg) || !std::isfinite(c.ortho_height) || !std::isfinite(c.near))
    return Status::error("camera fov, ortho height and near must be finite numbers");
  Vec3 f = c.center - c.eye;
  if (length(f) <= 0) return Status::error("camera eye and center coincide");
  if (length(cross(f, c.up)) <= 1e-6f * length(f) * length(c.up))
    return Status::error("camera up is zero or parallel to the view direction");
  if (c.ortho_height < 0) return Status::error("orthographic height must be positive");
  if (!c.orthographic() && !(c.fov_deg > 0 && c.fov_deg < 180))
    return Status::error("field of view must be between 0 and 180 degrees");
  if (c.near < 0) return Status::error("near plane distance must not be negative");
  return {};
}

Status validate(const ClipBox& b) {
  if (!b.enabled) return {};
  for (Vec3 p : {b.min, b.max})
    for (int a = 0; a < 3; ++a)
      if (!(std::abs(p[a]) <= kMaxClipBoxCoordinate))  // false for NaN too
        return Status::error("clip box corners must be finite numbers within +-1e9 world units");
  for (int a = 0; a < 3; ++a)
    if (b.min[a] > b.max[a])
      return Status::error(std::string("clip box min must not exceed max (axis ") + "xyz"[a] + ")");
  return {};
}

Camera orbit_camera(const VolumeBox& box, float azimuth_deg, float elevation_deg, float distance,
                    float fov_deg) {
  float az = azimuth_deg * kDegrees, el = elevation_deg * kDegrees;
  Vec3 dir{std::sin(az) * std::cos(el), std::sin(el), std::cos(az) * std::cos(el)};
  // The derivative of dir with respect to elevation: perpendicular to dir at every elevation.
  Vec3 up{-std::sin(az) * std::sin(el), std::cos(el), -std::cos(az) * std::sin(el)};
  Camera c;
  c.center = box.centre();
  c.eye = c.center + dir * (distance * box.half_diagonal());
  c.up = up;
  c.fov_deg = fov_deg;
  return c;
}

Camera orbit_camera(const VolumeBox& box, float azimuth_deg, float elevation_deg, float distance,
                    float fov_deg, Vec3 front, Vec3 up, Vec3 side) {
  float az = azimuth_deg * kDegrees, el = elevation_deg * kDegrees;
  Vec3 level = side * std::sin(az) + front * std::cos(az);  // the eye's direction at elevation 0
  Camera c;
  c.center = box.centre();
  c.eye = c.center + (level * std::cos(el) + up * std::sin(el)) * (distance * box.half_diagonal());
  c.up = up * std::cos(el) - level * std::sin(el);
  c.fov_deg = fov_deg;
  return c;
}

View::View(const Camera& c, int w, int h) : eye(c.eye), width(w), height(h) {
  forward = normalize(c.center - c.eye);
  right = normalize(cross(forward, c.up));
  up = cross(right, forward);
  float aspect = float(w) / float(h);
  ortho = c.orthographic();
  half_h = ortho ? c.ortho_height / 2 : std::tan(c.fov_deg * kDegrees / 2);
  half_w = half_h * aspect;
  near = c.near;
}

bool View::project(Vec3 p, float& sx, float& sy) const {
  Vec3 d = p - eye;
  float z = dot(d, forward);
  float u = dot(d, right), v = dot(d, up);
  if (!ortho) {
    if (z <= 1e-6f) return false;
    u /= z;
    v /= z;
  }
  sx = (u / half_w + 1) * 0.5f * float(width) - 0.5f;
  sy = (1 - v / half_h) * 0.5f * float(height) - 0.5f;
  return true;
}

}  // namespace ra
