// A client of the coordinator's admin verbs (hilumi/admin_command, docs/coordinator.md):
// what `hilumi admin`, the trainer bridge and `hilumi demo` send rounds' plans and phase
// changes with. One requester on the caller's participant; every call has a deadline.
// Threading: Call() is thread-safe and blocks; not from the participant's own callbacks.
#ifndef HILUMI_COORDINATOR_ADMIN_CLIENT_H_
#define HILUMI_COORDINATOR_ADMIN_CLIENT_H_

#include <chrono>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "hilumi/base/status.h"
#include "hilumi/transport/participant.h"

namespace hilumi::coordinator {

class AdminClient {
 public:
  // `client_id` names the caller in the coordinator's records ("admin:<client_id>").
  static Result<std::unique_ptr<AdminClient>> Create(transport::Participant& participant,
                                                     const std::string& client_id,
                                                     const std::string& coordinator_id,
                                                     std::string token);
  ~AdminClient();

  // Sends `verb` with `args` (the token is added) and returns the result's JSON. Waits at
  // most `budget` for the coordinator to be found and at most `budget` for its answer:
  // UNAVAILABLE when no coordinator answered, the coordinator's error otherwise.
  Result<nlohmann::json> Call(const std::string& verb, nlohmann::json args,
                              std::chrono::milliseconds budget);

 private:
  AdminClient();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hilumi::coordinator

#endif  // HILUMI_COORDINATOR_ADMIN_CLIENT_H_
