# Status/Result, bounded file reads and atomic writes, SHA-256, strict JSON.
find_package(OpenSSL REQUIRED)
add_library(hilumi_base src/status.cc src/file_util.cc src/sha256.cc src/json.cc)
target_include_directories(hilumi_base PUBLIC include)
target_link_libraries(hilumi_base PUBLIC nlohmann_json::nlohmann_json PRIVATE OpenSSL::Crypto)
hilumi_strict_warnings(hilumi_base)

if(HILUMI_BUILD_TESTS)
  hilumi_add_gtest(hilumi_base_test
    SOURCES test/status_test.cc test/file_util_test.cc test/sha256_test.cc test/json_test.cc
    LIBS hilumi_base)
endif()
