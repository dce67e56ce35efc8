#include "hilumi/metrics/registry.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

namespace hilumi::metrics {
namespace {

bool ValidName(const std::string& s, bool allow_colon) {
  if (s.empty()) return false;
  for (size_t i = 0; i < s.size(); ++i) {
    const char c = s[i];
    const bool alpha =
        (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '_' || (allow_colon && c == ':');
    if (!alpha && !(i > 0 && c >= '0' && c <= '9')) return false;
  }
  return true;
}

// Help text: backslash and newline escaped. Label values: also double quotes.
std::string Escape(const std::string& s, bool quotes) {
  std::string out;
  for (char c : s) {
    if (c == '\\') {
      out += "\\\\";
    } else if (c == '\n') {
      out += "\\n";
    } else if (quotes && c == '"') {
      out += "\\\"";
    } else {
      out += c;
    }
  }
  return out;
}

std::string Number(double v) {
  if (std::isnan(v)) return "NaN";
  if (std::isinf(v)) return v > 0 ? "+Inf" : "-Inf";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

std::string LabelText(const Labels& labels, const std::string& extra_name = "",
                      const std::string& extra_value = "") {
  if (labels.empty() && extra_name.empty()) return "";
  std::string out = "{";
  bool first = true;
  for (const auto& [k, v] : labels) {
    out += (first ? "" : ",") + k + "=\"" + Escape(v, true) + "\"";
    first = false;
  }
  if (!extra_name.empty()) out += (first ? "" : ",") + extra_name + "=\"" + extra_value + "\"";
  return out + "}";
}

}  // namespace

Histogram::Histogram(std::vector<double> upper_bounds)
    : bounds_(std::move(upper_bounds)), counts_(bounds_.size() + 1, 0) {}

void Histogram::Observe(double value) {
  const size_t i = static_cast<size_t>(std::lower_bound(bounds_.begin(), bounds_.end(), value) -
                                       bounds_.begin());
  std::lock_guard<std::mutex> lock(mutex_);
  ++counts_[i];
  if (std::isfinite(value)) sum_ += value;
  ++count_;
}

Histogram::Snapshot Histogram::snapshot() const {
  std::lock_guard<std::mutex> lock(mutex_);
  Snapshot s;
  s.bounds = bounds_;
  uint64_t running = 0;
  for (uint64_t c : counts_) {
    running += c;
    s.cumulative.push_back(running);
  }
  s.sum = sum_;
  s.count = count_;
  return s;
}

Result<MetricsRegistry::Series*> MetricsRegistry::Find(const std::string& name,
                                                       const std::string& help, Type type,
                                                       const Labels& labels) {
  if (!ValidName(name, true)) return InvalidArgumentError("metric name '" + name + "' is invalid");
  if (type == Type::kCounter && (name.size() < 6 || name.substr(name.size() - 6) != "_total")) {
    return InvalidArgumentError("counter '" + name + "' must end in _total");
  }
  for (const auto& [k, v] : labels) {
    if (!ValidName(k, false) || k.rfind("__", 0) == 0 || k == "le") {
      return InvalidArgumentError("metric " + name + ": label name '" + k + "' is invalid");
    }
  }
  std::lock_guard<std::mutex> lock(mutex_);
  auto [it, inserted] = families_.try_emplace(name, Family{type, help, {}});
  Family& f = it->second;
  if (!inserted && f.type != type) {
    return InvalidArgumentError("metric " + name + " already exists with another type");
  }
  for (auto& s : f.series) {
    if (s->labels == labels) return s.get();
    if (s->labels.size() != labels.size()) {
      return InvalidArgumentError("metric " + name + ": every series needs the same label names");
    }
    for (size_t i = 0; i < labels.size(); ++i) {
      if (s->labels[i].first != labels[i].first) {
        return InvalidArgumentError("metric " + name + ": every series needs the same labels");
      }
    }
  }
  f.series.push_back(std::make_unique<Series>());
  f.series.back()->labels = labels;
  return f.series.back().get();
}

Result<Counter*> MetricsRegistry::AddCounter(const std::string& name, const std::string& help,
                                             const Labels& labels) {
  HILUMI_ASSIGN_OR_RETURN(Series * s, Find(name, help, Type::kCounter, labels));
  std::lock_guard<std::mutex> lock(mutex_);
  if (!s->counter) s->counter = std::make_unique<Counter>();
  return s->counter.get();
}

Result<Gauge*> MetricsRegistry::AddGauge(const std::string& name, const std::string& help,
                                         const Labels& labels) {
  HILUMI_ASSIGN_OR_RETURN(Series * s, Find(name, help, Type::kGauge, labels));
  std::lock_guard<std::mutex> lock(mutex_);
  if (s->read) return InvalidArgumentError("gauge " + name + " is a callback gauge");
  if (!s->gauge) s->gauge = std::make_unique<Gauge>();
  return s->gauge.get();
}

Status MetricsRegistry::AddCallbackGauge(const std::string& name, const std::string& help,
                                         const Labels& labels, std::function<double()> read) {
  HILUMI_ASSIGN_OR_RETURN(Series * s, Find(name, help, Type::kGauge, labels));
  std::lock_guard<std::mutex> lock(mutex_);
  if (s->gauge || s->read) return InvalidArgumentError("gauge " + name + " already exists");
  s->read = std::move(read);
  return Status::Ok();
}

Status MetricsRegistry::AddCallbackCounter(const std::string& name, const std::string& help,
                                           const Labels& labels, std::function<double()> read) {
  HILUMI_ASSIGN_OR_RETURN(Series * s, Find(name, help, Type::kCounter, labels));
  std::lock_guard<std::mutex> lock(mutex_);
  if (s->counter || s->read) return InvalidArgumentError("counter " + name + " already exists");
  s->read = std::move(read);
  return Status::Ok();
}

Result<Histogram*> MetricsRegistry::AddHistogram(const std::string& name, const std::string& help,
                                                 std::vector<double> upper_bounds,
                                                 const Labels& labels) {
  if (upper_bounds.empty() || !std::is_sorted(upper_bounds.begin(), upper_bounds.end()) ||
      std::adjacent_find(upper_bounds.begin(), upper_bounds.end()) != upper_bounds.end()) {
    return InvalidArgumentError("histogram " + name + ": bounds must be increasing");
  }
  HILUMI_ASSIGN_OR_RETURN(Series * s, Find(name, help, Type::kHistogram, labels));
  std::lock_guard<std::mutex> lock(mutex_);
  if (!s->histogram) s->histogram = std::make_unique<Histogram>(std::move(upper_bounds));
  return s->histogram.get();
}

std::string MetricsRegistry::Render() const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::ostringstream out;
  for (const auto& [name, f] : families_) {
    const char* type = f.type == Type::kCounter ? "counter"
                       : f.type == Type::kGauge ? "gauge"
                                                : "histogram";
    out << "# HELP " << name << " " << Escape(f.help, false) << "\n";
    out << "# TYPE " << name << " " << type << "\n";
    for (const auto& s : f.series) {
      if (s->counter) {
        out << name << LabelText(s->labels) << " " << s->counter->value() << "\n";
      } else if (s->gauge) {
        out << name << LabelText(s->labels) << " " << Number(s->gauge->value()) << "\n";
      } else if (s->read) {
        out << name << LabelText(s->labels) << " " << Number(s->read()) << "\n";
      } else if (s->histogram) {
        const Histogram::Snapshot snap = s->histogram->snapshot();
        for (size_t i = 0; i < snap.bounds.size(); ++i) {
          out << name << "_bucket" << LabelText(s->labels, "le", Number(snap.bounds[i])) << " "
              << snap.cumulative[i] << "\n";
        }
        out << name << "_bucket" << LabelText(s->labels, "le", "+Inf") << " " << snap.count << "\n";
        out << name << "_sum" << LabelText(s->labels) << " " << Number(snap.sum) << "\n";
        out << name << "_count" << LabelText(s->labels) << " " << snap.count << "\n";
      }
    }
  }
  return out.str();
}

std::vector<double> LatencyBucketsSeconds() {
  return {0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025,
          0.05,   0.1,     0.25,   0.5,   1,      2.5,   5,    10};
}

}  // namespace hilumi::metrics
