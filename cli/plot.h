// A small line-plot writer (OpenCV drawing, PNG output) for score traces.
#ifndef HILUMI_CLI_PLOT_H_
#define HILUMI_CLI_PLOT_H_

#include <string>
#include <vector>

#include "hilumi/base/status.h"

namespace hilumi::cli {

struct PlotPanel {
  std::string title;
  std::vector<double> values;  // per frame; NaN = no value at that frame
  double threshold = 0.0;      // drawn as a dashed line
  std::string threshold_label;
  std::vector<size_t> onsets;  // frames marked with a vertical tick
};

// Stacks the panels vertically over a shared frame axis and writes a PNG.
Status WritePlot(const std::string& path, const std::string& title,
                 const std::vector<PlotPanel>& panels);

}  // namespace hilumi::cli

#endif  // HILUMI_CLI_PLOT_H_
