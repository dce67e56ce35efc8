// `hilumi score energy` input: strict JSON parsing, chunk validation and the Energy Score.
// Any input must give either a result with finite numbers or an error, never a crash.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "score_energy.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  auto out = hilumi::cli::ScoreEnergyText(text, "fuzz input", 1.2, {});
  if (out.ok()) {
    for (const char* key : {"energy_score", "fit_term", "spread_term"}) {
      const auto& v = (*out)[key];
      if (!v.is_number() || !std::isfinite(v.get<double>())) std::abort();  // a silent null
    }
    if ((*out)["triggered"].get<bool>() != ((*out)["energy_score"].get<double>() > 1.2)) {
      std::abort();
    }
  } else if (out.status().message().empty()) {
    std::abort();  // errors must say something
  }
  return 0;
}
