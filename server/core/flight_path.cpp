#include "flight_path.h"

#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

namespace ra {
namespace {

bool read_vec3(const nlohmann::json& j, const char* key, Vec3& out) {
  if (!j.contains(key) || !j[key].is_array() || j[key].size() != 3) return false;
  for (int a = 0; a < 3; ++a) {
    if (!j[key][a].is_number()) return false;
    out[a] = j[key][a].get<float>();
  }
  return true;
}

}  // namespace

Result<FlightPath> parse_flight_path(const std::string& text, const VolumeBox& box) {
  nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return Status::error("flight path is not a JSON object");
  FlightPath path;
  path.name = j.value("name", "");
  std::string space = j.value("space", "world");
  if (space != "world" && space != "volume")
    return Status::error("flight path space must be \"world\" or \"volume\", not \"" + space + "\"");
  float fov = j.contains("fov") && j["fov"].is_number() ? j["fov"].get<float>() : 30.f;
  if (!j.contains("keyframes") || !j["keyframes"].is_array() || j["keyframes"].empty())
    return Status::error("flight path has no keyframes");
  const Vec3 half = (box.hi - box.lo) * 0.5f;
  for (const auto& k : j["keyframes"]) {
    size_t n = path.keyframes.size();
    auto bad = [&](const std::string& what) {
      return Status::error("flight path keyframe " + std::to_string(n) + ": " + what);
    };
    if (!k.is_object()) return bad("not an object");
    Keyframe kf;
    kf.t = k.contains("t") && k["t"].is_number() ? k["t"].get<double>() : double(n) / 30;
    kf.camera.fov_deg = k.contains("fov") && k["fov"].is_number() ? k["fov"].get<float>() : fov;
    if (!read_vec3(k, "up", kf.camera.up)) return bad("needs \"up\": [x, y, z]");
    if (space == "world") {
      if (!read_vec3(k, "eye", kf.camera.eye) || !read_vec3(k, "center", kf.camera.center))
        return bad("needs \"eye\" and \"center\": [x, y, z]");
    } else {
      Vec3 c, dir;
      if (!read_vec3(k, "center", c) || !read_vec3(k, "eye_dir", dir) || !k.contains("distance") ||
          !k["distance"].is_number())
        return bad("needs \"center\", \"eye_dir\" and \"distance\"");
      kf.camera.center = box.centre() + mul(c, half);
      kf.camera.eye = kf.camera.center + normalize(dir) * (k["distance"].get<float>() *
                                                           box.half_diagonal());
    }
    if (Status s = validate(kf.camera); !s.ok()) return bad(s.message());
    path.keyframes.push_back(kf);
  }
  return path;
}

Result<FlightPath> load_flight_path(const std::string& path, const VolumeBox& box) {
  std::ifstream in(path);
  if (!in) return Status::error("cannot open flight path '" + path + "'");
  std::stringstream text;
  text << in.rdbuf();
  auto p = parse_flight_path(text.str(), box);
  if (!p.ok()) return Status::error("'" + path + "': " + p.message());
  return p;
}

std::string flight_path_dir() {
  if (const char* d = std::getenv("RENDASUNDER_FLIGHTPATHS")) return d;
  return RENDASUNDER_FLIGHTPATH_DIR;
}

}  // namespace ra
