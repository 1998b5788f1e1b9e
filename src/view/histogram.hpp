#pragma once
#include <vector>

#include "scene/scene_renderer.hpp"

namespace sparsecast::view {

// The panel's histogram: `bins` bins over the table's value range [scene.lo, scene.hi], each
// log(1 + count) over the largest (so 1 at the fullest bin). Dense volumes count their voxels
// (every k-th, at most ~4 M); brick files the finest pyramid level of at most 16 M voxels.
std::vector<double> value_histogram(const Scene& scene, unsigned bins);

}  // namespace sparsecast::view
