#include "hilumi/base/json.h"

#include <gtest/gtest.h>

namespace hilumi {
namespace {

TEST(ParseJson, ParsesNestedDocuments) {
  auto j = ParseJson(R"({"a": [1, 2.5, {"b": null}], "c": "x", "d": true})", "doc");
  ASSERT_TRUE(j.ok()) << j.status().ToString();
  EXPECT_EQ((*j)["a"][1].get<double>(), 2.5);
  EXPECT_TRUE((*j)["a"][2]["b"].is_null());
  EXPECT_EQ((*j)["c"], "x");
}

TEST(ParseJson, RefusesADuplicateKeyAndNamesItsPath) {
  auto j = ParseJson(R"({"samples": [{"x": 1}, {"x": 1, "x": 2}]})", "in.json");
  ASSERT_FALSE(j.ok());
  EXPECT_EQ(j.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(j.status().message().find("in.json: duplicate key \"x\""), std::string::npos)
      << j.status().message();
  EXPECT_NE(j.status().message().find("$.samples[1]"), std::string::npos) << j.status().message();
}

TEST(ParseJson, SameKeyInDifferentObjectsIsFine) {
  EXPECT_TRUE(ParseJson(R"({"a": {"x": 1}, "b": {"x": 2}})", "doc").ok());
}

TEST(ParseJson, NumberBeyondDoubleRangeIsAnErrorNotAnException) {
  auto j = ParseJson(R"({"v": [1e400]})", "doc");
  ASSERT_FALSE(j.ok());
  EXPECT_NE(j.status().message().find("1e400"), std::string::npos) << j.status().message();
  EXPECT_NE(j.status().message().find("outside the range of a double"), std::string::npos);
  EXPECT_FALSE(ParseJson("-1e999", "doc").ok());
}

TEST(ParseJson, LargeFiniteNumbersStillParse) {
  auto j = ParseJson("[1e308, -1.7e308, 5e-324]", "doc");
  ASSERT_TRUE(j.ok()) << j.status().ToString();
  EXPECT_EQ((*j)[0].get<double>(), 1e308);
}

TEST(ParseJson, RefusesDeepNesting) {
  const std::string deep = std::string(65, '[') + std::string(65, ']');
  auto j = ParseJson(deep, "doc");
  ASSERT_FALSE(j.ok());
  EXPECT_NE(j.status().message().find("nested deeper than 64"), std::string::npos);
  const std::string ok = std::string(64, '[') + std::string(64, ']');
  EXPECT_TRUE(ParseJson(ok, "doc").ok());
}

TEST(ParseJson, SyntaxErrorsAndTrailingGarbageAreErrors) {
  EXPECT_FALSE(ParseJson("", "doc").ok());
  EXPECT_FALSE(ParseJson("{\"a\": }", "doc").ok());
  EXPECT_FALSE(ParseJson("[1] [2]", "doc").ok());
  auto j = ParseJson("{", "x.json");
  ASSERT_FALSE(j.ok());
  EXPECT_EQ(j.status().message().rfind("x.json: not valid JSON", 0), 0u) << j.status().message();
}

}  // namespace
}  // namespace hilumi
