// hilumi-episode-reader: the child process in which hilumi parses one HDF5 episode file (see
// episode_reader.h). hilumi starts it; it is not a user command.
#include "episode_reader.h"

int main(int argc, char** argv) { return hilumi::dataset::RunEpisodeReader(argc, argv); }
