// What the station tests run against: base demos and the two reference models trained on
// them with the hilumi binary (about 7 s), and an in-process reference-backend server and
// coordinator on one participant.
#ifndef HILUMI_STATIONS_TEST_SERVICES_H_
#define HILUMI_STATIONS_TEST_SERVICES_H_

#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <memory>
#include <string>

#include "hilumi/coordinator/coordinator.h"
#include "hilumi/inference/backend.h"
#include "hilumi/inference/server.h"
#include "hilumi/testing/temp_dir.h"
#include "hilumi/transport/participant.h"

#ifndef HILUMI_BIN
#error "HILUMI_BIN (the hilumi executable) comes from stations/CMakeLists.txt"
#endif

namespace hilumi::stations::testing {

// Runs `cmd` in a shell; "" if it exited 0, else the command, its status and its output.
inline std::string Shell(const std::string& cmd) {
  const std::string out = hilumi::testing::TempPath("shell.txt");
  const int rc = std::system((cmd + " > " + out + " 2>&1").c_str());
  std::string text;
  if (rc != 0) {
    std::ifstream in(out);
    text.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  std::remove(out.c_str());
  return rc == 0 ? "" : cmd + " exited " + std::to_string(rc) + ":\n" + text;
}

// Makes dir/pol.hlm and dir/adv.hlm from 12 base demos; "" or what failed.
inline std::string MakeReferenceModels(const std::string& dir) {
  const std::string bin = HILUMI_BIN;
  std::string error;
  for (const std::string& cmd :
       {bin + " sim demos --count 12 --seed 3 --out " + dir + "/d0",
        bin + " train-reference advantage --data " + dir + "/d0 --out " + dir +
            "/adv.hlm --steps 300",
        bin + " train-reference policy --data " + dir + "/d0 --advantage " + dir +
            "/adv.hlm --out " + dir + "/pol.hlm"}) {
    error += Shell(cmd);
  }
  return error;
}

inline transport::ParticipantOptions Dds(uint32_t domain, const std::string& name) {
  transport::ParticipantOptions o;
  o.vendor = transport::Vendor::kFastDds;
  o.domain_id = domain;
  o.name = name;
  return o;
}

// A reference server ("ref-1": pol0, adv0) and a coordinator sharing one participant.
struct Services {
  std::unique_ptr<transport::Participant> participant;
  std::unique_ptr<inference::Server> server;
  std::unique_ptr<coordinator::Coordinator> coordinator;
  coordinator::CoordinatorOptions options;

  // Fails the test (and returns false) if anything could not start.
  bool Start(uint32_t domain, const std::string& models, const std::string& work) {
    auto p = transport::Participant::Create(Dds(domain, "services"));
    EXPECT_TRUE(p.ok()) << p.status().ToString();
    if (!p.ok()) return false;
    participant = std::move(*p);
    auto backend = inference::CreateBackend("reference", YAML::Node());
    EXPECT_TRUE(backend.ok()) << backend.status().ToString();
    if (!backend.ok()) return false;
    inference::ServerOptions so;
    so.server_id = "ref-1";
    so.id_check_ms = 0;
    so.models = {{"pol0", msg::MODEL_POLICY, models + "/pol.hlm", ""},
                 {"adv0", msg::MODEL_ADVANTAGE, models + "/adv.hlm", ""}};
    auto s = inference::Server::Create(*participant, std::move(*backend), so);
    EXPECT_TRUE(s.ok()) << s.status().ToString();
    if (!s.ok()) return false;
    server = std::move(*s);
    options.ledger_path = work + "/ledger.db";
    options.data_dir = work + "/data";
    options.tick_ms = 50;
    auto c = coordinator::Coordinator::Create(*participant, options);
    EXPECT_TRUE(c.ok()) << c.status().ToString();
    if (!c.ok()) return false;
    coordinator = std::move(*c);
    return true;
  }

  // Sites, each with the stations given, and a started round; its number, or 0.
  uint32_t StartRound(const std::vector<std::pair<std::string, std::vector<std::string>>>& sites,
                      coordinator::RoundPlan plan) {
    const coordinator::Actor admin{"test"};
    for (const auto& [site, stations] : sites) {
      coordinator::SiteSpec spec;
      spec.name = site;
      EXPECT_TRUE(coordinator->AddSite(spec).ok());
      for (const std::string& st : stations) {
        EXPECT_TRUE(coordinator->EnrollStation(site + "/" + st, site).ok());
      }
      plan.sites.push_back(site);
    }
    plan.policy_version = "pol0";
    plan.advantage_version = "adv0";
    auto round = coordinator->Plan(plan, admin);
    EXPECT_TRUE(round.ok()) << round.status().ToString();
    if (!round.ok()) return 0;
    EXPECT_TRUE(coordinator->Start(*round, admin).ok());
    return *round;
  }
};

}  // namespace hilumi::stations::testing

#endif  // HILUMI_STATIONS_TEST_SERVICES_H_
