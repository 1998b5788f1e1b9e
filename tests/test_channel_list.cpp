// The viewer's channel list (view/channel_list) without a window: what it reads of a file's
// channels when the engine streams them, against when they are in memory.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

#include "convert/brick_converter.hpp"
#include "core/default_tf.hpp"
#include "io/slab_source.hpp"
#include "scene/scene.hpp"
#include "view/channel_list.hpp"
#include "view/histogram.hpp"

namespace fs = std::filesystem;
using namespace sparsecast;
using namespace sparsecast::view;

namespace {

// Three channels of one 48^3 grid: blobs of three seeds (different histograms).
std::string three_channel_file(const fs::path& dir) {
  const std::string out = (dir / "three.scv").string();
  ChannelInputs in;
  in.count = 3;
  in.open = [](uint32_t c) {
    return open_slab_source("synth:blobs:48x48x48:uint8:seed=" + std::to_string(7 + c), RawReadOptions{});
  };
  convert_channels_to_scv(in, out, ConvertOptions{});
  return out;
}

Scene load(const std::string& scv, ResidencyMode mode) {
  SceneDesc d;
  d.volume.path = scv;
  d.residency.mode = mode;
  d.channels.shown = std::vector<uint32_t>{0};  // channels 1 and 2 hidden: in the list, not drawn
  return load_scene(d, {});
}

}  // namespace

// A streamed list never reads a channel whole (a large file's level 0 would be read to draw one
// histogram): showing or selecting a channel counts its bins on histogram_level's level and keeps
// no voxels. In memory (dense) the list keeps the voxels the renderer is given.
TEST(ChannelList, AStreamedListReadsHistogramsFromASmallLevelAndKeepsNoVoxels) {
  const fs::path dir = fs::path(::testing::TempDir()) / ("channel_list_" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string scv = three_channel_file(dir);

  Scene streamed = load(scv, ResidencyMode::Sparse);
  ChannelList list(streamed, 64, true);
  ASSERT_EQ(list.size(), 3u);
  ASSERT_TRUE(list.apply(ChannelEdit{.index = 2, .visible = true, .select = true}, false));
  for (size_t k = 0; k < list.size(); ++k) EXPECT_FALSE(list.at(k).voxels) << "channel " << k << " was read whole";
  const ScvReader& reader = *streamed.reader;
  DenseVolume level = reader.read_level(histogram_level(reader), list.at(2).look.index);
  EXPECT_EQ(list.histogram(), panel_histogram(value_histogram(level, streamed.lo, streamed.hi), 64));
  EXPECT_THROW(list.volumes(), Error);  // the stream draws them, never the list

  Scene dense = load(scv, ResidencyMode::Dense);
  ChannelList in_memory(dense, 64, false);
  ASSERT_TRUE(in_memory.apply(ChannelEdit{.index = 2, .visible = true, .select = true}, false));
  EXPECT_TRUE(in_memory.at(2).voxels);
  EXPECT_EQ(in_memory.volumes().size(), 2u);
  fs::remove_all(dir);
}
