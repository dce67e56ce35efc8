#include "episode_reader.h"

#include <fcntl.h>
#include <hdf5.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <mutex>

#include "hdf5_util.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/dataset/image.h"

namespace hilumi::dataset {
namespace {

#ifndef HILUMI_EPISODE_READER_BUILD_PATH
#error "HILUMI_EPISODE_READER_BUILD_PATH (the reader program this build makes) comes from CMake"
#endif

// "HEE2": version 2 carries the action tail. A reader program of another build answers with
// another magic, which is the reader's failure, not the file's (below).
constexpr uint32_t kWireMagic = 0x48454532;
// A child's answer is at most the episode (bounded by the file size) plus bookkeeping.
constexpr size_t kMaxWireBytes = 2 * kMaxEpisodeFileBytes + (size_t{1} << 20);

// Guarded: a test may change the hooks while another thread reads (the coordinator's).
std::mutex& HooksMutex() {
  static std::mutex m;
  return m;
}
IsolatedReaderHooks& HooksLocked() {
  static IsolatedReaderHooks hooks;
  return hooks;
}
IsolatedReaderHooks Hooks() {
  std::lock_guard<std::mutex> lock(HooksMutex());
  return HooksLocked();
}

bool WriteAll(int fd, const char* data, size_t size) {
  size_t done = 0;
  while (done < size) {
    const ssize_t n = ::write(fd, data + done, size - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return false;
    done += static_cast<size_t>(n);
  }
  return true;
}

// Appends to a string, or streams to a file descriptor in 64 KiB pieces (so the reader's child
// never holds a second copy of the episode).
class Writer {
 public:
  Writer() = default;
  explicit Writer(int fd) : fd_(fd) {}
  void U8(uint8_t v) { Append(&v, 1); }
  void U64(uint64_t v) { Append(&v, sizeof v); }
  void F64(double v) { Append(&v, sizeof v); }
  void Bytes(const void* data, size_t size) {
    U64(size);
    Append(data, size);
  }
  void Str(const std::string& s) { Bytes(s.data(), s.size()); }
  // Sends what is buffered; false if a write failed (now or earlier).
  bool Flush() {
    if (fd_ >= 0 && ok_ && !out_.empty()) ok_ = WriteAll(fd_, out_.data(), out_.size());
    out_.clear();
    return ok_;
  }
  std::string Take() { return std::move(out_); }

 private:
  void Append(const void* data, size_t size) {
    out_.append(static_cast<const char*>(data), size);
    if (fd_ >= 0 && out_.size() >= (size_t{1} << 16)) Flush();
  }
  int fd_ = -1;
  bool ok_ = true;
  std::string out_;
};

class Reader {
 public:
  explicit Reader(std::string_view in) : in_(in) {}
  bool U8(uint8_t& v) { return Raw(&v, 1); }
  bool U64(uint64_t& v) { return Raw(&v, sizeof v); }
  bool I64(int64_t& v) { return Raw(&v, sizeof v); }
  bool F64(double& v) { return Raw(&v, sizeof v); }
  // A length-prefixed blob of at most `max` bytes.
  bool Blob(std::string_view& v, size_t max) {
    uint64_t n = 0;
    if (!U64(n) || n > max || n > in_.size() - at_) return false;
    v = in_.substr(at_, n);
    at_ += n;
    return true;
  }
  bool Str(std::string& s) {
    std::string_view v;
    if (!Blob(v, in_.size())) return false;
    s.assign(v);
    return true;
  }
  bool Count(uint64_t& n, uint64_t max) { return U64(n) && n <= max; }
  bool AtEnd() const { return at_ == in_.size(); }

 private:
  bool Raw(void* v, size_t n) {
    if (n > in_.size() - at_) return false;
    std::memcpy(v, in_.data() + at_, n);
    at_ += n;
    return true;
  }
  std::string_view in_;
  size_t at_ = 0;
};

template <typename T>
void PutArray(Writer& w, const std::vector<T>& v) {
  w.Bytes(v.data(), v.size() * sizeof(T));
}

template <typename T>
bool GetArray(Reader& r, std::vector<T>& v) {
  std::string_view blob;
  if (!r.Blob(blob, kMaxWireBytes) || blob.size() % sizeof(T) != 0) return false;
  v.resize(blob.size() / sizeof(T));
  if (!v.empty()) std::memcpy(v.data(), blob.data(), blob.size());
  return true;
}

// Caps the child's address space at what it has now plus `budget` bytes, so a libhdf5
// allocation sized by a corrupt file (one asked for 3.9 GB for a 23 KB file) fails inside
// HDF5 instead of taking the machine's memory. Relative to the current size, so it also works
// under ASan, whose shadow memory is already mapped.
void LimitAddressSpace(size_t budget) {
  FILE* statm = std::fopen("/proc/self/statm", "r");
  if (statm == nullptr) return;
  unsigned long pages = 0;
  const bool read = std::fscanf(statm, "%lu", &pages) == 1;
  std::fclose(statm);
  if (!read) return;
  const rlim_t limit = static_cast<rlim_t>(pages) * static_cast<rlim_t>(::sysconf(_SC_PAGESIZE)) +
                       static_cast<rlim_t>(budget);
  const rlimit cap{limit, limit};
  ::setrlimit(RLIMIT_AS, &cap);
}

LoadedEpisode Failed(std::string why) {
  LoadedEpisode out;
  out.defects.push_back(std::move(why));
  return out;
}

// The reader did not get to the file (see LoadedEpisode::reader_failed).
LoadedEpisode ReaderFailed(std::string why) {
  LoadedEpisode out = Failed(std::move(why));
  out.reader_failed = true;
  return out;
}

}  // namespace

void SetIsolatedReaderHooks(const IsolatedReaderHooks& hooks) {
  std::lock_guard<std::mutex> lock(HooksMutex());
  HooksLocked() = hooks;
}

namespace {

void Encode(const LoadedEpisode& l, Writer& w) {
  w.U64(kWireMagic);
  w.U64(l.defects.size());
  for (const std::string& d : l.defects) w.Str(d);
  w.U8(l.header_ok ? 1 : 0);
  const EpisodeMeta& m = l.episode.meta;
  for (const std::string* s :
       {&m.episode_id, &m.task, &m.site, &m.station, &m.operator_id, &m.trigger.kind}) {
    w.Str(*s);
  }
  w.U64(static_cast<uint64_t>(m.round));
  w.U8(static_cast<uint8_t>(m.stream));
  w.F64(m.trigger.score);
  w.F64(m.trigger.threshold);
  w.U64(static_cast<uint64_t>(m.trigger.frame));
  w.U8(m.truncated ? 1 : 0);
  w.U8(m.simulated ? 1 : 0);
  w.F64(m.fps);
  PutArray(w, l.episode.qpos);
  PutArray(w, l.episode.action);
  PutArray(w, l.episode.timestamp);
  PutArray(w, l.episode.frame_id);
  PutArray(w, l.episode.action_tail);
  for (int cam = 0; cam < 2; ++cam) {
    const auto& frames = cam == 0 ? l.episode.wrist : l.episode.third;
    w.U64(static_cast<uint64_t>(l.raw_height[cam]));
    w.U64(static_cast<uint64_t>(l.raw_width[cam]));
    w.U64(frames.size());
    for (const auto& f : frames) w.Bytes(f.data(), f.size());
  }
}

}  // namespace

std::string SerializeLoadedEpisode(const LoadedEpisode& l) {
  Writer w;
  Encode(l, w);
  return w.Take();
}

bool DeserializeLoadedEpisode(std::string_view bytes, LoadedEpisode& l) {
  Reader r(bytes);
  uint64_t magic = 0, n = 0;
  if (!r.U64(magic) || magic != kWireMagic || !r.Count(n, bytes.size())) return false;
  l.defects.resize(n);
  for (std::string& d : l.defects) {
    if (!r.Str(d)) return false;
  }
  uint8_t flag = 0;
  if (!r.U8(flag)) return false;
  l.header_ok = flag != 0;
  EpisodeMeta& m = l.episode.meta;
  for (std::string* s :
       {&m.episode_id, &m.task, &m.site, &m.station, &m.operator_id, &m.trigger.kind}) {
    if (!r.Str(*s)) return false;
  }
  uint8_t stream = 0, truncated = 0, simulated = 0;
  if (!r.I64(m.round) || !r.U8(stream) || stream > 2 || !r.F64(m.trigger.score) ||
      !r.F64(m.trigger.threshold) || !r.I64(m.trigger.frame) || !r.U8(truncated) ||
      !r.U8(simulated) || !r.F64(m.fps)) {
    return false;
  }
  m.stream = static_cast<EpisodeStream>(stream);
  m.truncated = truncated != 0;
  m.simulated = simulated != 0;
  if (!GetArray(r, l.episode.qpos) || !GetArray(r, l.episode.action) ||
      !GetArray(r, l.episode.timestamp) || !GetArray(r, l.episode.frame_id) ||
      !GetArray(r, l.episode.action_tail)) {
    return false;
  }
  for (int cam = 0; cam < 2; ++cam) {
    auto& frames = cam == 0 ? l.episode.wrist : l.episode.third;
    uint64_t h = 0, w = 0, count = 0;
    if (!r.Count(h, kMaxImageSide) || !r.Count(w, kMaxImageSide) ||
        !r.Count(count, kMaxEpisodeFrames)) {
      return false;
    }
    l.raw_height[cam] = static_cast<int>(h);
    l.raw_width[cam] = static_cast<int>(w);
    frames.resize(count);
    for (auto& f : frames) {
      std::string_view blob;
      if (!r.Blob(blob, kMaxWireBytes)) return false;
      f.assign(blob.begin(), blob.end());
      if (h != 0 && f.size() != h * w * 3) return false;
    }
  }
  return r.AtEnd();
}

namespace {

// Waits for the child `pid` to send its answer on `fd` (which this closes), at most
// `deadline_ms`, and turns what happened to it into a LoadedEpisode.
LoadedEpisode CollectAnswer(pid_t pid, int fd, int deadline_ms) {
  std::string answer;
  bool too_long = false, timed_out = false;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(deadline_ms);
  char buf[1 << 16];
  while (true) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
                          deadline - std::chrono::steady_clock::now())
                          .count();
    if (left <= 0) {
      timed_out = true;
      break;
    }
    pollfd p{fd, POLLIN, 0};
    const int ready = ::poll(&p, 1, static_cast<int>(std::min<long long>(left, 1000)));
    if (ready < 0 && errno == EINTR) continue;
    if (ready <= 0) continue;
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    if (answer.size() + static_cast<size_t>(n) > kMaxWireBytes) {
      too_long = true;
      break;
    }
    answer.append(buf, static_cast<size_t>(n));
  }
  ::close(fd);
  if (timed_out || too_long) ::kill(pid, SIGKILL);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (timed_out) {
    return Failed("HDF5 did not finish reading it within " +
                  (deadline_ms % 1000 == 0 ? std::to_string(deadline_ms / 1000) + " s"
                                           : std::to_string(deadline_ms) + " ms") +
                  " (corrupt file?)");
  }
  if (too_long) return Failed("the HDF5 reader's answer for it was longer than any file's");
  if (WIFSIGNALED(status)) {
    return Failed("HDF5 crashed reading it (signal " + std::to_string(WTERMSIG(status)) + ", " +
                  strsignal(WTERMSIG(status)) + "): the file is corrupt");
  }
  if (WIFEXITED(status) && (WEXITSTATUS(status) == 2 || WEXITSTATUS(status) == 3)) {
    // RunEpisodeReader(): 2 = it could not take its input, 3 = it could not write its answer.
    return ReaderFailed(
        "the HDF5 reader could not " +
        std::string(WEXITSTATUS(status) == 2 ? "read its input" : "send its answer") +
        " (exit status " + std::to_string(WEXITSTATUS(status)) + "); not a defect of the file");
  }
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
    return Failed("the HDF5 reader failed on it (exit status " +
                  std::to_string(WIFEXITED(status) ? WEXITSTATUS(status) : -1) +
                  "): the file is corrupt");
  }
  uint64_t magic = 0;
  for (size_t i = 0; i < 8 && i < answer.size(); ++i) {
    magic |= uint64_t{static_cast<uint8_t>(answer[i])} << (8 * i);
  }
  if (answer.size() >= 8 && magic != kWireMagic) {
    return ReaderFailed(
        "the HDF5 reader program answers in another format (a hilumi-episode-reader of "
        "another build? HILUMI_EPISODE_READER or the one next to the executable); not a "
        "defect of the file");
  }
  LoadedEpisode out;
  if (!DeserializeLoadedEpisode(answer, out)) {
    return Failed("the HDF5 reader returned a malformed answer for it");
  }
  return out;
}

// The reader program: HILUMI_EPISODE_READER, else next to this executable, else this build's.
std::string ReaderProgram() {
  if (const char* env = std::getenv("HILUMI_EPISODE_READER"); env != nullptr && *env != '\0') {
    return env;
  }
  std::error_code ec;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const std::filesystem::path beside = self.parent_path() / kReaderProgramName;
    if (::access(beside.c_str(), X_OK) == 0) return beside.string();
  }
  return HILUMI_EPISODE_READER_BUILD_PATH;
}

LoadedEpisode LoadEpisodeSpawned(std::string_view bytes, bool with_images,
                                 const IsolatedReaderHooks& hooks) {
  std::vector<std::string> command = hooks.reader_command;
  if (command.empty()) command.push_back(ReaderProgram());
  if (with_images) command.emplace_back("--images");
  std::vector<char*> argv;
  for (std::string& a : command) argv.push_back(a.data());
  argv.push_back(nullptr);

  // The file image goes to the child as its standard input, a memory file it maps.
  const int image = ::memfd_create("hilumi-episode", MFD_CLOEXEC);
  if (image < 0) {
    return ReaderFailed(std::string("cannot create a memory file for the HDF5 reader: ") +
                        std::strerror(errno));
  }
  if (!WriteAll(image, bytes.data(), bytes.size())) {
    const int e = errno;
    ::close(image);
    return ReaderFailed(std::string("cannot copy the file for the HDF5 reader: ") +
                        std::strerror(e));
  }
  int fds[2];
  if (::pipe2(fds, O_CLOEXEC) != 0) {
    const int e = errno;
    ::close(image);
    return ReaderFailed(std::string("cannot create a pipe for the HDF5 reader: ") +
                        std::strerror(e));
  }
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, image, STDIN_FILENO);
  posix_spawn_file_actions_adddup2(&actions, fds[1], STDOUT_FILENO);
  posix_spawn_file_actions_addopen(&actions, STDERR_FILENO, "/dev/null", O_WRONLY, 0);
  // The child starts with no signal blocked and default dispositions (the coordinator blocks
  // SIGTERM to wait for it), and without the admin token: it parses untrusted files.
  posix_spawnattr_t attr;
  posix_spawnattr_init(&attr);
  sigset_t none, defaults;
  sigemptyset(&none);
  sigemptyset(&defaults);
  for (int sig : {SIGINT, SIGTERM, SIGPIPE, SIGHUP}) sigaddset(&defaults, sig);
  posix_spawnattr_setsigmask(&attr, &none);
  posix_spawnattr_setsigdefault(&attr, &defaults);
  posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
  std::vector<char*> env;
  for (char** e = environ; *e != nullptr; ++e) {
    if (std::strncmp(*e, "HILUMI_ADMIN_TOKEN=", 19) != 0) env.push_back(*e);
  }
  env.push_back(nullptr);
  pid_t pid = -1;
  const int err = ::posix_spawn(&pid, argv[0], &actions, &attr, argv.data(), env.data());
  posix_spawnattr_destroy(&attr);
  posix_spawn_file_actions_destroy(&actions);
  ::close(image);
  ::close(fds[1]);
  if (err != 0) {
    ::close(fds[0]);
    return ReaderFailed("cannot start the HDF5 reader program " + command[0] + ": " +
                        std::strerror(err) + " (build the " + kReaderProgramName +
                        " target, or name it in HILUMI_EPISODE_READER)");
  }
  return CollectAnswer(pid, fds[0], hooks.deadline_ms);
}

LoadedEpisode LoadEpisodeForked(std::string_view bytes, bool with_images,
                                const IsolatedReaderHooks& hooks) {
  int fds[2];
  if (::pipe2(fds, O_CLOEXEC) != 0) {
    return ReaderFailed(std::string("cannot create a pipe for the HDF5 reader: ") +
                        std::strerror(errno));
  }
  // Holding the HDF5 lock across fork() means no other thread is inside HDF5, so the child's
  // copy of the library is consistent; the child then uses the lock it inherited.
  std::unique_lock<std::mutex> lock(h5::Hdf5Mutex());
  H5open();  // initialise the library once, here, instead of in every child
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::close(fds[0]);
    const int null = ::open("/dev/null", O_WRONLY);
    if (null >= 0) ::dup2(null, STDERR_FILENO);  // the child never prints; its parent reports
    if (hooks.child_start) hooks.child_start();
    // The child needs the episode (about the file's size) and little else.
    LimitAddressSpace(2 * bytes.size() + (size_t{512} << 20));
    bool sent = false;
    {
      h5::Hdf5Session session{h5::Hdf5Session::InheritedLock{}};
      Writer w(fds[1]);
      Encode(LoadEpisodeInProcess(bytes, with_images), w);
      sent = w.Flush();
    }
    if (hooks.child_exit) hooks.child_exit();
    ::_exit(sent ? 0 : 3);
  }
  lock.unlock();
  ::close(fds[1]);
  if (pid < 0) {
    ::close(fds[0]);
    return ReaderFailed(std::string("cannot start the HDF5 reader process: ") +
                        std::strerror(errno));
  }
  return CollectAnswer(pid, fds[0], hooks.deadline_ms);
}

}  // namespace

LoadedEpisode LoadEpisodeIsolated(std::string_view bytes, bool with_images) {
  const IsolatedReaderHooks hooks = Hooks();
  return hooks.fork_child ? LoadEpisodeForked(bytes, with_images, hooks)
                          : LoadEpisodeSpawned(bytes, with_images, hooks);
}

int RunEpisodeReader(int argc, char** argv) {
  // Nothing of the parent's but the three standard streams (libraries there open sockets
  // without CLOEXEC), and no life beyond it: a reader stuck in libhdf5 after its parent was
  // killed would otherwise run on, unwatched.
  ::close_range(3, ~0U, 0);
  ::prctl(PR_SET_PDEATHSIG, SIGKILL);
  bool with_images = false;
  for (int i = 1; i < argc; ++i) {
    const std::string_view arg = argv[i];
    if (arg == "--images") {
      with_images = true;
    } else if (arg == "--help" || arg == "-h") {
      std::printf(
          "usage: %s [--images] < EPISODE_FILE > ANSWER\n"
          "Parses one HDF5 episode file (standard input, a regular or memory file) and writes\n"
          "what it holds, in hilumi's internal wire format, to standard output. hilumi starts\n"
          "it for every file it reads, so a libhdf5 crash on a corrupt file ends this process\n"
          "and not hilumi's; it is not meant to be run by hand.\n"
          "  --images  also send the camera frames\n",
          kReaderProgramName);
      return 0;
    } else {
      std::fprintf(stderr, "%s: unknown argument '%s' (see --help)\n", kReaderProgramName, argv[i]);
      return 2;
    }
  }
  struct stat st {};
  if (::fstat(STDIN_FILENO, &st) != 0 || !S_ISREG(st.st_mode)) {
    std::fprintf(stderr, "%s: standard input must be the episode file (see --help)\n",
                 kReaderProgramName);
    return 2;
  }
  const auto size = static_cast<size_t>(st.st_size);
  if (size > kMaxEpisodeFileBytes) {
    std::fprintf(stderr, "%s: the file is larger than %zu bytes\n", kReaderProgramName,
                 kMaxEpisodeFileBytes);
    return 2;
  }
  std::string_view bytes;
  if (size > 0) {
    void* map = ::mmap(nullptr, size, PROT_READ, MAP_PRIVATE, STDIN_FILENO, 0);
    if (map == MAP_FAILED) {
      std::fprintf(stderr, "%s: cannot map the file: %s\n", kReaderProgramName,
                   std::strerror(errno));
      return 2;
    }
    bytes = std::string_view(static_cast<const char*>(map), size);
  }
  // The reader needs the episode (about the file's size) and little else.
  LimitAddressSpace(2 * size + (size_t{512} << 20));
  h5::Hdf5Session session;
  Writer w(STDOUT_FILENO);
  Encode(LoadEpisodeInProcess(bytes, with_images), w);
  return w.Flush() ? 0 : 3;
}

}  // namespace hilumi::dataset
