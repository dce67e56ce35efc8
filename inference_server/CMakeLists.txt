# The inference server pool: backends (reference, openpi, onnx, synthetic), the
# server (validation, micro-batching, status, hot-swap, HTTP metrics) and the
# pool client that stations use (server choice, budgets, failover).
find_package(yaml-cpp REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs dnn)
# openpi backend: Boost.Beast (header-only) for the websocket client, msgpack-c
# for the wire format. Debian's msgpack-cxx installs msgpack-config.cmake under
# cmake/msgpackc-cxx/ and names its target msgpackc-cxx.
find_package(Boost 1.74 REQUIRED)
find_package(msgpack CONFIG REQUIRED)

add_library(hilumi_inference
  src/validate.cc
  src/backend_registry.cc
  src/synthetic_backend.cc
  src/reference_backend.cc
  src/server.cc
  src/pool_client.cc
  src/observation.cc
  src/openpi_backend.cc
  src/openpi_client.cc
  src/openpi_protocol.cc
  src/msgpack_numpy.cc)
target_include_directories(hilumi_inference PUBLIC include)
target_link_libraries(hilumi_inference
  PUBLIC hilumi_base hilumi_config hilumi_transport hilumi_msg hilumi_metrics hilumi_dataset yaml-cpp
  PRIVATE hilumi_models opencv_core opencv_imgproc opencv_imgcodecs
          Boost::headers msgpackc-cxx Threads::Threads)
hilumi_strict_warnings(hilumi_inference)
if(HILUMI_SANITIZE MATCHES "thread" AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  # GCC's -Wtsan flags the atomic_thread_fence inside Asio's handler calls (TSan
  # does not model fences). Each connection's io_context runs on one thread and
  # hand-offs between threads go through mutexes, so nothing relies on them.
  set_source_files_properties(src/openpi_client.cc PROPERTIES COMPILE_OPTIONS -Wno-tsan)
endif()

# The onnx backend: user models run by OpenCV DNN (docs/onnx.md).
target_sources(hilumi_inference PRIVATE src/onnx_backend.cc src/onnx_graph_info.cc)
target_link_libraries(hilumi_inference PRIVATE opencv_dnn)

if(HILUMI_BUILD_TESTS)
  hilumi_add_gtest(hilumi_inference_test
    SOURCES test/validate_test.cc
            test/pool_test.cc
            test/openpi_protocol_test.cc
            test/openpi_backend_test.cc
    LIBS hilumi_inference opencv_core opencv_imgproc opencv_imgcodecs msgpackc-cxx)
  # The openpi tests: unit tests of the internal codec (src/), and the stand-in
  # openpi server that openpi_backend_test.cc starts.
  target_include_directories(hilumi_inference_test PRIVATE src)
  # The onnx backend's tests build their models with Debian's python3-onnx at run time.
  target_sources(hilumi_inference_test PRIVATE test/onnx_backend_test.cc)
  target_compile_definitions(hilumi_inference_test PRIVATE
    HILUMI_OPENPI_STANDIN="${PROJECT_SOURCE_DIR}/tests/interop/openpi_standin.py"
    HILUMI_PYTHON="/usr/bin/python3"
    HILUMI_ONNX_MODEL_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/test/make_onnx_models.py")
endif()
