// The demo's report: summary statistics over seeds, the terminal table and index.html
// (inline SVG plots, no scripts, no network).
#ifndef HILUMI_CLI_DEMO_REPORT_H_
#define HILUMI_CLI_DEMO_REPORT_H_

#include <nlohmann/json.hpp>
#include <string>

namespace hilumi::cli {

// Adds report["summary"]: per round, for "hil" (and "sft" when compared) the mean, sample
// standard deviation, min and max over seeds of the closed-loop TPS and success rate, and
// whether |D^A_r| = |D^P_r| = B with equal site shares held in every seed.
void SummariseDemo(nlohmann::json& report);

// The summary as a text table.
std::string DemoTable(const nlohmann::json& report);

// A self-contained HTML page with the four plots (ES over time per station with the tau_P
// line; per-site budget use per round; advantage loss per round; closed-loop evaluation per
// round, HIL-UMI and SFT, mean with min-max over seeds) and the table.
std::string DemoHtml(const nlohmann::json& report);

}  // namespace hilumi::cli

#endif  // HILUMI_CLI_DEMO_REPORT_H_
