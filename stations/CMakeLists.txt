# Operator stations: sources, detectors, the crash-safe spool, and the host that runs
# one or many stations on one DDS participant (`hilumi station`).
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio)
add_library(hilumi_stations src/spool.cc src/detectors.cc src/sources.cc src/station.cc
            src/config.cc)
target_include_directories(hilumi_stations PUBLIC include)
target_link_libraries(hilumi_stations PUBLIC hilumi_base hilumi_dataset hilumi_math hilumi_sim
                      hilumi_transport hilumi_msg hilumi_inference hilumi_config hilumi_models
                      PRIVATE nlohmann_json::nlohmann_json opencv_imgproc opencv_videoio)
hilumi_strict_warnings(hilumi_stations)

if(HILUMI_BUILD_TESTS)
  hilumi_add_gtest(hilumi_stations_test
    SOURCES test/spool_test.cc test/detectors_test.cc test/capture_source_test.cc
            test/config_test.cc
    LIBS hilumi_stations opencv_imgcodecs opencv_videoio)
  target_compile_definitions(hilumi_stations_test PRIVATE HILUMI_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()

if(HILUMI_BUILD_TESTS)
  # Simulated stations against a reference server and the coordinator over real DDS.
  hilumi_add_gtest(hilumi_station_e2e_test
    SOURCES test/station_test.cc
    LIBS hilumi_stations hilumi_coordinator)
  target_compile_definitions(hilumi_station_e2e_test PRIVATE HILUMI_BIN="$<TARGET_FILE:hilumi>")
  add_dependencies(hilumi_station_e2e_test hilumi)
endif()

if(HILUMI_BUILD_TESTS)
  # `hilumi station` killed with SIGKILL mid-segment and started again on its spool.
  hilumi_add_gtest(hilumi_station_kill_test
    SOURCES test/kill_test.cc
    LIBS hilumi_stations hilumi_coordinator)
  target_compile_definitions(hilumi_station_kill_test PRIVATE HILUMI_BIN="$<TARGET_FILE:hilumi>")
  add_dependencies(hilumi_station_kill_test hilumi)
endif()

if(HILUMI_BUILD_TESTS)
  # The station in a network namespace whose veth is set down for 10 s mid-upload (root).
  add_test(NAME stations.link_cut_mid_upload_loses_nothing
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test/check_link_cut.sh $<TARGET_FILE:hilumi>
                   ${CMAKE_CURRENT_BINARY_DIR}/link_cut)
  set_tests_properties(stations.link_cut_mid_upload_loses_nothing PROPERTIES
                       TIMEOUT 240 SKIP_RETURN_CODE 77 LABELS integration)
endif()

if(HILUMI_BUILD_TESTS)
  # The live table in tmux (capture-pane), and plain lines into a pipe.
  add_test(NAME stations.terminal_table_in_tmux
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test/check_station_tui.sh $<TARGET_FILE:hilumi>
                   ${CMAKE_CURRENT_BINARY_DIR}/station_tui)
  set_tests_properties(stations.terminal_table_in_tmux PROPERTIES TIMEOUT 120 LABELS integration)
endif()
