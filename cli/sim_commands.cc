// `hilumi sim demos` (base demonstrations D_0) and `hilumi sim eval` (closed loop).
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>

#include "command.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/dataset/manifest.h"
#include "hilumi/models/features.h"
#include "hilumi/models/reference_policy.h"
#include "hilumi/sim/episodes.h"
#include "progress.h"
#include "reference_eval.h"

namespace hilumi::cli {
namespace {

namespace fs = std::filesystem;

struct DemosArgs {
  size_t count = 0;
  std::string out;
  uint64_t seed = 1;
  std::string situations = "base";
  double noise = 0.3;
  double skill = 0.8;
  int jpeg_quality = 90;
  size_t max_frames = 900;
  std::string site = "sim";
  std::string station = "sim-station-0";
  std::string name;
  bool json = false;
};

// An output directory must be new or empty, so nothing recorded is overwritten and the new
// dataset holds nothing but its own files.
Status PrepareOutputDir(const std::string& dir) {
  std::error_code ec;
  if (fs::exists(dir, ec)) {
    if (!fs::is_directory(dir, ec)) {
      return InvalidArgumentError("--out " + dir + ": not a directory");
    }
    fs::directory_iterator it(dir, ec);
    if (ec) return UnavailableError("--out " + dir + ": cannot list: " + ec.message());
    if (it != fs::directory_iterator()) {
      const std::string name = it->path().filename().string();
      const bool dataset = name == dataset::kManifestFileName || name.rfind("episode_", 0) == 0;
      return AlreadyExistsError("--out " + dir + " is not empty (" + name + ")" +
                                (dataset ? "; refusing to overwrite recorded data" : "") +
                                "; choose a new or empty directory");
    }
    return Status::Ok();
  }
  fs::create_directories(dir, ec);
  if (ec) return UnavailableError("--out " + dir + ": cannot create: " + ec.message());
  return Status::Ok();
}

// A run that fails part-way still indexes the episodes it finished, so they are usable and
// `dataset check` sees a consistent directory.
int FailAfterPartialWrite(const std::string& what, const std::string& dir, const std::string& name,
                          size_t written, const Status& status) {
  if (written > 0) {
    auto manifest = dataset::IndexDataset(dir, name);
    std::fprintf(stderr, "hilumi %s: %zu episodes written before the error %s\n", what.c_str(),
                 written, manifest.ok() ? "are indexed in manifest.json" : "(indexing failed too)");
  }
  return Fail(what, status);
}

std::string DatasetName(const DemosArgs& a) {
  return a.name.empty() ? fs::path(a.out).filename().string() : a.name;
}

// The recording options shared by `sim demos` and `sim segments`, validated.
Result<sim::DemoOptions> RecordingOptions(const DemosArgs& a) {
  if (a.count == 0) return InvalidArgumentError("--count must be at least 1");
  if (a.jpeg_quality < 1 || a.jpeg_quality > 100) {
    return InvalidArgumentError("--jpeg-quality must be in 1..100");
  }
  auto situations = sim::ParseSituations(a.situations);
  if (!situations.ok()) return situations.status().WithContext("--situations");
  sim::DemoOptions options;
  options.situations = *situations;
  options.operator_options = {a.noise, a.skill, 0};
  HILUMI_RETURN_IF_ERROR(sim::ValidateOperatorOptions(options.operator_options));
  options.max_frames = a.max_frames;
  options.jpeg_quality = a.jpeg_quality;
  options.site = a.site;
  options.station = a.station;
  return options;
}

// Registers the flags `sim demos` and `sim segments` share; `what` names one recording.
void AddRecordingFlags(CLI::App* app, DemosArgs& a, const std::string& what) {
  app->add_option("--count,-n", a.count, "number of " + what + "s")->required();
  app->add_option("--out,-o", a.out, "output dataset directory (new or empty)")->required();
  app->add_option("--seed", a.seed, "scene and operator seed")->capture_default_str();
  app->add_option("--situations", a.situations,
                  "base, or a comma list of perturbed,distractor,drop (ood = all three)")
      ->capture_default_str();
  app->add_option("--noise", a.noise, "operator hand noise in [0, 1]")->capture_default_str();
  app->add_option("--skill", a.skill, "operator speed in [0, 1]")->capture_default_str();
  app->add_option("--jpeg-quality", a.jpeg_quality, "camera JPEG quality 1..100")
      ->capture_default_str();
  app->add_option("--max-frames", a.max_frames, "cut (and mark truncated) after this many")
      ->capture_default_str();
  app->add_option("--site", a.site, "site attribute")->capture_default_str();
  app->add_option("--station", a.station, "station attribute")->capture_default_str();
  app->add_option("--name", a.name, "dataset name in the manifest (default: directory name)");
}

int RunDemos(const DemosArgs& a) {
  auto recording = RecordingOptions(a);
  if (!recording.ok()) return Fail("sim demos", recording.status());
  sim::DemoOptions options = std::move(*recording);
  if (auto st = PrepareOutputDir(a.out); !st.ok()) return Fail("sim demos", st);
  Progress progress("sim demos", a.count, "episodes");
  size_t frames = 0, truncated = 0;
  for (size_t i = 0; i < a.count; ++i) {
    const uint64_t scene = sim::EpisodeSeed(a.seed, i, sim::SeedSalt::kDemos);
    // Each episode starts a minute after the previous one, on a fixed clock.
    options.start_time = 1.8e9 + 60.0 * static_cast<double>(i);
    char id[32];
    std::snprintf(id, sizeof id, "%06zu", i);
    auto episode = sim::RecordDemonstration(scene, options, id);
    if (!episode.ok()) {
      return FailAfterPartialWrite("sim demos", a.out, DatasetName(a), i, episode.status());
    }
    const std::string path = (fs::path(a.out) / dataset::EpisodeFileName(id)).string();
    if (auto st = dataset::WriteEpisodeFile(path, *episode); !st.ok()) {
      return FailAfterPartialWrite("sim demos", a.out, DatasetName(a), i, st);
    }
    frames += episode->size();
    truncated += episode->meta.truncated ? 1 : 0;
    progress.Update(i + 1, std::to_string(frames) + " frames");
  }
  auto manifest = dataset::IndexDataset(a.out, DatasetName(a));
  if (!manifest.ok()) return Fail("sim demos", manifest.status());
  progress.Finish();
  const double mean = static_cast<double>(frames) / static_cast<double>(a.count);
  if (a.json) {
    std::cout << nlohmann::json({{"dir", a.out},
                                 {"episodes", a.count},
                                 {"frames", frames},
                                 {"mean_length", mean},
                                 {"truncated", truncated},
                                 {"situations", sim::SituationsName(options.situations)},
                                 {"seed", a.seed}})
                     .dump(2)
              << "\n";
  } else {
    std::printf("wrote %zu episodes, %zu frames (mean length %.1f, %zu truncated) to %s\n", a.count,
                frames, mean, truncated, a.out.c_str());
  }
  return kExitOk;
}

struct SegmentsArgs {
  DemosArgs demos;
  std::string stream;
  int64_t round = 1;
  int64_t earliest = 0;
  int64_t latest = 80;
};

// Corrective segments with manual triggers at seeded frames (stations trigger from detectors).
int RunSegments(SegmentsArgs& s) {
  const DemosArgs& a = s.demos;
  const std::string what = "sim segments";
  auto stream = dataset::ParseEpisodeStream(s.stream);
  if (!stream.ok()) return Fail(what, stream.status().WithContext("--stream"));
  if (*stream == dataset::EpisodeStream::kBase) {
    return Fail(what, InvalidArgumentError("--stream: segments are advantage or policy data; "
                                           "use `hilumi sim demos` for base data"));
  }
  if (s.round < 1) return Fail(what, InvalidArgumentError("--round must be >= 1"));
  if (s.earliest < 0 || s.latest < s.earliest) {
    return Fail(what, InvalidArgumentError(
                          "--earliest-trigger / --latest-trigger: need 0 <= earliest <= latest"));
  }
  auto recording = RecordingOptions(a);
  if (!recording.ok()) return Fail(what, recording.status());
  sim::DemoOptions options = std::move(*recording);
  if (auto st = PrepareOutputDir(a.out); !st.ok()) return Fail(what, st);
  Progress progress(what, a.count, "segments");
  size_t frames = 0;
  for (size_t i = 0; i < a.count; ++i) {
    const uint64_t scene = sim::EpisodeSeed(a.seed, i, sim::SeedSalt::kDemos);
    options.start_time = 1.8e9 + 60.0 * static_cast<double>(i);
    sim::SegmentSpec spec;
    spec.stream = *stream;
    spec.round = s.round;
    // The trigger must fall while the operator is still working on the task.
    auto complete = sim::TaskCompletionFrame(scene, options);
    if (!complete.ok()) {
      return FailAfterPartialWrite(what, a.out, DatasetName(a), i, complete.status());
    }
    const int64_t latest = std::min<int64_t>(s.latest, *complete - 1);
    if (latest < s.earliest) {
      return FailAfterPartialWrite(
          what, a.out, DatasetName(a), i,
          InvalidArgumentError("scene " + std::to_string(i) + " is complete at frame " +
                               std::to_string(*complete) + ", before --earliest-trigger " +
                               std::to_string(s.earliest)));
    }
    spec.start_frame =
        s.earliest + static_cast<int64_t>(scene % static_cast<uint64_t>(latest - s.earliest + 1));
    spec.trigger = {"manual", NAN, NAN, spec.start_frame};
    char id[48];
    std::snprintf(id, sizeof id, "r%lld-%s-%06zu", static_cast<long long>(s.round),
                  s.stream.c_str(), i);
    auto segment = sim::RecordSegment(scene, options, spec, id);
    if (!segment.ok())
      return FailAfterPartialWrite(what, a.out, DatasetName(a), i, segment.status());
    const std::string path = (fs::path(a.out) / dataset::EpisodeFileName(id)).string();
    if (auto st = dataset::WriteEpisodeFile(path, *segment); !st.ok()) {
      return FailAfterPartialWrite(what, a.out, DatasetName(a), i, st);
    }
    frames += segment->size();
    progress.Update(i + 1, std::to_string(frames) + " frames");
  }
  auto manifest = dataset::IndexDataset(a.out, DatasetName(a));
  if (!manifest.ok()) return Fail(what, manifest.status());
  progress.Finish();
  std::printf("wrote %zu %s segments of round %lld, %zu frames, to %s\n", a.count, s.stream.c_str(),
              static_cast<long long>(s.round), frames, a.out.c_str());
  return kExitOk;
}

struct EvalArgs {
  std::string policy;
  size_t episodes = 20;
  uint64_t seed = 1;
  std::string situations = "base";
  size_t max_frames = 600;
  size_t execute_steps = 4;
  bool json = false;
};

int RunEval(const EvalArgs& a) {
  auto situations = sim::ParseSituations(a.situations);
  if (!situations.ok()) return Fail("sim eval", situations.status().WithContext("--situations"));
  auto policy = models::ReferencePolicy::Load(a.policy);
  if (!policy.ok()) return Fail("sim eval", policy.status().WithContext("--policy"));
  if (a.execute_steps > policy->chunk_length()) {
    return Fail("sim eval",
                InvalidArgumentError("--execute-steps " + std::to_string(a.execute_steps) +
                                     " exceeds the policy's chunk length " +
                                     std::to_string(policy->chunk_length())));
  }
  sim::EvalOptions options;
  options.episodes = a.episodes;
  options.seed = a.seed;
  options.situations = *situations;
  options.max_frames = a.max_frames;
  options.execute_steps = a.execute_steps;
  // Inference always uses the positive advantage tag (SPEC, ACBC).
  const sim::ChunkPolicy run = ReferenceChunkPolicy(*policy, a.seed);
  Progress progress("sim eval", a.episodes, "episodes");
  size_t successes = 0;
  auto report = sim::EvaluatePolicy(run, options, [&](size_t i, const sim::EpisodeOutcome& o) {
    successes += o.success ? 1 : 0;
    progress.Update(i + 1, std::to_string(successes) + " successes");
  });
  if (!report.ok()) return Fail("sim eval", report.status());
  progress.Finish();
  if (a.json) {
    nlohmann::json eps = nlohmann::json::array();
    for (const auto& o : report->episodes) {
      eps.push_back({{"scene_seed", o.scene_seed},
                     {"success", o.success},
                     {"progress", o.progress},
                     {"frames", o.frames}});
    }
    std::cout << nlohmann::json({{"policy", a.policy},
                                 {"policy_sha256", policy->sha256()},
                                 {"situations", sim::SituationsName(*situations)},
                                 {"seed", a.seed},
                                 {"episodes", eps},
                                 {"success_rate", report->success_rate},
                                 {"task_progress", report->mean_progress}})
                     .dump(2)
              << "\n";
    return kExitOk;
  }
  std::printf("%-8s %-20s %-8s %-9s %s\n", "episode", "scene_seed", "success", "progress",
              "frames");
  for (size_t i = 0; i < report->episodes.size(); ++i) {
    const auto& o = report->episodes[i];
    std::printf("%-8zu %-20llu %-8s %-9.2f %zu\n", i, static_cast<unsigned long long>(o.scene_seed),
                o.success ? "yes" : "no", o.progress, o.frames);
  }
  std::printf("success rate %.2f (%zu/%zu), task progress %.2f  [situations: %s]\n",
              report->success_rate, successes, report->episodes.size(), report->mean_progress,
              sim::SituationsName(*situations).c_str());
  return kExitOk;
}

}  // namespace

void AddSimCommands(CLI::App& root, Commands& out) {
  auto* simc = root.add_subcommand(
      "sim", "simulator: sim demos (base data), sim segments (corrective), sim eval (closed loop)");
  simc->require_subcommand(1);

  auto d = std::make_shared<DemosArgs>();
  auto* demos = simc->add_subcommand(
      "demos",
      "record base demonstrations D_0 with the scripted operator: one episode_<id>.hdf5 per\n"
      "demonstration (ALOHA layout, docs/dataset-format.md) plus manifest.json. Same --seed,\n"
      "same files, byte for byte. The --out directory must be new or empty.");
  AddRecordingFlags(demos, *d, "demonstration");
  demos->add_flag("--json", d->json, "print the summary as JSON");
  out.push_back({demos, [d] { return RunDemos(*d); }});

  auto g = std::make_shared<SegmentsArgs>();
  g->demos.situations = "ood";
  auto* segments = simc->add_subcommand(
      "segments",
      "record corrective segments (D^A_r or D^P_r) the way an operator does after a trigger:\n"
      "the scripted operator performs a scene, recording starts at a seeded trigger frame and\n"
      "ends when the subtask in progress is complete. Triggers are marked 'manual' (no\n"
      "detector ran); stations record detector-triggered segments themselves.");
  AddRecordingFlags(segments, g->demos, "segment");
  segments->add_option("--stream", g->stream, "advantage or policy")->required();
  segments->add_option("--round", g->round, "collection round r >= 1")->capture_default_str();
  segments->add_option("--earliest-trigger", g->earliest, "first possible trigger frame")
      ->capture_default_str();
  segments->add_option("--latest-trigger", g->latest, "last possible trigger frame")
      ->capture_default_str();
  out.push_back({segments, [g] { return RunSegments(*g); }});

  auto e = std::make_shared<EvalArgs>();
  auto* eval = simc->add_subcommand(
      "eval",
      "run a reference policy in closed loop on fresh scenes (never the demo scenes of the same\n"
      "seed) and print success rate and task progress score (fraction of subtasks done).\n"
      "The policy re-plans every --execute-steps frames, with the positive advantage tag.");
  eval->add_option("--policy", e->policy, "reference policy model file")->required();
  eval->add_option("--episodes", e->episodes, "number of scenes")->capture_default_str();
  eval->add_option("--seed", e->seed, "scene seed")->capture_default_str();
  eval->add_option("--situations", e->situations,
                   "base, or a comma list of perturbed,distractor,drop (ood = all three)")
      ->capture_default_str();
  eval->add_option("--max-frames", e->max_frames, "frames per attempt (30 Hz)")
      ->capture_default_str();
  eval->add_option("--execute-steps", e->execute_steps, "actions executed per chunk")
      ->capture_default_str();
  eval->add_flag("--json", e->json, "print JSON instead of the table");
  out.push_back({eval, [e] { return RunEval(*e); }});
}

}  // namespace hilumi::cli
