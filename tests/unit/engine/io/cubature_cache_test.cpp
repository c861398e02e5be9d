// Cubature cache: round trip, and stale, corrupt or truncated files are refused with a reason.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>

#include "quilt/engine/io/cubature_cache.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

CubatureData sample() {
  CubatureData d;
  d.training_seconds = 1.5;
  d.optimization_seconds = 2.5;
  ElementRule a;
  a.elements = {3, 1, 7};
  a.weights = Eigen::Vector3d(0.5, 2.0, 1.25);
  a.training_error = 0.01;
  ElementRule b = a;
  b.linear_correction = (Eigen::Matrix2d() << 1.5, -0.25, -0.25, 3.0).finished();
  d.domain = {b, ElementRule{}};
  d.group = {a};
  return d;
}

TEST(CubatureCache, RoundTrip) {
  const std::string path = test::scratch_dir("cubature_cache") + "/a.qcub";
  ASSERT_TRUE(save_cubature_cache(path, 42, sample()).ok());
  auto r = load_cubature_cache(path, 42);
  ASSERT_TRUE(r.ok()) << r.error().to_string();
  EXPECT_EQ(r->domain.size(), 2u);
  EXPECT_EQ(r->domain[0].elements, sample().domain[0].elements);
  EXPECT_EQ(r->domain[0].weights, sample().domain[0].weights);
  EXPECT_EQ(r->domain[0].linear_correction, sample().domain[0].linear_correction);
  EXPECT_EQ(r->domain[1].linear_correction.size(), 0);
  EXPECT_TRUE(r->domain[1].elements.empty());
  EXPECT_EQ(r->group[0].training_error, 0.01);
  EXPECT_EQ(r->optimization_seconds, 2.5);
}

TEST(CubatureCache, StaleCorruptAndTruncatedAreRefused) {
  const std::string path = test::scratch_dir("cubature_cache") + "/b.qcub";
  ASSERT_TRUE(save_cubature_cache(path, 42, sample()).ok());
  auto stale = load_cubature_cache(path, 43);
  ASSERT_FALSE(stale.ok());
  EXPECT_NE(stale.error().message.find("stale"), std::string::npos);
  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  std::string flipped = bytes;
  flipped[30] ^= 0x10;
  std::ofstream(path, std::ios::binary | std::ios::trunc) << flipped;
  auto corrupt = load_cubature_cache(path, 42);
  ASSERT_FALSE(corrupt.ok());
  EXPECT_NE(corrupt.error().message.find("corrupt"), std::string::npos);
  std::ofstream(path, std::ios::binary | std::ios::trunc) << bytes.substr(0, 20);
  EXPECT_FALSE(load_cubature_cache(path, 42).ok());
  EXPECT_FALSE(load_cubature_cache(path + ".missing", 42).ok());
}

}  // namespace
}  // namespace quilt
