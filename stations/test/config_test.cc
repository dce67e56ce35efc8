#include "hilumi/stations/config.h"

#include <gtest/gtest.h>

#include "hilumi/config/yaml.h"

#ifndef HILUMI_SOURCE_DIR
#error "HILUMI_SOURCE_DIR comes from stations/CMakeLists.txt"
#endif

namespace hilumi::stations {
namespace {

TEST(StationConfig, TheShippedExampleReadsAndNamesItsStations) {
  auto root = config::LoadFile(std::string(HILUMI_SOURCE_DIR) + "/deploy/station.example.yaml");
  ASSERT_TRUE(root.ok()) << root.status().ToString();
  auto hc = ReadHostConfig(*root, "/tmp/spool");
  ASSERT_TRUE(hc.ok()) << hc.status().ToString();
  EXPECT_EQ(hc->host.host_id, "lab-a-stations");
  ASSERT_EQ(hc->stations.size(), 2u);
  EXPECT_EQ(hc->stations[1].station, "sim-b");
  EXPECT_EQ(hc->stations[1].sim.seed, 2u);
  EXPECT_EQ(hc->stations[0].operator_id, "field-team");  // from defaults
  EXPECT_EQ(hc->stations[0].spool.min_free_bytes, uint64_t{256} << 20);
  EXPECT_EQ(hc->stations[0].spool.dir, "/tmp/spool/lab-a-sim-a");
}

TEST(StationConfig, TyposAndBadValuesAreRefusedWithTheirPlace) {
  auto bad = [](const std::string& text) {
    auto root = config::LoadString(text, "t.yaml");
    EXPECT_TRUE(root.ok());
    return ReadHostConfig(*root, "spool").status();
  };
  EXPECT_NE(bad("stations: [{site: a, station: s, strem: policy}]").message().find("strem"),
            std::string::npos);
  EXPECT_NE(bad("stations: [{site: a, station: s, stream: both}]").message().find("stream"),
            std::string::npos);
  EXPECT_NE(bad("stations: [{site: a, station: s, spool: {fsync: sometimes}}]")
                .message()
                .find("fsync policy"),
            std::string::npos);
  EXPECT_NE(bad("stations: [{site: a, station: 's/1'}]").message().find("station"),
            std::string::npos);
  EXPECT_NE(bad("stations: []").message().find("at least one"), std::string::npos);
  EXPECT_NE(bad("stations: [{site: a, station: s, source: capture}]").message().find("capture"),
            std::string::npos);
}

}  // namespace
}  // namespace hilumi::stations
