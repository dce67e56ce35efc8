// hilumi: the one command of the system. Each subcommand is a thin shell over
// a component library: parse flags, build the object, run it.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include "command.h"
#include "hilumi/math/energy_score.h"
#include "score_energy.h"

namespace {

using hilumi::cli::kExitUsage;  // bad input, or a subcommand that is not built yet

struct Planned {
  const char* name;
  const char* what;
  const char* issue;  // where its work is tracked
};

// Subcommands of the design that are not implemented yet. They are listed in
// --help so the shape of the system is visible, and they refuse to run:
// no placeholder output.
const std::vector<Planned> kPlanned = {
    {"loadtest", "many simulated stations against the server pool, with a results table",
     "the load-test issue"},
};

int NotBuilt(const Planned& p) {
  std::fprintf(stderr,
               "hilumi %s: not built yet (%s). Nothing was run. See README.md for what works "
               "today.\n",
               p.name, p.issue);
  return kExitUsage;
}

int RunScoreEnergy(const std::string& input, double tau_p, const std::string& weights_text,
                   bool pretty) {
  auto weights = hilumi::cli::ParseWeights(weights_text);
  if (!weights.ok()) {
    std::fprintf(stderr, "hilumi score energy: %s\n", weights.status().message().c_str());
    return kExitUsage;
  }
  auto doc = hilumi::cli::ReadJsonFile(input);
  if (!doc.ok()) {
    std::fprintf(stderr, "hilumi score energy: %s\n", doc.status().message().c_str());
    return kExitUsage;
  }
  auto out = hilumi::cli::ScoreEnergy(*doc, tau_p, *weights);
  if (!out.ok()) {
    std::fprintf(stderr, "hilumi score energy: %s: %s\n", input.c_str(),
                 out.status().message().c_str());
    return kExitUsage;
  }
  std::cout << out->dump(pretty ? 2 : -1) << "\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "hilumi: distributed human-in-the-loop UMI data collection (HIL-UMI) over DDS.\n"
      "Operator stations stream observations to a pool of inference servers; a coordinator\n"
      "enforces equal per-round frame budgets; a trainer bridge runs the ACBC rounds.",
      "hilumi"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "hilumi 0.1.0");

  // score
  auto* score = app.add_subcommand(
      "score",
      "offline scoring and thresholds: score energy, score episode, score calibrate (tau_P)");
  score->require_subcommand(1);
  std::string input;
  double tau_p = hilumi::math::kDefaultTauP;
  std::string weights = "0.5,0.25,0.25";
  bool pretty = false;
  auto* energy = score->add_subcommand(
      "energy",
      "Energy Score of one human chunk against N policy samples.\n"
      "Input JSON: {\"human\": [[px,py,pz,qw,qx,qy,qz,g], ...T], \"samples\": [[[...], ...T], "
      "...N]}\n(metres within 1000 of the origin, unit quaternion w,x,y,z, gripper opening in "
      "[0, 1];\n2 <= N <= 256, 1 <= T <= 256; at most 16 MiB, no repeated keys). Prints one JSON "
      "object:\nenergy_score, fit_term, spread_term (ES = fit - spread), tau_p, triggered "
      "(ES > tau_p).\nExit 0 on success, 2 on bad input (the message names the field).");
  energy->add_option("--input,-i", input, "JSON file, or - for standard input")->required();
  energy->add_option("--tau-p", tau_p, "policy OOD threshold tau_P")->capture_default_str();
  energy->add_option("--weights", weights, "chunk distance weights lp,lR,lg")
      ->capture_default_str();
  energy->add_flag("--pretty", pretty, "indent the JSON output");
  hilumi::cli::Commands commands;
  hilumi::cli::AddScoreEpisodeCommand(*score, commands);
  hilumi::cli::AddScoreCalibrateCommand(*score, commands);
  hilumi::cli::AddSimCommands(app, commands);
  hilumi::cli::AddDatasetCommands(app, commands);
  hilumi::cli::AddTrainCommands(app, commands);
#ifdef HILUMI_WITH_TRANSPORT
  hilumi::cli::AddPoolCommands(app, commands);
  hilumi::cli::AddCoordinatorCommands(app, commands);
  hilumi::cli::AddStationCommands(app, commands);
  hilumi::cli::AddBridgeCommands(app, commands);
  hilumi::cli::AddDemoCommand(app, commands);
#endif

  std::vector<CLI::App*> planned;
  for (const Planned& p : kPlanned) {
    auto* sub = app.add_subcommand(p.name, std::string(p.what) + " (not built yet)");
    sub->allow_extras();
    planned.push_back(sub);
  }

  if (const std::string unknown = hilumi::cli::UnknownSubcommand(app, argc, argv);
      !unknown.empty()) {
    std::fprintf(stderr, "hilumi: %s\nRun hilumi --help for more information.\n", unknown.c_str());
    return kExitUsage;
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? 0 : kExitUsage;
  }

  if (energy->parsed()) return RunScoreEnergy(input, tau_p, weights, pretty);
  for (const auto& command : commands) {
    if (command.app->parsed()) return command.run();
  }
  for (size_t i = 0; i < planned.size(); ++i) {
    if (planned[i]->parsed()) return NotBuilt(kPlanned[i]);
  }
  return kExitUsage;
}
