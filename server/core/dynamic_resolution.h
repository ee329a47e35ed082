// Dynamic resolution (thesis Fig. 2.7): full ray density in the centre of the screen, 1/2 and 1/4
// density in outer bands while the user moves, refined in steps when motion stops.
//
// The screen has three rectangular bands by distance from the centre (centre half, next quarter,
// the rest). At level L a pixel of band b is on a lattice of stride 2^clamp(b + L - 2, 0, 2), so
//   level 0: full resolution everywhere
//   level 1: centre and middle band full, outer band 1/2
//   level 2: centre full, middle 1/2, outer 1/4
//   level 3: centre 1/2, the rest 1/4.
// Rays are cast at lattice points only; other pixels are interpolated bilinearly from the four
// lattice points around them, which the ray mask always includes.
#pragma once

#include <cstdint>
#include <vector>

#include "image.h"

namespace ra {

constexpr int kMaxResolutionLevel = 3;
constexpr int kMaxStride = 4;  // the sparsest lattice's

int resolution_stride(int x, int y, int width, int height, int level);

// The share of a full frame's rays cast at `level`, in the limit of a large image (the bands
// cover 1/4, 5/16 and 7/16 of the screen).
double ray_share(int level);

// cast[y * width + x] = 1 where a ray is cast.
void build_ray_mask(int width, int height, int level, std::vector<uint8_t>& cast);

// Fills the pixels without a ray from the lattice around them. `image` holds the pixels of the
// rectangle at (x0, y0) of the frame `cast` is the mask of (all of it by default); a pixel whose
// lattice points are not all in the rectangle stays as it is. (Grown by kMaxStride to the right
// and below, and to a multiple of it to the left and above, a rectangle holds the lattice points
// of all its original pixels.) On `threads` threads, 0: OpenMP's default (every core).
void upsample(ImageRGBA& image, int level, const std::vector<uint8_t>& cast, int x0 = 0,
              int y0 = 0, int frame_width = 0, int frame_height = 0, int threads = 0);

}  // namespace ra
