// What an ONNX file declares about its graph: its inputs and outputs (names,
// element types, shapes) and its opset, read straight from the protobuf bytes.
//
// OpenCV 4.6's DNN module lists neither the input names nor their declared
// shapes of an imported net, and it imports a model whose inputs do not match
// what the caller will feed; the onnx backend checks its model contract
// (hilumi/inference/onnx_backend.h) against this instead. Only the few fields
// needed are decoded; weights and nodes are skipped, never copied.
// Threading: free functions, no shared state.
#ifndef HILUMI_INFERENCE_SRC_ONNX_GRAPH_INFO_H_
#define HILUMI_INFERENCE_SRC_ONNX_GRAPH_INFO_H_

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "hilumi/base/status.h"

namespace hilumi::inference::internal {

inline constexpr int32_t kOnnxFloat = 1;  // TensorProto.DataType FLOAT

struct OnnxTensorInfo {
  std::string name;
  int32_t elem_type = 0;          // TensorProto.DataType; 0 if the type is not a tensor
  bool has_shape = false;         // false: the file declares no shape at all
  std::vector<int64_t> dims;      // -1 where a dimension is symbolic or unknown
  std::vector<std::string> text;  // each dimension as declared: "224", "batch" or "?"

  // "[batch,3,224,224]" (or "[no shape]"), for messages.
  std::string ShapeText() const;
};

struct OnnxGraphInfo {
  int64_t ir_version = 0;
  int64_t opset = 0;                    // of the default domain ("" / "ai.onnx"); 0 if absent
  std::vector<OnnxTensorInfo> inputs;   // graph inputs that are not initializers, in order
  std::vector<OnnxTensorInfo> outputs;  // graph outputs, in order

  const OnnxTensorInfo* FindInput(const std::string& name) const;
  const OnnxTensorInfo* FindOutput(const std::string& name) const;
};

// Name of a TensorProto.DataType ("float32", "int64", ...), for messages.
std::string OnnxTypeName(int32_t elem_type);

// Reads the declarations from the bytes of a .onnx file. DATA_LOSS if the bytes
// are not a protobuf ModelProto with a graph.
Result<OnnxGraphInfo> ReadOnnxGraphInfo(std::string_view bytes);

}  // namespace hilumi::inference::internal

#endif  // HILUMI_INFERENCE_SRC_ONNX_GRAPH_INFO_H_
