// The --dds and --domain flags every networked subcommand takes, and joining
// the DDS domain they name.
#ifndef HILUMI_CLI_DDS_FLAGS_H_
#define HILUMI_CLI_DDS_FLAGS_H_

#include <CLI/CLI.hpp>
#include <memory>
#include <string>
#include <vector>

#include "hilumi/transport/participant.h"

namespace hilumi::cli {

struct DdsFlags {
  std::string dds = "fastdds";
  uint32_t domain = 0;
  std::vector<std::string> interfaces;  // empty: loopback only (the default)
  std::vector<std::string> peers;       // empty: 127.0.0.1
};

inline void AddDdsFlags(CLI::App* app, DdsFlags& f) {
  app->add_option("--dds", f.dds, "DDS implementation: fastdds or cyclonedds")
      ->check(CLI::IsMember({"fastdds", "cyclonedds"}))
      ->capture_default_str();
  app->add_option("--domain", f.domain, "DDS domain id (0..232)")
      ->check(CLI::Range(0, 232))
      ->capture_default_str();
  app->add_option("--interface", f.interfaces,
                  "IPv4 address of an interface DDS binds (repeat for more; default 127.0.0.1)")
      ->expected(1)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  app->add_option("--peer", f.peers,
                  "IPv4 address of a unicast discovery peer (repeat; default 127.0.0.1); other "
                  "hosts, other network namespaces, WAN sites")
      ->expected(1)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
}

inline Result<std::unique_ptr<transport::Participant>> JoinDomain(const DdsFlags& f,
                                                                  const std::string& name) {
  transport::ParticipantOptions o;
  o.vendor = f.dds == "cyclonedds" ? transport::Vendor::kCycloneDds : transport::Vendor::kFastDds;
  o.domain_id = f.domain;
  o.name = name;
  if (!f.interfaces.empty()) o.interfaces = f.interfaces;
  if (!f.peers.empty()) o.peers = f.peers;
  return transport::Participant::Create(o);
}

}  // namespace hilumi::cli

#endif  // HILUMI_CLI_DDS_FLAGS_H_
