// `hilumi dataset check DIR` and `hilumi dataset index DIR`.
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>

#include "command.h"
#include "hilumi/dataset/manifest.h"

namespace hilumi::cli {

void AddDatasetCommands(CLI::App& root, Commands& out) {
  auto* dataset = root.add_subcommand(
      "dataset", "dataset directories (episode_*.hdf5 + manifest.json): dataset check, index");
  dataset->require_subcommand(1);

  struct CheckArgs {
    std::string dir;
    bool json = false;
  };
  auto check_args = std::make_shared<CheckArgs>();
  auto* check = dataset->add_subcommand(
      "check",
      "verify a dataset directory and list every defect found in one run: manifest missing or\n"
      "malformed (each bad entry, a wrong total), files missing or not listed, files that do\n"
      "not belong in a dataset, SHA-256 or frame-count mismatch, missing or mis-shaped arrays,\n"
      "missing attributes, non-finite poses, non-unit quaternions, gripper outside [0, 1],\n"
      "non-monotonic /timestamp, images that do not decode or decode with corrupt data.\n"
      "Exit 0 if sound, 1 if any defect was found, 2 if DIR is not a directory.");
  check->add_option("dir", check_args->dir, "dataset directory")->required();
  check->add_flag("--json", check_args->json,
                  "print {\"dir\", \"defects\": [...], \"ok\", \"episodes\", \"frames\"}");
  out.push_back({check, [check_args]() {
                   if (!std::filesystem::is_directory(check_args->dir)) {
                     return Fail("dataset check",
                                 NotFoundError(check_args->dir + ": not a directory"));
                   }
                   const dataset::DatasetReport report = dataset::CheckDataset(check_args->dir);
                   const auto& defects = report.defects;
                   if (check_args->json) {
                     nlohmann::json doc = {{"dir", check_args->dir},
                                           {"defects", defects},
                                           {"ok", defects.empty()},
                                           {"episodes", report.episodes},
                                           {"frames", report.frames}};
                     std::cout << doc.dump(2) << "\n";
                   } else if (defects.empty()) {
                     std::cout << check_args->dir << ": OK, " << report.episodes << " episodes, "
                               << report.frames << " frames\n";
                   } else {
                     for (const auto& d : defects) std::cout << d << "\n";
                     std::cout << defects.size() << " defect(s) in " << check_args->dir << "\n";
                   }
                   return defects.empty() ? kExitOk : kExitProblem;
                 }});

  struct IndexArgs {
    std::string dir;
    std::string name;
  };
  auto index_args = std::make_shared<IndexArgs>();
  auto* index = dataset->add_subcommand(
      "index",
      "(re)write DIR/manifest.json from the episode_*.hdf5 files present (hashes every file)");
  index->add_option("dir", index_args->dir, "dataset directory")->required();
  index->add_option("--name", index_args->name, "dataset name (default: the directory name)");
  out.push_back({index, [index_args]() {
                   std::string name = index_args->name;
                   if (name.empty()) {
                     name = std::filesystem::path(index_args->dir).filename().string();
                   }
                   auto m = dataset::IndexDataset(index_args->dir, name);
                   if (!m.ok()) return Fail("dataset index", m.status());
                   std::cout << index_args->dir << ": indexed " << m->episodes.size()
                             << " episodes, " << m->total_frames << " frames\n";
                   return kExitOk;
                 }});
}

}  // namespace hilumi::cli
