#include "command.h"

#include <cstdio>

namespace hilumi::cli {

int Fail(const std::string& what, const Status& status) {
  std::fprintf(stderr, "hilumi %s: %s\n", what.c_str(), status.message().c_str());
  return kExitUsage;
}

}  // namespace hilumi::cli
