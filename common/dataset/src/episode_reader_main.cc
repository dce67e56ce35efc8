// hilumi-episode-reader: the child process in which hilumi parses one HDF5 episode file (see
// episode_reader.h). hilumi starts it; it is not a user command.
#include <unistd.h>

#include <cstdio>

#include "episode_reader.h"

int main(int argc, char** argv) {
  const int rc = hilumi::dataset::RunEpisodeReader(argc, argv);
  // Ends like the forked child: without exit-time teardown, which a one-shot process does not
  // need, and which under LeakSanitizer would fail every read on libhdf5's own leak (72 bytes
  // per file in H5LTopen_file_image).
  std::fflush(nullptr);
  ::_exit(rc);
}
