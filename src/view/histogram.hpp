#pragma once
#include <vector>

#include "core/default_tf.hpp"
#include "scene/scene_renderer.hpp"

namespace sparsecast::view {

// The panel's histogram: `bins` bins (a divisor of kDefaultTfBins) over the table's value range
// [scene.lo, scene.hi], each log(1 + count) over the largest (so 1 at the fullest bin). The counts
// are those the default transfer function is chosen from (scene_histogram: a volume in memory
// counts its voxels, a brick file its finest pyramid level of at most 16 M voxels).
std::vector<double> value_histogram(const Scene& scene, unsigned bins);
// The same of counts already made (a channel's, view/channel_list.hpp).
std::vector<double> panel_histogram(const ValueHistogram& h, unsigned bins);

}  // namespace sparsecast::view
