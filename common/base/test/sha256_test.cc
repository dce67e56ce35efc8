#include "hilumi/base/sha256.h"

#include <gtest/gtest.h>

#include <filesystem>

#include "hilumi/base/file_util.h"
#include "hilumi/testing/temp_dir.h"

namespace hilumi {
namespace {

TEST(Sha256, MatchesFips180TestVectors) {
  EXPECT_EQ(Sha256Hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(Sha256Hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(Sha256Hex("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"),
            "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
}

TEST(Sha256, IncrementalUpdatesEqualOneShot) {
  Sha256 h;
  h.Update("ab");
  h.Update("c");
  EXPECT_EQ(h.HexDigest(), Sha256Hex("abc"));
}

TEST(Sha256, FileHashEqualsHashOfItsBytesAcrossBlockBoundaries) {
  const std::string path = hilumi::testing::TempPath("sha_file");
  std::string data;
  for (int i = 0; i < 200000; ++i) data += static_cast<char>(i * 31);  // > 3 read blocks
  ASSERT_TRUE(WriteFileAtomically(path, data).ok());
  auto sha = Sha256File(path);
  ASSERT_TRUE(sha.ok()) << sha.status().ToString();
  EXPECT_EQ(*sha, Sha256Hex(data));
}

TEST(Sha256, FileErrorsNameThePath) {
  auto missing = Sha256File("/nonexistent/hilumi_x");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_NE(missing.status().message().find("/nonexistent/hilumi_x"), std::string::npos);
  auto dir = Sha256File(std::filesystem::temp_directory_path().string());
  ASSERT_FALSE(dir.ok());
  EXPECT_EQ(dir.status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace hilumi
