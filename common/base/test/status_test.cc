#include "hilumi/base/status.h"

#include <gtest/gtest.h>

namespace hilumi {
namespace {

TEST(StatusTest, DefaultIsOkWithEmptyMessage) {
  Status s;
  EXPECT_TRUE(s.ok());
  EXPECT_EQ(s.ToString(), "OK");
}

TEST(StatusTest, ErrorCarriesCodeAndMessage) {
  Status s = InvalidArgumentError("samples: N = 1");
  EXPECT_FALSE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(s.ToString(), "INVALID_ARGUMENT: samples: N = 1");
}

TEST(StatusTest, WithContextPrefixesMessage) {
  EXPECT_EQ(DataLossError("bad crc").WithContext("spool/seg-1").message(), "spool/seg-1: bad crc");
  EXPECT_TRUE(Status::Ok().WithContext("x").ok());
}

Result<int> Half(int x) {
  if (x % 2 != 0) return InvalidArgumentError("odd");
  return x / 2;
}

Result<int> Quarter(int x) {
  HILUMI_ASSIGN_OR_RETURN(int h, Half(x));
  return Half(h);
}

TEST(ResultTest, AssignOrReturnPropagatesErrors) {
  EXPECT_EQ(*Quarter(8), 2);
  EXPECT_EQ(Quarter(6).status().code(), StatusCode::kInvalidArgument);
  EXPECT_TRUE(Quarter(8).status().ok());
}

TEST(ResultTest, OkStatusWithoutValueBecomesInternalError) {
  Result<int> r = Status::Ok();
  EXPECT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInternal);
}

TEST(ResultTest, ValueOfAnErrorResultThrowsRatherThanReadingGarbage) {
  Result<int> r = NotFoundError("x");
  EXPECT_THROW((void)r.value(), std::bad_variant_access);
}

TEST(StatusTest, ResourceExhaustedHasItsName) {
  EXPECT_EQ(ResourceExhaustedError("queue full").ToString(), "RESOURCE_EXHAUSTED: queue full");
}

}  // namespace
}  // namespace hilumi
