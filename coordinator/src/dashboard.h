// Private to the coordinator: the dashboard page it serves at GET /.
#ifndef HILUMI_COORDINATOR_SRC_DASHBOARD_H_
#define HILUMI_COORDINATOR_SRC_DASHBOARD_H_

#include <string_view>

namespace hilumi::coordinator {

// The whole page (HTML with its style and script inline).
std::string_view DashboardHtml();

}  // namespace hilumi::coordinator

#endif  // HILUMI_COORDINATOR_SRC_DASHBOARD_H_
