// Private to the dataset library: how episode files are read.
//
// LoadEpisodeInProcess() does every HDF5 call and the structural checks; it
// runs in a child process (LoadEpisodeIsolated()), because libhdf5 1.10 has
// memory-safety bugs on corrupt files (the fuzzer finds heap overflows inside
// H5HG_read within seconds) that hilumi cannot fix. The child is the program
// hilumi-episode-reader (RunEpisodeReader()), started with posix_spawn, or,
// for the fuzzer, a fork of the (single-threaded) process. It sends back a
// LoadedEpisode, serialised; the parent checks it like any untrusted input. A
// child that crashes, or does not finish within the deadline, becomes a
// defect of the file; a reader that cannot be started, or that exits 2 or 3
// (it could not read its input or write its answer), is not the file's fault
// and sets reader_failed instead. Raw RGB frames come back raw; the parent encodes them
// (OpenCV's thread pool is not safe to use in a forked child).
#ifndef HILUMI_DATASET_SRC_EPISODE_READER_H_
#define HILUMI_DATASET_SRC_EPISODE_READER_H_

#include <array>
#include <cstddef>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "hilumi/dataset/episode.h"

namespace hilumi::dataset {

struct LoadedEpisode {
  Episode episode;
  std::vector<std::string> defects;
  bool header_ok = false;  // attributes and frame count readable (what ReadEpisodeHeader needs)
  // Set by the parent (never sent): the reader could not be run or could not read its input
  // (defects[0] says why). Not the file's fault: reading it again later may succeed.
  bool reader_failed = false;
  // Per camera (wrist, third): non-zero when its frames are raw RGB of this size, in which case
  // the frame vectors hold H*W*3 bytes each instead of encoded images.
  std::array<int, 2> raw_height{0, 0};
  std::array<int, 2> raw_width{0, 0};
};

inline constexpr const char* kCameraNames[2] = {"wrist", "third"};
// At most this many defects are listed per array; the rest are counted.
inline constexpr size_t kMaxDefectsPerArray = 5;
inline void AddDefect(std::vector<std::string>& defects, std::string text) {
  defects.push_back(std::move(text));
}

// Reads a file image with HDF5; the caller holds the HDF5 lock (or its inherited copy).
LoadedEpisode LoadEpisodeInProcess(std::string_view bytes, bool with_images);

// The same, in a child process (see IsolatedReaderHooks for which).
LoadedEpisode LoadEpisodeIsolated(std::string_view bytes, bool with_images);

// The reader program's main(): the file image on standard input, the answer on standard output.
inline constexpr const char* kReaderProgramName = "hilumi-episode-reader";
int RunEpisodeReader(int argc, char** argv);

// The wire format between child and parent. Deserialize checks every length against the
// buffer and returns false on anything malformed.
std::string SerializeLoadedEpisode(const LoadedEpisode& loaded);
bool DeserializeLoadedEpisode(std::string_view bytes, LoadedEpisode& out);

}  // namespace hilumi::dataset

#endif  // HILUMI_DATASET_SRC_EPISODE_READER_H_
