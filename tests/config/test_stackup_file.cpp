#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "errors.hpp"
#include "files.hpp"
#include "tiltbench/config/stackup.hpp"

using tiltbench::config::parse_stackup;

namespace {
using tiltbench::testing_support::read_file;
bool any_error(const tiltbench::config::StackupFile& f, const std::string& text) {
    return tiltbench::testing_support::has_error(f.errors, text);
}
}  // namespace

TEST(StackupFile, ShippedPaperExampleHasSixLayers) {
    const auto f = parse_stackup(read_file(std::string(TILTBENCH_SOURCE_DIR) + "/config/examples/stackup-paper.json"));
    ASSERT_TRUE(f.ok()) << f.errors.front();
    ASSERT_EQ(f.layers.size(), 6u);
    EXPECT_EQ(f.layers[1].name, "Socket");
    EXPECT_EQ(f.layers[1].length_um, 40132);
    EXPECT_EQ(f.layers[5].thickness_max_um, 12);
}

TEST(StackupFile, EveryErrorNamesItsPathAndAllAreReported) {
    const auto f = parse_stackup(R"({"layers": [
        {"name": "A", "length_um": -1, "thickness_min_um": 5, "thickness_max_um": 4},
        {"name": 7, "length_um": "long", "thickness_min_um": 1, "thickness_max_um": 2, "colour": "red"},
        {"length_um": 10, "thickness_min_um": 1}
      ], "extra": 1})");
    EXPECT_FALSE(f.ok());
    EXPECT_TRUE(f.layers.empty());
    EXPECT_TRUE(any_error(f, "layers[0].length_um: must be > 0"));
    EXPECT_TRUE(any_error(f, "layers[0].thickness_max_um: must be >= thickness_min_um"));
    EXPECT_TRUE(any_error(f, "layers[1].name: must be a string, not number"));
    EXPECT_TRUE(any_error(f, "layers[1].length_um: must be a number, not string"));
    EXPECT_TRUE(any_error(f, "layers[1].colour: unknown key"));
    EXPECT_TRUE(any_error(f, "layers[2].name: is required"));
    EXPECT_TRUE(any_error(f, "layers[2].thickness_max_um: is required"));
    EXPECT_TRUE(any_error(f, "extra: unknown key"));
}

TEST(StackupFile, MalformedAndEmpty) {
    EXPECT_TRUE(any_error(parse_stackup("{\"layers\": [}"), "not valid JSON"));
    EXPECT_TRUE(any_error(parse_stackup("{\"layers\": []}"), "layers: must have at least one layer"));
    EXPECT_TRUE(any_error(parse_stackup("[1, 2]"), "(top level): must be an object"));
    EXPECT_TRUE(any_error(parse_stackup("{}"), "layers: is required"));
    EXPECT_TRUE(any_error(parse_stackup("{\"layers\": [3]}"), "layers[0]: must be an object"));
}
