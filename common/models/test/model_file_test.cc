#include "hilumi/models/model_file.h"

#include <gtest/gtest.h>

#include <filesystem>

#include "hilumi/base/file_util.h"
#include "hilumi/base/sha256.h"
#include "hilumi/testing/temp_dir.h"

namespace hilumi::models {
namespace {

std::string TempPath(const std::string& name) {
  return hilumi::testing::TempPath("model_test_" + name);
}

ModelFile Sample() {
  ModelFile f;
  f.kind = "advantage";
  f.header["note"] = "test";
  Matrix m(2, 3);
  m << 1, 2, 3, 4, 5, 6;
  f.tensors["w"] = m;
  return f;
}

TEST(ModelFile, RoundTripsTensorsAndHeader) {
  ModelFile f = Sample();
  const std::string path = TempPath("roundtrip");
  ASSERT_TRUE(WriteModelFile(path, f).ok());
  auto back = ReadModelFile(path, "advantage");
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(back->header["note"], "test");
  EXPECT_EQ(back->tensors.at("w"), f.tensors.at("w"));
  EXPECT_EQ(back->sha256, f.sha256);
  EXPECT_EQ(back->sha256.size(), 64u);
}

TEST(ModelFile, FlippedByteIsAChecksumError) {
  ModelFile f = Sample();
  const std::string path = TempPath("flipped");
  ASSERT_TRUE(WriteModelFile(path, f).ok());
  std::string bytes = *ReadFileBytes(path, kMaxModelFileBytes);
  bytes[bytes.size() - 80] ^= 0x01;  // inside the payload
  ASSERT_TRUE(WriteFileAtomically(path, bytes).ok());
  auto back = ReadModelFile(path, "");
  ASSERT_FALSE(back.ok());
  EXPECT_EQ(back.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(back.status().message().find("SHA-256 mismatch"), std::string::npos);
}

TEST(ModelFile, TruncatedFileIsReported) {
  ModelFile f = Sample();
  const std::string path = TempPath("truncated");
  ASSERT_TRUE(WriteModelFile(path, f).ok());
  std::filesystem::resize_file(path, std::filesystem::file_size(path) - 10);
  auto back = ReadModelFile(path, "");
  ASSERT_FALSE(back.ok());
  EXPECT_NE(back.status().message().find("corrupt or truncated"), std::string::npos);
}

TEST(ModelFile, WrongKindSaysWhichKindItIs) {
  ModelFile f = Sample();
  const std::string path = TempPath("kind");
  ASSERT_TRUE(WriteModelFile(path, f).ok());
  auto back = ReadModelFile(path, "policy");
  ASSERT_FALSE(back.ok());
  EXPECT_NE(back.status().message().find("is an advantage model, expected a policy model"),
            std::string::npos)
      << back.status().message();
}

TEST(ModelFile, NotAModelFile) {
  const std::string path = TempPath("notmodel");
  ASSERT_TRUE(WriteFileAtomically(path, std::string(200, 'x')).ok());
  auto back = ReadModelFile(path, "");
  ASSERT_FALSE(back.ok());
  EXPECT_NE(back.status().message().find("not a hilumi model"), std::string::npos);
}

// `path`'s header with its one-digit format_version replaced by `version` (so the header
// keeps its length), checksum recomputed: a file as another build would have written it.
void SetFormatVersion(const std::string& path, char version) {
  std::string bytes = *ReadFileBytes(path, kMaxModelFileBytes);
  const std::string key = "\"format_version\":";
  const size_t at = bytes.find(key);
  ASSERT_NE(at, std::string::npos);
  ASSERT_TRUE(bytes[at + key.size() + 1] == ',' || bytes[at + key.size() + 1] == '}');
  bytes[at + key.size()] = version;
  bytes.replace(bytes.size() - 64, 64, Sha256Hex(bytes.data(), bytes.size() - 64));
  ASSERT_TRUE(WriteFileAtomically(path, bytes).ok());
}

TEST(ModelFile, VersionOneFilesStillLoadAndNewerOnesAreRefused) {
  ModelFile f = Sample();
  const std::string path = TempPath("version");
  ASSERT_TRUE(WriteModelFile(path, f).ok());
  EXPECT_EQ(f.header["format_version"], 2);
  SetFormatVersion(path, '1');
  auto one = ReadModelFile(path, "advantage");
  ASSERT_TRUE(one.ok()) << one.status().ToString();
  EXPECT_EQ(one->tensors.at("w"), f.tensors.at("w"));
  SetFormatVersion(path, '3');
  auto three = ReadModelFile(path, "advantage");
  ASSERT_FALSE(three.ok());
  EXPECT_NE(three.status().message().find("format_version 3, this build reads 1 to 2"),
            std::string::npos)
      << three.status().message();
}

TEST(ModelFile, MissingTensorIsNamed) {
  ModelFile f = Sample();
  auto t = TakeTensor(f, "w9", 1, 1);
  ASSERT_FALSE(t.ok());
  EXPECT_NE(t.status().message().find("'w9'"), std::string::npos);
  EXPECT_FALSE(TakeTensor(f, "w", 3, 2).ok());
}

}  // namespace
}  // namespace hilumi::models
