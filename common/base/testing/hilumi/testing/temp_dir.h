// Temporary paths for tests that ctest runs in parallel.
//
// ctest starts every gtest case as its own process and runs several at once, so
// a fixed name under /tmp is shared between cases that run side by side: one
// case's clean-up removes the other's files. Every path made here carries the
// process id, so two cases never meet.

#ifndef HILUMI_TESTING_TEMP_DIR_H_
#define HILUMI_TESTING_TEMP_DIR_H_

#include <unistd.h>

#include <filesystem>
#include <string>

namespace hilumi::testing {

// "<tmp>/hilumi-<pid>-<name>": not created, not removed. `name` may end in an
// extension (".png") that a writer relies on.
inline std::string TempPath(const std::string& name) {
  return (std::filesystem::temp_directory_path() /
          ("hilumi-" + std::to_string(::getpid()) + "-" + name))
      .string();
}

// The same path as a fresh, empty directory (what was there before is removed).
inline std::string FreshTempDir(const std::string& name) {
  const std::string dir = TempPath(name);
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

}  // namespace hilumi::testing

#endif  // HILUMI_TESTING_TEMP_DIR_H_
