#include "demo_report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <vector>

namespace hilumi::cli {

namespace {

struct Stats {
  double mean = 0, sd = 0, min = 0, max = 0;
  size_t n = 0;
};

Stats Of(const std::vector<double>& v) {
  Stats s;
  s.n = v.size();
  if (v.empty()) return s;
  s.min = *std::min_element(v.begin(), v.end());
  s.max = *std::max_element(v.begin(), v.end());
  for (double x : v) s.mean += x / static_cast<double>(v.size());
  if (v.size() > 1) {
    double ss = 0;
    for (double x : v) ss += (x - s.mean) * (x - s.mean);
    s.sd = std::sqrt(ss / static_cast<double>(v.size() - 1));
  }
  return s;
}

nlohmann::json ToJson(const Stats& s) {
  return {{"mean", s.mean}, {"sd", s.sd}, {"min", s.min}, {"max", s.max}, {"seeds", s.n}};
}

std::string Esc(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '<') {
      out += "&lt;";
    } else if (c == '>') {
      out += "&gt;";
    } else if (c == '&') {
      out += "&amp;";
    } else if (c == '"') {
      out += "&quot;";
    } else {
      out += c;
    }
  }
  return out;
}

std::string Fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

const char* kColours[] = {"#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd",
                          "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"};

struct Series {
  std::string name;
  std::string colour;
  std::vector<std::pair<double, double>> points;
  std::vector<std::pair<double, double>> range;  // (lo, hi) per point, optional
  bool dots_only = false;
};

// A line chart as inline SVG.
std::string Chart(const std::string& title, const std::string& xlabel, const std::string& ylabel,
                  const std::vector<Series>& series, double hline = NAN,
                  const std::string& hlabel = "") {
  const double w = 640, h = 320, l = 60, r = 150, t = 30, b = 45;
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  for (const auto& s : series) {
    for (size_t i = 0; i < s.points.size(); ++i) {
      x0 = std::min(x0, s.points[i].first);
      x1 = std::max(x1, s.points[i].first);
      double lo = s.points[i].second, hi = lo;
      if (i < s.range.size()) {
        lo = s.range[i].first;
        hi = s.range[i].second;
      }
      y0 = std::min(y0, lo);
      y1 = std::max(y1, hi);
    }
  }
  if (std::isfinite(hline)) {
    y0 = std::min(y0, hline);
    y1 = std::max(y1, hline);
  }
  if (!std::isfinite(x0)) x0 = 0, x1 = 1, y0 = 0, y1 = 1;
  if (x1 <= x0) x1 = x0 + 1;
  y0 = std::min(y0, 0.0);
  if (y1 <= y0) y1 = y0 + 1;
  y1 += (y1 - y0) * 0.05;
  auto X = [&](double x) { return l + (x - x0) / (x1 - x0) * (w - l - r); };
  auto Y = [&](double y) { return h - b - (y - y0) / (y1 - y0) * (h - t - b); };
  std::string s = "<svg xmlns='http://www.w3.org/2000/svg' width='" + Fmt("%.0f", w) +
                  "' height='" + Fmt("%.0f", h) + "' font-family='sans-serif' font-size='11'>";
  s += "<text x='" + Fmt("%.0f", l) + "' y='18' font-size='13' font-weight='bold'>" + Esc(title) +
       "</text>";
  s += "<line x1='" + Fmt("%.1f", l) + "' y1='" + Fmt("%.1f", h - b) + "' x2='" +
       Fmt("%.1f", w - r) + "' y2='" + Fmt("%.1f", h - b) + "' stroke='black'/>";
  s += "<line x1='" + Fmt("%.1f", l) + "' y1='" + Fmt("%.1f", t) + "' x2='" + Fmt("%.1f", l) +
       "' y2='" + Fmt("%.1f", h - b) + "' stroke='black'/>";
  for (int i = 0; i <= 4; ++i) {
    const double yv = y0 + (y1 - y0) * i / 4, xv = x0 + (x1 - x0) * i / 4;
    s += "<text x='5' y='" + Fmt("%.1f", Y(yv) + 4) + "'>" + Fmt("%.3g", yv) + "</text>";
    s += "<text x='" + Fmt("%.1f", X(xv) - 8) + "' y='" + Fmt("%.1f", h - b + 15) + "'>" +
         Fmt("%.3g", xv) + "</text>";
  }
  s += "<text x='" + Fmt("%.0f", (l + w - r) / 2 - 30) + "' y='" + Fmt("%.0f", h - 8) + "'>" +
       Esc(xlabel) + "</text>";
  s += "<text x='12' y='" + Fmt("%.0f", t - 8) + "'>" + Esc(ylabel) + "</text>";
  if (std::isfinite(hline)) {
    s += "<line x1='" + Fmt("%.1f", l) + "' y1='" + Fmt("%.1f", Y(hline)) + "' x2='" +
         Fmt("%.1f", w - r) + "' y2='" + Fmt("%.1f", Y(hline)) +
         "' stroke='black' stroke-dasharray='5,4'/>";
    s += "<text x='" + Fmt("%.1f", w - r + 4) + "' y='" + Fmt("%.1f", Y(hline) + 4) + "'>" +
         Esc(hlabel) + "</text>";
  }
  for (size_t k = 0; k < series.size(); ++k) {
    const Series& se = series[k];
    std::string path;
    for (size_t i = 0; i < se.points.size(); ++i) {
      const double px = X(se.points[i].first), py = Y(se.points[i].second);
      if (se.dots_only) {
        s += "<circle cx='" + Fmt("%.1f", px) + "' cy='" + Fmt("%.1f", py) + "' r='1.6' fill='" +
             se.colour + "'/>";
      } else {
        path += (i == 0 ? "M" : "L") + Fmt("%.1f", px) + "," + Fmt("%.1f", py);
        s += "<circle cx='" + Fmt("%.1f", px) + "' cy='" + Fmt("%.1f", py) + "' r='3' fill='" +
             se.colour + "'/>";
      }
      if (i < se.range.size()) {
        s += "<line x1='" + Fmt("%.1f", px) + "' y1='" + Fmt("%.1f", Y(se.range[i].first)) +
             "' x2='" + Fmt("%.1f", px) + "' y2='" + Fmt("%.1f", Y(se.range[i].second)) +
             "' stroke='" + se.colour + "'/>";
      }
    }
    if (!path.empty()) {
      s += "<path d='" + path + "' fill='none' stroke='" + se.colour + "' stroke-width='2'/>";
    }
    s += "<rect x='" + Fmt("%.1f", w - r + 8) + "' y='" + Fmt("%.1f", t + 14.0 * k) +
         "' width='10' height='10' fill='" + se.colour + "'/><text x='" + Fmt("%.1f", w - r + 22) +
         "' y='" + Fmt("%.1f", t + 14.0 * k + 9) + "'>" + Esc(se.name) + "</text>";
  }
  return s + "</svg>";
}

}  // namespace

void SummariseDemo(nlohmann::json& report) {
  nlohmann::json rows = nlohmann::json::array();
  const uint32_t rounds = report.value("rounds", 0u);
  const uint32_t budget = report.value("budget", 0u);
  bool equal = true;
  for (uint32_t r = 0; r <= rounds; ++r) {
    std::map<std::string, std::vector<double>> v;
    bool budgets = true;
    for (const auto& seed : report["seeds"]) {
      if (r >= seed["rounds"].size()) continue;
      const auto& row = seed["rounds"][r];
      const auto take = [&v](const std::string& arm, const nlohmann::json& e) {
        v[arm + "_tps"].push_back(e["tps"].get<double>());
        v[arm + "_success"].push_back(e["success"].get<double>());
        v[arm + "_base_tps"].push_back(e["base"]["tps"].get<double>());
        v[arm + "_ood_tps"].push_back(e["ood"]["tps"].get<double>());
      };
      take("hil", row["eval"]);
      const auto& sft = r == 0 ? row["eval"] : row.value("sft_eval", nlohmann::json());
      if (!sft.is_null()) take("sft", sft);
      if (r > 0) {
        budgets = budgets && row.value("advantage_frames", 0u) == budget &&
                  row.value("policy_frames", 0u) == budget;
        std::vector<uint32_t> shares;
        for (const auto& [site, s] : row["sites"].items()) {
          shares.push_back(s.value("advantage", 0u));
          shares.push_back(s.value("policy", 0u));
        }
        if (!shares.empty()) {
          const auto [lo, hi] = std::minmax_element(shares.begin(), shares.end());
          budgets = budgets && *hi - *lo <= 1;  // B / n each, the first B mod n one more
        }
      }
    }
    equal = equal && budgets;
    nlohmann::json row = {{"round", r}};
    const auto put = [&row, &v](const std::string& arm) {
      for (const char* key : {"_tps", "_success", "_base_tps", "_ood_tps"}) {
        row[arm + key] = ToJson(Of(v[arm + key]));
      }
    };
    put("hil");
    if (r > 0) row["budgets_equal"] = budgets;
    if (!v["sft_tps"].empty() && report.value("compare_sft", false)) put("sft");
    rows.push_back(std::move(row));
  }
  report["summary"] = {{"rounds", rows}, {"budgets_equal_every_round", equal}};
}

std::string DemoTable(const nlohmann::json& report) {
  const bool sft = report.value("compare_sft", false);
  std::string out = "round  HIL-UMI TPS (mean +- sd, min..max)  base/off  success";
  if (sft) out += "   SFT TPS (mean +- sd, min..max)  base/off  success";
  out += "   |D^A|=|D^P|=B, equal sites\n";
  const auto arm = [](const nlohmann::json& r, const std::string& a) {
    const auto& t = r[a + "_tps"];
    char cell[160];
    std::snprintf(cell, sizeof cell, "%.2f +- %.2f (%.2f..%.2f)     %.2f/%.2f %.2f",
                  t["mean"].get<double>(), t["sd"].get<double>(), t["min"].get<double>(),
                  t["max"].get<double>(), r[a + "_base_tps"]["mean"].get<double>(),
                  r[a + "_ood_tps"]["mean"].get<double>(), r[a + "_success"]["mean"].get<double>());
    return std::string(cell);
  };
  for (const auto& r : report["summary"]["rounds"]) {
    char head[16];
    std::snprintf(head, sizeof head, "%-6u ", r["round"].get<unsigned>());
    out += head + arm(r, "hil");
    if (sft && r.contains("sft_tps")) out += "      " + arm(r, "sft");
    out += std::string("    ") +
           (r.contains("budgets_equal") ? (r["budgets_equal"].get<bool>() ? "yes" : "NO") : "-") +
           "\n";
  }
  char tail[300];
  std::snprintf(tail, sizeof tail,
                "seeds: %zu; TPS = task progress score in closed loop, the mean of base scenes "
                "and off-base scenes (perturbed start, distractor, drop: a third each); base/off "
                "= the two means; %u episodes per kind",
                report["seeds"].size(), report.value("eval_episodes", 0u));
  out += tail;
  if (report.contains("incomplete")) {
    const auto& inc = report["incomplete"];
    const uint32_t failed = inc.value("failed_seed", 0u);
    const uint32_t requested = inc.value("seeds_requested", failed);
    out += "\nINCOMPLETE: seed " + std::to_string(failed) +
           " failed and is not in these figures: " + inc.value("error", std::string("?"));
    if (requested > failed) {
      out += "; seed" + std::string(requested > failed + 1 ? "s " : " ") +
             std::to_string(failed + 1) +
             (requested > failed + 1 ? ".." + std::to_string(requested) : "") + " did not run";
    }
  }
  return out;
}

std::string DemoHtml(const nlohmann::json& report) {
  std::string h =
      "<!doctype html><html><head><meta charset='utf-8'><title>hilumi demo</title>"
      "<style>body{font-family:sans-serif;max-width:1400px;margin:20px}"
      "figure{display:inline-block;margin:8px}pre{background:#f4f4f4;padding:8px}</style>"
      "</head><body><h1>hilumi demo</h1>";
  char intro[600];
  std::snprintf(intro, sizeof intro,
                "<p>%u rounds after round 0, B = %u frames per stream and round over %zu sites of "
                "%u simulated stations, %zu seed(s), %.0f s in all.</p>",
                report.value("rounds", 0u), report.value("budget", 0u), report["sites"].size(),
                report.value("stations_per_site", 0u), report["seeds"].size(),
                report.value("seconds", 0.0));
  h += intro;
  h += "<pre>" + Esc(DemoTable(report)) + "</pre>";
  const auto& seed1 = report["seeds"][0];
  // 1. ES over time per station, seed 1.
  std::map<std::string, Series> by_station;
  for (const auto& e : seed1.value("energy_scores", nlohmann::json::array())) {
    auto& s = by_station[e[1].get<std::string>()];
    s.name = e[1].get<std::string>();
    s.dots_only = true;
    s.points.emplace_back(e[0].get<double>(), e[3].get<double>());
  }
  std::vector<Series> es;
  for (auto& [k, s] : by_station) {
    s.colour = kColours[es.size() % 10];
    es.push_back(std::move(s));
  }
  h += "<figure>" +
       Chart("Energy Score per station (seed 1)", "seconds since start", "ES", es,
             seed1.value("tau_p", NAN), "tau_P") +
       "</figure>";
  // 2. Per-site budget use per round, seed 1.
  std::map<std::string, Series> use;
  for (const auto& row : seed1["rounds"]) {
    if (!row.contains("sites")) continue;
    for (const auto& [site, v] : row["sites"].items()) {
      for (const char* stream : {"advantage", "policy"}) {
        auto& s = use[site + " " + stream];
        s.name = site + (std::string(stream) == "advantage" ? " D^A" : " D^P");
        s.points.emplace_back(row["round"].get<double>(), v.value(stream, 0.0));
      }
    }
  }
  std::vector<Series> uses;
  for (auto& [k, s] : use) {
    s.colour = kColours[uses.size() % 10];
    uses.push_back(std::move(s));
  }
  h += "<figure>" +
       Chart("Frames stored per site and round (seed 1)", "round", "frames", uses,
             report.value("budget", 0.0) / std::max<size_t>(1, report["sites"].size()),
             "B / sites") +
       "</figure>";
  // 3. Advantage loss per round, each seed.
  std::vector<Series> loss;
  for (const auto& seed : report["seeds"]) {
    Series s;
    s.name = "seed " + std::to_string(seed["seed"].get<int>());
    s.colour = kColours[loss.size() % 10];
    for (const auto& row : seed["rounds"]) {
      if (row["advantage_loss"].is_number()) {
        s.points.emplace_back(row["round"].get<double>(), row["advantage_loss"].get<double>());
      }
    }
    loss.push_back(std::move(s));
  }
  h += "<figure>" + Chart("Advantage model loss (end of training)", "round", "MSE", loss) +
       "</figure>";
  // 4. Closed-loop evaluation per round, HIL-UMI vs SFT.
  std::vector<Series> ev;
  for (const char* arm : {"hil", "sft"}) {
    Series s;
    s.name = std::string(arm) == "hil" ? "HIL-UMI" : "SFT";
    s.colour = std::string(arm) == "hil" ? kColours[0] : kColours[1];
    for (const auto& r : report["summary"]["rounds"]) {
      const std::string key = std::string(arm) + "_tps";
      if (!r.contains(key)) continue;
      s.points.emplace_back(r["round"].get<double>(), r[key]["mean"].get<double>());
      s.range.emplace_back(r[key]["min"].get<double>(), r[key]["max"].get<double>());
    }
    if (!s.points.empty()) ev.push_back(std::move(s));
  }
  h += "<figure>" +
       Chart("Closed-loop task progress (mean, min-max over seeds)", "round", "TPS", ev) +
       "</figure>";
  h += "<p>Data: <a href='report.json'>report.json</a>. Round 0 is theta_0 trained on D_0; SFT "
       "starts from the same theta_0.</p></body></html>\n";
  return h;
}

}  // namespace hilumi::cli
