// The test programs' main: GoogleTest's, after installing the assimp surface importer the
// scenes and loaders under test read .obj/.ply/.stl files through (a game does the same once).
#include <gtest/gtest.h>

#include "quilt/io_assimp.hpp"

int main(int argc, char** argv) {
  quilt::enable_assimp_import();
  testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
