// The coordinator's dashboard as a browser shows it: Debian's headless
// Chromium loads the page from a coordinator serving HTTP, the page's script
// asks /api/admin with the token given in the address, and the test reads the
// DOM Chromium rendered (not the HTML the server sent) and a screenshot.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <string>
#include <thread>

#include "hilumi/coordinator/coordinator.h"
#include "hilumi/testing/temp_dir.h"
#include "hilumi/transport/inproc.h"
#include "hilumi/transport/topics.h"
#include "stand_in_station.h"

namespace hilumi::coordinator {
namespace {

namespace fs = std::filesystem;
using testing::AddSitesWithStations;
using testing::StandInStation;
const Actor kAdmin{"admin:test"};

std::string ReadText(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// Runs Debian's chromium headless on `url` with `what` (--dump-dom or
// --screenshot=...), output to `out`; its exit status.
int Chromium(const std::string& url, const std::string& what, const std::string& out,
             const std::string& log) {
  const std::string command =
      "timeout -k 5 90 chromium --headless --no-sandbox --disable-gpu --no-first-run "
      "--disable-extensions --window-size=1200,1400 --virtual-time-budget=8000 " +
      what + " '" + url + "' > '" + out + "' 2>> '" + log + "'";
  return std::system(command.c_str());
}

TEST(DashboardTest,
     HeadlessChromiumRendersTheRoundItsSitesProgressStationsServersTriggersAndQueue) {
  const std::string dir = hilumi::testing::FreshTempDir("dashboard");
  auto bus = std::make_shared<transport::InProcessBus>();
  transport::ParticipantOptions po;
  po.vendor = transport::Vendor::kInProcess;
  po.bus = bus;
  auto p = transport::Participant::Create(po);
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  CoordinatorOptions o;
  o.ledger_path = dir + "/ledger.db";
  o.data_dir = dir + "/data";
  o.http_port = 0;
  o.admin_token = "dash-token";
  auto c = Coordinator::Create(**p, o);
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  ASSERT_TRUE(AddSitesWithStations(**c, {"lab-a", "lab-b"}));
  RoundPlan plan;
  plan.task = "stack";
  plan.budget = 20;
  plan.sites = {"lab-a", "lab-b"};
  plan.order = StreamOrder::kParallel;
  auto round = (*c)->Plan(plan, kAdmin);
  ASSERT_TRUE(round.ok());
  ASSERT_TRUE((*c)->Start(*round, kAdmin).ok());
  plan.task = "pour";
  ASSERT_TRUE((*c)->Plan(plan, kAdmin).ok());  // queued behind it
  fs::create_directories(dir + "/station");
  StandInStation a(**p, "lab-a", "lab-a/st1", dir + "/station");
  StandInStation b(**p, "lab-b", "lab-b/st1", dir + "/station");
  auto la = a.Lease(*round, msg::STREAM_ADVANTAGE, 10);
  auto lb = b.Lease(*round, msg::STREAM_ADVANTAGE, 10);
  ASSERT_TRUE(la.ok() && lb.ok());
  ASSERT_TRUE(a.Upload(*la, 4, "s1").ok());
  ASSERT_TRUE(b.Upload(*lb, 6, "s1").ok());

  // The fleet as the dashboard hears it: a server, lab-a/st1's status (announced every
  // 300 ms while the browser runs, as stations do) and one trigger.
  auto servers = (*p)->CreatePublisher<msg::ServerStatus>(transport::topics::kServerStatus);
  auto statuses = (*p)->CreatePublisher<msg::StationStatus>(transport::topics::kStationStatus);
  auto events = (*p)->CreatePublisher<msg::OperatorEvent>(transport::topics::kOperatorEvent);
  ASSERT_TRUE(servers.ok() && statuses.ok() && events.ok());
  msg::ServerStatus server;
  server.server_id("gpu-1");
  server.backend("reference");
  server.state(msg::SERVER_SERVING);
  server.policy_versions().push_back("stack/r0/policy");
  server.capacity(64);
  server.heartbeat_ms(60000);  // alive for the whole test
  server.mean_latency_ms(12.5);
  ASSERT_TRUE((*servers)->Publish(server).ok());
  msg::OperatorEvent trigger;
  trigger.kind(msg::EVENT_TRIGGER);
  trigger.id().site("lab-a");
  trigger.id().station("st1");
  trigger.id().frame(42);
  trigger.trigger().kind(msg::TRIGGER_POLICY);
  trigger.trigger().score(0.31);
  trigger.trigger().threshold(0.2);
  trigger.message("record a correction");
  ASSERT_TRUE((*events)->Publish(trigger).ok());
  std::atomic<bool> stop{false};
  std::thread announcer([&] {
    msg::StationStatus st;
    st.station_key("lab-a/st1");
    st.site("lab-a");
    st.station("st1");
    st.state(msg::STATION_RECORDING);
    st.round(*round);
    st.stream(msg::STREAM_ADVANTAGE);
    st.frames_recorded(4);
    st.last_energy_score(0.2345);
    st.last_advantage(std::nan(""));
    while (!stop) {
      (void)(*statuses)->Publish(st);
      std::this_thread::sleep_for(std::chrono::milliseconds(300));
    }
  });
  struct Join {
    std::atomic<bool>& stop;
    std::thread& t;
    ~Join() {
      stop = true;
      t.join();
    }
  } join{stop, announcer};
  std::this_thread::sleep_for(std::chrono::milliseconds(400));

  const std::string url = (*c)->http_url() + "/#token=dash-token";
  const std::string log = dir + "/chromium.log";
  const std::string dom_path = dir + "/dom.html";
  ASSERT_EQ(Chromium(url, "--dump-dom", dom_path, log), 0) << ReadText(log);
  const std::string dom = ReadText(dom_path);
  // What the script rendered from /api/admin; none of it is in the page's source.
  for (const std::string words :
       {"round 1 (stack): collecting, B = 20 per stream, stored 10 advantage and 0 policy",
        "site lab-a", "site lab-b",
        "4 / 10 stored, 6 leased",  // lab-a advantage: 4 stored of its 10, 6 more leased
        "6 / 10 stored, 4 leased",  // lab-b advantage
        "0 / 10 stored, 0 leased",  // the policy streams
        "<td>lab-a/st1</td><td>lab-a</td><td>yes</td><td>online</td><td>recording</td>"
        "<td>1 / advantage</td><td>4</td><td>0</td><td>0</td><td>0.2345</td><td>-</td>",
        "<td>lab-b/st1</td><td>lab-b</td><td>yes</td><td class=\"muted\">offline</td>"
        "<td>never heard</td>",
        "1 online, 4 recorded, ",  // lab-a advantage, from its status
        "<td>gpu-1</td><td>yes</td><td>serving</td><td>reference</td><td>0 / 64</td>"
        "<td>12.5 ms</td><td>stack/r0/policy</td>",
        "<td>lab-a/st1</td><td>42</td><td>policy</td><td>0.3100 / 0.2000</td>"
        "<td>record a correction</td>",
        "<td>pour</td><td class=\"phase\">planned</td>", ">pause</button>",
        "planned -&gt; collecting"}) {
    EXPECT_NE(dom.find(words), std::string::npos) << "'" << words << "' not rendered in:\n" << dom;
  }
  // No error shown, and the token form hidden once the token worked.
  EXPECT_NE(dom.find("<div class=\"error\" id=\"error\"></div>"), std::string::npos) << dom;
  EXPECT_NE(dom.find("<div id=\"login\" style=\"display: none;\">"), std::string::npos) << dom;

  // The screenshot: kept (build/artifacts/dashboard.png, or $HILUMI_ARTIFACT_DIR) for CI,
  // and it shows the progress bars' green.
  const char* artefacts = std::getenv("HILUMI_ARTIFACT_DIR");
  const std::string shot_dir = artefacts != nullptr ? artefacts : HILUMI_ARTIFACT_DIR_DEFAULT;
  fs::create_directories(shot_dir);
  const std::string shot = shot_dir + "/dashboard.png";
  fs::remove(shot);
  ASSERT_EQ(Chromium(url, "--screenshot=" + shot, "/dev/null", log), 0) << ReadText(log);
  const cv::Mat image = cv::imread(shot, cv::IMREAD_COLOR);
  ASSERT_FALSE(image.empty()) << shot << " is not an image";
  EXPECT_EQ(image.cols, 1200);
  int green = 0;
  for (int y = 0; y < image.rows; ++y) {
    for (int x = 0; x < image.cols; ++x) {
      const cv::Vec3b px = image.at<cv::Vec3b>(y, x);  // BGR; the bars are #33aa77
      green += px[2] == 0x33 && px[1] == 0xaa && px[0] == 0x77;
    }
  }
  EXPECT_GT(green, 500) << "no progress bar in " << shot;
  std::printf("dashboard screenshot: %s (%d bar pixels)\n", shot.c_str(), green);
}

}  // namespace
}  // namespace hilumi::coordinator
