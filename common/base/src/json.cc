#include "hilumi/base/json.h"

#include <vector>

namespace hilumi {
namespace {

using nlohmann::json;

// Builds the document like nlohmann's own DOM parser, and refuses what ParseJson() documents.
class StrictBuilder {
 public:
  explicit StrictBuilder(size_t max_depth) : max_depth_(max_depth) {}

  bool null() { return Add(json(nullptr)); }
  bool boolean(bool v) { return Add(json(v)); }
  bool number_integer(json::number_integer_t v) { return Add(json(v)); }
  bool number_unsigned(json::number_unsigned_t v) { return Add(json(v)); }
  bool number_float(json::number_float_t v, const json::string_t& /*text*/) { return Add(json(v)); }
  bool string(json::string_t& v) { return Add(json(std::move(v))); }
  bool binary(json::binary_t& v) { return Add(json::binary(std::move(v))); }

  bool start_object(std::size_t /*elements*/) { return Open(json::object()); }
  bool start_array(std::size_t /*elements*/) { return Open(json::array()); }
  bool end_object() { return Close(); }
  bool end_array() { return Close(); }

  bool key(json::string_t& k) {
    Frame& top = stack_.back();
    if (top.value->contains(k)) {
      error_ = "duplicate key \"" + k + "\" in the object at " + Path() +
               " (JSON leaves the meaning of a repeated key open, so it is refused)";
      return false;
    }
    top.key = std::move(k);
    return true;
  }

  bool parse_error(std::size_t position, const std::string& last_token,
                   const nlohmann::detail::exception& ex) {
    if (ex.id == 406) {  // out_of_range.406: number overflow
      error_ = "number " + last_token + " at byte " + std::to_string(position) +
               " is outside the range of a double";
    } else {
      error_ = std::string("not valid JSON: ") + ex.what();
    }
    return false;
  }

  json& root() { return root_; }
  const std::string& error() const { return error_; }

 private:
  struct Frame {
    json* value;
    std::string key;   // pending key (objects)
    size_t index = 0;  // next element index (arrays), for paths
  };

  // Inserts `v` into the container on top of the stack (or as the root); returns where.
  json* Insert(json v) {
    if (stack_.empty()) {
      root_ = std::move(v);
      return &root_;
    }
    Frame& top = stack_.back();
    if (top.value->is_array()) {
      top.value->push_back(std::move(v));
      ++top.index;
      return &top.value->back();
    }
    json& slot = (*top.value)[top.key];
    slot = std::move(v);
    return &slot;
  }

  bool Add(json v) {
    Insert(std::move(v));
    return true;
  }

  bool Open(json container) {
    if (stack_.size() >= max_depth_) {
      error_ = "nested deeper than " + std::to_string(max_depth_) + " levels at " + Path();
      return false;
    }
    json* at = Insert(std::move(container));
    stack_.push_back({at, {}, 0});
    return true;
  }

  bool Close() {
    stack_.pop_back();
    return true;
  }

  // "$", "$.samples[3]": where the parser is, for messages.
  std::string Path() const {
    std::string out = "$";
    for (size_t i = 0; i + 1 < stack_.size(); ++i) {
      const Frame& f = stack_[i];
      if (f.value->is_array()) {
        out += "[" + std::to_string(f.index - 1) + "]";
      } else {
        out += "." + f.key;
      }
    }
    return out;
  }

  size_t max_depth_;
  json root_;
  std::vector<Frame> stack_;
  std::string error_;
};

}  // namespace

Result<nlohmann::json> ParseJson(std::string_view text, const std::string& name, size_t max_depth) {
  StrictBuilder builder(max_depth);
  bool ok = false;
  try {
    ok = json::sax_parse(text, &builder, json::input_format_t::json, /*strict=*/true);
  } catch (const json::exception& e) {  // defensive: sax_parse reports through parse_error
    return InvalidArgumentError(name + ": not valid JSON: " + e.what());
  }
  if (!ok) {
    return InvalidArgumentError(name + ": " +
                                (builder.error().empty() ? "not valid JSON" : builder.error()));
  }
  return std::move(builder.root());
}

}  // namespace hilumi
