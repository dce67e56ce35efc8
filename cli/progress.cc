#include "progress.h"

#include <unistd.h>

#include <cstdio>

namespace hilumi::cli {

Progress::Progress(std::string label, size_t total, std::string unit)
    : label_(std::move(label)),
      total_(total),
      unit_(std::move(unit)),
      tty_(isatty(STDERR_FILENO) == 1),
      start_(std::chrono::steady_clock::now()) {}

void Progress::Update(size_t done, const std::string& note) {
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  // A rate over less than a millisecond says nothing; it is left out rather than made up.
  char rate_text[32] = "";
  if (seconds >= 1e-3) {
    std::snprintf(rate_text, sizeof rate_text, " (%.1f/s)", static_cast<double>(done) / seconds);
  }
  if (tty_) {
    constexpr int kWidth = 30;
    const int filled = total_ ? static_cast<int>(kWidth * done / total_) : kWidth;
    std::fprintf(stderr, "\r%s [%-*s] %zu/%zu %s%s %s\033[K", label_.c_str(), kWidth,
                 std::string(filled, '#').c_str(), done, total_, unit_.c_str(), rate_text,
                 note.c_str());
    std::fflush(stderr);
    return;
  }
  const size_t decile = total_ ? 10 * done / total_ : 10;
  if (decile > last_decile_ || done == total_) {
    last_decile_ = decile;
    std::fprintf(stderr, "%s: %zu/%zu %s%s %s\n", label_.c_str(), done, total_, unit_.c_str(),
                 rate_text, note.c_str());
  }
}

void Progress::Finish(const std::string& note) {
  if (finished_) return;
  finished_ = true;
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  if (tty_) std::fprintf(stderr, "\r\033[K");
  std::fprintf(stderr, "%s: done in %.1f s %s\n", label_.c_str(), seconds, note.c_str());
}

}  // namespace hilumi::cli
