#include "hilumi/transport/cdr.h"

#include <gtest/gtest.h>

#include <vector>

namespace hilumi::transport {
namespace {

msg::Observation MakeObservation() {
  msg::Observation o;
  o.id().site("lab-a");
  o.id().station("st-1");
  o.id().episode("ep-7");
  o.id().frame(42);
  o.task("stack-cube");
  o.capture_ns(1700000000000000000LL);
  o.wrist().camera("wrist");
  o.wrist().encoding("jpeg");
  o.wrist().width(224);
  o.wrist().height(224);
  o.wrist().data(std::vector<uint8_t>(1000, 0xab));
  o.state().position().x(0.25);
  o.state().orientation().w(1.0);
  o.state().gripper(0.04);
  return o;
}

TEST(CdrTest, RoundTripsAMessage) {
  const msg::Observation in = MakeObservation();
  const std::vector<uint8_t> bytes = SerializeCdr(in);
  msg::Observation out;
  ASSERT_TRUE(DeserializeCdr(bytes, &out).ok());
  EXPECT_EQ(in, out);
}

TEST(CdrTest, WritesPlainCdrEncapsulationHeader) {
  const std::vector<uint8_t> bytes = SerializeCdr(MakeObservation());
  ASSERT_GE(bytes.size(), 4u);
  EXPECT_EQ(bytes[0], 0x00);
  EXPECT_EQ(bytes[1], 0x01);  // CDR_LE on this (little-endian) machine
  EXPECT_EQ(bytes[2], 0x00);
  EXPECT_EQ(bytes[3], 0x00);
}

TEST(CdrTest, KnownLayoutOfASmallStruct) {
  // Vec3 {1.0, 2.0, 3.0}: header + three little-endian doubles, no padding.
  msg::Vec3 v;
  v.x(1.0);
  v.y(2.0);
  v.z(3.0);
  const std::vector<uint8_t> bytes = SerializeCdr(v);
  ASSERT_EQ(bytes.size(), 4u + 24u);
  const std::vector<uint8_t> one = {0, 0, 0, 0, 0, 0, 0xf0, 0x3f};  // 1.0
  EXPECT_EQ(std::vector<uint8_t>(bytes.begin() + 4, bytes.begin() + 12), one);
}

TEST(CdrTest, TruncatedSampleIsDataLossNotACrash) {
  std::vector<uint8_t> bytes = SerializeCdr(MakeObservation());
  for (size_t cut : {size_t{0}, size_t{3}, size_t{10}, bytes.size() / 2, bytes.size() - 1}) {
    msg::Observation out;
    Status s = DeserializeCdr(std::span<const uint8_t>(bytes.data(), cut), &out);
    EXPECT_EQ(s.code(), StatusCode::kDataLoss) << "cut at " << cut;
  }
}

TEST(CdrTest, HugeSequenceLengthIsRejected) {
  std::vector<uint8_t> bytes = SerializeCdr(MakeObservation());
  // The first field after the header is FrameId.site: a uint32 string length.
  bytes[4] = bytes[5] = bytes[6] = bytes[7] = 0xff;
  msg::Observation out;
  EXPECT_EQ(DeserializeCdr(bytes, &out).code(), StatusCode::kDataLoss);
}

TEST(CdrTest, NonPlainCdrEncapsulationIsRejected) {
  std::vector<uint8_t> bytes = SerializeCdr(MakeObservation());
  bytes[1] = 0x07;  // PLAIN_CDR2_LE
  msg::Observation out;
  Status s = DeserializeCdr(bytes, &out);
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_NE(s.message().find("XCDR1"), std::string::npos);
}

TEST(CdrTest, MaxSizeBoundsWhatIsWritten) {
  const msg::Observation in = MakeObservation();
  std::vector<uint8_t> buffer(CdrMaxSize(in));
  const size_t written = WriteCdr(in, buffer.data(), buffer.size());
  EXPECT_GT(written, 1000u);
  EXPECT_LE(written, buffer.size());
  EXPECT_EQ(std::vector<uint8_t>(buffer.begin(), buffer.begin() + written), SerializeCdr(in));
}

// Alignment padding (here after the 6-byte string "lab-a" + NUL) must be
// zero whatever the buffer held before.
TEST(CdrTest, PaddingIsZeroEvenInADirtyBuffer) {
  const msg::Observation in = MakeObservation();
  std::vector<uint8_t> dirty(CdrMaxSize(in), 0xee);
  const size_t written = WriteCdr(in, dirty.data(), dirty.size());
  dirty.resize(written);
  EXPECT_EQ(dirty, SerializeCdr(in));
  EXPECT_EQ(dirty[4 + 4 + 6], 0);  // first pad byte after "lab-a\0"
}

TEST(CdrTest, TooSmallBufferWritesNothingInsteadOfOverrunning) {
  const msg::Observation in = MakeObservation();
  std::vector<uint8_t> buffer(CdrMaxSize(in) / 2);
  EXPECT_EQ(WriteCdr(in, buffer.data(), buffer.size()), 0u);
}

}  // namespace
}  // namespace hilumi::transport
