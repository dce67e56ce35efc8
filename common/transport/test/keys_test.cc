// Key hashes of keyed topics, checked against two independent computations:
// MD5 digests worked out with Python's hashlib over the big-endian key bytes,
// and the getKey() that fastddsgen generates from idl/ for the same type.
#include <gtest/gtest.h>

#include <cstring>
#include <string>

#include "hilumi/statusPubSubTypes.h"
#include "hilumi/transport/cdr.h"
#include "hilumi/transport/participant.h"

namespace hilumi::transport {
namespace {

std::string Hex(const KeyHash& key) {
  std::string out;
  char buf[3];
  for (uint8_t b : key) {
    std::snprintf(buf, sizeof(buf), "%02x", b);
    out += buf;
  }
  return out;
}

TEST(KeyHashTest, ServerStatusKeyMatchesAnMd5WorkedOutByHand) {
  msg::ServerStatus s;
  s.server_id("srv-1");
  s.backend("reference");
  auto key = KeyHashOfCdr(SerializeCdr(s), msg::MessageTraits<msg::ServerStatus>::kKeyStrings);
  ASSERT_TRUE(key.ok()) << key.status().ToString();
  // hashlib.md5(b"\x00\x00\x00\x06srv-1\x00")
  EXPECT_EQ(Hex(*key), "da501baf87fe087d9a373047aec2591d");
}

// Two leading strings taken as a key (no hilumi type has two key strings,
// but the function serves any count).
TEST(KeyHashTest, TwoKeyStringsArePaddedTo4BetweenThem) {
  msg::StationStatus s;
  s.station_key("lab-a");
  s.site("st-03");
  auto key = KeyHashOfCdr(SerializeCdr(s), 2);
  ASSERT_TRUE(key.ok()) << key.status().ToString();
  // hashlib.md5(b"\x00\x00\x00\x06lab-a\x00" b"\x00\x00" b"\x00\x00\x00\x06st-03\x00")
  EXPECT_EQ(Hex(*key), "da5adc4a199a6e9e9652e53019e8604f");
}

TEST(KeyHashTest, AgreesWithFastddsgenGeneratedGetKey) {
  msg::StationStatusPubSubType generated;  // one instance, as an application has
  for (const std::string key : {"a/b", "lab-a/st-03", "", "site-with-a-long-name/x"}) {
    msg::StationStatus s;
    s.station_key(key);
    s.site("not part of the key");
    eprosima::fastrtps::rtps::InstanceHandle_t handle;
    ASSERT_TRUE(generated.getKey(&s, &handle, false));
    auto ours = KeyHashOfCdr(SerializeCdr(s), msg::MessageTraits<msg::StationStatus>::kKeyStrings);
    ASSERT_TRUE(ours.ok());
    EXPECT_EQ(std::memcmp(ours->data(), handle.value, 16), 0) << key;
  }
}

TEST(KeyHashTest, KeylessTypesHashToZero) {
  auto key = KeyHashOfCdr(SerializeCdr(msg::OperatorEvent()), 0);
  ASSERT_TRUE(key.ok());
  EXPECT_EQ(*key, KeyHash{});
}

TEST(KeyHashTest, TruncatedOrLyingKeyIsDataLoss) {
  msg::ServerStatus s;
  s.server_id("srv-1");
  std::vector<uint8_t> bytes = SerializeCdr(s);
  EXPECT_EQ(KeyHashOfCdr(std::span<const uint8_t>(bytes.data(), 6), 1).status().code(),
            StatusCode::kDataLoss);
  bytes[4] = 0x7f;  // key string length far past the end
  EXPECT_EQ(KeyHashOfCdr(bytes, 1).status().code(), StatusCode::kDataLoss);
}

}  // namespace
}  // namespace hilumi::transport
