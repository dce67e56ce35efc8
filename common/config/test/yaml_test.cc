#include "hilumi/config/yaml.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <string>

namespace hilumi::config {
namespace {

YAML::Node Parse(const std::string& text) { return *LoadString(text, "test.yaml"); }

TEST(YamlConfig, AbsentKeyKeepsTheDefault) {
  int value = 7;
  ASSERT_TRUE(Get(Parse("other: 1"), "value", &value, "s").ok());
  EXPECT_EQ(value, 7);
}

TEST(YamlConfig, ReadsEachKindOfValue) {
  const YAML::Node n = Parse("i: 3\nd: 2.5\nb: true\ns: text");
  int i = 0;
  double d = 0;
  bool b = false;
  std::string s;
  ASSERT_TRUE(Get(n, "i", &i, "s").ok());
  ASSERT_TRUE(Get(n, "d", &d, "s").ok());
  ASSERT_TRUE(Get(n, "b", &b, "s").ok());
  ASSERT_TRUE(Get(n, "s", &s, "s").ok());
  EXPECT_EQ(i, 3);
  EXPECT_EQ(d, 2.5);
  EXPECT_TRUE(b);
  EXPECT_EQ(s, "text");
}

TEST(YamlConfig, FractionalOrOutOfRangeIntegersAreRefusedWithTheLine) {
  const YAML::Node n = Parse("a: 1\nx: 1.5\ny: -1\nz: 99999999999");
  int x = 0;
  uint32_t y = 0;
  int32_t z = 0;
  const Status sx = Get(n, "x", &x, "server");
  EXPECT_FALSE(sx.ok());
  EXPECT_NE(sx.message().find("server.x (line 2)"), std::string::npos) << sx.message();
  EXPECT_FALSE(Get(n, "y", &y, "server").ok());
  EXPECT_FALSE(Get(n, "z", &z, "server").ok());
  EXPECT_EQ(x, 0);
}

TEST(YamlConfig, NonFiniteAndNonNumericDoublesAreRefused) {
  const YAML::Node n = Parse("a: .nan\nb: .inf\nc: fast");
  double v = 1;
  EXPECT_FALSE(Get(n, "a", &v, "s").ok());
  EXPECT_FALSE(Get(n, "b", &v, "s").ok());
  const Status c = Get(n, "c", &v, "s");
  EXPECT_FALSE(c.ok());
  EXPECT_NE(c.message().find("'fast'"), std::string::npos) << c.message();
  EXPECT_EQ(v, 1);
}

TEST(YamlConfig, AListWhereAValueBelongsIsRefused) {
  int v = 0;
  EXPECT_FALSE(Get(Parse("v: [1, 2]"), "v", &v, "s").ok());
}

TEST(YamlConfig, UnknownKeyIsNamedWithTheKnownOnes) {
  const Status s = OnlyKeys(Parse("capacity: 1\ncapacty: 2"), "server", {"capacity"});
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("unknown key 'capacty' at line 2"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("known: capacity"), std::string::npos) << s.message();
  EXPECT_TRUE(OnlyKeys(Parse("capacity: 1"), "server", {"capacity"}).ok());
  EXPECT_TRUE(OnlyKeys(YAML::Node(), "server", {"capacity"}).ok());
  EXPECT_FALSE(OnlyKeys(Parse("[1]"), "server", {"capacity"}).ok());
}

TEST(YamlConfig, BrokenYamlNamesTheLine) {
  auto r = LoadString("a: 1\nb: [unclosed\n", "x.yaml");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("x.yaml: not valid YAML at line"), std::string::npos)
      << r.status().message();
}

TEST(YamlConfig, MissingFileIsAnError) { EXPECT_FALSE(LoadFile("/nonexistent/x.yaml").ok()); }

}  // namespace
}  // namespace hilumi::config
