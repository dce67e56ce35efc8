// A stand-in station for the coordinator's tests (the real one is stations/): asks for
// leases, writes real HDF5 segment files and uploads them with the transport's segment
// sender, and returns leases.
#ifndef HILUMI_COORDINATOR_TEST_STAND_IN_STATION_H_
#define HILUMI_COORDINATOR_TEST_STAND_IN_STATION_H_

#include <gtest/gtest.h>

#include <chrono>
#include <future>
#include <initializer_list>
#include <memory>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "hilumi/coordinator/coordinator.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/segment_transfer.h"
#include "hilumi/transport/topics.h"

namespace hilumi::coordinator::testing {

namespace topics = transport::topics;
using namespace std::chrono_literals;

inline std::vector<uint8_t> Jpeg(int seed) {
  cv::Mat img(32, 32, CV_8UC3, cv::Scalar(seed * 7 % 255, seed * 13 % 255, 90));
  std::vector<uint8_t> out;
  cv::imencode(".jpg", img, out);
  return out;
}

// A stand-in station: asks for leases, writes segment files, uploads them.
class StandInStation {
 public:
  StandInStation(transport::Participant& p, std::string site, std::string station, std::string dir)
      : site_(std::move(site)), station_(std::move(station)), dir_(std::move(dir)) {
    auto r = transport::Requester<msg::LeaseRequest, msg::LeaseGrant>::Create(
        p, {"lease/" + station_, topics::kLeaseRequest, topics::kLeaseGrant});
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    leases_ = std::move(*r);
    auto s = transport::SegmentSender::Create(p, {});
    EXPECT_TRUE(s.ok()) << s.status().ToString();
    sender_ = std::move(*s);
    auto ret = p.CreatePublisher<msg::LeaseReturn>(topics::kLeaseReturn);
    EXPECT_TRUE(ret.ok());
    returns_ = std::move(*ret);
  }

  Result<msg::LeaseGrant> Lease(uint32_t round, msg::Stream stream, uint32_t frames,
                                std::chrono::milliseconds wait = 5000ms) {
    msg::LeaseRequest r;
    r.site(site_);
    r.station(station_);
    r.stream(stream);
    r.round(round);
    r.frames(frames);
    return leases_->Call(r, "coordinator", wait);
  }

  // Writes a segment of `frames` frames under `lease` and uploads it. The final ack, or
  // INVALID_ARGUMENT with the reason when the coordinator rejected it.
  Result<msg::SegmentAck> Upload(const msg::LeaseGrant& lease, uint32_t frames,
                                 const std::string& tag, int64_t file_round = -1,
                                 std::chrono::milliseconds wait = 60s) {
    dataset::Episode e;
    e.meta.episode_id = site_ + "-" + station_.substr(station_.find('/') + 1) + "-" + tag;
    e.meta.task = task_;
    e.meta.site = site_;
    e.meta.station = station_;
    e.meta.round = file_round >= 0 ? file_round : lease.round();
    e.meta.stream = lease.stream() == msg::STREAM_ADVANTAGE ? dataset::EpisodeStream::kAdvantage
                                                            : dataset::EpisodeStream::kPolicy;
    e.meta.trigger.kind = "manual";
    for (uint32_t t = 0; t < frames; ++t) {
      const float x = 0.01f * static_cast<float>(t);
      e.qpos.push_back({x, 0.1f, 0.2f, 1, 0, 0, 0, 0.5f});
      e.action.push_back({x + 0.01f, 0.1f, 0.2f, 1, 0, 0, 0, 0.5f});
      e.timestamp.push_back(1.7e9 + t / 30.0);
      e.frame_id.push_back(t);
      e.wrist.push_back(Jpeg(static_cast<int>(t)));
      e.third.push_back(Jpeg(static_cast<int>(t) + 50));
    }
    const std::string path = dir_ + "/" + dataset::EpisodeFileName(e.meta.episode_id);
    HILUMI_RETURN_IF_ERROR(dataset::WriteEpisodeFile(path, e));
    msg::SegmentManifest m;
    m.segment_id(site_ + "/" + station_ + "/" + segment_prefix_ + tag);
    m.lease_id(lease.lease_id());
    m.site(site_);
    m.station(station_);
    m.episode(e.meta.episode_id);
    m.round(lease.round());
    m.stream(lease.stream());
    m.task(task_);
    m.frame_count(frames);
    // Shared with the callback, which may still run after a wait that gave up.
    auto done = std::make_shared<std::promise<Result<msg::SegmentAck>>>();
    auto answer = done->get_future();
    HILUMI_RETURN_IF_ERROR(sender_->Send(
        m, path, [done](Result<msg::SegmentAck> a) { done->set_value(std::move(a)); }));
    if (answer.wait_for(wait) != std::future_status::ready) {
      return DeadlineExceededError("segment " + m.segment_id() + ": no final ack within " +
                                   std::to_string(wait.count()) + " ms");
    }
    Result<msg::SegmentAck> ack = answer.get();
    // The tests read a refusal as an error: INVALID_ARGUMENT with the coordinator's reason.
    if (ack.ok() && ack->code() == msg::ACK_REJECTED) {
      return InvalidArgumentError("segment '" + ack->segment_id() +
                                  "' rejected by the receiver: " + ack->error());
    }
    return ack;
  }

  // The task its segments are of ("stack" unless set).
  void set_task(std::string task) { task_ = std::move(task); }
  // Put before the tag in segment ids (not in episode ids): a new segment of an old episode.
  void set_segment_prefix(std::string prefix) { segment_prefix_ = std::move(prefix); }

  void Return(const msg::LeaseGrant& lease, uint32_t used) {
    msg::LeaseReturn r;
    r.lease_id(lease.lease_id());
    r.site(site_);
    r.station(station_);
    r.round(lease.round());
    r.frames_used(used);
    r.frames_returned(lease.frames_granted() - used);
    EXPECT_TRUE(returns_->Publish(r).ok());
  }

 private:
  std::string site_, station_, dir_;
  std::string task_ = "stack";
  std::string segment_prefix_;
  std::unique_ptr<transport::Requester<msg::LeaseRequest, msg::LeaseGrant>> leases_;
  std::unique_ptr<transport::SegmentSender> sender_;
  std::unique_ptr<transport::Publisher<msg::LeaseReturn>> returns_;
};

// Adds each site to `c` with one station, "<site>/st1"; false if any of it failed
// (each failure is also reported as a test failure).
inline bool AddSitesWithStations(Coordinator& c, std::initializer_list<const char*> sites) {
  bool ok = true;
  for (const char* site : sites) {
    SiteSpec spec;
    spec.name = site;
    const Status added = c.AddSite(spec);
    const Status enrolled = c.EnrollStation(std::string(site) + "/st1", site);
    EXPECT_TRUE(added.ok()) << added.ToString();
    EXPECT_TRUE(enrolled.ok()) << enrolled.ToString();
    ok = ok && added.ok() && enrolled.ok();
  }
  return ok;
}

}  // namespace hilumi::coordinator::testing

#endif  // HILUMI_COORDINATOR_TEST_STAND_IN_STATION_H_
