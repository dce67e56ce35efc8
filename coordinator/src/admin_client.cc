#include "hilumi/coordinator/admin_client.h"

#include "hilumi/base/json.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/topics.h"

namespace hilumi::coordinator {

struct AdminClient::Impl {
  std::string coordinator_id;
  std::string token;
  std::unique_ptr<transport::Requester<msg::AdminCommand, msg::AdminReply>> requester;
};

AdminClient::AdminClient() : impl_(std::make_unique<Impl>()) {}
AdminClient::~AdminClient() = default;

Result<std::unique_ptr<AdminClient>> AdminClient::Create(transport::Participant& participant,
                                                         const std::string& client_id,
                                                         const std::string& coordinator_id,
                                                         std::string token) {
  if (token.empty()) return InvalidArgumentError("no admin token");
  std::unique_ptr<AdminClient> c(new AdminClient());
  c->impl_->coordinator_id = coordinator_id;
  c->impl_->token = std::move(token);
  HILUMI_ASSIGN_OR_RETURN(c->impl_->requester,
                          (transport::Requester<msg::AdminCommand, msg::AdminReply>::Create(
                              participant, {client_id, transport::topics::kAdminCommand,
                                            transport::topics::kAdminReply})));
  return c;
}

Result<nlohmann::json> AdminClient::Call(const std::string& verb, nlohmann::json args,
                                         std::chrono::milliseconds budget) {
  args["token"] = impl_->token;
  if (!impl_->requester->WaitForServer(impl_->coordinator_id, budget)) {
    return UnavailableError("no coordinator '" + impl_->coordinator_id + "' answered within " +
                            std::to_string(budget.count()) + " ms");
  }
  msg::AdminCommand c;
  c.verb(verb);
  c.args_json(args.dump());
  HILUMI_ASSIGN_OR_RETURN(msg::AdminReply reply,
                          impl_->requester->Call(c, impl_->coordinator_id, budget));
  return ParseJson(reply.result_json(), "the coordinator's reply");
}

}  // namespace hilumi::coordinator
