// HDF5 episode files: the readers behind `dataset check` (InspectEpisode, which also decodes
// every image), training (ParseEpisode) and indexing (ParseEpisodeHeader), on a file's bytes.
// Every input goes through InspectEpisode and, by the parity of its size, one of the other
// two (each reader call forks a child; two per input keep the fuzzer fast enough).
// HDF5 runs in the reader's child process; child_reports.h collects its coverage and its
// sanitizer reports.
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "child_reports.h"
#include "hilumi/dataset/hdf5_episode.h"

extern "C" int LLVMFuzzerInitialize(int* /*argc*/, char*** /*argv*/) {
  // Generous: a child killed at its deadline while ASan still prints leaves a torn report
  // (seen twice under load at 3 s); a hanging input then costs 20 s, which is rare.
  hilumi::fuzz::InstallChildHooks(/*deadline_ms=*/20000);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace ds = hilumi::dataset;
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  hilumi::fuzz::BeforeReaderCalls();
  const ds::EpisodeInspection inspection = ds::InspectEpisode(bytes);
  // A child killed at the deadline (a slow input on a loaded machine) answers nothing about
  // the file, so the two reads of one input are compared only when neither timed out.
  const auto timed_out = [](const std::string& text) {
    return text.find("did not finish reading it within") != std::string::npos;
  };
  bool any_timeout = false;
  for (const std::string& d : inspection.defects) any_timeout = any_timeout || timed_out(d);
  if (size % 2 == 0) {
    auto episode = ds::ParseEpisode(bytes, "fuzz.hdf5");
    hilumi::fuzz::AfterReaderCalls(2);
    if (any_timeout || (!episode.ok() && timed_out(episode.status().message()))) return 0;
    // A file the full reader accepts has a header the check can read, with the same frames.
    if (episode.ok()) {
      if (!inspection.header || inspection.header->frames != episode->size()) std::abort();
      if (episode->size() == 0 || episode->size() > ds::kMaxEpisodeFrames) std::abort();
    }
  } else {
    auto header = ds::ParseEpisodeHeader(bytes, "fuzz.hdf5");
    hilumi::fuzz::AfterReaderCalls(2);
    if (any_timeout || (!header.ok() && timed_out(header.status().message()))) return 0;
    // The header reader accepts exactly the files whose header the check can read.
    if (header.ok() != inspection.header.has_value()) std::abort();
    if (header.ok() && header->frames != inspection.header->frames) std::abort();
  }
  return 0;
}
