// dataset manifest.json: ParseManifest() is what `dataset check`, ReadManifest() and
// LoadDataset() run on the manifest's bytes.
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "hilumi/dataset/manifest.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const hilumi::dataset::ManifestParse parsed = hilumi::dataset::ParseManifest(text, "m.json");
  if (!parsed.manifest && parsed.defects.empty()) std::abort();  // neither a manifest nor why
  if (parsed.manifest) {
    size_t sum = 0;
    for (const auto& e : parsed.manifest->episodes) {
      if (!hilumi::dataset::IsEpisodeFileName(e.file) || e.sha256.size() != 64) std::abort();
      sum += e.frames;
    }
    // A manifest reported sound must add up.
    if (parsed.defects.empty() && sum != parsed.manifest->total_frames) std::abort();
  }
  return 0;
}
