#include "plot.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace hilumi::cli {
namespace {

constexpr int kWidth = 1000, kPanelHeight = 260, kLeft = 70, kRight = 20, kTop = 40, kGap = 50;

std::string Fmt(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3g", v);
  return buf;
}

}  // namespace

Status WritePlot(const std::string& path, const std::string& title,
                 const std::vector<PlotPanel>& panels) {
  if (panels.empty()) return InvalidArgumentError("plot: no panels");
  const int height = kTop + static_cast<int>(panels.size()) * (kPanelHeight + kGap);
  cv::Mat img(height, kWidth, CV_8UC3, cv::Scalar(255, 255, 255));
  cv::putText(img, title, {kLeft, 25}, cv::FONT_HERSHEY_SIMPLEX, 0.6, {0, 0, 0}, 1, cv::LINE_AA);
  for (size_t p = 0; p < panels.size(); ++p) {
    const PlotPanel& panel = panels[p];
    const int top = kTop + static_cast<int>(p) * (kPanelHeight + kGap) + 20;
    const int bottom = top + kPanelHeight - 20;
    const int n = static_cast<int>(panel.values.size());
    double lo = panel.threshold, hi = panel.threshold;
    for (double v : panel.values) {
      if (std::isfinite(v)) lo = std::min(lo, v), hi = std::max(hi, v);
    }
    if (hi - lo < 1e-9) hi = lo + 1.0;
    const double pad = 0.05 * (hi - lo);
    lo -= pad, hi += pad;
    auto x_of = [&](double i) {
      return kLeft + static_cast<int>((kWidth - kLeft - kRight) * i / std::max(1, n - 1));
    };
    auto y_of = [&](double v) {
      return bottom - static_cast<int>((bottom - top) * (v - lo) / (hi - lo));
    };
    cv::rectangle(img, {kLeft, top}, {kWidth - kRight, bottom}, {120, 120, 120}, 1);
    cv::putText(img, panel.title, {kLeft, top - 6}, cv::FONT_HERSHEY_SIMPLEX, 0.5, {0, 0, 0}, 1,
                cv::LINE_AA);
    cv::putText(img, Fmt(hi), {5, top + 12}, cv::FONT_HERSHEY_SIMPLEX, 0.4, {60, 60, 60}, 1);
    cv::putText(img, Fmt(lo), {5, bottom}, cv::FONT_HERSHEY_SIMPLEX, 0.4, {60, 60, 60}, 1);
    for (int f = 0; f < n; f += std::max(1, n / 10)) {
      cv::putText(img, std::to_string(f), {x_of(f) - 8, bottom + 15}, cv::FONT_HERSHEY_SIMPLEX,
                  0.35, {60, 60, 60}, 1);
    }
    // Threshold, dashed.
    const int ty = y_of(panel.threshold);
    for (int x = kLeft; x < kWidth - kRight; x += 12) {
      cv::line(img, {x, ty}, {std::min(x + 6, kWidth - kRight), ty}, {0, 0, 200}, 1);
    }
    cv::putText(img, panel.threshold_label, {kWidth - kRight - 160, ty - 4},
                cv::FONT_HERSHEY_SIMPLEX, 0.4, {0, 0, 200}, 1, cv::LINE_AA);
    for (size_t f : panel.onsets) {
      const int x = x_of(static_cast<double>(f));
      cv::line(img, {x, top}, {x, bottom}, {0, 140, 255}, 1);
    }
    // The series, broken where values are missing.
    std::vector<cv::Point> run;
    auto flush = [&] {
      if (run.size() > 1) cv::polylines(img, run, false, {160, 60, 0}, 2, cv::LINE_AA);
      run.clear();
    };
    for (int i = 0; i < n; ++i) {
      if (!std::isfinite(panel.values[i])) {
        flush();
        continue;
      }
      run.emplace_back(x_of(i), y_of(panel.values[i]));
    }
    flush();
  }
  cv::putText(img, "frame", {kWidth / 2, height - 8}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1);
  if (!cv::imwrite(path, img)) return UnavailableError(path + ": cannot write PNG");
  return Status::Ok();
}

}  // namespace hilumi::cli
