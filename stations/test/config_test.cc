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

TEST(StationConfig, ACaptureStationReadsItsCamerasTrackerAndJumpLimit) {
  auto root = config::LoadString(
      "stations:\n"
      "  - site: a\n"
      "    station: st1\n"
      "    max_pose_jump_m: 0.05\n"
      "    capture: {wrist_camera: '0', third_camera: 'rtsp://10.0.0.7/s', tracker_port: 9870,\n"
      "              tracker_bind: 0.0.0.0, max_pose_age_ms: 50, jpeg_quality: 80}\n",
      "t.yaml");
  ASSERT_TRUE(root.ok());
  auto hc = ReadHostConfig(*root, "spool");
  ASSERT_TRUE(hc.ok()) << hc.status().ToString();
  const StationConfig& c = hc->stations[0];
  EXPECT_EQ(c.source, "capture");  // implied by the capture section
  EXPECT_EQ(c.capture.wrist_camera, "0");
  EXPECT_EQ(c.capture.third_camera, "rtsp://10.0.0.7/s");
  EXPECT_EQ(c.capture.tracker_port, 9870);
  EXPECT_EQ(c.capture.tracker_bind, "0.0.0.0");
  EXPECT_EQ(c.capture.max_pose_age_ms, 50u);
  EXPECT_EQ(c.capture.jpeg_quality, 80);
  EXPECT_DOUBLE_EQ(c.max_pose_jump_m, 0.05);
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
