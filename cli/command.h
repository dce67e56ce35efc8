// How subcommands plug into the `hilumi` binary.
//
// Each Add*Commands() adds its subcommands to the CLI11 tree and appends one
// Command per runnable leaf; main() parses, then runs the leaf that was
// parsed. Argument storage lives in the lambdas (shared_ptr), so it outlives
// parsing. Exit codes: 0 success, 1 the work ran and found a problem (e.g.
// dataset defects), 2 bad input or a refusal.
#ifndef HILUMI_CLI_COMMAND_H_
#define HILUMI_CLI_COMMAND_H_

#include <CLI/CLI.hpp>
#include <functional>
#include <string>
#include <vector>

#include "hilumi/base/status.h"

namespace hilumi::cli {

inline constexpr int kExitOk = 0;
inline constexpr int kExitProblem = 1;
inline constexpr int kExitUsage = 2;

struct Command {
  CLI::App* app = nullptr;
  std::function<int()> run;
};
using Commands = std::vector<Command>;

// Prints "hilumi <what>: <message>" to stderr and returns kExitUsage.
int Fail(const std::string& what, const Status& status);

// If argv names a subcommand that does not exist (e.g. `hilumi bogus`, `hilumi sim bogus`),
// a message naming the word and the subcommands that do exist; "" otherwise. CLI11 alone says
// only "A subcommand is required". Words after a leaf command are that command's own.
std::string UnknownSubcommand(CLI::App& root, int argc, const char* const* argv);

void AddSimCommands(CLI::App& root, Commands& out);
void AddDatasetCommands(CLI::App& root, Commands& out);
void AddTrainCommands(CLI::App& root, Commands& out);
void AddScoreEpisodeCommand(CLI::App& score, Commands& out);
void AddScoreCalibrateCommand(CLI::App& score, Commands& out);
// serve, query (built with the transport layer).
void AddPoolCommands(CLI::App& root, Commands& out);
// coordinator, admin (built with the transport layer).
void AddCoordinatorCommands(CLI::App& root, Commands& out);
// station (built with the transport layer).
void AddStationCommands(CLI::App& root, Commands& out);
// trainer-bridge (built with the transport layer).
void AddBridgeCommands(CLI::App& root, Commands& out);
// demo (built with the transport layer).
void AddDemoCommand(CLI::App& root, Commands& out);

}  // namespace hilumi::cli

#endif  // HILUMI_CLI_COMMAND_H_
