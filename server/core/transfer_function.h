// Transfer function: voxel value -> colour and opacity, piecewise linear between control points,
// and optionally a second opacity curve over the gradient's magnitude that multiplies it. Or, for
// a label map, one colour and opacity per label id.
#pragma once

#include <string>
#include <vector>

#include "status.h"

namespace ra {

struct TransferFunction {
  struct OpacityPoint { float value, alpha; };
  struct ColorPoint { float value, r, g, b; };
  // factor multiplies a sample's opacity where the gradient's magnitude is `magnitude`, in world
  // units: value per unit of world length (VTK's and Slicer's gradient opacity).
  struct GradientPoint { float magnitude, factor; };
  std::vector<OpacityPoint> opacity;  // alpha is the opacity over unit_distance of world length
  std::vector<ColorPoint> color;
  std::vector<GradientPoint> gradient_opacity;  // empty: none, and no gradient is taken for it
  // A label map's categorical transfer function: non-empty makes this one, looked up at the
  // corner id of its cell weighing most (no interpolation across ids), ids not listed
  // transparent; opacity, color
  // and gradient_opacity are then empty. a is the opacity over unit_distance, as alpha.
  struct LabelColor { int id; float r, g, b, a; };
  std::vector<LabelColor> labels;
  bool is_labels() const { return !labels.empty(); }
  // World length over which `alpha` applies; <= 0 means one voxel (the smallest spacing).
  float unit_distance = 0;
};

constexpr int kMaxTransferFunctionPoints = 4096;  // of each curve, and labels
constexpr int kMaxLabelId = 65535;

// Points sorted by value, finite, colours and opacities within [0, 1], at most
// kMaxTransferFunctionPoints of each; label ids unique within [0, kMaxLabelId]; the message
// names the problem.
Status validate(const TransferFunction& tf);

// Presets, with values given for the value range [0, value_max]:
// grayscale, bone, hot, viridis, cool-warm; and labels, a label map of ids 1..255 in distinct
// colours, opaque.
Result<TransferFunction> transfer_function_preset(const std::string& name, int value_max);
const std::vector<std::string>& transfer_function_presets();
// {"opacity": [[value, alpha], ...], "color": [[value, r, g, b], ...], "unit_distance": D,
//  "gradient_opacity": [[magnitude, factor], ...]}  (the last two optional); a label map:
// {"labels": {"ID": [r, g, b, a], ...}, "unit_distance": D}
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
  // Gradient opacity, empty without: the factor at magnitude m is entry
  // min(round(m * gradient_scale), kGradientEntries - 1). The factor scales the sample's
  // step-corrected opacity and colour, as VTK's does.
  std::vector<float> gradient_factor;
  float gradient_scale = 0;
};

constexpr int kGradientEntries = 256;  // gradient opacity over [0, the last point's magnitude]

// Entries: 256 for 8-bit volumes, 4096 for 16-bit (spanning 0..value_max); a label map's, one
// per id the voxels can hold (256 or 65536), scale 1.
// step_world: sample spacing in world units; unit_world resolves unit_distance <= 0.
SampleTable build_sample_table(const TransferFunction& tf, int bits, int value_max,
                               float step_world, float voxel_world);

}  // namespace ra
