# Prometheus text exposition and the /metrics + /healthz HTTP endpoint
# (cpp-httplib) every long-running hilumi process serves.
find_package(PkgConfig REQUIRED)
pkg_check_modules(CPP_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
add_library(hilumi_metrics src/registry.cc src/http_endpoint.cc)
target_include_directories(hilumi_metrics PUBLIC include)
target_link_libraries(hilumi_metrics PUBLIC hilumi_base Threads::Threads PRIVATE PkgConfig::CPP_HTTPLIB)
hilumi_strict_warnings(hilumi_metrics)

if(HILUMI_BUILD_TESTS)
  hilumi_add_gtest(hilumi_metrics_test SOURCES test/registry_test.cc test/http_endpoint_test.cc
                   LIBS hilumi_metrics PkgConfig::CPP_HTTPLIB)
endif()
