#include "transfer_function.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <utility>

namespace ra {
namespace {

// Colour maps as control points on [0, 1].
using Stops = std::vector<std::array<float, 4>>;

const Stops& preset_colors(const std::string& name) {
  static const Stops grayscale{{0, 0, 0, 0}, {1, 1, 1, 1}};
  static const Stops bone{{0, 0.0f, 0.0f, 0.0f},
                          {0.25f, 0.55f, 0.25f, 0.15f},
                          {0.40f, 0.88f, 0.60f, 0.45f},
                          {0.65f, 1.00f, 0.95f, 0.85f},
                          {1, 1, 1, 1}};
  static const Stops hot{{0, 0, 0, 0}, {0.35f, 0.9f, 0, 0}, {0.7f, 1, 0.85f, 0}, {1, 1, 1, 1}};
  // matplotlib's viridis at 0, 0.25, 0.5, 0.75, 1
  static const Stops viridis{{0, 0.267f, 0.005f, 0.329f},
                             {0.25f, 0.229f, 0.322f, 0.546f},
                             {0.5f, 0.128f, 0.567f, 0.551f},
                             {0.75f, 0.369f, 0.789f, 0.383f},
                             {1, 0.993f, 0.906f, 0.144f}};
  // Moreland's diverging cool-warm
  static const Stops cool_warm{{0, 0.230f, 0.299f, 0.754f},
                               {0.5f, 0.865f, 0.865f, 0.865f},
                               {1, 0.706f, 0.016f, 0.150f}};
  static const Stops none;
  if (name == "grayscale") return grayscale;
  if (name == "bone") return bone;
  if (name == "hot") return hot;
  if (name == "viridis") return viridis;
  if (name == "cool-warm") return cool_warm;
  return none;
}

// Where a point sits on its curve's axis: a value, or a gradient magnitude.
template <class P>
float key(const P& p) { return p.value; }
float key(const TransferFunction::GradientPoint& p) { return p.magnitude; }

template <class P, class Get>
float interpolate(const std::vector<P>& pts, float v, Get get) {
  if (pts.empty()) return 0;
  if (v <= key(pts.front())) return get(pts.front());
  if (v >= key(pts.back())) return get(pts.back());
  auto hi = std::upper_bound(pts.begin(), pts.end(), v,
                             [](float x, const P& p) { return x < key(p); });
  auto lo = hi - 1;
  float span = key(*hi) - key(*lo);
  float w = span > 0 ? (v - key(*lo)) / span : 1;
  return get(*lo) + w * (get(*hi) - get(*lo));
}

}  // namespace

static Status validate_labels(const TransferFunction& tf) {
  if (!tf.opacity.empty() || !tf.color.empty())
    return Status::error("a label map has no opacity or color curves");
  if (!tf.gradient_opacity.empty())
    return Status::error("gradient_opacity does not apply to a label map");
  if (tf.labels.size() > size_t(kMaxTransferFunctionPoints))
    return Status::error("label map has more than " + std::to_string(kMaxTransferFunctionPoints) +
                         " labels");
  std::vector<int> ids;
  for (const auto& l : tf.labels) {
    if (l.id < 0 || l.id > kMaxLabelId)
      return Status::error("label ids must be within [0, " + std::to_string(kMaxLabelId) + "]");
    auto in_unit = [](float v) { return v >= 0 && v <= 1; };  // false for NaN
    if (!in_unit(l.r) || !in_unit(l.g) || !in_unit(l.b) || !in_unit(l.a))
      return Status::error("label " + std::to_string(l.id) +
                           ": colour and opacity must be within [0, 1]");
    ids.push_back(l.id);
  }
  std::sort(ids.begin(), ids.end());
  if (std::adjacent_find(ids.begin(), ids.end()) != ids.end())
    return Status::error("label ids must be unique");
  if (!std::isfinite(tf.unit_distance))
    return Status::error("transfer function unit_distance must be finite");
  return {};
}

Status validate(const TransferFunction& tf) {
  if (tf.is_labels()) return validate_labels(tf);
  if (tf.opacity.empty()) return Status::error("transfer function has no opacity points");
  if (tf.color.empty()) return Status::error("transfer function has no color points");
  if (tf.opacity.size() > size_t(kMaxTransferFunctionPoints) ||
      tf.color.size() > size_t(kMaxTransferFunctionPoints))
    return Status::error("transfer function has more than " +
                         std::to_string(kMaxTransferFunctionPoints) + " points");
  auto by_value = [](const auto& a, const auto& b) { return a.value < b.value; };
  if (!std::is_sorted(tf.opacity.begin(), tf.opacity.end(), by_value) ||
      !std::is_sorted(tf.color.begin(), tf.color.end(), by_value))
    return Status::error("transfer function points must be sorted by value");
  auto in_unit = [](float v) { return v >= 0 && v <= 1; };  // false for NaN
  for (const auto& p : tf.opacity)
    if (!std::isfinite(p.value) || !in_unit(p.alpha))
      return Status::error("transfer function opacity must be finite and within [0, 1]");
  for (const auto& p : tf.color)
    if (!std::isfinite(p.value) || !in_unit(p.r) || !in_unit(p.g) || !in_unit(p.b))
      return Status::error("transfer function colours must be finite and within [0, 1]");
  if (tf.gradient_opacity.size() > size_t(kMaxTransferFunctionPoints))
    return Status::error("gradient opacity has more than " +
                         std::to_string(kMaxTransferFunctionPoints) + " points");
  if (!std::is_sorted(tf.gradient_opacity.begin(), tf.gradient_opacity.end(),
                      [](const auto& a, const auto& b) { return a.magnitude < b.magnitude; }))
    return Status::error("gradient opacity points must be sorted by magnitude");
  for (const auto& p : tf.gradient_opacity)
    if (!(p.magnitude >= 0) || !std::isfinite(p.magnitude) || !in_unit(p.factor))
      return Status::error(
          "gradient opacity magnitudes must be finite and >= 0, factors within [0, 1]");
  if (!std::isfinite(tf.unit_distance))
    return Status::error("transfer function unit_distance must be finite");
  return {};
}

const std::vector<std::string>& transfer_function_presets() {
  static const std::vector<std::string> names{"grayscale", "bone", "hot", "viridis", "cool-warm",
                                              "labels"};
  return names;
}

// Distinct colours for ids 1..255: hues a golden angle apart, so neighbouring ids differ most,
// in three bands of saturation and value so ids a cycle apart differ too.
static TransferFunction label_palette() {
  TransferFunction tf;
  for (int id = 1; id <= 255; ++id) {
    const float h = std::fmod(float(id) * 0.618034f, 1.f) * 6;
    const float s = (id % 3 == 0) ? 0.45f : 0.75f, v = (id % 3 == 1) ? 0.95f : 0.8f;
    const float f = h - std::floor(h), p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
    float r, g, b;
    switch (int(h) % 6) {
      case 0: r = v, g = t, b = p; break;
      case 1: r = q, g = v, b = p; break;
      case 2: r = p, g = v, b = t; break;
      case 3: r = p, g = q, b = v; break;
      case 4: r = t, g = p, b = v; break;
      default: r = v, g = p, b = q; break;
    }
    tf.labels.push_back({id, r, g, b, 1});
  }
  return tf;
}

Result<TransferFunction> transfer_function_preset(const std::string& name, int value_max) {
  if (name == "labels") return label_palette();
  const Stops& stops = preset_colors(name);
  if (stops.empty()) {
    std::string known;
    for (const auto& n : transfer_function_presets()) known += (known.empty() ? "" : ", ") + n;
    return Status::error("unknown transfer function preset '" + name + "' (" + known + ")");
  }
  const float m = float(value_max);
  TransferFunction tf;
  for (const auto& s : stops) tf.color.push_back({s[0] * m, s[1], s[2], s[3]});
  if (name == "bone") {
    // Air and soft tissue clear, bone opaque: tuned for CT windowed to 8 bits ((HU+1024)/16).
    tf.opacity = {{0, 0}, {0.30f * m, 0}, {0.42f * m, 0.15f}, {0.65f * m, 0.8f}, {m, 0.9f}};
  } else {
    // The lowest tenth (background, air) clear, then a ramp.
    tf.opacity = {{0, 0}, {0.1f * m, 0}, {m, 0.5f}};
  }
  return tf;
}

// Reads n numbers of a JSON row.
static bool numbers(const nlohmann::json& row, size_t n, float* out) {
  if (!row.is_array() || row.size() != n) return false;
  for (size_t i = 0; i < n; ++i) {
    if (!row[i].is_number()) return false;
    out[i] = row[i].get<float>();
  }
  return true;
}

// j[key], rows of N numbers each ("form" names them), into `out`.
template <size_t N, class P>
static Status parse_rows(const nlohmann::json& j, const char* key, const char* form,
                         std::vector<P>& out) {
  if (!j.contains(key) || !j[key].is_array())
    return Status::error(std::string("transfer function needs \"") + key + "\": [" + form + ", ...]");
  for (const auto& row : j[key]) {
    float v[N];
    if (!numbers(row, N, v)) return Status::error(std::string(key) + " points must be " + form);
    [&]<size_t... I>(std::index_sequence<I...>) { out.push_back({v[I]...}); }(std::make_index_sequence<N>{});
  }
  return {};
}

// {"ID": [r, g, b, a], ...}; the ids' range and uniqueness are validate()'s.
static Status parse_labels(const nlohmann::json& labels, TransferFunction& tf) {
  if (!labels.is_object() || labels.empty())
    return Status::error("labels must be {\"ID\": [r, g, b, a], ...}, not empty");
  if (labels.size() > size_t(kMaxTransferFunctionPoints))
    return Status::error("label map has more than " + std::to_string(kMaxTransferFunctionPoints) +
                         " labels");
  for (const auto& [key, row] : labels.items()) {
    const bool digits = !key.empty() && key.size() <= 5 &&
                        std::all_of(key.begin(), key.end(), [](char c) { return c >= '0' && c <= '9'; });
    if (!digits)
      return Status::error("label ids must be decimal numbers, not '" + key.substr(0, 16) + "'");
    float v[4];
    if (!numbers(row, 4, v)) return Status::error("label " + key + " must be [r, g, b, a]");
    tf.labels.push_back({std::stoi(key), v[0], v[1], v[2], v[3]});
  }
  return {};
}

Result<TransferFunction> transfer_function_from_json(const std::string& text) {
  nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return Status::error("transfer function is not a JSON object");
  TransferFunction tf;
  // A label map needs no curves (validate() refuses non-empty ones); a scalar one needs both.
  const bool labels = j.contains("labels");
  if (labels)
    if (Status s = parse_labels(j["labels"], tf); !s.ok()) return s;
  if (!labels || j.contains("opacity"))
    if (Status s = parse_rows<2>(j, "opacity", "[value, alpha]", tf.opacity); !s.ok()) return s;
  if (!labels || j.contains("color"))
    if (Status s = parse_rows<4>(j, "color", "[value, r, g, b]", tf.color); !s.ok()) return s;
  if (j.contains("unit_distance")) {
    if (!j["unit_distance"].is_number()) return Status::error("unit_distance must be a number");
    tf.unit_distance = j["unit_distance"].get<float>();
  }
  if (j.contains("gradient_opacity"))
    if (Status s = parse_rows<2>(j, "gradient_opacity", "[magnitude, factor]", tf.gradient_opacity);
        !s.ok())
      return s;
  if (Status s = validate(tf); !s.ok()) return s;
  return tf;
}

std::string transfer_function_to_json(const TransferFunction& tf) {
  if (tf.is_labels()) {
    nlohmann::json j = {{"labels", nlohmann::json::object()}};
    for (const auto& l : tf.labels) j["labels"][std::to_string(l.id)] = {l.r, l.g, l.b, l.a};
    if (tf.unit_distance > 0) j["unit_distance"] = tf.unit_distance;
    return j.dump();
  }
  nlohmann::json j = {{"opacity", nlohmann::json::array()}, {"color", nlohmann::json::array()}};
  for (const auto& p : tf.opacity) j["opacity"].push_back({p.value, p.alpha});
  for (const auto& p : tf.color) j["color"].push_back({p.value, p.r, p.g, p.b});
  if (tf.unit_distance > 0) j["unit_distance"] = tf.unit_distance;
  if (!tf.gradient_opacity.empty()) {
    j["gradient_opacity"] = nlohmann::json::array();
    for (const auto& p : tf.gradient_opacity)
      j["gradient_opacity"].push_back({p.magnitude, p.factor});
  }
  return j.dump();
}

Result<TransferFunction> load_transfer_function(const std::string& path) {
  std::ifstream in(path);
  if (!in) return Status::error("cannot open transfer function file '" + path + "'");
  std::stringstream text;
  text << in.rdbuf();
  auto tf = transfer_function_from_json(text.str());
  if (!tf.ok()) return Status::error("transfer function file '" + path + "': " + tf.message());
  return tf;
}

// One entry per id the voxels can hold, opacity-corrected as the curves' are.
static SampleTable build_label_table(const TransferFunction& tf, int bits, float exponent) {
  const int n = 1 << bits;
  SampleTable t;
  t.scale = 1;
  t.entries.assign(n, {0, 0, 0, 0});
  t.raw.assign(n, {0, 0, 0, 0});
  for (const auto& l : tf.labels) {
    if (l.id >= n) continue;  // no voxel holds it
    const float a_step = l.a >= 1 ? 1.f : 1.f - std::pow(1.f - l.a, exponent);
    t.entries[l.id] = {l.r * a_step, l.g * a_step, l.b * a_step, a_step};
    t.raw[l.id] = {l.r, l.g, l.b, l.a};
  }
  t.visible_prefix.assign(n + 1, 0);
  for (int i = 0; i < n; ++i)
    t.visible_prefix[i + 1] = t.visible_prefix[i] + (t.entries[i].a > 0 ? 1 : 0);
  return t;
}

SampleTable build_sample_table(const TransferFunction& tf, int bits, int value_max,
                               float step_world, float voxel_world) {
  const float unit = tf.unit_distance > 0 ? tf.unit_distance : voxel_world;
  const float exponent = step_world / unit;
  if (tf.is_labels()) return build_label_table(tf, bits, exponent);
  const int n = bits == 8 ? 256 : 4096;
  const float top = bits == 8 ? 255.f : float(std::max(value_max, 1));
  SampleTable t;
  t.scale = float(n - 1) / top;
  t.entries.resize(n);
  t.raw.resize(n);
  t.visible_prefix.assign(n + 1, 0);
  for (int i = 0; i < n; ++i) {
    float v = float(i) / t.scale;
    float a = std::clamp(interpolate(tf.opacity, v, [](const auto& p) { return p.alpha; }), 0.f, 1.f);
    // Opacity correction: alpha holds over `unit`; over a step it is 1 - (1 - alpha)^(step/unit).
    float a_step = a >= 1 ? 1.f : 1.f - std::pow(1.f - a, exponent);
    float r = interpolate(tf.color, v, [](const auto& p) { return p.r; });
    float g = interpolate(tf.color, v, [](const auto& p) { return p.g; });
    float b = interpolate(tf.color, v, [](const auto& p) { return p.b; });
    t.entries[i] = {r * a_step, g * a_step, b * a_step, a_step};
    t.raw[i] = {r, g, b, a};
    t.visible_prefix[i + 1] = t.visible_prefix[i] + (a_step > 0 ? 1 : 0);
  }
  if (!tf.gradient_opacity.empty()) {
    const float top_m = tf.gradient_opacity.back().magnitude;
    t.gradient_scale = top_m > 0 ? float(kGradientEntries - 1) / top_m : 0;
    t.gradient_factor.resize(kGradientEntries);
    for (int i = 0; i < kGradientEntries; ++i) {
      const float m = t.gradient_scale > 0 ? float(i) / t.gradient_scale : 0;
      t.gradient_factor[i] =
          interpolate(tf.gradient_opacity, m, [](const auto& p) { return p.factor; });
    }
  }
  return t;
}

bool SampleTable::visible(int lo, int hi) const {
  int n = int(entries.size());
  int a = std::clamp(int(float(lo) * scale), 0, n - 1);
  int b = std::clamp(int(std::ceil(float(hi) * scale)), 0, n - 1);
  return visible_prefix[b + 1] - visible_prefix[a] > 0;
}

}  // namespace ra
