# The inference server pool: backends (reference, openpi, onnx, synthetic), the
# server (validation, micro-batching, status, hot-swap, HTTP metrics) and the
# pool client that stations use (server choice, budgets, failover).
find_package(yaml-cpp REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs dnn)

add_library(hilumi_inference
  src/validate.cc
  src/backend_registry.cc
  src/synthetic_backend.cc
  src/reference_backend.cc
  src/server.cc
  src/pool_client.cc
  src/observation.cc)
target_include_directories(hilumi_inference PUBLIC include)
target_link_libraries(hilumi_inference
  PUBLIC hilumi_base hilumi_config hilumi_transport hilumi_msg hilumi_metrics hilumi_dataset yaml-cpp
  PRIVATE hilumi_models hilumi_dataset opencv_core opencv_imgproc opencv_imgcodecs)
hilumi_strict_warnings(hilumi_inference)

# The onnx backend: user models run by OpenCV DNN (docs/onnx.md).
target_sources(hilumi_inference PRIVATE src/onnx_backend.cc src/onnx_graph_info.cc)
target_link_libraries(hilumi_inference PRIVATE opencv_dnn)

if(HILUMI_BUILD_TESTS)
  hilumi_add_gtest(hilumi_inference_test
    SOURCES test/validate_test.cc test/pool_test.cc
    LIBS hilumi_inference opencv_core opencv_imgproc opencv_imgcodecs)

  # The onnx backend's tests build their models with Debian's python3-onnx at run time.
  target_sources(hilumi_inference_test PRIVATE test/onnx_backend_test.cc)
  target_compile_definitions(hilumi_inference_test PRIVATE
    HILUMI_PYTHON="/usr/bin/python3"
    HILUMI_ONNX_MODEL_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/test/make_onnx_models.py")
endif()
