#include "onnx_graph_info.h"

#include <iterator>
#include <set>

namespace hilumi::inference::internal {
namespace {

// Protobuf wire-format fields of onnx.proto (onnx/onnx.proto3 in the ONNX repository).
enum : uint32_t {
  kModelIrVersion = 1,
  kModelGraph = 7,
  kModelOpsetImport = 8,
  kOpsetDomain = 1,
  kOpsetVersion = 2,
  kGraphInitializer = 5,
  kGraphInput = 11,
  kGraphOutput = 12,
  kTensorName = 8,
  kValueInfoName = 1,
  kValueInfoType = 2,
  kTypeTensor = 1,
  kTensorTypeElemType = 1,
  kTensorTypeShape = 2,
  kShapeDim = 1,
  kDimValue = 1,
  kDimParam = 2,
};

enum : uint32_t { kVarint = 0, kFixed64 = 1, kLen = 2, kFixed32 = 5 };

// A cursor over one protobuf message. On malformed input it sets failed() and
// returns zeros and empty strings from then on, so callers check once at the end.
class Wire {
 public:
  explicit Wire(std::string_view data, size_t base = 0) : data_(data), base_(base) {}

  bool More() const { return !failed_ && pos_ < data_.size(); }
  bool failed() const { return failed_; }
  size_t offset() const { return base_ + pos_; }  // in the whole file, for messages

  // The next field's number and wire type.
  bool Next(uint32_t* field, uint32_t* wire) {
    const uint64_t key = Varint();
    *field = static_cast<uint32_t>(key >> 3);
    *wire = static_cast<uint32_t>(key & 7);
    if (*field == 0) failed_ = true;
    return !failed_;
  }

  uint64_t Varint() {
    uint64_t v = 0;
    for (int shift = 0; shift < 64 && !failed_; shift += 7) {
      if (pos_ >= data_.size()) break;
      const uint8_t c = static_cast<uint8_t>(data_[pos_++]);
      v |= static_cast<uint64_t>(c & 0x7f) << shift;
      if ((c & 0x80) == 0) return v;
    }
    failed_ = true;
    return 0;
  }

  // A length-delimited field's bytes and where they start in the file.
  std::string_view Len(size_t* start = nullptr) {
    const uint64_t n = Varint();
    if (failed_ || n > data_.size() - pos_) {
      failed_ = true;
      return {};
    }
    if (start != nullptr) *start = base_ + pos_;
    std::string_view out = data_.substr(pos_, n);
    pos_ += n;
    return out;
  }

  void Skip(uint32_t wire) {
    switch (wire) {
      case kVarint:
        Varint();
        break;
      case kFixed64:
        Advance(8);
        break;
      case kLen:
        Len();
        break;
      case kFixed32:
        Advance(4);
        break;
      default:  // groups (3, 4) are not used by onnx.proto
        failed_ = true;
    }
  }

  // Marks the message malformed (a known field with the wrong wire type).
  void Fail() { failed_ = true; }

 private:
  void Advance(size_t n) {
    if (n > data_.size() - pos_) {
      failed_ = true;
      return;
    }
    pos_ += n;
  }

  std::string_view data_;
  size_t base_;
  size_t pos_ = 0;
  bool failed_ = false;
};

// Reads a sub-message: returns a cursor over it (failed if `wire` is not LEN).
Wire Sub(Wire& parent, uint32_t wire) {
  if (wire != kLen) {
    parent.Fail();
    return Wire({});
  }
  size_t start = 0;
  std::string_view bytes = parent.Len(&start);
  return Wire(bytes, start);
}

std::string ReadString(Wire& parent, uint32_t wire) {
  if (wire != kLen) {
    parent.Fail();
    return {};
  }
  return std::string(parent.Len());
}

uint64_t ReadVarint(Wire& parent, uint32_t wire) {
  if (wire != kVarint) {
    parent.Fail();
    return 0;
  }
  return parent.Varint();
}

// Every failure of a nested cursor is copied into its parent by this.
bool Check(Wire& parent, const Wire& child) {
  if (child.failed()) parent.Fail();
  return !parent.failed();
}

void ReadDim(Wire& w, OnnxTensorInfo* t) {
  int64_t value = -1;
  std::string text = "?";
  uint32_t field = 0, wire = 0;
  while (w.More() && w.Next(&field, &wire)) {
    if (field == kDimValue) {
      value = static_cast<int64_t>(ReadVarint(w, wire));
      text = std::to_string(value);
      if (value <= 0) value = -1;
    } else if (field == kDimParam) {
      text = ReadString(w, wire);
      value = -1;
    } else {
      w.Skip(wire);
    }
  }
  t->dims.push_back(value);
  t->text.push_back(text.empty() ? "?" : text);
}

void ReadTensorType(Wire& w, OnnxTensorInfo* t) {
  uint32_t field = 0, wire = 0;
  while (w.More() && w.Next(&field, &wire)) {
    if (field == kTensorTypeElemType) {
      t->elem_type = static_cast<int32_t>(ReadVarint(w, wire));
    } else if (field == kTensorTypeShape) {
      t->has_shape = true;
      Wire shape = Sub(w, wire);
      uint32_t f = 0, wt = 0;
      while (shape.More() && shape.Next(&f, &wt)) {
        if (f == kShapeDim) {
          Wire dim = Sub(shape, wt);
          ReadDim(dim, t);
          Check(shape, dim);
        } else {
          shape.Skip(wt);
        }
      }
      Check(w, shape);
    } else {
      w.Skip(wire);
    }
  }
}

OnnxTensorInfo ReadValueInfo(Wire& w) {
  OnnxTensorInfo t;
  uint32_t field = 0, wire = 0;
  while (w.More() && w.Next(&field, &wire)) {
    if (field == kValueInfoName) {
      t.name = ReadString(w, wire);
    } else if (field == kValueInfoType) {
      Wire type = Sub(w, wire);
      uint32_t f = 0, wt = 0;
      while (type.More() && type.Next(&f, &wt)) {
        if (f == kTypeTensor) {
          Wire tensor = Sub(type, wt);
          ReadTensorType(tensor, &t);
          Check(type, tensor);
        } else {
          type.Skip(wt);  // sequence, map, optional: not a tensor, elem_type stays 0
        }
      }
      Check(w, type);
    } else {
      w.Skip(wire);
    }
  }
  return t;
}

std::string ReadInitializerName(Wire& w) {
  std::string name;
  uint32_t field = 0, wire = 0;
  while (w.More() && w.Next(&field, &wire)) {
    if (field == kTensorName) {
      name = ReadString(w, wire);
    } else {
      w.Skip(wire);
    }
  }
  return name;
}

}  // namespace

std::string OnnxTensorInfo::ShapeText() const {
  if (!has_shape) return "[no shape]";
  std::string s = "[";
  for (size_t i = 0; i < text.size(); ++i) s += (i ? "," : "") + text[i];
  return s + "]";
}

const OnnxTensorInfo* OnnxGraphInfo::FindInput(const std::string& name) const {
  for (const OnnxTensorInfo& t : inputs) {
    if (t.name == name) return &t;
  }
  return nullptr;
}

const OnnxTensorInfo* OnnxGraphInfo::FindOutput(const std::string& name) const {
  for (const OnnxTensorInfo& t : outputs) {
    if (t.name == name) return &t;
  }
  return nullptr;
}

std::string OnnxTypeName(int32_t elem_type) {
  static const char* const kNames[] = {"undefined",  "float32", "uint8",  "int8",   "uint16",
                                       "int16",      "int32",   "int64",  "string", "bool",
                                       "float16",    "float64", "uint32", "uint64", "complex64",
                                       "complex128", "bfloat16"};
  if (elem_type >= 0 && elem_type < static_cast<int32_t>(std::size(kNames))) {
    return elem_type == 0 ? "not a tensor" : kNames[elem_type];
  }
  return "type " + std::to_string(elem_type);
}

Result<OnnxGraphInfo> ReadOnnxGraphInfo(std::string_view bytes) {
  OnnxGraphInfo info;
  std::vector<OnnxTensorInfo> declared_inputs;
  std::set<std::string> initializers;
  int graphs = 0;
  Wire model(bytes);
  uint32_t field = 0, wire = 0;
  while (model.More() && model.Next(&field, &wire)) {
    if (field == kModelIrVersion) {
      info.ir_version = static_cast<int64_t>(ReadVarint(model, wire));
    } else if (field == kModelOpsetImport) {
      Wire opset = Sub(model, wire);
      std::string domain;
      int64_t version = 0;
      uint32_t f = 0, wt = 0;
      while (opset.More() && opset.Next(&f, &wt)) {
        if (f == kOpsetDomain) {
          domain = ReadString(opset, wt);
        } else if (f == kOpsetVersion) {
          version = static_cast<int64_t>(ReadVarint(opset, wt));
        } else {
          opset.Skip(wt);
        }
      }
      if (!Check(model, opset)) break;
      if (domain.empty() || domain == "ai.onnx") info.opset = version;
    } else if (field == kModelGraph) {
      ++graphs;
      Wire graph = Sub(model, wire);
      uint32_t f = 0, wt = 0;
      while (graph.More() && graph.Next(&f, &wt)) {
        if (f == kGraphInitializer || f == kGraphInput || f == kGraphOutput) {
          Wire sub = Sub(graph, wt);
          if (f == kGraphInitializer) {
            initializers.insert(ReadInitializerName(sub));
          } else {
            (f == kGraphInput ? declared_inputs : info.outputs).push_back(ReadValueInfo(sub));
          }
          if (!Check(graph, sub)) break;
        } else {
          graph.Skip(wt);
        }
      }
      if (!Check(model, graph)) break;
    } else {
      model.Skip(wire);
    }
  }
  if (model.failed()) {
    return DataLossError("not an ONNX model: malformed protobuf near byte " +
                         std::to_string(model.offset()) + " of " + std::to_string(bytes.size()));
  }
  if (graphs != 1) {
    return DataLossError("not an ONNX model: " + std::to_string(graphs) +
                         " graphs in the file, expected 1");
  }
  // Before IR version 4 every initializer was also listed as a graph input.
  for (OnnxTensorInfo& t : declared_inputs) {
    if (!initializers.count(t.name)) info.inputs.push_back(std::move(t));
  }
  return info;
}

}  // namespace hilumi::inference::internal
