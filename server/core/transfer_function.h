// Transfer function: voxel value -> colour and opacity, piecewise linear between control points.
#pragma once

#include <string>
#include <vector>

#include "status.h"

namespace ra {

struct TransferFunction {
  struct OpacityPoint { float value, alpha; };
  struct ColorPoint { float value, r, g, b; };
  std::vector<OpacityPoint> opacity;  // alpha is the opacity over unit_distance of world length
  std::vector<ColorPoint> color;
  // World length over which `alpha` applies; <= 0 means one voxel (the smallest spacing).
  float unit_distance = 0;
};

constexpr int kMaxTransferFunctionPoints = 4096;

// Points sorted by value, finite, colours and opacities within [0, 1], at most
// kMaxTransferFunctionPoints of each; the message names the problem.
Status validate(const TransferFunction& tf);

// Presets, with values given for the value range [0, value_max]:
// grayscale, bone, hot, viridis, cool-warm.
Result<TransferFunction> transfer_function_preset(const std::string& name, int value_max);
const std::vector<std::string>& transfer_function_presets();
// {"opacity": [[value, alpha], ...], "color": [[value, r, g, b], ...], "unit_distance": D}
Result<TransferFunction> transfer_function_from_json(const std::string& text);
std::string transfer_function_to_json(const TransferFunction& tf);  // the same form
Result<TransferFunction> load_transfer_function(const std::string& path);

struct Rgba { float r, g, b, a; };

// The lookup table the ray caster reads: premultiplied colour and opacity for one sample step.
// A value v maps to entry round(v * scale).
struct SampleTable {
  std::vector<Rgba> entries;
  float scale = 1;
  // Colour and opacity before premultiplication and step correction (MIP shows these).
  std::vector<Rgba> raw;
  // True if any value in [lo, hi] has non-zero opacity.
  bool visible(int lo, int hi) const;
  std::vector<int> visible_prefix;  // visible_prefix[i]: entries in [0, i) with non-zero opacity
};

// Entries: 256 for 8-bit volumes, 4096 for 16-bit (spanning 0..value_max).
// step_world: sample spacing in world units; unit_world resolves unit_distance <= 0.
SampleTable build_sample_table(const TransferFunction& tf, int bits, int value_max,
                               float step_world, float voxel_world);

}  // namespace ra
