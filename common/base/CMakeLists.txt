add_library(hilumi_base src/status.cc src/file_util.cc)
target_include_directories(hilumi_base PUBLIC include)
hilumi_strict_warnings(hilumi_base)

if(HILUMI_BUILD_TESTS)
  hilumi_add_gtest(hilumi_base_test SOURCES test/status_test.cc LIBS hilumi_base)
endif()
