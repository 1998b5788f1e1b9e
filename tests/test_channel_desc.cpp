// The channels of a scene (issue 28, scene/channel_desc.hpp): the option syntaxes, the scene
// file's "channels" read back into the same description, the precedence rule per channel, and
// the resolution against what a file says (its colours and windows, the palette, the ranges).
#include <gtest/gtest.h>

#include "scene/channel_desc.hpp"
#include "scene/scene_desc.hpp"
#include "util/error.hpp"

using namespace sparsecast;

namespace {

SceneDesc from_text(const std::string& text) {
  return scene_desc_from_json(nlohmann::json::parse(text), "/data", "scene test.json");
}

std::vector<ChannelDisplay> three_from_a_file() {
  std::vector<ChannelDisplay> f(3);
  f[0].name = "DAPI";
  f[0].color = Vec3{0, 0, 1};
  f[0].window = std::pair{10.0, 200.0};
  f[1].name = "GFP";
  f[2].visible = false;
  return f;
}

std::pair<double, double> range_of(uint32_t c) { return {double(c), 100.0 + c}; }

}  // namespace

TEST(ChannelDesc, OptionSyntaxesParseOnceAndRefuseWhatTheyCannotRead) {
  EXPECT_EQ(parse_channel_list("0,2"), (std::vector<uint32_t>{0, 2}));
  EXPECT_EQ(parse_channel_list("5"), (std::vector<uint32_t>{5}));
  for (const char* bad : {"", "0,,1", "a", "-1", "64", "1,1", "0,"}) EXPECT_THROW(parse_channel_list(bad), Error) << bad;
  const Vec3 hex = parse_color("#ff8000", "--channel-color");
  EXPECT_DOUBLE_EQ(hex.x, 1.0);
  EXPECT_DOUBLE_EQ(hex.y, 128.0 / 255.0);
  EXPECT_DOUBLE_EQ(hex.z, 0.0);
  EXPECT_DOUBLE_EQ(parse_color("0,0.5,1", "--channel-color").y, 0.5);
  for (const char* bad : {"#ff80", "2,0,0", "red", "0,0"}) EXPECT_THROW(parse_color(bad, "--channel-color"), Error) << bad;
}

TEST(ChannelDesc, TheSceneFileReadsBackIntoTheSameChannels) {
  const SceneDesc d = from_text(R"({"shown_channels": [2, 0], "channels": [
      {"index": 2, "color": [1, 0, 0], "window": [5, 50], "gamma": 0.5},
      {"index": 0, "visible": false, "transfer_function": {"points": [[0, 1, 1, 1, 0], [9, 1, 1, 1, 1]]}}]})");
  ASSERT_TRUE(d.channels.shown);
  EXPECT_EQ(*d.channels.shown, (std::vector<uint32_t>{2, 0}));
  ASSERT_EQ(d.channels.looks.size(), 2u);
  EXPECT_EQ(d.channels.looks[0].index, 0u) << "sorted by index";
  EXPECT_EQ(d.channels.looks[1].gamma, 0.5);
  EXPECT_EQ(from_text(to_json(d).dump()).channels, d.channels);
  for (const char* bad : {R"({"channels": [{"index": 0, "colour": [1, 0, 0]}]})",
                          R"({"channels": [{"index": 70}]})", R"({"channels": [{"index": 1}, {"index": 1}]})",
                          R"({"channels": [{"index": 1, "window": [5, 5]}]})",
                          R"({"channels": [{"index": 1, "color": [2, 0, 0]}]})",
                          R"({"channels": [{"index": 1, "gamma": 0}]})", R"({"shown_channels": [1, 1]})"})
    EXPECT_THROW(from_text(bad), Error) << bad;
}

TEST(ChannelDesc, TheCommandLineWinsPerChannelAndField) {
  ChannelsDesc cli, file;
  cli.looks = {{.index = 1, .color = Vec3{0, 1, 0}}};
  file.shown = std::vector<uint32_t>{0, 1};
  file.looks = {{.index = 1, .color = Vec3{1, 0, 0}, .window = std::pair{1.0, 2.0}}, {.index = 3, .gamma = 2.0}};
  const ChannelsDesc m = merge(cli, file);
  ASSERT_EQ(m.looks.size(), 2u);
  EXPECT_EQ(m.looks[0].color->y, 1.0);
  EXPECT_EQ(m.looks[0].window->second, 2.0) << "the field the command line leaves out comes from the file";
  EXPECT_EQ(m.looks[1].gamma, 2.0);
  EXPECT_EQ(*m.shown, (std::vector<uint32_t>{0, 1}));
}

TEST(ChannelDesc, ResolvingTakesTheAskedThenTheFileThenTheDefaults) {
  const auto file = three_from_a_file();
  // Nothing asked: the visible channels (2 is not), the file's colour and window, else the
  // palette and the channel's range.
  auto drawn = resolve_channels({}, file, range_of, std::nullopt, 8);
  ASSERT_EQ(drawn.size(), 2u);
  EXPECT_EQ(drawn[0].label, "DAPI");
  EXPECT_EQ(drawn[0].color.z, 1.0);
  EXPECT_EQ(drawn[0].window, (std::pair{10.0, 200.0}));
  EXPECT_EQ(drawn[1].color.x, default_channel_color(1, 3).x);
  EXPECT_EQ(drawn[1].window, range_of(1));
  EXPECT_EQ(drawn[0].tf.evaluate(10.0)[3], 0.0) << "transparent at and below the window";
  EXPECT_EQ(drawn[0].tf.evaluate(200.0)[3], 1.0);
  // --channels 2,0 and a look: the order asked, the look's fields.
  ChannelsDesc asked{.shown = std::vector<uint32_t>{2, 0}, .looks = {{.index = 2, .window = std::pair{0.0, 4.0}}}};
  drawn = resolve_channels(asked, file, range_of, TransferFunction::ramp(0, 1), 8);
  ASSERT_EQ(drawn.size(), 2u);
  EXPECT_EQ(drawn[0].index, 2u);
  EXPECT_EQ(drawn[0].label, "channel 2");
  EXPECT_EQ(drawn[0].window.second, 4.0);
  EXPECT_EQ(drawn[1].tf.points.size(), 2u) << "--tf applies to channel 0";
  EXPECT_EQ(drawn[1].tf.points[1].value, 1.0);
}

TEST(ChannelDesc, AnIndexOutOfRangeOrTooManyChannelsIsAOneLineError) {
  const auto file = three_from_a_file();
  const auto message = [&](const ChannelsDesc& d, uint32_t max) {
    try {
      resolve_channels(d, file, range_of, std::nullopt, max);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(message({.shown = std::vector<uint32_t>{0, 3}}, 8).find("channel 3 is out of range: the volume has 3 channels (0..2)"),
            std::string::npos);
  EXPECT_NE(message({.looks = {{.index = 5, .gamma = 1.0}}}, 8).find("channel 5 is out of range"), std::string::npos);
  EXPECT_NE(message({}, 1).find("at most 1 are drawn"), std::string::npos);
  EXPECT_NE(message({.looks = {{.index = 0, .visible = false}, {.index = 1, .visible = false}}}, 8).find("no channel is visible"),
            std::string::npos);
}
