// Flight paths: camera keyframes with times. The thesis' suites (axisorbit, typicalview) are flight
// paths like any other, kept as files under flightpaths/ (written by flightpaths/make_suites.py).
#pragma once

#include <string>
#include <vector>

#include "camera.h"

namespace ra {

struct Keyframe {
  double t = 0;  // seconds from the start
  Camera camera;
};

struct FlightPath {
  std::string name;
  std::vector<Keyframe> keyframes;
};

// Parses a flight path, placing "volume"-space keyframes (centre in box units, eye at
// centre + eye_dir * distance half-diagonals) around the given volume. "world" space keyframes
// carry eye, center and up in world units.
Result<FlightPath> parse_flight_path(const std::string& text, const VolumeBox& box);
Result<FlightPath> load_flight_path(const std::string& path, const VolumeBox& box);

// Directory of the built-in suites: $RENDASUNDER_FLIGHTPATHS, else the source tree's flightpaths/.
std::string flight_path_dir();

}  // namespace ra
