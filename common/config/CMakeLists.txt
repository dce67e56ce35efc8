# Strict YAML config reading shared by every component's config file.
find_package(yaml-cpp REQUIRED)
add_library(hilumi_config src/yaml.cc)
target_include_directories(hilumi_config PUBLIC include)
target_link_libraries(hilumi_config PUBLIC hilumi_base yaml-cpp)
hilumi_strict_warnings(hilumi_config)

if(HILUMI_BUILD_TESTS)
  hilumi_add_gtest(hilumi_config_test SOURCES test/yaml_test.cc LIBS hilumi_config)
endif()
