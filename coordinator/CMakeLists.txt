# The coordinator: the ledger of rounds, budgets, leases and segments
# (SQLite), and the service that puts it behind DDS.
find_package(PkgConfig REQUIRED)
pkg_check_modules(SQLITE3 REQUIRED IMPORTED_TARGET sqlite3)
find_package(nlohmann_json REQUIRED)

add_library(hilumi_coordinator
  src/sqlite.cc
  src/ledger.cc)
target_include_directories(hilumi_coordinator PUBLIC include)
target_link_libraries(hilumi_coordinator
  PUBLIC hilumi_base hilumi_dataset
  PRIVATE PkgConfig::SQLITE3)
hilumi_strict_warnings(hilumi_coordinator)

if(HILUMI_BUILD_TRANSPORT)
  pkg_check_modules(CPP_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
  target_sources(hilumi_coordinator PRIVATE src/coordinator.cc src/dashboard.cc src/fleet.cc
                                            src/admin_client.cc)
  target_link_libraries(hilumi_coordinator PUBLIC hilumi_transport hilumi_msg
                        PRIVATE hilumi_inference hilumi_metrics nlohmann_json::nlohmann_json
                                PkgConfig::CPP_HTTPLIB)
endif()

if(HILUMI_BUILD_TESTS)
  hilumi_add_gtest(hilumi_coordinator_test
    SOURCES test/ledger_test.cc
    LIBS hilumi_coordinator PkgConfig::SQLITE3)
  target_include_directories(hilumi_coordinator_test PRIVATE src)
  if(HILUMI_BUILD_TRANSPORT)
    find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
    target_sources(hilumi_coordinator_test PRIVATE test/coordinator_test.cc test/fleet_test.cc)
    target_link_libraries(hilumi_coordinator_test PRIVATE opencv_core opencv_imgcodecs
                          PkgConfig::CPP_HTTPLIB)
    # The coordinator as a process, killed and restarted while stations upload over DDS.
    hilumi_add_gtest(hilumi_coordinator_kill_test
      SOURCES test/kill_test.cc
      LIBS hilumi_coordinator opencv_core opencv_imgcodecs)
    target_compile_definitions(hilumi_coordinator_kill_test PRIVATE
      HILUMI_BIN="$<TARGET_FILE:hilumi>")
    add_dependencies(hilumi_coordinator_kill_test hilumi)
    # The dashboard in Debian's headless chromium (deploy/packages.txt); the screenshot
    # goes to build/artifacts/dashboard.png.
    hilumi_add_gtest(hilumi_dashboard_test
      SOURCES test/dashboard_test.cc
      LIBS hilumi_coordinator opencv_core opencv_imgcodecs)
    target_compile_definitions(hilumi_dashboard_test PRIVATE
      HILUMI_ARTIFACT_DIR_DEFAULT="${PROJECT_BINARY_DIR}/artifacts")
  endif()
endif()
