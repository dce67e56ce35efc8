// The --dds and --domain flags every networked subcommand takes, and joining
// the DDS domain they name.
#ifndef HILUMI_CLI_DDS_FLAGS_H_
#define HILUMI_CLI_DDS_FLAGS_H_

#include <CLI/CLI.hpp>
#include <memory>
#include <string>

#include "hilumi/transport/participant.h"

namespace hilumi::cli {

struct DdsFlags {
  std::string dds = "fastdds";
  uint32_t domain = 0;
};

inline void AddDdsFlags(CLI::App* app, DdsFlags& f) {
  app->add_option("--dds", f.dds, "DDS implementation: fastdds or cyclonedds")
      ->check(CLI::IsMember({"fastdds", "cyclonedds"}))
      ->capture_default_str();
  app->add_option("--domain", f.domain, "DDS domain id (0..232)")
      ->check(CLI::Range(0, 232))
      ->capture_default_str();
}

inline Result<std::unique_ptr<transport::Participant>> JoinDomain(const DdsFlags& f,
                                                                  const std::string& name) {
  transport::ParticipantOptions o;
  o.vendor = f.dds == "cyclonedds" ? transport::Vendor::kCycloneDds : transport::Vendor::kFastDds;
  o.domain_id = f.domain;
  o.name = name;
  return transport::Participant::Create(o);
}

}  // namespace hilumi::cli

#endif  // HILUMI_CLI_DDS_FLAGS_H_
