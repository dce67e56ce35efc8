#include "command.h"

#include <cstdio>

namespace hilumi::cli {

int Fail(const std::string& what, const Status& status) {
  std::fprintf(stderr, "hilumi %s: %s\n", what.c_str(), status.message().c_str());
  return kExitUsage;
}

std::string UnknownSubcommand(CLI::App& root, int argc, const char* const* argv) {
  CLI::App* current = &root;
  std::string path = root.get_name();
  for (int i = 1; i < argc; ++i) {
    const std::string word = argv[i];
    if (word.empty()) continue;
    if (word[0] == '-') {
      // An option of a group (e.g. `admin --domain 7 round list`): skip its
      // value too, unless it came as --name=value or the option takes none.
      if (word.find('=') == std::string::npos) {
        const CLI::Option* o = current->get_option_no_throw(word);
        if (o != nullptr && o->get_expected_min() > 0) ++i;
      }
      continue;
    }
    const auto subs = current->get_subcommands([](CLI::App*) { return true; });
    if (subs.empty()) return "";  // a leaf: the rest are its own arguments
    CLI::App* next = nullptr;
    std::string names;
    for (CLI::App* sub : subs) {
      if (sub->check_name(word)) next = sub;
      names += (names.empty() ? "" : ", ") + sub->get_name();
    }
    if (next == nullptr) {
      return "'" + word + "' is not a subcommand of '" + path + "'; expected one of: " + names;
    }
    current = next;
    path += " " + next->get_name();
  }
  return "";
}

}  // namespace hilumi::cli
